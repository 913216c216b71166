"""Results of a navigation run (Section 5.4.2): convergence, Table 1 and Table 2.

Convergence episode (:func:`convergence_episode`): the *plateau* is the mean greedy evaluation
reward of the last ``window`` evaluations. The run has converged if the plateau's mean success
rate is at least ``min_success``; its convergence episode is then the first evaluation episode
from which every later evaluation reward stays within ``tol * |plateau|`` (10%) of the plateau.
A run that does not reach the target on its plateau has no convergence episode (``None``, the
"-" of Table 2's D-DQN (44K) row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

__all__ = [
    "convergence_episode",
    "failure_anatomy",
    "loop_period",
    "node_mean_cells",
    "table1_markdown",
    "table1_columns",
    "table2_row",
]


def convergence_episode(
    episodes: Sequence[int],
    rewards: Sequence[float],
    success: Sequence[float],
    tol: float = 0.1,
    window: int = 5,
    min_success: float = 0.9,
) -> int | None:
    """The first evaluation episode after which the reward stays within ``tol`` of its final
    plateau (see the module docstring), or ``None`` if the run did not converge."""
    if not (len(episodes) == len(rewards) == len(success)):
        raise ValueError("episodes, rewards and success must have the same length")
    if not episodes:
        return None
    w = max(1, min(int(window), len(rewards)))
    plateau = sum(rewards[-w:]) / w
    if sum(success[-w:]) / w < min_success:
        return None
    band = tol * abs(plateau)
    first = len(rewards) - 1
    for k in range(len(rewards) - 1, -1, -1):
        if abs(rewards[k] - plateau) > band:
            break
        first = k
    return int(episodes[first])


def table1_columns(table: Sequence[dict[str, Any]], n_columns: int) -> list[dict[str, Any]]:
    """Up to ``n_columns`` recorded subgoal choices, evenly spread over training (the last one
    always included; the one before training skipped when there is more than one)."""
    rows = [r for r in table if r["episode"] > 0] or list(table)
    if len(rows) <= n_columns:
        return list(rows)
    step = (len(rows) - 1) / (n_columns - 1)
    picks = sorted({round(i * step) for i in range(n_columns)})
    return [rows[i] for i in picks]


def table1_markdown(columns: Sequence[dict[str, Any]]) -> str:
    """Table 1: the subgoal H_DQN picks at each PC-GWR node (nodes numbered from 1 as in the
    paper and in Figures 7 and 10) at several points of training."""
    if not columns:
        return "(no subgoal choices recorded)\n"
    n = len(columns[0]["subgoals"])
    head = "| PC-GWR node | " + " | ".join(f"episode {c['episode']}" for c in columns) + " |"
    sep = "|---" * (len(columns) + 1) + "|"
    lines = [head, sep]
    for node in range(n):
        picks = " | ".join(_node_label(c["subgoals"][node]) for c in columns)
        lines.append(f"| {node + 1} | {picks} |")
    return "\n".join(lines) + "\n"


def _node_label(node: int) -> str:
    """A node numbered from 1, or ``-`` for none (a node without a state to read it at)."""
    return "-" if node < 0 else str(node + 1)


def table2_row(
    history: Sequence[dict[str, Any]],
    n_subgoals: int,
    tol: float = 0.1,
    window: int = 5,
    min_success: float = 0.9,
) -> dict[str, Any]:
    """Table 2's columns for one run: subgoal number, convergence episode, final reward (the
    plateau), average trajectory length and success rate over the last ``window`` evaluations,
    and the stability of a converged run: its evaluations from the convergence episode on and
    how many of them fell below ``min_success``."""
    episodes = [r["episode"] for r in history]
    rewards = [r["reward"] for r in history]
    success = [r["success"] for r in history]
    w = max(1, min(window, len(history)))
    last = history[-w:]
    conv = convergence_episode(episodes, rewards, success, tol, window, min_success)
    after = [s for e, s in zip(episodes, success, strict=True) if conv is not None and e >= conv]
    return {
        "subgoals": n_subgoals,
        "episodes": episodes[-1] if episodes else 0,
        "convergence_episode": conv,
        "final_reward": sum(r["reward"] for r in last) / w,
        "avg_trajectory_length": sum(r["length"] for r in last) / w,
        "success_rate": sum(r["success"] for r in last) / w,
        # evaluations from the convergence episode on, and how many fell below min_success
        "evaluations_after_convergence": len(after),
        "fallbacks_after_convergence": sum(s < min_success for s in after),
    }


def node_mean_cells(cells: torch.Tensor, nodes: torch.Tensor, n_nodes: int) -> torch.Tensor:
    """``[n_nodes, C]``: the mean place-cell vector of the frames ``cells [N, C]`` that each node
    wins (``nodes [N]``, the best-matching nodes): a state the networks really see in each
    node's region (Table 1 reads H_DQN's subgoal there). A node that wins no frame gets NaN."""
    if cells.ndim != 2 or nodes.shape != cells.shape[:1]:
        raise ValueError(
            f"cells must be [N, C] and nodes [N], got {tuple(cells.shape)} and {tuple(nodes.shape)}"
        )
    nodes = nodes.long()
    if len(nodes) and not 0 <= int(nodes.min()) <= int(nodes.max()) < n_nodes:
        lo, hi = int(nodes.min()), int(nodes.max())
        raise ValueError(f"nodes must lie in [0, {n_nodes - 1}], got [{lo}, {hi}]")
    sums = torch.zeros(n_nodes, cells.shape[1], dtype=torch.float64)
    sums.index_add_(0, nodes, cells.double())
    counts = torch.bincount(nodes, minlength=n_nodes).double()[:, None]
    return (sums / counts).float()  # 0 / 0: NaN for a node without frames


def loop_period(path: torch.Tensor, window: int = 200, max_period: int = 100, tol: float = 1e-3):
    """The period of the loop that ``path [T, 2]`` ends in: the smallest ``p <= max_period`` with
    every position of the last ``window`` steps equal (within ``tol``) to the one ``p`` steps
    earlier; ``None`` if the path does not end in a loop (or is too short to tell)."""
    if path.ndim != 2 or path.shape[-1] != 2:
        raise ValueError(f"path must be [T, 2], got {tuple(path.shape)}")
    tail = path[-window:].double()
    for p in range(1, min(max_period, len(tail) // 2) + 1):
        if float((tail[p:] - tail[:-p]).norm(dim=-1).max()) <= tol:
            return p
    return None


def failure_anatomy(
    paths: torch.Tensor, length: torch.Tensor, success: torch.Tensor, collided: torch.Tensor
) -> dict[str, Any]:
    """How greedy episodes failed: ``collision``, ``loop`` (ran out of time in a loop of
    positions, :func:`loop_period`; ``loop_periods`` counts them by period) or ``no_loop`` (ran
    out of time wandering). ``paths [n, T, 2]`` are the episodes' positions (entry ``t`` after
    ``t`` steps), ``length``, ``success`` and ``collided`` are ``[n]``."""
    counts = {"collision": 0, "loop": 0, "no_loop": 0}
    periods: dict[str, int] = {}
    for i in (~success.bool()).nonzero()[:, 0].tolist():
        if bool(collided[i]):
            counts["collision"] += 1
            continue
        period = loop_period(paths[i, : int(length[i]) + 1])
        if period is None:
            counts["no_loop"] += 1
        else:
            counts["loop"] += 1
            periods[str(period)] = periods.get(str(period), 0) + 1
    return {**counts, "loop_periods": dict(sorted(periods.items(), key=lambda kv: int(kv[0])))}
