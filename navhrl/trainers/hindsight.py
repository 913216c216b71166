"""Hindsight relabelling of the low level's transitions (after Andrychowicz et al., 2017).

Not in the paper. When a robot enters a new PC-GWR node without a collision, its latest steps
are stored again in D_L with that node as their subgoal: reached on the entering step (the
subgoal reward, terminal), the step reward before. L_DQN gets a positive example for every node
it enters, whatever subgoal it was pursuing. Which node a step credits, and the target's node
once it is known, are :meth:`navhrl.trainers.subgoals.SubgoalRules.relabel_goal`'s.

* :class:`RecentSteps`: each robot's latest ``k`` single steps, relabelled when it enters a node
  (``agent.hindsight = k`` without action repeat);
* :func:`relabel_decisions`: with action repeat, the decision (a repeated compass move) that
  entered the node, relabelled with :func:`navhrl.trainers.action_repeat.hindsight_reward`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch.nn import functional as F

from navhrl.trainers.action_repeat import hindsight_reward
from navhrl.trainers.options import Rewards
from navhrl.trainers.subgoals import SubgoalRules

__all__ = ["RecentSteps", "relabel_decisions"]


class RecentSteps:
    """The latest ``k`` steps of each of ``batch`` robots, newest first: place cells, action,
    next place cells and node, and whether the step belongs to the robot's current episode."""

    def __init__(self, batch: int, k: int, n_cells: int, device: torch.device | str) -> None:
        long = {"dtype": torch.long, "device": device}
        self.steps = {
            "cells": torch.zeros(batch, k, n_cells, device=device),
            "action": torch.zeros(batch, k, **long),
            "next_cells": torch.zeros(batch, k, n_cells, device=device),
            "next_node": torch.zeros(batch, k, **long),
            "valid": torch.zeros(batch, k, dtype=torch.bool, device=device),
        }

    def relabel(
        self, info: dict[str, torch.Tensor], rules: SubgoalRules, rewards: Rewards
    ) -> TensorDict:
        """Push this step (``info`` of the trainer's step) into each robot's recent steps; for
        robots that entered a new node (no collision), return their steps since they were last
        in it (at most ``k``) relabeled with that node as the subgoal."""
        r = self.steps
        new = {
            "cells": info["cells"],
            "action": info["action"],
            "next_cells": info["next_cells"],
            "next_node": info["next_node"],
            "valid": torch.ones_like(info["done"]),
        }
        for key, value in new.items():
            r[key] = torch.cat([value[:, None], r[key][:, :-1]], 1)
        entered, goal, to_target = rules.relabel_goal(
            info["node"], info["next_node"], info["collided"], info["at_target"]
        )
        # step k (k steps before this one) belongs to the relabeled episode if every later step
        # started outside the goal node (the state after step j is the start of step j - 1);
        # the target ends the episode, so every earlier step started away from it
        outside = (r["next_node"] != goal[:, None]) | to_target[:, None]
        outside[:, 0] = True
        seg = entered[:, None] & r["valid"] & outside.cumprod(1).bool()
        r["valid"] = r["valid"] & ~info["done"][:, None]  # episodes end: forget their steps
        i, k = seg.nonzero(as_tuple=True)
        n = len(i)
        g = F.one_hot(goal[i], rules.n_nodes).float()
        first = k == 0
        reward = torch.where(first, rewards.subgoal, rewards.step).reshape(n, 1)
        return TensorDict(
            place_cells=r["cells"][i, k],
            subgoal=g,
            action=r["action"][i, k],
            next=TensorDict(
                place_cells=r["next_cells"][i, k],
                subgoal=g,
                reward=reward.float(),
                terminated=first.reshape(n, 1),
                done=first.reshape(n, 1),
                batch_size=[n],
            ),
            batch_size=[n],
        )

    def state_dict(self) -> dict[str, torch.Tensor]:
        return dict(self.steps)

    def load_state_dict(self, state: dict[str, torch.Tensor], device: torch.device) -> None:
        self.steps = {k: v.to(device) for k, v in state.items()}


def relabel_decisions(
    info: dict[str, torch.Tensor], rules: SubgoalRules, rewards: Rewards, gamma: float
) -> TensorDict:
    """The decisions of this step (``info["decisions"]``, ended where ``info["decision_end"]``)
    that ended by entering a new node (no collision), relabeled with that node as their subgoal
    (the target's node as :meth:`SubgoalRules.relabel_goal` says): the subgoal reward on the last
    of their ``n`` steps, the step reward before, discounted by ``gamma`` within the decision,
    terminal (:func:`hindsight_reward`)."""
    dec, end = info["decisions"], info["decision_end"]
    entered, goal, _ = rules.relabel_goal(
        info["decision_node"], info["next_node"][end], info["collided"][end],
        info["at_target"][end],
    )  # fmt: skip
    out = dec[entered].clone()
    n = out.shape[0]
    g = F.one_hot(goal[entered], rules.n_nodes).float()
    steps = info["decision_steps"][entered]
    reward = hindsight_reward(steps, gamma, rewards.step, rewards.subgoal)
    out["subgoal"] = g
    out["next", "subgoal"] = g
    out["next", "reward"] = reward.reshape(n, 1)
    out["next", "terminated"] = torch.ones(n, 1, dtype=torch.bool, device=g.device)
    out["next", "done"] = torch.ones(n, 1, dtype=torch.bool, device=g.device)
    return out
