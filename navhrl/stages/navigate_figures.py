"""Figure 9 (the learning curve of one run) and Figure 10 (a greedy trajectory over the arena with
the PC-GWR: current node red, current subgoal blue, visited nodes green)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.envs.world import World  # noqa: E402
from navhrl.viz import draw_top_view  # noqa: E402

__all__ = ["figure9", "figure10"]


def figure9(
    history: Sequence[dict[str, Any]],
    label: str,
    convergence: int | None = None,
    phase1_episodes: int = 0,
    kept_episode: int | None = None,
) -> Figure:
    """Greedy evaluation reward and success rate from the fixed start against training
    episodes, the success rate on the validation starts (where the rows have it) and the
    episode of the kept policy (the best on those starts)."""
    ep = np.array([r["episode"] for r in history], dtype=float)
    reward = np.array([r["reward"] for r in history], dtype=float)
    success = np.array([r["success"] for r in history], dtype=float)
    validation = np.array([r.get("val_success", np.nan) for r in history], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if phase1_episodes > 0 and len(ep):
        end = min(phase1_episodes, ep.max())
        ax.axvspan(0, end, color="0.92", label="phase 1 (low level only)")
    ax.plot(ep, reward, marker="o", ms=3, color="tab:blue", label=f"{label}: reward")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("total reward of the greedy policy")
    if convergence is not None:
        ax.axvline(convergence, color="tab:green", ls="--", label=f"converged at {convergence}")
    twin = ax.twinx()
    twin.plot(ep, success, color="tab:orange", lw=1, alpha=0.7, label="success rate")
    if np.isfinite(validation).any():
        label = "success rate, validation starts"
        twin.plot(ep, validation, color="tab:purple", lw=1, ls=":", label=label)
    if kept_episode is not None:
        ax.axvline(kept_episode, color="tab:purple", lw=0.8, label=f"kept policy ({kept_episode})")
    twin.set_ylim(-0.05, 1.05)
    twin.set_ylabel("success rate")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="lower right", fontsize=8)
    ax.set_title("Figure 9: learning curve (greedy evaluations)")
    fig.tight_layout()
    return fig


def _map_layer(
    ax,
    centroid: np.ndarray,
    edges: np.ndarray,
    visited: set[int],
    current: int,
    subgoal: int | None,
) -> None:
    ok = np.isfinite(centroid).all(-1)
    for i, j in edges:
        if ok[i] and ok[j]:
            ax.plot(centroid[[i, j], 0], centroid[[i, j], 1], color="0.55", lw=0.8, zorder=2)
    for k, (x, y) in enumerate(centroid):
        if not ok[k]:
            continue
        color = "tab:green" if k in visited else "0.6"
        if k == subgoal:
            color = "tab:blue"
        if k == current:
            color = "red"
        ax.scatter([x], [y], s=150, color=color, edgecolors="k", linewidths=0.5, zorder=3)
        ax.annotate(str(k + 1), (x, y), fontsize=7, ha="center", va="center", color="w", zorder=4)


def figure10(
    world: World,
    trajectory: dict[str, list],
    centroid: torch.Tensor,
    edges: torch.Tensor,
    phases: Sequence[float] = (0.0, 0.5, 1.0),
) -> Figure:
    """The greedy trajectory at several moments (fractions of its length): the path so far (red),
    the PC-GWR drawn at its nodes' region centroids (numbered from 1), the current node (red),
    the current subgoal (blue) and the nodes visited so far (green)."""
    pose = np.asarray(trajectory["pose"], dtype=float)
    nodes = list(trajectory["node"])
    subgoals = list(trajectory.get("subgoal", []))
    c, e = centroid.numpy(), edges.numpy() if len(edges) else np.zeros((0, 2), dtype=int)
    fig, axes = plt.subplots(1, len(phases), figsize=(5.2 * len(phases), 4.2))
    axes = np.atleast_1d(axes)
    names = "abcdefgh"
    for n, (ax, frac) in enumerate(zip(axes, phases, strict=True)):
        t = int(round(frac * (len(pose) - 1)))
        draw_top_view(ax, world, trajectory=None, pose=tuple(pose[t]))
        ax.plot(pose[: t + 1, 0], pose[: t + 1, 1], color="red", lw=1.5, zorder=5)
        goal = subgoals[min(t, len(subgoals) - 1)] if subgoals else None
        goal = None if goal is None or goal < 0 else goal
        _map_layer(ax, c, e, set(nodes[: t + 1]), nodes[t], goal)
        extra = f", subgoal {goal + 1}" if goal is not None else ""
        ax.set_title(f"({names[n]}) step {t}: node {nodes[t] + 1}{extra}", fontsize=9)
    fig.suptitle(
        "Figure 10: greedy navigation over the PC-GWR (red: current node, blue: "
        "subgoal, green: visited)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig
