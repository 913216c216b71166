"""An oracle pose code for the navigation diagnostics (not part of the package).

A :class:`PoseCodeCache` whose "place cells" are 24 Gaussian bumps of the true position (a 6 x 4
grid of centres, width = their spacing) plus cos/sin of the heading, and whose nodes are the
Voronoi regions of k-means centroids of free space: a smooth, heading-invariant position code
and position-only nodes, to separate the learner from the representation.
"""

from __future__ import annotations

import math

import torch

from navhrl.envs.pose_cache import N_HEADINGS, PoseCodeCache
from navhrl.envs.world import World


def kmeans_nodes(points: torch.Tensor, free: torch.Tensor, n_nodes: int, iters: int = 50):
    """Nearest of ``n_nodes`` k-means centroids of the free points, for every point."""
    pts = points[free]
    gen = torch.Generator().manual_seed(0)
    centroids = pts[torch.randperm(len(pts), generator=gen)[:n_nodes]].clone()
    for _ in range(iters):
        label = torch.cdist(pts, centroids).argmin(1)
        for k in range(n_nodes):
            if (label == k).any():
                centroids[k] = pts[label == k].mean(0)
    return torch.cdist(points, centroids).argmin(1)


def oracle_cache(world: World, spacing: float, n_nodes: int) -> PoseCodeCache:
    """The oracle code and k-means nodes on the pose grid of ``spacing``."""
    grid, (nx, ny) = PoseCodeCache.grid_positions(world, spacing)
    flat = grid.reshape(-1, 2)
    free = world.clearance(flat) > 0
    x0, y0, x1, y1 = world.bounds
    cx = torch.linspace(x0 + 5, x1 - 5, 6)
    cy = torch.linspace(y0 + 5, y1 - 5, 4)
    centres = torch.stack(torch.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)
    width = float(cx[1] - cx[0])
    bumps = torch.exp(-(torch.cdist(flat, centres) ** 2) / (2 * width**2))
    angle = torch.arange(N_HEADINGS) * (2 * math.pi / N_HEADINGS)
    heading = torch.stack([angle.cos(), angle.sin()], -1)
    cells = torch.cat(
        [
            bumps[:, None].expand(-1, N_HEADINGS, -1),
            heading[None].expand(len(flat), -1, -1),
        ],
        -1,
    )
    node = kmeans_nodes(flat, free, n_nodes)
    return PoseCodeCache(
        (x0, y0),
        spacing,
        cells.reshape(nx, ny, N_HEADINGS, -1).contiguous(),
        node[:, None].expand(-1, N_HEADINGS).reshape(nx, ny, N_HEADINGS).contiguous(),
        free.reshape(nx, ny),
    )
