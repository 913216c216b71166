"""Action repeat for the low level (frame-skip, Mnih et al. 2015) over B robots.

The low level chooses a compass move at a *decision* and the robot repeats it for up to
``repeat`` env steps. The repetition stops early when the robot's PC-GWR node changes (the
subgoal may have been reached, and the high level may pick a new one), when L_DQN's episode
ends (subgoal reached, collision, target) or when the option or the episode ends. One decision
is one L_DQN transition ``(s, a, R, s')`` over the ``n`` steps it took:
``R = sum_{k<n} gamma^k r_k`` and the bootstrap is discounted by ``gamma^n``
(``steps_to_next_obs = n``, the key TorchRL's TD(0) estimator reads;
:mod:`navhrl.trainers.learner`).
With ``per_decision`` (``agent.discount_unit=decision``) the discount counts decisions instead, as
Mnih et al.'s frame-skip does: ``R = sum_{k<n} r_k`` and the bootstrap is discounted by ``gamma``
(``steps_to_next_obs = 1``). ``repeat = 1`` is one decision per step, the paper's loop.

Not in the paper (its step is 0.2 units in a 60 x 40 arena, so reaching a neighbouring node takes
30-60 decisions); with it the low level reaches adjacent nodes far more often (docs/findings.md).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict

from navhrl.state_io import TensorFields

__all__ = ["ActionRepeat", "hindsight_reward"]


def hindsight_reward(
    steps: torch.Tensor, gamma: float, step: float, reached: float
) -> torch.Tensor:
    """Return of ``steps`` (``n >= 1``) steps that reach a subgoal on the last one:
    ``step * sum_{k < n-1} gamma^k + gamma^(n-1) * reached`` (``reached`` for ``n = 1``)."""
    n = steps.to(torch.float32)
    head = step * (1.0 - gamma ** (n - 1)) / (1.0 - gamma) if gamma < 1 else step * (n - 1)
    return head + gamma ** (n - 1) * reached


class ActionRepeat(TensorFields):
    """The in-flight repeated action of each of ``batch`` robots.

    Per robot: ``active``, the ``action`` being repeated, the decision's state ``start_cells``
    and ``start_node``, its subgoal (``-1`` for the flat agent), the discounted return ``ret``
    and the number of steps ``steps`` taken so far. ``per_decision``: one ``gamma`` per decision
    (the steps' rewards summed), else ``gamma`` per step.
    """

    _FIELDS = ("active", "action", "start_cells", "start_node", "subgoal", "ret", "steps")

    def __init__(
        self,
        batch: int,
        n_cells: int,
        repeat: int,
        gamma: float,
        n_nodes: int | None = None,
        device: torch.device | str = "cpu",
        per_decision: bool = False,
    ) -> None:
        if int(repeat) < 1:
            raise ValueError(f"action_repeat must be >= 1, got {repeat}")
        self.repeat, self.gamma, self.n_nodes = int(repeat), float(gamma), n_nodes
        self.per_decision = bool(per_decision)
        dev = torch.device(device)
        self.active = torch.zeros(batch, dtype=torch.bool, device=dev)
        self.action = torch.zeros(batch, dtype=torch.long, device=dev)
        self.start_cells = torch.zeros(batch, n_cells, device=dev)
        self.start_node = torch.zeros(batch, dtype=torch.long, device=dev)
        self.subgoal = torch.full((batch,), -1, dtype=torch.long, device=dev)
        self.ret = torch.zeros(batch, device=dev)
        self.steps = torch.zeros(batch, dtype=torch.long, device=dev)

    def begin(
        self,
        mask: torch.Tensor,
        action: torch.Tensor,
        cells: torch.Tensor,
        node: torch.Tensor,
        subgoal: torch.Tensor | None = None,
    ) -> None:
        """Start decisions where ``mask [B]`` (no decision in flight there): the move ``action``
        in state ``cells``/``node``, towards ``subgoal``, ``R = 0``, ``n = 0``."""
        if bool((self.active & mask).any()):
            raise RuntimeError("a decision was started for a robot whose decision has not ended")
        if bool(mask.any()):
            self.action[mask] = action[mask]
            self.start_cells[mask] = cells[mask].detach().clone()
            self.start_node[mask] = node[mask]
            if subgoal is not None:
                self.subgoal[mask] = subgoal[mask]
            self.ret[mask] = 0.0
            self.steps[mask] = 0
            self.active |= mask

    def record(self, reward: torch.Tensor) -> None:
        """One step of every robot's decision: ``R += gamma^n r`` (``R += r`` per decision),
        ``n += 1``."""
        if self.per_decision:
            self.ret += reward
        else:
            self.ret += reward * self.gamma ** self.steps.to(self.ret.dtype)
        self.steps += 1

    def would_end(self, next_node: torch.Tensor, stop: torch.Tensor) -> torch.Tensor:
        """``[B]`` long: 1 where this step (not yet recorded) ends the decision by itself: its
        ``repeat`` steps used up, the node changed, or ``stop``."""
        return self._ends(self.steps + 1, next_node, stop).long()

    def ending(self, next_node: torch.Tensor, stop: torch.Tensor) -> torch.Tensor:
        """Decisions that end after this step: ``repeat`` steps taken, the node changed, or
        ``stop`` (L_DQN's episode, the option or the episode ended)."""
        return self._ends(self.steps, next_node, stop)

    def _ends(self, steps: torch.Tensor, next_node: torch.Tensor, stop: torch.Tensor):
        return self.active & ((steps >= self.repeat) | (next_node != self.start_node) | stop)

    def end(
        self,
        mask: torch.Tensor,
        next_cells: torch.Tensor,
        terminated: torch.Tensor,
        done: torch.Tensor,
    ) -> TensorDict:
        """End the decisions where ``mask``; return their L_DQN transitions ``[n]``
        (``place_cells``, ``subgoal`` one-hot for HRL, ``action``, ``steps_to_next_obs``: ``n``, or
        ``1`` per decision; ``next``: ``place_cells``, ``reward``, ``terminated``, ``done``)."""
        idx = mask.nonzero()[:, 0]
        n = len(idx)
        now = {"place_cells": self.start_cells[idx].clone()}
        nxt = {
            "place_cells": next_cells[idx].detach().clone(),
            "reward": self.ret[idx, None].clone(),
            "terminated": terminated[idx].reshape(n, 1).clone(),
            "done": done[idx].reshape(n, 1).clone(),
        }
        if self.n_nodes is not None:
            now["subgoal"] = nxt["subgoal"] = F.one_hot(self.subgoal[idx], self.n_nodes).float()
        out = TensorDict(
            **now,
            action=self.action[idx].clone(),
            steps_to_next_obs=(
                torch.ones_like(self.steps[idx, None])
                if self.per_decision
                else self.steps[idx, None].clone()
            ),
            next=TensorDict(**nxt, batch_size=[n]),
            batch_size=[n],
        )
        self.active[idx] = False
        return out
