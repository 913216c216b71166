"""Figures of the learned cells: firing maps (Figure 5) and the entropy scatter (Figure 6)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.envs.world import World  # noqa: E402
from navhrl.stages.cells_analysis import PoseGrid  # noqa: E402

__all__ = ["figure5", "figure6"]


def _raster(grid: PoseGrid, values: torch.Tensor) -> np.ndarray:
    img = np.full(grid.shape, np.nan)
    ij = grid.ij.numpy()
    img[ij[:, 0], ij[:, 1]] = values.numpy()
    return img


def figure5(
    activity: dict[str, torch.Tensor], grid: PoseGrid, world: World, cells: dict[str, list[int]]
) -> Figure:
    """For each cell type, one row of spatial firing maps averaged over directions and one row of
    polar plots of the directional tuning averaged over positions (Figure 5). Colour scales run
    from each map's 2nd to 98th percentile, so one extreme position does not hide the rest."""
    types = list(activity)
    n = max(len(c) for c in cells.values())
    fig = plt.figure(figsize=(2.0 * n, 3.6 * len(types)))
    theta = np.append(grid.headings.numpy(), grid.headings.numpy()[0])
    for t, name in enumerate(types):
        act = activity[name]
        spatial, tuning = act.mean(1), act.mean(0)  # [P, cells], [D, cells]
        for k, c in enumerate(cells[name]):
            ax = fig.add_subplot(2 * len(types), n, 2 * t * n + k + 1)
            values = spatial[:, c]
            lo, hi = np.nanpercentile(values.numpy(), [2, 98])
            ax.imshow(_raster(grid, values), origin="lower", extent=grid.extent, cmap="jet",
                      vmin=lo, vmax=hi, interpolation="nearest")  # fmt: skip
            for bx in world.layout.boxes:
                ax.add_patch(plt.Rectangle(bx[:2], bx[2] - bx[0], bx[3] - bx[1], fill=False,
                                           color="w", lw=1))  # fmt: skip
            ax.set_axis_off()
            ax.set_title(f"{name} {c}", fontsize=8)
            ax = fig.add_subplot(2 * len(types), n, (2 * t + 1) * n + k + 1, projection="polar")
            r = tuning[:, c].numpy()
            r = np.append(r - r.min(), r[0] - r.min())
            ax.plot(theta, r, color="tab:red")
            ax.fill(theta, r, color="tab:red", alpha=0.3)
            ax.set_xticklabels([])
            ax.set_yticklabels([])
    fig.suptitle("spatial maps (averaged over directions) and directional tuning (averaged over "
                 "positions; 0 deg = east, counter-clockwise)")  # fmt: skip
    fig.tight_layout()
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
