"""The place filter (navhrl/modules/place_filter.py) and its transform: known answers of the
forward recursion, the fit, errors, and the env chain's belief through steps and partial resets."""

from __future__ import annotations

import pytest
import torch

from navhrl.envs import World
from navhrl.modules import LocalCode, PlaceFilter
from navhrl.transforms import PlaceFilterTransform
from tests.nav_worlds import CORRIDOR, coordinate_cache, env_factory


def _three_state_filter(floor: float) -> PlaceFilter:
    """Prototypes at three unit vectors of 2 cells (the statistics the identity), a chain walk
    0 - 1 - 2 and each prototype's mean cells set by hand."""
    filt = PlaceFilter(2, 3, floor)
    code = LocalCode(2, 3)
    code.mean, code.std = torch.zeros(2), torch.ones(2)
    angles = torch.tensor([0.0, 0.5, 1.0]) * torch.pi / 2
    code.centres = torch.stack([angles.cos(), angles.sin()], 1)
    code.sigma = torch.tensor(0.5)
    filt.prototypes = code
    filt.walk = torch.tensor([[0.5, 0.5, 0.0], [0.25, 0.5, 0.25], [0.0, 0.5, 0.5]])
    filt.means = torch.tensor([[1.0, 0.0], [2.0, 2.0], [0.0, 3.0]])
    return filt


def _kernel(filt: PlaceFilter, x: torch.Tensor) -> torch.Tensor:
    u = x / x.norm()
    d2 = ((u - filt.prototypes.centres) ** 2).sum(1)
    w = torch.exp(-d2 / (2 * 0.5**2))
    return w / w.sum()


def test_the_recursion_is_prediction_by_the_walk_then_the_frames_kernel_weights() -> None:
    filt = _three_state_filter(floor=0.1)
    x0, x1 = torch.tensor([1.0, 0.1]), torch.tensor([0.2, 1.0])
    b0 = 0.9 * _kernel(filt, x0) + 0.1 / 3
    torch.testing.assert_close(filt.start(x0), b0)
    prior = b0 @ filt.walk
    post = prior * _kernel(filt, x1)
    b1 = 0.9 * post / post.sum() + 0.1 / 3
    torch.testing.assert_close(filt.update(b0, x1), b1)
    torch.testing.assert_close(filt.decode(b1), b1 @ filt.means)
    assert abs(float(b1.sum()) - 1) < 1e-6


def test_the_walk_lets_the_belief_overrule_a_distant_match() -> None:
    # the robot was at prototype 0 for sure; a frame that matches prototype 2 best is read as
    # 1 (the nearest state the walk reaches in one step), never as 2 (two steps away)
    filt = _three_state_filter(floor=0.0)
    far = torch.tensor([0.0, 1.0])  # prototype 2's centre
    assert int(filt.start(far).argmax()) == 2
    belief = filt.update(torch.tensor([1.0, 0.0, 0.0]), far)
    assert belief[2] == 0 and belief[1] > belief[0] > 0


def test_filter_sequences_restarts_at_each_sequence_and_steps_within_it() -> None:
    filt = _three_state_filter(floor=0.1)
    x = torch.tensor([[1.0, 0.1], [0.2, 1.0], [0.0, 1.0], [1.0, 0.0], [0.7, 0.7]])
    seq = torch.tensor([[0, 0], [0, 0], [0, 0], [0, 1], [0, 1]])  # frames 0-2, then 3-4
    b0 = filt.start(x[0])
    b1 = filt.update(b0, x[1])
    b2 = filt.update(b1, x[2])
    b3 = filt.start(x[3])
    b4 = filt.update(b3, x[4])
    expected = filt.decode(torch.stack([b0, b1, b2, b3, b4]))
    torch.testing.assert_close(filt.filter_sequences(x, seq), expected)
    with pytest.raises(ValueError, match=r"one sequence id per frame: cells \(5, 2\)"):
        filt.filter_sequences(x, seq[:4])


