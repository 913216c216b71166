"""Figure 7: the PC-GWR and HD-GWR maps (MDS projections), the HD activity bump, and the PC-GWR
drawn over the arena."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.envs.world import World  # noqa: E402
from navhrl.stages.maps_analysis import classical_mds  # noqa: E402
from navhrl.viz import draw_top_view  # noqa: E402

__all__ = ["figure7"]


def _graph(ax, xy: np.ndarray, edges: np.ndarray, current: int, labels: bool = True) -> None:
    for i, j in edges:
        ax.plot(xy[[i, j], 0], xy[[i, j], 1], color="0.5", lw=1, zorder=1)
    ax.scatter(xy[:, 0], xy[:, 1], s=60, color="tab:blue", zorder=2)
    ax.scatter(xy[current, 0], xy[current, 1], s=120, color="red", zorder=3)
    if labels:
        for k, (x, y) in enumerate(xy):
            ax.annotate(
                str(k + 1), (x, y), fontsize=7, ha="center", va="center", color="w", zorder=4
            )
    ax.set_xticks([])
    ax.set_yticks([])


def figure7(
    pc: torch.nn.Module,
    hd: torch.nn.Module,
    world: World,
    centroid: torch.Tensor,
    train_pos: torch.Tensor,
    train_nodes: torch.Tensor,
    preferred: torch.Tensor,
    current_pc: torch.Tensor,
    current_hd: torch.Tensor,
    pose: tuple[float, float, float],
) -> Figure:
    """``current_pc`` / ``current_hd``: the cell activities of the robot's current view."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    pc_node = int(pc(current_pc[None])[0])
    hd_node, hd_act = hd(current_hd[None], return_activities=True)
    hd_node, hd_act = int(hd_node[0]), hd_act[0]
    _graph(axes[0, 0], classical_mds(pc.weights).numpy(), pc.edges.numpy(), pc_node)
    axes[0, 0].set_title(f"(a) PC-GWR, {pc.n_nodes} nodes (MDS); red: current node")
    _graph(axes[0, 1], classical_mds(hd.weights).numpy(), hd.edges.numpy(), hd_node, labels=False)
    axes[0, 1].set_title(f"(b) HD-GWR, {hd.n_nodes} nodes (MDS); red: current node")
    order = torch.argsort(torch.nan_to_num(preferred, nan=10.0))
    deg = torch.rad2deg(preferred[order]).numpy()
    colors = ["red" if int(k) == hd_node else "tab:blue" for k in order]
    axes[1, 0].bar(np.arange(len(order)), hd_act[order].numpy(), color=colors)
    axes[1, 0].set_xticks(np.arange(len(order))[::3], [f"{d:.0f}" for d in deg[::3]], fontsize=7)
    axes[1, 0].set_xlabel("HD-GWR nodes by preferred heading (deg)")
    axes[1, 0].set_ylabel("node activity")
    axes[1, 0].set_title(f"(c) activity bump; true heading {np.degrees(pose[2]):.0f} deg")
    ax = axes[1, 1]
    draw_top_view(ax, world, pose=pose)
    cmap = plt.get_cmap("tab20")
    ax.scatter(train_pos[:, 0], train_pos[:, 1], s=2, c=[cmap(int(n) % 20) for n in train_nodes],
               alpha=0.3, zorder=1)  # fmt: skip
    c = centroid.numpy()
    for i, j in pc.edges.numpy():
        ax.plot(c[[i, j], 0], c[[i, j], 1], color="k", lw=1.2, zorder=4)
    ax.scatter(c[:, 0], c[:, 1], s=80, color="tab:blue", edgecolor="k", zorder=5)
    ax.scatter(c[pc_node, 0], c[pc_node, 1], s=140, color="red", edgecolor="k", zorder=6)
    for k, (x, y) in enumerate(c):
        ax.annotate(str(k + 1), (x, y), fontsize=7, ha="center", va="center", color="w", zorder=7)
    ax.set_title("(d) PC-GWR nodes (centroid of the positions each wins) and edges")
    fig.tight_layout()
    return fig
