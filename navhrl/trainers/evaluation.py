"""What a greedy evaluation records per episode, and the option statistics (Section 5.4.2).

:class:`EpisodeTally` follows a batch of evaluation episodes step by step: return, length,
success (the env ended the episode without a collision: the target), collisions, the robots'
paths (Figure 10), and the ``gamma^t``-discounted sums of the env's reward and of the PC-GWR
node changes. The greedy policy, the env and the chain are deterministic, so robots that start
from the same pose run the same episode: with ``once_per_start`` only the first of them steps
(:func:`distinct_starts`) and the others get its episode.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = [
    "EpisodeTally",
    "count_options",
    "distinct_starts",
    "new_option_counts",
    "option_statistics",
]


def distinct_starts(starts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For start poses ``[n, d]``: each robot's representative (the first robot with the same
    pose) and how many robots each represents (0 for the others)."""
    n = starts.shape[0]
    _, inverse = torch.unique(starts, dim=0, return_inverse=True)
    index = torch.arange(n, device=starts.device)
    first = torch.full((n,), n, dtype=torch.long, device=starts.device)
    first = first.scatter_reduce(0, inverse, index, reduce="amin")
    source = first[inverse]
    return source, torch.bincount(source, minlength=n)


def new_option_counts() -> dict[str, int]:
    """Counters of ended options: ended, ended by reaching the subgoal, ended by reaching a
    subgoal other than the start node (a real move), and those of the moves that reached it."""
    return {"ended": 0, "reached": 0, "moves": 0, "moves_reached": 0}


def count_options(
    info: dict[str, torch.Tensor], counts: dict[str, int], weight: torch.Tensor | None = None
) -> None:
    """Add a step's ended options (``option_end``, ``goal``, ``start``, ``reached`` per robot)
    to ``counts``, each robot's ``weight`` times (default once)."""
    end = info["option_end"]
    if not bool(end.any()):
        return
    move = end & (info["goal"] != info["start"])
    w = torch.ones_like(end, dtype=torch.long) if weight is None else weight

    def count(mask: torch.Tensor) -> int:
        return int((w * mask).sum())

    counts["ended"] += count(end)
    counts["reached"] += count(end & info["reached"])
    counts["moves"] += count(move)
    counts["moves_reached"] += count(move & info["reached"])


def _ratio(a: int, b: int) -> float:
    return a / b if b else float("nan")


def option_statistics(prefix: str, counts: dict[str, int]) -> dict[str, float]:
    """Option statistics (HRL; NaN when none ended): the number of options that ended, the
    fraction that reached their subgoal, overall and among "moves" (subgoal != the option's
    start node)."""
    return {
        f"{prefix}_options": counts["ended"],
        f"{prefix}_option_success": _ratio(counts["reached"], counts["ended"]),
        f"{prefix}_move_share": _ratio(counts["moves"], counts["ended"]),
        f"{prefix}_move_success": _ratio(counts["moves_reached"], counts["moves"]),
    }


def success_ratio(at_target: int, ended: int) -> float:
    """The fraction of ended episodes that reached the target (NaN when none ended)."""
    return _ratio(at_target, ended)


class EpisodeTally:
    """The figures of ``n`` greedy evaluation episodes that start at ``starts [n, 3]`` (poses,
    for the records only) and of robot 0's trajectory (poses, nodes, subgoals).

    Args:
        starts: the start poses.
        start_node: ``[n]`` the start nodes (robot 0's trajectory).
        gamma: the discount of the discounted sums.
        per_decision: discount per L_DQN decision instead of per env step.
        once_per_start: step only the first robot of each distinct start pose.
    """

    def __init__(
        self,
        starts: torch.Tensor,
        start_node: torch.Tensor,
        gamma: float,
        per_decision: bool,
        once_per_start: bool = True,
    ) -> None:
        n, device = starts.shape[0], starts.device
        self.gamma, self.per_decision = float(gamma), bool(per_decision)
        self.starts = starts.clone()
        if once_per_start:
            self.source, self.copies = distinct_starts(self.starts)
        else:
            self.source = torch.arange(n, device=device)
            self.copies = torch.ones(n, dtype=torch.long, device=device)
        self.active = self.copies > 0
        zeros = torch.zeros(n, device=device)
        self.ret, self.env_value, self.change_value = zeros.clone(), zeros.clone(), zeros.clone()
        self.length = torch.zeros(n, dtype=torch.long, device=device)
        self.decisions = torch.zeros_like(self.length)
        self.success = torch.zeros(n, dtype=torch.bool, device=device)
        self.collided = torch.zeros_like(self.success)
        self.paths = [self.starts[:, :2].clone()]
        self.trajectory: dict[str, list] = {
            "pose": [self.starts[0].tolist()],
            "node": [int(start_node[0])],
            "subgoal": [],
        }

    @property
    def running(self) -> bool:
        return bool(self.active.any())

    def add(self, info: dict[str, torch.Tensor], decided: torch.Tensor | None = None) -> None:
        """Record one step of the active robots (``info`` of the trainer's step; ``decided``:
        which robots' decisions ended, with action repeat); robots whose episode ended stop,
        and once all have, nothing is recorded (the paths end with the last episode)."""
        if not self.running:
            return
        active = self.active
        if bool(active[0]):
            self.trajectory["pose"].append(info["pose"][0].tolist())
            self.trajectory["node"].append(int(info["next_node"][0]))
            goal = info.get("goal")
            self.trajectory["subgoal"].append(int(goal[0]) if goal is not None else -1)
        self.ret += torch.where(active, info["r_e"], torch.zeros_like(self.ret))
        # gamma^t, t = env steps = length so far, or the decisions so far with per_decision
        k = self.decisions if self.per_decision else self.length
        discount = torch.where(active, self.gamma ** k.float(), 0.0)
        self.env_value += discount * info["env_reward"]
        self.change_value += discount * info["node_changed"].float()
        self.length += active.long()
        self.decisions += (active & decided) if decided is not None else active
        self.success |= active & info["at_target"]
        self.collided |= active & info["collided"]
        self.paths.append(info["pose"][:, :2].clone())
        self.active = active & ~info["done"]

    def episodes(self) -> dict[str, torch.Tensor]:
        """Per episode (each robot, its representative's figures): start pose, success, length,
        collided, positions ``paths [n, T + 1, 2]``, decisions, and the discounted sums of the
        env's reward and of the node changes."""
        s = self.source
        return {
            "start": self.starts,
            "success": self.success[s],
            "length": self.length[s],
            "collided": self.collided[s],
            "paths": torch.stack(self.paths, 1)[s],
            "decisions": self.decisions[s],
            "discounted_env_return": self.env_value[s],
            "discounted_node_changes": self.change_value[s],
        }

    def summary(self) -> dict[str, Any]:
        """Mean extrinsic return, success rate and mean length over all ``n`` episodes."""
        s = self.source
        return {
            "reward": float(self.ret[s].mean()),
            "success": float(self.success[s].float().mean()),
            "length": float(self.length[s].float().mean()),
        }
