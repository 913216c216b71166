"""The real encoders, precomputed on a fine pose grid (a throughput option for Section 5.4).

Rendering a panorama and running the hierarchical SFA on it costs about 0.5 + 1-3 ms per frame
on a CPU core, far more than the Q-networks. But the place cells depend only on the pose, and
only 8 headings ever occur (every compass action turns the robot to its direction; with
``NavigationEnv(start_heading="compass")`` the start heading is one of them too). So
:class:`PoseCodeCache` renders every position of a square raster (step ``spacing``, covering the
arena's bounding box) at the 8 compass headings once, runs the trained place-cell network on
those frames and stores ``place_cells [nx, ny, 8, C]``. A lookup interpolates the four grid
points around a position bilinearly (at its compass heading): exact at grid poses (the numbers
the live ``EncoderTransform`` produces there) and, since slow features vary smoothly with the
position, close to them in between, so that every move changes the observation. Grid points
that are not in free space take the values of the nearest free grid point (the robot never
stands there; they only enter the interpolation next to walls).

:class:`navhrl.transforms.PoseCacheTransform` looks the cells up at the env's ``pose``: the
drop-in for the place-cell ``EncoderTransform`` in
``TransformedEnv(NavigationEnv(..., pixels=False), Compose(PoseCacheTransform(cache),
MapTransform(pc_gwr)))``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from torch import nn
from tqdm.auto import tqdm

from navhrl.envs.motion import COMPASS_NAMES
from navhrl.envs.navigation_env import compass_index
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World
from navhrl.io import DamagedFileError, load_tensors, save_tensors

__all__ = ["PoseCodeCache"]

N_HEADINGS = len(COMPASS_NAMES)


class PoseCodeCache:
    """Place cells of the 8 compass headings at every point of a square raster.

    Args:
        origin: ``(x, y)`` of grid point ``(0, 0)``.
        spacing: distance between neighbouring grid points.
        cells: ``[nx, ny, 8, C]`` place-cell activities; heading ``k`` is ``k * 45`` degrees.
        free: ``[nx, ny]`` whether the grid point is in free space (else values were copied).
    """

    def __init__(
        self,
        origin: tuple[float, float],
        spacing: float,
        cells: torch.Tensor,
        free: torch.Tensor,
    ) -> None:
        if cells.ndim != 4 or cells.shape[2] != N_HEADINGS:
            raise ValueError(f"cells must be [nx, ny, {N_HEADINGS}, C], got {tuple(cells.shape)}")
        if free.shape != cells.shape[:2]:
            raise ValueError(
                f"free must be [nx, ny] = {tuple(cells.shape[:2])}, got {tuple(free.shape)}"
            )
        self.origin = (float(origin[0]), float(origin[1]))
        self.spacing = float(spacing)
        self.cells, self.free = cells.float(), free.bool()

    @property
    def n_cells(self) -> int:
        return self.cells.shape[-1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape[0], self.cells.shape[1]

    def to(self, device: torch.device | str) -> PoseCodeCache:
        return PoseCodeCache(self.origin, self.spacing, self.cells.to(device), self.free.to(device))

    @staticmethod
    def grid_positions(world: World, spacing: float) -> tuple[torch.Tensor, tuple[int, int]]:
        """Raster positions ``[nx, ny, 2]`` over the world's bounding box, both ends included."""
        if spacing <= 0:
            raise ValueError(f"cache spacing must be > 0, got {spacing}")
        x0, y0, x1, y1 = world.bounds
        nx = int(math.floor((x1 - x0) / spacing + 1e-9)) + 1
        ny = int(math.floor((y1 - y0) / spacing + 1e-9)) + 1
        xs = x0 + spacing * torch.arange(nx, dtype=torch.float64)
        ys = y0 + spacing * torch.arange(ny, dtype=torch.float64)
        gx, gy = torch.meshgrid(xs, ys, indexing="ij")
        return torch.stack([gx, gy], -1).float(), (nx, ny)

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        renderer: PanoramaRenderer,
        encoder: nn.Module,
        spacing: float,
        batch: int = 512,
        progress: bool = False,
    ) -> PoseCodeCache:
        """Render and encode every free grid pose (the real network, no shortcut; cells that
        read the pose, the ideal place cells, are computed at it)."""
        world = renderer.world
        grid, (nx, ny) = cls.grid_positions(world, spacing)
        flat = grid.reshape(-1, 2)
        free = (world.clearance(flat.to(world.device)) > 0).cpu()
        if not free.any():
            raise ValueError(f"no grid point with spacing {spacing} lies in free space")
        pos = flat[free].repeat_interleave(N_HEADINGS, 0)
        heading = torch.arange(N_HEADINGS).repeat(int(free.sum())) * (2 * math.pi / N_HEADINGS)
        parts = []
        for i in tqdm(range(0, len(pos), batch), desc="pose-grid cache", disable=not progress):
            p, h = pos[i : i + batch].to(world.device), heading[i : i + batch].to(world.device)
            if getattr(encoder, "input_key", "pixels") == "pose":  # the ideal place cells
                x = torch.cat([p, h[:, None]], -1)
            else:
                x = renderer.render(p, h)
            parts.append(encoder(x).float().cpu())
        free_cells = torch.cat(parts).reshape(-1, N_HEADINGS, parts[0].shape[-1])
        # grid points outside free space copy their nearest free grid point
        free_idx = free.nonzero()[:, 0]
        nearest = torch.empty(len(flat), dtype=torch.long)
        for i in range(0, len(flat), 4096):
            d = torch.cdist(flat[i : i + 4096], flat[free_idx])
            nearest[i : i + 4096] = free_idx[d.argmin(-1)]
        rank = torch.full((len(flat),), -1, dtype=torch.long)
        rank[free_idx] = torch.arange(len(free_idx))
        cells = free_cells[rank[nearest]].reshape(nx, ny, N_HEADINGS, -1)
        x0, y0, _, _ = world.bounds
        return cls((x0, y0), spacing, cells, free.reshape(nx, ny))

    def lookup(self, pos: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Place cells ``[..., C]`` at positions ``[..., 2]`` and headings ``[...]``: the bilinear
        interpolation of the four grid points around each position (outside the raster: its
        border values) at the nearest compass heading."""
        nx, ny = self.shape
        u = ((pos[..., 0] - self.origin[0]) / self.spacing).clamp(0, nx - 1)
        v = ((pos[..., 1] - self.origin[1]) / self.spacing).clamp(0, ny - 1)
        i0 = u.floor().long().clamp(max=max(nx - 2, 0))
        j0 = v.floor().long().clamp(max=max(ny - 2, 0))
        i1, j1 = (i0 + 1).clamp(max=nx - 1), (j0 + 1).clamp(max=ny - 1)
        fu, fv = (u - i0)[..., None], (v - j0)[..., None]
        k = compass_index(heading)
        c = self.cells
        return (
            c[i0, j0, k] * (1 - fu) * (1 - fv)
            + c[i1, j0, k] * fu * (1 - fv)
            + c[i0, j1, k] * (1 - fu) * fv
            + c[i1, j1, k] * fu * fv
        )

    def save(self, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
        """Write the cache as safetensors with a digest of its contents (temporary file, then
        rename)."""
        header = {"origin": f"{self.origin[0]!r},{self.origin[1]!r}", "spacing": repr(self.spacing)}
        header.update({k: str(v) for k, v in (meta or {}).items()})
        return save_tensors(path, {"cells": self.cells, "free": self.free}, header)

    @classmethod
    def load(cls, path: str | Path) -> PoseCodeCache:
        """Read a cache written by :meth:`save`, verified against its digest (a damaged file
        raises :class:`navhrl.io.DamagedFileError` naming it)."""
        advice = "delete it to build it again"
        tensors, header = load_tensors(path, advice)
        try:
            ox, oy = (float(v) for v in header["origin"].split(","))
            spacing, cells, free = float(header["spacing"]), tensors["cells"], tensors["free"]
        except (KeyError, ValueError) as err:
            raise DamagedFileError(path, f"is not a pose-grid cache ({err!r})", advice) from None
        if not torch.isfinite(cells).all():
            raise DamagedFileError(path, "holds NaN or infinite place cells", advice)
        return cls((ox, oy), spacing, cells, free)
