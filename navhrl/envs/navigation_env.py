"""``NavigationEnv``: :class:`RatLabEnv` for the learning agents (Section 5.4.1).

Two additions to the task env, nothing else changes (dynamics, rewards, termination):

* ``start_heading="compass"`` rounds the random start heading to the nearest of the 8 compass
  directions. After any move the heading *is* a compass direction (an action turns the robot to
  its direction), so with compass starts only 8 headings ever occur; this is what makes the
  pose-grid cache (:mod:`navhrl.envs.pose_cache`) exact in heading. ``"random"`` keeps
  RatLabEnv's uniform start heading.
* :meth:`get_state` / :meth:`set_state`: the robots' poses, step counters and the start-pose
  generator, so that a training checkpoint can resume in-flight episodes exactly;
  :meth:`observe` returns the observation of the current poses without stepping.

The live observation path is ``TransformedEnv(NavigationEnv(...), EncoderTransform(place-cell
network), MapTransform(PC-GWR))``: ``pixels -> place_cells -> pc_node`` every step.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from navhrl.envs.motion import COMPASS_NAMES
from navhrl.envs.ratlab_env import RatLabEnv

__all__ = ["NavigationEnv", "compass_index"]


def compass_index(heading: torch.Tensor) -> torch.Tensor:
    """Index ``k`` of the compass direction ``k * 45 deg`` nearest to each heading (radians)."""
    n = len(COMPASS_NAMES)
    return torch.remainder(torch.round(heading * (n / (2 * math.pi))), n).long()


class NavigationEnv(RatLabEnv):
    """:class:`RatLabEnv` with compass start headings (optional) and a saveable state.

    Args:
        start_heading: ``"compass"`` (round start headings to the 8 compass directions) or
            ``"random"`` (uniform, as RatLabEnv).
        *args, **kwargs: passed to :class:`RatLabEnv`.
    """

    def __init__(self, *args, start_heading: str = "compass", **kwargs) -> None:
        if start_heading not in ("compass", "random"):
            raise ValueError(f"start_heading must be 'compass' or 'random', got {start_heading!r}")
        self.start_heading = start_heading
        super().__init__(*args, **kwargs)

    def _sample_starts(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        pos, heading = super()._sample_starts(n)
        if self.start_heading == "compass":
            heading = compass_index(heading).to(heading.dtype) * (2 * math.pi / len(COMPASS_NAMES))
        return pos, heading

    def observe(self) -> TensorDictBase:
        """The observation of the current poses, without stepping (``collided`` False): e.g.
        after :meth:`set_state`. Transforms of a ``TransformedEnv`` are not applied."""
        return self._observation(torch.zeros(self.batch_size, dtype=torch.bool, device=self.device))

    def get_state(self) -> dict[str, torch.Tensor]:
        """Poses, step counters and the start-pose generator state (copies)."""
        return {
            "pos": self._pos.clone(),
            "heading": self._heading.clone(),
            "steps": self._steps.clone(),
            "rng": self.rng.get_state(),
        }

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what :meth:`get_state` returned (the batch size must match)."""
        if state["pos"].shape != self._pos.shape:
            raise ValueError(
                f"env state is for {state['pos'].shape[0]} robots, this env has "
                f"{self._pos.shape[0]}"
            )
        self._pos = state["pos"].to(self.device).clone()
        self._heading = state["heading"].to(self.device).clone()
        self._steps = state["steps"].to(self.device).clone()
        self.rng.set_state(state["rng"])
