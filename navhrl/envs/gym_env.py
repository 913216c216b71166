"""Single-robot Gymnasium view of :class:`RatLabEnv` (``gymnasium.make("navhrl/RatLab-v0")``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from navhrl.envs.motion import COMPASS_NAMES
from navhrl.envs.ratlab_env import RatLabEnv

__all__ = ["RatLabGymEnv"]


class RatLabGymEnv(gym.Env):
    """Observation: the 40 x 320 x 3 uint8 panorama; action: one of the 8 compass moves.

    ``info`` carries the true ``pose`` (x, y, heading), ``at_target`` and ``collided``.
    Keyword arguments are those of :class:`RatLabEnv` (batch size and device are fixed to one
    robot on the CPU).
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self._env = RatLabEnv(batch_size=1, device="cpu", **kwargs)
        r = self._env.renderer
        self.observation_space = gym.spaces.Box(0, 255, (r.height, r.width, 3), dtype=np.uint8)
        self.action_space = gym.spaces.Discrete(len(COMPASS_NAMES))
        self.render_mode = render_mode
        self._last: np.ndarray | None = None

    def _split(self, td: TensorDict) -> tuple[np.ndarray, dict[str, Any]]:
        self._last = td["pixels"][0].numpy()
        info = {
            "pose": td["pose"][0].numpy(),
            "at_target": bool(td["at_target"][0, 0]),
            "collided": bool(td["collided"][0, 0]),
        }
        return self._last, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        return self._split(self._env.reset())

    def step(self, action: int):
        if not self.action_space.contains(int(action)) or int(action) != action:
            raise ValueError(f"action must be an integer in [0, 7], got {action!r}")
        td = TensorDict(action=torch.tensor([int(action)]), batch_size=[1])
        out = self._env.step(td)["next"]
        obs, info = self._split(out)
        reward = float(out["reward"][0, 0])
        return obs, reward, bool(out["terminated"][0, 0]), bool(out["truncated"][0, 0]), info

    def render(self) -> np.ndarray | None:
        return self._last
