"""World layouts: the arena boundary, extra wall segments and box obstacles (Section 5.1).

Coordinates are in RatLab units: ``x`` grows to the east, ``y`` to the north, headings are measured
counter-clockwise from east. The default layout is RatLab's 60 x 40 rectangle with two boxes that
block the straight line from the lower-left start to the upper-right target (Figure 8a).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Layout", "LAYOUTS", "make_layout"]


@dataclass(frozen=True)
class Layout:
    """Geometry of a world.

    Args:
        name: a label for logs and file names.
        boundary: vertices of the closed arena polygon, counter-clockwise, ``[[x, y], ...]``.
        walls: extra free-standing wall segments ``[[x0, y0, x1, y1], ...]`` inside the arena.
        boxes: axis-aligned rectangular obstacles ``[[x_min, y_min, x_max, y_max], ...]``.
        start: the fixed start position of navigation episodes (lower left in the paper).
        target: the navigation target (upper right in the paper).
    """

    name: str
    boundary: tuple[tuple[float, float], ...]
    walls: tuple[tuple[float, float, float, float], ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    start: tuple[float, float] = (6.0, 6.0)
    target: tuple[float, float] = (54.0, 34.0)
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.boundary) < 3:
            raise ValueError(
                f"layout {self.name!r}: boundary needs at least 3 vertices, "
                f"got {len(self.boundary)}"
            )
        for wall in self.walls:
            if len(wall) != 4:
                raise ValueError(f"layout {self.name!r}: wall {wall} must be [x0, y0, x1, y1]")
        xs = [p[0] for p in self.boundary]
        ys = [p[1] for p in self.boundary]
        for box in self.boxes:
            if len(box) != 4 or not (box[0] < box[2] and box[1] < box[3]):
                raise ValueError(
                    f"layout {self.name!r}: box {list(box)} must be [x_min, y_min, x_max, y_max] "
                    "with x_min < x_max and y_min < y_max"
                )
            corners = [(box[0], box[1]), (box[2], box[1]), (box[2], box[3]), (box[0], box[3])]
            if not all(_inside_polygon(c, self.boundary) for c in corners):
                raise ValueError(
                    f"layout {self.name!r}: obstacle {list(box)} lies (partly) outside the arena "
                    f"(boundary x in [{min(xs)}, {max(xs)}], y in [{min(ys)}, {max(ys)}])"
                )
        for label, point in (("start", self.start), ("target", self.target)):
            if not _inside_polygon(point, self.boundary):
                raise ValueError(
                    f"layout {self.name!r}: {label} {list(point)} is outside the arena"
                )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the boundary polygon."""
        xs = [p[0] for p in self.boundary]
        ys = [p[1] for p in self.boundary]
        return min(xs), min(ys), max(xs), max(ys)

    def segments(self) -> list[tuple[float, float, float, float]]:
        """Every wall as ``(x0, y0, x1, y1)``: the boundary's edges, the extra walls, the
        boxes' sides."""
        n = len(self.boundary)
        edges = [(*self.boundary[i], *self.boundary[(i + 1) % n]) for i in range(n)]
        sides = []
        for x0, y0, x1, y1 in self.boxes:
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            sides += [(*corners[i], *corners[(i + 1) % 4]) for i in range(4)]
        return [*edges, *self.walls, *sides]

    def is_free(self, point: Sequence[float]) -> bool:
        """Inside the arena (its boundary included) and not strictly inside a box."""
        x, y = point
        in_box = any(b[0] < x < b[2] and b[1] < y < b[3] for b in self.boxes)
        return _inside_polygon(point, self.boundary) and not in_box

    def clearance(self, point: Sequence[float]) -> float:
        """Distance from ``point`` to the nearest wall; negative where it is not free (the
        plain-Python twin of :meth:`navhrl.envs.World.clearance`, for checks without torch)."""
        distance = min(_segment_distance(point, seg) for seg in self.segments())
        return distance if self.is_free(point) else -distance

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Layout:
        """Build a layout from a (Hydra) mapping with the fields of this class."""
        known = {"name", "boundary", "walls", "boxes", "start", "target"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(
                f"unknown layout keys {sorted(unknown)}; expected some of {sorted(known)}"
            )
        return cls(
            name=str(cfg.get("name", "custom")),
            boundary=tuple(tuple(float(v) for v in p) for p in cfg["boundary"]),
            walls=tuple(tuple(float(v) for v in w) for w in cfg.get("walls", ()) or ()),
            boxes=tuple(tuple(float(v) for v in b) for b in cfg.get("boxes", ()) or ()),
            start=tuple(float(v) for v in cfg.get("start", (6.0, 6.0))),
            target=tuple(float(v) for v in cfg.get("target", (54.0, 34.0))),
        )


def _segment_distance(point: Sequence[float], segment: Sequence[float]) -> float:
    """Euclidean distance from ``point`` to the segment ``(x0, y0, x1, y1)``."""
    x, y = point
    x0, y0, x1, y1 = segment
    dx, dy = x1 - x0, y1 - y0
    t = ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)
    t = min(1.0, max(0.0, t))
    return math.hypot(x - x0 - t * dx, y - y0 - t * dy)


