"""Figures of the learned cells: firing maps (Figure 5) and the entropy scatter (Figure 6)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.cell_analysis import PoseGrid  # noqa: E402
from navhrl.envs.world import World  # noqa: E402

__all__ = ["figure5", "figure6"]


def _raster(grid: PoseGrid, values: torch.Tensor) -> np.ndarray:
    img = np.full(grid.shape, np.nan)
    ij = grid.ij.numpy()
    img[ij[:, 0], ij[:, 1]] = values.numpy()
    return img


def figure5(
    activity: dict[str, torch.Tensor], grid: PoseGrid, world: World, cells: dict[str, list[int]]
) -> Figure:
    """For each cell type: spatial firing maps averaged over directions (left) and polar plots of
    the directional tuning averaged over positions (right), for the chosen cells."""
    types = list(activity)
    n = max(len(c) for c in cells.values())
    side = int(np.ceil(np.sqrt(n)))
    fig = plt.figure(figsize=(6.5 * len(types) * 2 / 2, 3.2 * side))
    sub = fig.subfigures(1, 2 * len(types))
    theta = np.append(grid.headings.numpy(), grid.headings.numpy()[0])
    for t, name in enumerate(types):
        act = activity[name]
        spatial = act.mean(1)  # [P, cells]
        tuning = act.mean(0)  # [D, cells]
        axes_map = sub[2 * t].subplots(side, side)
        sub[2 * t].suptitle(f"{name}: spatial maps")
        axes_polar = sub[2 * t + 1].subplots(side, side, subplot_kw={"projection": "polar"})
        sub[2 * t + 1].suptitle(f"{name}: directional tuning")
        for k, ax in enumerate(np.ravel(axes_map)):
            ax.set_axis_off()
            if k < len(cells[name]):
                c = cells[name][k]
                ax.imshow(_raster(grid, spatial[:, c]), origin="lower", extent=grid.extent,
                          cmap="jet", interpolation="nearest")  # fmt: skip
                for bx in world.layout.boxes:
                    ax.add_patch(plt.Rectangle(bx[:2], bx[2] - bx[0], bx[3] - bx[1],
                                               fill=False, color="w", lw=1))  # fmt: skip
                ax.set_title(f"cell {c}", fontsize=8)
        for k, ax in enumerate(np.ravel(axes_polar)):
            if k < len(cells[name]):
                c = cells[name][k]
                r = tuning[:, c].numpy()
                r = r - r.min()
                ax.plot(theta, np.append(r, r[0]), color="tab:red")
                ax.fill(theta, np.append(r, r[0]), color="tab:red", alpha=0.3)
                ax.set_xticklabels([])
                ax.set_yticklabels([])
                ax.set_title(f"cell {c}", fontsize=8)
            else:
                ax.set_axis_off()
    return fig


def figure6(entropies: dict[str, dict[str, tuple[torch.Tensor, torch.Tensor]]]) -> Figure:
    """Entropy scatter ``H_pos`` vs ``H_dir``, one panel per training paradigm.

    ``entropies[panel][cell_type] = (h_dir, h_pos)``.
    """
    fig, axes = plt.subplots(1, len(entropies), figsize=(5.2 * len(entropies), 4.4), squeeze=False)
    colors = {"place_cells": "tab:blue", "hd_cells": "tab:red", "cells": "tab:gray"}
    for ax, (panel, by_type) in zip(axes[0], entropies.items(), strict=True):
        for name, (h_dir, h_pos) in by_type.items():
            ax.scatter(h_pos.numpy(), h_dir.numpy(), s=16, label=name, color=colors.get(name))
        ax.set_xlabel("H_pos (entropy over positions)")
        ax.set_ylabel("H_dir (entropy over directions)")
        ax.set_title(panel)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
