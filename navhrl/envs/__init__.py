"""The simulated RatLab-style world: layouts, textures, renderer, motion and environments."""

import gymnasium as gym

from navhrl.envs.layouts import LAYOUTS, Layout, make_layout
from navhrl.envs.motion import COMPASS_NAMES, PHASES, PhaseSeparatedWalk, RatWalk, compass_step
from navhrl.envs.ratlab_env import RatLabEnv
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World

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

if "navhrl/RatLab-v0" not in gym.registry:
    gym.register(id="navhrl/RatLab-v0", entry_point="navhrl.envs.gym_env:RatLabGymEnv")
