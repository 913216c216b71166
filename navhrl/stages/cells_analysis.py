"""Do the learned cells behave as place and head-direction cells? (Section 5.2, Figure 5, Eq. 8)

Cells are probed on a grid of poses (positions x headings): ``activity[p, d, c]`` is cell ``c``'s
response to the panorama at position ``p`` facing heading ``d``. From it come the spatial firing
maps (averaged over directions), the directional tuning curves (averaged over positions), and the
entropies of Eq. 8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from tqdm.auto import tqdm

from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World

__all__ = [
    "PoseGrid",
    "pose_grid",
    "probe",
    "encode_frames",
    "entropies",
    "separation",
    "knn_decoding_error",
    "cells_headline",
]


@dataclass
class PoseGrid:
    """Positions ``[P, 2]`` on a regular grid (``ij`` indices into a ``shape`` raster, for
    plotting) and headings ``[D]`` (radians)."""

    positions: torch.Tensor
    ij: torch.Tensor
    shape: tuple[int, int]
    headings: torch.Tensor
    extent: tuple[float, float, float, float]


def pose_grid(world: World, spacing: float, n_headings: int, clearance: float) -> PoseGrid:
    """Grid positions with at least ``clearance`` to every wall, and ``n_headings`` directions."""
    if spacing <= 0 or n_headings < 1:
        raise ValueError(f"spacing must be > 0 and headings >= 1, got {spacing}, {n_headings}")
    x0, y0, x1, y1 = world.bounds
    xs = torch.arange(x0 + spacing / 2, x1, spacing)
    ys = torch.arange(y0 + spacing / 2, y1, spacing)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    pos = torch.stack([gx.reshape(-1), gy.reshape(-1)], -1)
    ij = torch.stack(
        torch.meshgrid(torch.arange(len(ys)), torch.arange(len(xs)), indexing="ij"), -1
    )
    keep = world.clearance(pos.to(world.device)).cpu() >= clearance
    if not keep.any():
        raise ValueError(f"no grid position has clearance >= {clearance}")
    headings = torch.arange(n_headings) * (2 * math.pi / n_headings) - math.pi
    return PoseGrid(
        pos[keep], ij.reshape(-1, 2)[keep], (len(ys), len(xs)), headings, (x0, x1, y0, y1)
    )


def reads_pose(net: nn.Module) -> bool:
    """Whether ``net`` computes its cells from poses (``input_key = "pose"``: the ideal place
    cells, :class:`navhrl.modules.IdealPlaceCells`) rather than from images."""
    return getattr(net, "input_key", "pixels") == "pose"


@torch.no_grad()
def encode_frames(
    net: nn.Module, frames: torch.Tensor, batch: int = 512, pose: torch.Tensor | None = None
) -> torch.Tensor:
    """Run ``net`` over ``frames [N, H, W, C]`` in batches (CPU tensors in, CPU tensors out);
    a network that reads poses (:func:`reads_pose`) runs on the frames' ``pose [N, 3]``."""
    if reads_pose(net):
        if pose is None:
            raise ValueError(f"{type(net).__name__} reads poses: pass the frames' pose")
        frames = pose
    dev = next(iter(net.buffers())).device
    outs = [net(frames[i : i + batch].to(dev)).cpu() for i in range(0, len(frames), batch)]
    return torch.cat(outs)


@torch.no_grad()
def probe(
    nets: dict[str, nn.Module],
    renderer: PanoramaRenderer,
    grid: PoseGrid,
    progress: bool = False,
    batch: int = 256,
) -> dict[str, torch.Tensor]:
    """Responses ``[P, D, cells]`` of each network to every pose of the grid."""
    n_pos, n_dir = len(grid.positions), len(grid.headings)
    pos = grid.positions.repeat_interleave(n_dir, 0)
    heading = grid.headings.repeat(n_pos)
    out: dict[str, list[torch.Tensor]] = {name: [] for name in nets}
    for i in tqdm(range(0, len(pos), batch), desc="probing cells", disable=not progress):
        p, h = pos[i : i + batch], heading[i : i + batch]
        frames = renderer.render(p, h)
        for name, net in nets.items():
            x = torch.cat([p, h[:, None]], -1).to(frames.device) if reads_pose(net) else frames
            out[name].append(net(x).cpu())
    return {name: torch.cat(v).reshape(n_pos, n_dir, -1) for name, v in out.items()}


