"""navhrl: vision-based hierarchical RL navigation (Zhou et al., Sensors 2019)."""

__version__ = "0.1.0"
