"""The ideal place cells (an upper bound on perception): Gaussian fields of the true position,
spread over the free space, read by the same chain as the learned cells."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

from navhrl.checkpoints import load_module, save_module
from navhrl.envs import PanoramaRenderer, World
from navhrl.envs.navigation_env import NavigationEnv
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.modules import IdealPlaceCells
from navhrl.stages.cells_analysis import encode_frames
from navhrl.transforms import EncoderTransform


@pytest.fixture(scope="module")
def world() -> World:
    return World("two_boxes")


def test_a_field_is_a_gaussian_of_the_position_and_ignores_the_heading() -> None:
    cells = IdealPlaceCells(2)
    cells.centres.copy_(torch.tensor([[0.0, 0.0], [3.0, 4.0]]))
    cells.width.fill_(2.0)
    pose = torch.tensor([[0.0, 0.0, 0.0], [0.0, 2.0, 1.0], [3.0, 4.0, -2.0], [0.0, 2.0, 3.0]])
    out = cells(pose)
    assert torch.allclose(out[0], torch.tensor([1.0, math.exp(-25 / 8)]))
    assert torch.allclose(out[1, 0], torch.tensor(math.exp(-0.5)))  # one width away
    assert torch.allclose(out[2, 1], torch.tensor(1.0))
    assert torch.equal(out[1], out[3])  # same position, another heading
    assert out.shape == (4, 2)


def test_place_spreads_the_centres_over_the_free_space_reproducibly(world) -> None:
    a = IdealPlaceCells(30).place(world, seed=3)
    b = IdealPlaceCells(30).place(world, seed=3)
    assert torch.equal(a.centres, b.centres) and torch.equal(a.width, b.width)
    assert bool((world.clearance(a.centres) >= 0.5).all())
    d = torch.cdist(a.centres.double(), a.centres.double())
    d.fill_diagonal_(float("inf"))
    nearest = d.amin(-1)
    assert float(a.width) == pytest.approx(0.5 * float(nearest.mean()), rel=1e-6)
    # farthest-point sampling: no two centres much closer than the typical spacing
    assert float(nearest.min()) > 0.5 * float(nearest.mean())
    # every free position is near some centre (within 2.5 widths), so some cell fires there
    probe = world.sample_free(500, 0.5, torch.Generator().manual_seed(0))
    assert float(a(probe).amax(-1).min()) > math.exp(-(2.5**2) / 2)
    other = IdealPlaceCells(30).place(world, seed=4)
    assert not torch.equal(a.centres, other.centres)


def test_unplaced_cells_and_bad_sizes_are_refused(world, tmp_path) -> None:
    with pytest.raises(ValueError, match="output_dim must be >= 2"):
        IdealPlaceCells(1)
    with pytest.raises(RuntimeError, match="place"):
        IdealPlaceCells(4)(torch.zeros(1, 3))
    with pytest.raises(ValueError, match=r"poses \[\.\.\., >= 2\]"):
        IdealPlaceCells(4).place(world)(torch.zeros(3, 1))
    cells = IdealPlaceCells(4).place(world, seed=1)
    path = save_module(cells, tmp_path / "ideal.safetensors", {"kind": "place_cells"})
    back = load_module(IdealPlaceCells(4), path, expect={"kind": "place_cells"})
    assert back.is_trained and torch.equal(back.centres, cells.centres)


def test_the_chain_and_the_pose_grid_read_the_pose(world) -> None:
    """``encode_frames``, the pose-grid cache and the live ``EncoderTransform`` all feed the
    ideal cells the pose, and agree with a direct call."""
    cells = IdealPlaceCells(6).place(world, seed=0)
    pose = torch.tensor([[2.0, 2.0, 0.0], [7.5, 3.0, 1.0]])
    direct = cells(pose)
    frames = torch.zeros(2, 4, 4, 3, dtype=torch.uint8)  # never read
    assert torch.equal(encode_frames(cells, frames, pose=pose), direct)
    with pytest.raises(ValueError, match="reads poses"):
        encode_frames(cells, frames)
    renderer = PanoramaRenderer(world, width=16, height=4)
    cache = PoseCodeCache.build(renderer, cells, spacing=0.5)
    on_grid = torch.tensor([[2.0, 2.0], [7.5, 3.0]])
    assert torch.allclose(cache.lookup(on_grid, pose[:, 2]), direct, atol=1e-6)
    env = TransformedEnv(
        NavigationEnv(world, batch_size=2, renderer=renderer, pixels=False, start_mode="fixed"),
        Compose(EncoderTransform(cells, "pose", "place_cells", input_dims=1)),
    )
    obs = env.reset()
    assert torch.allclose(obs["place_cells"], cells(obs["pose"]))
    nxt = env.step(obs.set("action", torch.tensor([0, 2])))["next"]
    assert torch.allclose(nxt["place_cells"], cells(nxt["pose"]))
