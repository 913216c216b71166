"""Known answers for the cell analysis (Eq. 8) and the read-out errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from navhrl.envs import World
from navhrl.stages.cells_analysis import entropies, knn_decoding_error, pose_grid, separation

P, D = 50, 36


def _synthetic() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    pos_profile = torch.rand(P, generator=gen)
    theta = torch.arange(D) * 2 * math.pi / D
    place = pos_profile[:, None].expand(P, D)  # depends on position only
    hd = torch.cos(theta - 1.0)[None, :].expand(P, D)  # depends on direction only
    return torch.stack([place, hd], -1), pos_profile, theta


def test_entropies_of_pure_cells() -> None:
    act, pos_profile, theta = _synthetic()
    h_dir, h_pos = entropies(act)
    # invariant to direction -> uniform over directions; invariant to position -> uniform
    assert h_dir[0] == pytest.approx(math.log(D), abs=1e-5)
    assert h_pos[1] == pytest.approx(math.log(P), abs=1e-5)

    # the peaked profiles, by hand with numpy
    def by_hand(profile: np.ndarray) -> float:
        a = profile - profile.min()
        a = a / a.sum()
        a = a[a > 0]
        return float(-(a * np.log(a)).sum())

    assert h_pos[0] == pytest.approx(by_hand(pos_profile.numpy()), rel=1e-5)
    assert h_dir[1] == pytest.approx(by_hand(np.cos(theta.numpy() - 1.0)), rel=1e-5)
    assert h_dir[1] < h_dir[0] and h_pos[0] < h_pos[1]


def test_entropy_input_shape() -> None:
    with pytest.raises(ValueError, match=r"\[positions, directions, cells\]"):
        entropies(torch.zeros(3, 4))


def test_separation() -> None:
    assert separation(torch.tensor([3.0, 2.0, 0.5]), torch.tensor([1.0, 0.2])) == pytest.approx(
        2 / 3
    )


def test_knn_read_out_known_answers() -> None:
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(800, 2, generator=gen) * 10
    # features that are the positions: near-perfect read-out; noise features: large error
    assert knn_decoding_error(pos, pos) < 0.3
    assert knn_decoding_error(torch.randn(800, 5, generator=gen), pos) > 2.0
    angle = torch.rand(800, generator=gen) * 2 * math.pi - math.pi
    feats = torch.stack([torch.cos(angle), torch.sin(angle)], -1)
    assert knn_decoding_error(feats, angle, circular=True) < math.radians(3)


def test_pose_grid_respects_clearance() -> None:
    world = World("two_boxes")
    grid = pose_grid(world, 2.0, 12, 2.0)
    assert (world.clearance(grid.positions) >= 2.0).all()
    assert len(grid.headings) == 12 and grid.ij.max(0).values.tolist() < list(grid.shape)
    with pytest.raises(ValueError, match="clearance >= 100"):
        pose_grid(world, 2.0, 12, 100.0)
