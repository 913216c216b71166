"""The place cells' local code (navhrl/modules/local_code.py): known answers, the fit, errors,
and the Q-networks and trainer that read it."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.envs.world import World
from navhrl.modules.local_code import LocalCode
from navhrl.modules.qnets import H_DQN, L_DQN, FlatDQN, Standardize
from tests.nav_worlds import CORRIDOR, coordinate_cache, corridor_recipe_trainer


def _code(centres: torch.Tensor, sigma: float) -> LocalCode:
    code = LocalCode(centres.shape[1], centres.shape[0])
    code.centres = centres.float()
    code.sigma = torch.tensor(sigma)
    return code  # mean 0, std 1: the unit vector of the input itself


def test_activities_are_gaussians_of_the_distance_on_the_unit_sphere() -> None:
    e = torch.eye(3)
    code = _code(e[:2], sigma=0.5)
    # (3, 0, 0) normalises to e0: distance 0 to e0, sqrt(2) to e1
    a = code(torch.tensor([[3.0, 0.0, 0.0], [0.0, 0.0, -2.0]]))
    torch.testing.assert_close(a[0], torch.tensor([1.0, math.exp(-2 / (2 * 0.25))]))
    # (0, 0, -1) is sqrt(2) from both centres
    torch.testing.assert_close(a[1], torch.full((2,), math.exp(-2 / 0.5)))
    # at distance sigma from a centre: exp(-1/2)
    theta = 2 * math.asin(0.5 / 2)  # chord 0.5 on the unit circle
    x = torch.tensor([[math.cos(theta), math.sin(theta), 0.0]])
    torch.testing.assert_close(code(x)[0, 0], torch.tensor(math.exp(-0.5)))


def test_weights_are_the_activities_normalised_to_sum_one() -> None:
    code = _code(torch.eye(3)[:2], sigma=0.5)
    x = torch.tensor([[3.0, 0.0, 0.0], [0.0, 0.0, -2.0]])
    near, far = 1.0, math.exp(-2 / (2 * 0.25))
    expected = torch.tensor([[near, far], [1.0, 1.0]])
    torch.testing.assert_close(code.weights(x), expected / expected.sum(1, keepdim=True))


def test_standardisation_uses_the_fitted_statistics() -> None:
    code = _code(torch.tensor([[1.0, 0.0]]), sigma=1.0)
    code.mean = torch.tensor([10.0, -5.0])
    code.std = torch.tensor([2.0, 4.0])
    # (12, -5) -> z = (1, 0): at the centre
    torch.testing.assert_close(code(torch.tensor([12.0, -5.0])), torch.tensor([1.0]))
    # (10, -1) -> z = (0, 1): sqrt(2) away
    torch.testing.assert_close(code(torch.tensor([10.0, -1.0])), torch.tensor([math.exp(-1.0)]))


def test_fit_finds_separated_clusters_and_sets_the_width_from_their_spacing() -> None:
    g = torch.Generator().manual_seed(0)
    directions = torch.tensor([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])
    cells = torch.cat([d + 0.01 * torch.randn(200, 4, generator=g) for d in directions])
    code = LocalCode.fit(cells, n_centres=3, width=2.0, seed=0)
    # the centres are the clusters' mean unit vectors (k-means' fixed point), in some order
    means = code.unit(cells).view(3, 200, 4).mean(1)
    d = torch.cdist(means, code.centres)
    assert sorted(d.argmin(1).tolist()) == [0, 1, 2]
    torch.testing.assert_close(code.centres[d.argmin(1)], means, atol=1e-5, rtol=0)
    gaps = torch.cdist(code.centres, code.centres) + torch.diag(torch.full((3,), torch.inf))
    torch.testing.assert_close(code.sigma, 2.0 * gaps.min(1).values.median())
    # each frame is coded closest to its own cluster's centre
    a = code(cells)
    assert torch.equal(a.argmax(1).view(3, 200), d.argmin(1).view(3, 1).expand(3, 200))


def test_fit_is_reproducible_and_seeded() -> None:
    cells = torch.randn(400, 6, generator=torch.Generator().manual_seed(1))
    a = LocalCode.fit(cells, 8, seed=3)
    b = LocalCode.fit(cells, 8, seed=3)
    c = LocalCode.fit(cells, 8, seed=4)
    assert torch.equal(a.centres, b.centres) and torch.equal(a.sigma, b.sigma)
    assert not torch.equal(a.centres, c.centres)


@pytest.mark.parametrize(
    ("cells", "kwargs", "message"),
    [
        (torch.randn(10, 3), {"n_centres": 11}, "n_centres must be in \\[2, 10\\]"),
        (torch.randn(10, 3), {"n_centres": 1}, "n_centres must be in"),
        (torch.randn(10, 3), {"n_centres": 4, "width": 0.0}, "width must be > 0, got 0.0"),
        (torch.randn(10), {"n_centres": 2}, "needs place cells \\[N, n_cells\\]"),
        (torch.full((10, 3), float("nan")), {"n_centres": 2}, "NaN or inf"),
    ],
)
def test_bad_fits_are_named(cells, kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        LocalCode.fit(cells, **kwargs)


def test_wrong_cell_count_is_named() -> None:
    code = LocalCode.fit(torch.randn(50, 4), 5)
    with pytest.raises(ValueError, match=r"expected place cells \[\.\.\., 4\], got \(2, 3\)"):
        code(torch.randn(2, 3))
    with pytest.raises(ValueError, match="code reads 4 place cells, the network 30"):
        H_DQN(30, 14, code=code)


def test_q_networks_read_the_code_and_save_it() -> None:
    code = LocalCode.fit(torch.randn(300, 30, generator=torch.Generator().manual_seed(2)), 16)
    for net, inputs in (
        (H_DQN(30, 14, code=code), ()),
        (L_DQN(30, 14, code=code), (torch.eye(14)[:2],)),
        (FlatDQN(30, code=code), ()),
    ):
        cells = torch.randn(2, 30)
        assert net.net[0].in_features == 16 + (14 if inputs else 0)
        feats = net.features(cells, *inputs)
        torch.testing.assert_close(feats[:, :16], code(cells))
        assert "norm.centres" in net.state_dict()
    assert isinstance(H_DQN(30, 14).norm, Standardize)  # without a code: the standardised cells


def test_the_trainer_builds_every_network_on_its_own_copy_of_the_code() -> None:
    cache = coordinate_cache(World(CORRIDOR), 0.5, bands=4)  # the corridor trainer's cells
    code = LocalCode.fit(cache.cells[cache.free].reshape(-1, cache.n_cells), 6)
    with pytest.raises(ValueError, match="input_code=local needs the local code"):
        corridor_recipe_trainer("hrl", input_code="local")
    local = corridor_recipe_trainer("hrl", local_code=code, input_code="local")
    high, low = local.high.qnet, local.low.qnet
    assert isinstance(high.norm, LocalCode) and isinstance(low.norm, LocalCode)
    assert high.norm is not low.norm
    torch.testing.assert_close(high.norm.centres, code.centres)
    flat = corridor_recipe_trainer("ddqn", local_code=code, input_code="local")
    assert isinstance(flat.low.qnet.norm, LocalCode)
    # without the setting the networks read the standardised cells, whatever is passed
    assert isinstance(corridor_recipe_trainer("hrl", local_code=code).low.qnet.norm, Standardize)