def _normalised(mean_activity: torch.Tensor) -> torch.Tensor:
    """Turn mean activities ``[K, cells]`` into distributions over ``K`` (non-negative, sum 1)."""
    shifted = mean_activity - mean_activity.amin(0, keepdim=True)
    total = shifted.sum(0, keepdim=True)
    uniform = torch.full_like(shifted, 1.0 / shifted.shape[0])
    # a profile flat up to float rounding (a cell blind to that variable) is uniform
    flat = shifted.amax(0, keepdim=True) <= 1e-6 * mean_activity.abs().amax(0, keepdim=True)
    return torch.where((total > 0) & ~flat, shifted / total.clamp(min=1e-30), uniform)


def entropies(activity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 8: ``H_dir`` and ``H_pos`` of every cell from ``activity [P, D, cells]``.

    ``a_theta`` is the cell's activity at direction theta averaged over positions, ``a_i`` at
    position i averaged over directions. Cell outputs are signed (SFA/ICA), so each averaged
    profile is shifted to a minimum of 0 and normalised to sum 1 before taking
    ``-sum a ln a``. A place cell is invariant to direction (``H_dir`` near ``ln D``), a
    head-direction cell to position (``H_pos`` near ``ln P``).
    """
    if activity.ndim != 3:
        raise ValueError(
            f"activity must be [positions, directions, cells], got {tuple(activity.shape)}"
        )

    def entropy(p: torch.Tensor) -> torch.Tensor:
        return -(p * torch.log(p.clamp(min=1e-30))).sum(0)

    h_dir = entropy(_normalised(activity.mean(0)))
    h_pos = entropy(_normalised(activity.mean(1)))
    return h_dir, h_pos


def separation(h_dir_place: torch.Tensor, h_dir_hd: torch.Tensor) -> float:
    """Fraction of place cells whose ``H_dir`` exceeds every head-direction cell's ``H_dir``."""
    return float((h_dir_place > h_dir_hd.max()).float().mean())


def knn_decoding_error(
    features: torch.Tensor, targets: torch.Tensor, k: int = 5, holdout: float = 0.25, seed: int = 0,
    circular: bool = False,
) -> float:  # fmt: skip
    """Median error of a k-nearest-neighbour read-out of ``targets`` from ``features``.

    A held-out fraction of the rows is decoded from the rest. For ``circular`` targets (angles in
    radians) the error is the absolute angular difference of the circular mean of the neighbours.
    """
    gen = torch.Generator().manual_seed(seed)
    perm = torch.randperm(len(features), generator=gen)
    n_test = max(1, int(len(features) * holdout))
    test, train = perm[:n_test], perm[n_test:]
    f = features.double()
    f = (f - f[train].mean(0)) / f[train].std(0).clamp(min=1e-12)
    nn_idx = torch.cdist(f[test], f[train]).topk(k, largest=False).indices
    neigh = targets[train][nn_idx]  # [n_test, k, ...]
    if circular:
        guess = torch.atan2(torch.sin(neigh).mean(1), torch.cos(neigh).mean(1))
        err = torch.remainder(guess - targets[test] + math.pi, 2 * math.pi) - math.pi
        return float(err.abs().median())
    return float((neigh.mean(1) - targets[test]).norm(dim=-1).median())


def cells_headline(metrics: dict) -> list[tuple[str, str]]:
    """The cells stage's headline numbers (its ``summary.json`` metrics) as ``(cells, text)``
    lines: k-NN read-out errors and the median entropies of Eq. 8 per population."""
    lines = []
    for name in ("place_cells", "hd_cells"):
        if name in metrics:
            m = metrics[name]
            lines.append((name, (
                f"k-NN position error {m['position_error_knn']:.2f}, heading error "
                f"{m['heading_error_deg_knn']:.1f} deg, median H_dir {m['H_dir_median']:.2f} / "
                f"H_pos {m['H_pos_median']:.2f}"
            )))  # fmt: skip
    return lines