def _inside_polygon(point: Sequence[float], polygon: Sequence[Sequence[float]]) -> bool:
    """Even-odd rule; points on the boundary count as inside."""
    x, y = point
    inside = False
    n = len(polygon)
    for i in range(n):
        x0, y0 = polygon[i]
        x1, y1 = polygon[(i + 1) % n]
        # on the edge?
        cross = (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)
        in_x = min(x0, x1) - 1e-9 <= x <= max(x0, x1) + 1e-9
        in_y = min(y0, y1) - 1e-9 <= y <= max(y0, y1) + 1e-9
        if abs(cross) < 1e-9 and in_x and in_y:
            return True
        if (y0 > y) != (y1 > y):
            x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if x < x_cross:
                inside = not inside
    return inside


_RECT = ((0.0, 0.0), (60.0, 0.0), (60.0, 40.0), (0.0, 40.0))

LAYOUTS: dict[str, Layout] = {
    # RatLab's default box without obstacles.
    "rectangle": Layout(name="rectangle", boundary=_RECT),
    # The paper's navigation world (Figure 8a): two boxes block the start -> target diagonal while
    # leaving a corridor around them that the explorer (wall_offset 5) can pass.
    "two_boxes": Layout(
        name="two_boxes",
        boundary=_RECT,
        boxes=((18.0, 14.0, 26.0, 24.0), (36.0, 16.0, 44.0, 26.0)),
    ),
    # An L-shaped room: the 60 x 40 rectangle with its upper-left 25 x 18 quadrant removed.
    "l_room": Layout(
        name="l_room",
        boundary=((0.0, 0.0), (60.0, 0.0), (60.0, 40.0), (25.0, 40.0), (25.0, 22.0), (0.0, 22.0)),
        start=(6.0, 6.0),
        target=(54.0, 34.0),
    ),
    # A T-maze: a 60 x 14 cross bar on top of a 16-wide stem.
    "t_maze": Layout(
        name="t_maze",
        boundary=(
            (22.0, 0.0),
            (38.0, 0.0),
            (38.0, 26.0),
            (60.0, 26.0),
            (60.0, 40.0),
            (0.0, 40.0),
            (0.0, 26.0),
            (22.0, 26.0),
        ),
        start=(30.0, 6.0),
        target=(54.0, 33.0),
    ),
}


def make_layout(spec: str | Mapping[str, Any] | Layout) -> Layout:
    """A layout by name (``"two_boxes"``), from a config mapping, or passed through."""
    if isinstance(spec, Layout):
        return spec
    if isinstance(spec, str):
        if spec not in LAYOUTS:
            raise ValueError(f"unknown world layout {spec!r}; known layouts: {sorted(LAYOUTS)}")
        return LAYOUTS[spec]
    return Layout.from_config(spec)
