"""The policy a training run keeps as its result: the best one on held-out validation starts.

Double DQN's greedy policy can change from one evaluation to the next ("policy churn"): a run
at 100% from the fixed start at one evaluation may collide at the next, and the last policy is
then a matter of where training stops. So the trainer validates the greedy policy at every
training-time evaluation on ``validation_episodes`` random starts of its own training chain
(the same starts each time, drawn from a seed that neither the fixed-start evaluations nor the
final evaluation use) and keeps a copy of the best policy: the highest validation success, ties
broken by the validation reward and then by the later evaluation. The final evaluation (live
chain, other starts) judges that policy. This is model selection on validation data, as early
stopping does; the test starts stay unseen.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["BestPolicy", "copy_weights"]

#: a Q-network, or its weights (a state dict)
Weights = nn.Module | Mapping[str, torch.Tensor]


def copy_weights(net: Weights) -> dict[str, torch.Tensor]:
    """A copy of a network's state dict (of ``net`` itself if it is one)."""
    state = net.state_dict() if isinstance(net, nn.Module) else net
    return {k: v.detach().clone() for k, v in state.items()}


class BestPolicy:
    """The best greedy policy seen so far: its Q-networks' weights and the target's node
    counts (what the policy acts on), the evaluation's episode, validation success and
    reward."""

    def __init__(self) -> None:
        self.episode: int | None = None
        self.success = float("-inf")
        self.reward = float("-inf")
        self.weights: dict[str, dict[str, torch.Tensor]] = {}
        self.goal_visits: torch.Tensor | None = None

    def offer(
        self,
        episode: int,
        success: float,
        reward: float,
        nets: Mapping[str, Weights],
        goal_visits: torch.Tensor,
    ) -> bool:
        """Keep ``nets`` (name -> online Q-network or its weights) if ``(success, reward)`` is
        at least as good as the best so far; return whether they were kept."""
        if (success, reward) < (self.success, self.reward):
            return False
        self.episode, self.success, self.reward = int(episode), float(success), float(reward)
        self.weights = {name: copy_weights(net) for name, net in nets.items()}
        self.goal_visits = goal_visits.detach().clone()
        return True

    def restore(self, nets: dict[str, nn.Module]) -> torch.Tensor:
        """Load the kept weights into ``nets``; return the kept target's node counts."""
        if self.episode is None or self.goal_visits is None:
            raise RuntimeError("no policy was validated yet: nothing to restore")
        for name, net in nets.items():
            net.load_state_dict(self.weights[name])
        return self.goal_visits.clone()

    def summary(self) -> dict[str, Any]:
        """The kept policy's evaluation: episode, validation success and reward."""
        return {"episode": self.episode, "success": self.success, "reward": self.reward}

    def state_dict(self) -> dict[str, Any]:
        return {**self.summary(), "weights": self.weights, "goal_visits": self.goal_visits}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episode = None if state["episode"] is None else int(state["episode"])
        self.success, self.reward = float(state["success"]), float(state["reward"])
        self.weights = {k: dict(v) for k, v in state["weights"].items()}
        self.goal_visits = state["goal_visits"]