def test_fit_links_consecutive_frames_and_averages_each_prototypes_cells() -> None:
    # two places far apart in cell space, visited in one sequence A A B B, then B A in another
    a, b = torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0])
    cells = torch.stack([a, a * 1.01, b, b * 0.99, b, a]) + 1e-3 * torch.arange(18.0).reshape(6, 3)
    seq = torch.tensor([0, 0, 0, 0, 1, 1])
    filt = PlaceFilter.fit(cells, seq, n_prototypes=2, floor=0.01, seed=0)
    labels = filt.weights(cells).argmax(1)
    assert labels[0] == labels[1] == labels[5] != labels[2] == labels[3] == labels[4]
    ia, ib = int(labels[0]), int(labels[2])
    # each state links to the other only: the lazy walk stays or crosses with probability 1/2
    torch.testing.assert_close(filt.walk, torch.full((2, 2), 0.5))
    torch.testing.assert_close(filt.means[ia], cells[[0, 1, 5]].mean(0))
    torch.testing.assert_close(filt.means[ib], cells[[2, 3, 4]].mean(0))
    assert filt.n_cells == 3 and filt.n_prototypes == 2


def test_fit_and_construction_reject_bad_input() -> None:
    cells = torch.randn(10, 3)
    with pytest.raises(ValueError, match="9 sequence ids for 10 frames"):
        PlaceFilter.fit(cells, torch.zeros(9), 2)
    with pytest.raises(ValueError, match=r"floor must be in \[0, 1\), got 1"):
        PlaceFilter(3, 2, floor=1.0)


def _corridor_filter(cache) -> PlaceFilter:
    """A filter of the corridor cache's cells, its grid rows as exploration sequences."""
    cells = cache.cells[:, :, 0][cache.free]  # [N, n_cells], row by row
    rows = torch.arange(cache.cells.shape[0])[:, None].expand(cache.free.shape)[cache.free]
    return PlaceFilter.fit(cells, rows, n_prototypes=6, floor=0.01, seed=0)


def test_the_chain_filters_each_robots_cells_and_a_partial_reset_restarts_only_its_robots() -> None:
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    filt = _corridor_filter(cache)
    make = env_factory(cache, 4, world, step_size=0.5, max_steps=50)
    plain, filtered = make(3, "random", 7), make(3, "random", 7)
    filtered.transform.insert(1, PlaceFilterTransform(filt))
    raw, obs = plain.reset(), filtered.reset()
    belief = filt.start(raw["place_cells"])
    torch.testing.assert_close(obs["place_belief"], belief)
    torch.testing.assert_close(obs["place_cells"], filt.decode(belief))
    actions = torch.tensor([[0, 2, 4], [1, 1, 6], [2, 0, 0], [7, 3, 5]])
    for action in actions:
        raw = plain.step(raw.set("action", action))["next"]
        obs = filtered.step(obs.set("action", action))["next"]
        belief = filt.update(belief, raw["place_cells"])
        torch.testing.assert_close(obs["place_belief"], belief)
        torch.testing.assert_close(obs["place_cells"], filt.decode(belief))
        torch.testing.assert_close(obs["pose"], raw["pose"])
    assert not torch.allclose(obs["place_cells"], raw["place_cells"])
    # a partial reset as step_and_maybe_reset makes it: the robots' observations with the mask
    mask = torch.tensor([[False], [True], [False]])
    fresh = filtered.reset(obs.clone().set("_reset", mask))
    raw_fresh = plain.reset(raw.clone().set("_reset", mask))
    torch.testing.assert_close(fresh["place_belief"][1], filt.start(raw_fresh["place_cells"][1]))
    torch.testing.assert_close(fresh["place_belief"][[0, 2]], belief[[0, 2]])


def test_a_step_without_the_previous_belief_is_refused() -> None:
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    env = env_factory(cache, 4, world, step_size=0.5, max_steps=50)(2, "random", 0)
    env.transform.insert(1, PlaceFilterTransform(_corridor_filter(cache)))
    obs = env.reset().exclude("place_belief")
    with pytest.raises(KeyError, match="previous observation's 'place_belief'"):
        env.step(obs.set("action", torch.tensor([0, 1])))
