"""Temporally-extended epsilon-greedy exploration ("ez-greedy", Dabney, Ostrovski & Barreto 2021).

Plain epsilon-greedy with the 8 compass moves of 0.2 units is a random walk: after ``n`` random
steps the robot is only ``0.2 * sqrt(n)`` units away (2 units after 100 steps), so random
exploration almost never carries it across a PC-GWR node region (~10 units) to a subgoal.
ez-greedy keeps epsilon-greedy's schedule (the same probability of starting a random choice)
but repeats a random action for a duration ``n ~ zeta(mu)`` (``p(n) ~ n^-mu``, truncated at
``max_repeat``): exploration becomes a series of straight runs and covers distance linearly in
time. Greedy actions are unchanged; ``max_repeat = 1`` is plain epsilon-greedy. Not in the paper
(Section 5.4.1 uses epsilon-greedy); in docs/navigation.md ("Session 3") it did not help the low
level, so ``agent.explore_repeat`` defaults to 1.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["ExtendedEpsilonGreedy", "zeta_probabilities"]


def zeta_probabilities(max_repeat: int, mu: float = 2.0) -> Tensor:
    """``p(n) = n^-mu / sum_k k^-mu`` for ``n = 1 .. max_repeat`` (float64)."""
    if max_repeat < 1:
        raise ValueError(f"max_repeat must be >= 1, got {max_repeat}")
    if mu <= 0:
        raise ValueError(f"mu must be > 0, got {mu}")
    n = torch.arange(1, max_repeat + 1, dtype=torch.float64)
    p = n.pow(-mu)
    return p / p.sum()


class ExtendedEpsilonGreedy:
    """Per-robot ez-greedy: a robot that is not repeating a random action starts one with
    probability ``eps`` (random action, duration ``n ~ zeta(mu)`` over ``1 .. max_repeat``),
    otherwise acts greedily; a robot that is repeating keeps its action until the duration is
    used up or :meth:`stop` ends it (at the end of its episode).

    Args:
        n_robots: batch size of the actions (one state per robot).
        n_actions: number of discrete actions.
        max_repeat: the longest repetition (``1``: plain epsilon-greedy).
        mu: exponent of the zeta distribution (Dabney et al. use 2).
        device: device of the state.

    Random draws use torch's global generator (seeded and checkpointed by the trainer).
    """

    def __init__(
        self,
        n_robots: int,
        n_actions: int,
        max_repeat: int,
        mu: float = 2.0,
        device: torch.device | str = "cpu",
    ) -> None:
        if n_robots < 1 or n_actions < 1:
            raise ValueError(f"need n_robots, n_actions >= 1, got {n_robots}, {n_actions}")
        self.n_actions = int(n_actions)
        self.max_repeat, self.mu = int(max_repeat), float(mu)
        self.probs = zeta_probabilities(self.max_repeat, self.mu).float().to(device)
        self.left = torch.zeros(n_robots, dtype=torch.long, device=device)
        self.action = torch.zeros(n_robots, dtype=torch.long, device=device)

    def __call__(self, greedy: Tensor, eps: float) -> Tensor:
        """Actions ``[n_robots]`` given the greedy ones and the current epsilon."""
        if greedy.shape != self.left.shape:
            raise ValueError(
                f"greedy actions must have shape {tuple(self.left.shape)}, "
                f"got {tuple(greedy.shape)}"
            )
        dev = greedy.device
        n = greedy.shape[0]
        free = self.left <= 0
        start = free & (torch.rand(n, device=dev) < eps)
        if bool(start.any()):
            k = int(start.sum())
            self.action[start] = torch.randint(self.n_actions, (k,), device=dev)
            self.left[start] = torch.multinomial(self.probs, k, replacement=True) + 1
        repeating = self.left > 0
        self.left[repeating] -= 1
        return torch.where(repeating, self.action, greedy)

    def stop(self, mask: Tensor) -> None:
        """End the repetitions of the robots in ``mask`` (their episodes ended)."""
        self.left[mask.reshape(-1)] = 0

    def state_dict(self) -> dict[str, Tensor]:
        return {"left": self.left.clone(), "action": self.action.clone()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        if state["left"].shape != self.left.shape:
            raise ValueError(
                f"ez-greedy state is for {state['left'].shape[0]} robots, this one has "
                f"{self.left.shape[0]}"
            )
        self.left.copy_(state["left"])
        self.action.copy_(state["action"])
