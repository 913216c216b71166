"""Figure 9 (the learning curve of one run, and of several runs per paradigm as bands over seeds)
and Figure 10 (a greedy trajectory over the arena with the PC-GWR: current node red, current
subgoal blue, visited nodes green)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.envs.world import World  # noqa: E402
from navhrl.viz import draw_top_view  # noqa: E402

__all__ = ["curves_on_common_grid", "figure9", "figure9_over_seeds", "figure10"]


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


def curves_on_common_grid(
    curves: Sequence[Sequence[dict[str, Any]]], key: str
) -> tuple[np.ndarray, np.ndarray]:
    """Several runs' learning curves (rows with ``episode`` and ``key``) on one episode grid:
    ``(episodes, values [runs, points])``.

    Batched training evaluates at slightly different episodes per run (the first evaluation
    after a multiple of ``eval_every`` episodes finished), so every run is linearly interpolated
    onto the evaluation episodes of the run with most of them, within the range all runs cover,
    and at the end of that range (every run's final evaluation, e.g. 9000, 9001 and 9002).
    """
    arrays = [
        (np.array([row["episode"] for row in c]), np.array([row[key] for row in c])) for c in curves
    ]
    end = min(ep[-1] for ep, _ in arrays)
    grid = max((ep for ep, _ in arrays), key=len)
    grid = grid[grid <= end]
    if len(grid) == 0 or grid[-1] < end:
        grid = np.append(grid, end)
    return grid, np.stack([np.interp(grid, ep, val) for ep, val in arrays])


def figure9_over_seeds(groups: Mapping[str, Sequence[Sequence[dict[str, Any]]]]) -> Figure:
    """Figure 9 over seeds: per label (a paradigm, in the mapping's order) the mean of its runs'
    greedy evaluation reward and success rate from the fixed start against training episodes,
    with the min-max range and +-1 std as bands; a third panel with the success rate on the
    validation starts when every run has it."""
    groups = {label: runs for label, runs in groups.items() if any(runs)}
    keys = ["reward", "success"]
    curves = [c for runs in groups.values() for c in runs if c]
    if curves and all("val_success" in c[0] for c in curves):
        keys.append("val_success")
    fig, axes = plt.subplots(1, len(keys), figsize=(6 * len(keys), 4.2))
    for i, (label, runs) in enumerate(groups.items()):
        runs = [c for c in runs if c]
        for ax, key in zip(axes, keys, strict=True):
            episodes, values = curves_on_common_grid(runs, key)
            mean, std = values.mean(0), values.std(0)
            name = f"{label} ({len(runs)} run{'s' * (len(runs) > 1)})"
            ax.plot(episodes, mean, color=f"C{i}", label=name)
            ax.fill_between(episodes, values.min(0), values.max(0), color=f"C{i}", alpha=0.12)
            ax.fill_between(episodes, mean - std, mean + std, color=f"C{i}", alpha=0.25)
    axes[0].set(xlabel="training episodes", ylabel="evaluation reward", title="Figure 9")
    axes[1].set(xlabel="training episodes", ylabel="success rate (greedy, fixed start)")
    if len(keys) == 3:
        axes[2].set(xlabel="training episodes", ylabel="success rate (greedy, validation starts)")
    for ax in axes[1:]:
        ax.set_ylim(-0.05, 1.05)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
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
