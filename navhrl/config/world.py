"""The world, the camera, the navigation task and the exploration (``world``, ``camera``,
``env`` and ``explore`` groups; Sections 5.1, 5.2 and 5.4.1)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from navhrl.envs.layouts import LAYOUTS, Layout

__all__ = [
    "CameraConfig",
    "EnvConfig",
    "ExploreConfig",
    "WorldConfig",
    "layout_fields",
    "layout_from_config",
]


@dataclass
class WorldConfig:
    """The arena (``world`` group): a layout of :data:`navhrl.envs.layouts.LAYOUTS` (the default,
    ``two_boxes``, is the paper's world of Figure 4 / 8a: RatLab's 60 x 40 box with two obstacles
    between the lower-left start and the upper-right target), or ``custom`` with its geometry
    given here. A geometry field that is set replaces the layout's."""

    #: a registered layout (conf/world/<name>.yaml selects one) or custom
    layout: str = "two_boxes"
    #: arena polygon [[x, y], ...], counter-clockwise (None: the layout's)
    boundary: Any = None
    #: extra wall segments [[x0, y0, x1, y1], ...] (None: the layout's)
    walls: Any = None
    #: obstacles [[x_min, y_min, x_max, y_max], ...] (None: the layout's)
    boxes: Any = None
    #: navigation start [x, y] (None: the layout's)
    start: Any = None
    #: navigation target [x, y] (None: the layout's)
    target: Any = None
    #: walls and obstacles (RatLab default)
    wall_height: float = 10.0


@dataclass
class ExploreConfig:
    """What the exploration collects (``explore`` group; :mod:`navhrl.collectors.exploration`
    calls it ``ExplorationSpec``); the numbers of Section 5.2 by default."""

    #: frames of rotations on the spot -> place-cell network (paper: 8000)
    turning_frames: int = 8000
    #: frames of forward runs -> head-direction network (paper: 10000)
    forward_frames: int = 10000
    #: plain RatLab walk for the baseline of Figure 6a (0: skip)
    random_walk_frames: int = 8000
    #: explorers rendered in parallel (does not change the statistics)
    robots: int = 64
    #: same seed, same frames
    seed: int = 0
    #: distance per frame while moving
    speed: float = 0.4
    #: keep this far from walls and obstacles (RatLab: 5; 1 lets the place cells see the poses the
    #: navigating robot reaches, body radius 0.5)
    wall_offset: float = 1.0
    #: forward run length range (frames)
    run_steps: list[int] = field(default_factory=lambda: [10, 60])
    #: total rotation of a turning phase (deg, either direction): every heading at every turning
    #: position
    turn_deg: list[float] = field(default_factory=lambda: [360.0, 720.0])
    #: rotation per frame while turning (the paper gives none). SFA charges a response by its change
    #: per frame: cos(heading) costs 2(1 - cos w) of its variance, 0.02 at w = 8 deg, 2 at 90 deg,
    #: while a function of position costs 0 within a turn (docs/navigation.md)
    turn_rate_deg: float = 90.0
    #: heading drift per frame during a forward run ("nearly constant")
    heading_jitter_deg: float = 1.0
    #: RatLab walk: v = normalize(0.55 v_prev + 0.45 n) * speed
    momentum: float = 0.55
    #: RatLab walk: n within +-160 deg of the heading
    arc_deg: float = 320.0

    def __post_init__(self) -> None:
        for name in ("turning_frames", "forward_frames", "random_walk_frames"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.turning_frames + self.forward_frames + self.random_walk_frames == 0:
            raise ValueError("an exploration must collect at least one frame")
        if self.robots < 1:
            raise ValueError(f"robots must be >= 1, got {self.robots}")


@dataclass
class CameraConfig:
    """RatLab's camera (Section 5.1): a 320 x 40 RGB panorama, 320 deg horizontal field of
    view."""

    #: eye height above the floor (walls are 10 high)
    camera_height: float = 3.0
    #: one column per degree
    width: int = 320
    #: rows
    height: int = 40
    #: horizontal field of view (deg)
    fov_h: float = 320.0
    #: vertical field of view of each column's perspective camera (deg)
    fov_v: float = 40.0
    #: seed of the procedural textures
    texture_seed: int = 0
    #: wall texture resolution (texels per world unit)
    texels_per_unit: float = 6.4
    #: floor texture resolution (texels per world unit)
    floor_texels_per_unit: float = 4.0
    #: colour patches along the walls (0: none): the place along a wall is visible (south wall bands
    #: and north checkerboard repeat along x)
    wall_landmarks: float = 0.0


@dataclass
class EnvConfig:
    """The navigation task (Section 5.4.1)."""

    #: distance moved per compass action
    step_size: float = 0.2
    #: closer than this to a wall or obstacle is a collision (the start and target must lie farther
    #: than this from every wall)
    body_radius: float = 0.5
    #: episode length limit
    max_steps: int = 1000
    #: the target counts as reached within this distance
    target_radius: float = 2.0
    #: extrinsic reward at the target (ends the episode)
    goal_reward: float = 2.0
    #: extrinsic reward on collision (ends the episode)
    collision_reward: float = -1.0


def layout_fields(cfg: Any) -> dict[str, Any]:
    """The geometry a ``world`` config describes (keyword fields of :meth:`Layout.from_config`):
    a registered layout, with any geometry field that is set overriding it (``layout: custom``
    needs at least ``boundary``)."""
    fields = ("boundary", "walls", "boxes", "start", "target")
    given = {k: cfg[k] for k in fields if cfg.get(k) is not None}
    if cfg.layout in LAYOUTS:
        base = LAYOUTS[cfg.layout]
        merged = {
            "name": base.name,
            "boundary": base.boundary,
            "walls": base.walls,
            "boxes": base.boxes,
            "start": base.start,
            "target": base.target,
        }
    elif cfg.layout == "custom":
        if "boundary" not in given:
            raise ValueError("world.layout=custom needs world.boundary: [[x, y], ...]")
        merged = {"name": "custom"}
    else:
        raise ValueError(
            f"unknown world layout {cfg.layout!r}; known layouts: {sorted(LAYOUTS)} or 'custom'"
        )
    merged.update({k: list(v) if not isinstance(v, tuple) else v for k, v in given.items()})
    return merged


def layout_from_config(cfg: Any) -> Layout:
    """A :class:`Layout` from a ``world`` config (:func:`layout_fields`)."""
    return Layout.from_config(layout_fields(cfg))
