"""navhrl: vision-based hierarchical RL navigation (Zhou et al., Sensors 2019)."""

import navhrl.envs  # noqa: F401  (registers gymnasium's "navhrl/RatLab-v0")

__version__ = "0.1.0"
