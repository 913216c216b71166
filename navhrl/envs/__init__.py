"""The simulated RatLab-style world: layouts, textures, renderer, motion and environments.

The names below load on first use, so that importing a light part (``navhrl.envs.layouts``,
which the start-up checks use) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from navhrl.envs.layouts import LAYOUTS, Layout, make_layout
    from navhrl.envs.motion import (
        COMPASS_NAMES,
        PHASES,
        PhaseSeparatedWalk,
        RatWalk,
        compass_step,
    )
    from navhrl.envs.ratlab_env import RatLabEnv
    from navhrl.envs.renderer import PanoramaRenderer
    from navhrl.envs.world import World

_HOMES = {
    "COMPASS_NAMES": "motion",
    "LAYOUTS": "layouts",
    "PHASES": "motion",
    "Layout": "layouts",
    "PanoramaRenderer": "renderer",
    "PhaseSeparatedWalk": "motion",
    "RatLabEnv": "ratlab_env",
    "RatWalk": "motion",
    "World": "world",
    "compass_step": "motion",
    "make_layout": "layouts",
}

__all__ = [
    "COMPASS_NAMES",
    "LAYOUTS",
    "PHASES",
    "Layout",
    "PanoramaRenderer",
    "PhaseSeparatedWalk",
    "RatLabEnv",
    "RatWalk",
    "World",
    "compass_step",
    "make_layout",
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
