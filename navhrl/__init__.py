"""navhrl: vision-based hierarchical RL navigation (Zhou, Bai, Gao & Han, Sensors 2019)."""

import gymnasium as gym

if "navhrl/RatLab-v0" not in gym.registry:  # the env loads on gymnasium.make only
    gym.register(id="navhrl/RatLab-v0", entry_point="navhrl.envs.gym_env:RatLabGymEnv")

__version__ = "0.1.0"
