"""The world's geometry in torch: wall segments, clearance and free-space tests (Section 5.1).

Every wall, the arena boundary and each face of a box obstacle is a line segment. Walls and
obstacles share one height (RatLab's default: 10 units), so the nearest segment along a ray is all
a camera column needs. All queries are batched over positions and run on the world's device.
"""

from __future__ import annotations

import math

import torch

from navhrl.envs.layouts import Layout, make_layout
from navhrl.envs.textures import MATERIALS

__all__ = ["World"]


def _ccw(polygon: list[tuple[float, float]]) -> list[tuple[float, float]]:
    area = 0.0
    for i, (x0, y0) in enumerate(polygon):
        x1, y1 = polygon[(i + 1) % len(polygon)]
        area += x0 * y1 - x1 * y0
    return polygon if area > 0 else polygon[::-1]


def _wall_material(dx: float, dy: float) -> int:
    """Material of a boundary edge from the direction its inner side faces.

    A counter-clockwise edge has the arena on its left: an inward normal pointing north means the
    south wall, west means the east wall, and so on (one texture per compass side).
    """
    normal_angle = math.atan2(dx, -dy)  # angle of (-dy, dx)
    quadrant = round(normal_angle / (math.pi / 2)) % 4  # 0: E, 1: N, 2: W, 3: S
    return {1: 0, 2: 1, 3: 2, 0: 3}[quadrant]


class World:
    """Segments and free-space queries for a :class:`Layout`.

    Args:
        layout: a layout, its registered name, or a config mapping.
        wall_height: height of walls and obstacles (RatLab: 10).
        device: where the geometry tensors live.
    """

    def __init__(
        self,
        layout: Layout | str = "two_boxes",
        wall_height: float = 10.0,
        device: torch.device | str = "cpu",
    ) -> None:
        self.layout = make_layout(layout)
        self.wall_height = float(wall_height)
        self.device = torch.device(device)
        if self.wall_height <= 0:
            raise ValueError(f"wall_height must be > 0, got {wall_height}")
        starts, ends, materials = [], [], []
        boundary = _ccw([tuple(p) for p in self.layout.boundary])
        for i, p0 in enumerate(boundary):
            p1 = boundary[(i + 1) % len(boundary)]
            starts.append(p0)
            ends.append(p1)
            materials.append(_wall_material(p1[0] - p0[0], p1[1] - p0[1]))
        self.n_boundary = len(starts)
        for x0, y0, x1, y1 in self.layout.walls:
            starts.append((x0, y0))
            ends.append((x1, y1))
            materials.append(_wall_material(x1 - x0, y1 - y0))
        obstacle = MATERIALS.index("obstacle")
        for x0, y0, x1, y1 in self.layout.boxes:
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            for i in range(4):
                starts.append(corners[i])
                ends.append(corners[(i + 1) % 4])
                materials.append(obstacle)
        kw = {"dtype": torch.float32, "device": self.device}
        self.seg_start = torch.tensor(starts, **kw)  # [S, 2]
        self.seg_vec = torch.tensor(ends, **kw) - self.seg_start  # [S, 2]
        self.seg_length = self.seg_vec.norm(dim=-1)
        if (self.seg_length <= 0).any():
            raise ValueError("layout has a wall segment of zero length")
        self.seg_material = torch.tensor(materials, dtype=torch.long, device=self.device)
        # texture coordinate offset per segment, so that faces show different parts of a texture
        self.seg_u_offset = torch.cumsum(self.seg_length, 0) - self.seg_length
        self.boxes = torch.tensor(self.layout.boxes, **kw).reshape(-1, 4)
        self.boundary = torch.tensor(boundary, **kw)
        # even-odd test constants per boundary edge (horizontal edges never cross: slope 0)
        b0, b1 = self.boundary, torch.roll(self.boundary, -1, 0)
        dy = b1[:, 1] - b0[:, 1]
        slope = torch.where(dy == 0, torch.zeros_like(dy), (b1[:, 0] - b0[:, 0]) / dy)
        self._edges = torch.stack([b0[:, 1], b1[:, 1], b0[:, 0], slope])
        self._box_cols = self.boxes.T.contiguous()

    @property
    def n_segments(self) -> int:
        return self.seg_start.shape[0]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.layout.bounds

    def to(self, device: torch.device | str) -> World:
        return World(self.layout, self.wall_height, device)

    def clearance(self, pos: torch.Tensor) -> torch.Tensor:
        """Distance from each position ``[..., 2]`` to the nearest segment; negative inside an
        obstacle or outside the arena."""
        p = pos[..., None, :]  # [..., 1, 2]
        rel = p - self.seg_start
        v = self.seg_vec
        s = (rel * v).sum(-1) / self.seg_length**2
        # inside a segment's span: the perpendicular distance |rel x v| / |v| (exactly 0 for a
        # point on the segment, unlike the distance to the projected point); else an endpoint
        across = (rel[..., 0] * v[..., 1] - rel[..., 1] * v[..., 0]).abs() / self.seg_length
        ends = torch.minimum(rel.norm(dim=-1), (rel - v).norm(dim=-1))
        dist = torch.where((s >= 0) & (s <= 1), across, ends).amin(-1)
        return torch.where(self.is_free(pos), dist, -dist)

    def is_free(self, pos: torch.Tensor) -> torch.Tensor:
        """Inside the arena boundary and outside every box."""
        x, y = pos[..., 0:1], pos[..., 1:2]
        e = self._edges  # precomputed per boundary edge: y0, y1, x0, dx/dy
        crosses = (e[0] > y) != (e[1] > y)
        x_cross = torch.addcmul(e[2], y - e[0], e[3])
        inside = ((crosses & (x < x_cross)).sum(-1) % 2) == 1
        if self.boxes.numel():
            bx = self._box_cols
            in_box = (x > bx[0]) & (x < bx[2]) & (y > bx[1]) & (y < bx[3])
            inside = inside & ~in_box.any(-1)
        return inside

    def sample_free(self, n: int, margin: float, generator: torch.Generator) -> torch.Tensor:
        """``n`` uniform random positions with clearance >= ``margin`` (rejection sampling)."""
        if n <= 0:
            raise ValueError(f"number of positions must be > 0, got {n}")
        x0, y0, x1, y1 = self.bounds
        lo = torch.tensor([x0, y0])
        span = torch.tensor([x1 - x0, y1 - y0])
        out = torch.empty(0, 2)
        for _ in range(1000):
            cand = lo + span * torch.rand((max(4 * n, 64), 2), generator=generator)
            ok = self.clearance(cand.to(self.device)).cpu() >= margin
            out = torch.cat([out, cand[ok]])
            if len(out) >= n:
                return out[:n].to(self.device)
        raise ValueError(
            f"layout {self.layout.name!r} has (almost) no free space with clearance >= {margin}"
        )
