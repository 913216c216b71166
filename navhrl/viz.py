"""Pictures of the world: the arena's top view and the robot's panorama (Figure 4)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from navhrl.envs.renderer import PanoramaRenderer  # noqa: E402
from navhrl.envs.world import World  # noqa: E402

__all__ = ["draw_top_view", "figure4", "save_figure"]

PHASE_COLORS = {0: "tab:orange", 1: "tab:blue", 2: "tab:gray"}
PHASE_NAMES = {0: "turning", 1: "forward", 2: "random walk"}


def draw_top_view(
    ax: Axes,
    world: World,
    trajectory: np.ndarray | torch.Tensor | None = None,
    phases: np.ndarray | torch.Tensor | None = None,
    pose: tuple[float, float, float] | None = None,
    floor: np.ndarray | None = None,
) -> Axes:
    """Walls, obstacles, start and target; optionally a trajectory ``[T, 2]`` coloured by phase,
    the robot's pose as a red arrow, and the floor texture underneath."""
    x0, y0, x1, y1 = world.bounds
    if floor is not None:
        ax.imshow(floor, extent=(x0, x1, y0, y1), origin="lower", alpha=0.35)
    starts = world.seg_start.cpu().numpy()
    ends = starts + world.seg_vec.cpu().numpy()
    for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
        obstacle = i >= world.n_boundary + len(world.layout.walls)
        ax.plot([a[0], b[0]], [a[1], b[1]], color="saddlebrown" if obstacle else "k", lw=2)
    for bx in world.layout.boxes:
        ax.add_patch(plt.Rectangle(bx[:2], bx[2] - bx[0], bx[3] - bx[1], color="peru", alpha=0.6))
    ax.plot(*world.layout.start, marker="x", color="k", ms=10, mew=3, ls="", label="start")
    ax.plot(*world.layout.target, marker="*", color="red", ms=16, ls="", label="target")
    if trajectory is not None:
        traj = np.asarray(trajectory)
        if phases is None:
            ax.plot(traj[:, 0], traj[:, 1], color="tab:blue", lw=0.8, alpha=0.8)
        else:
            ph = np.asarray(phases)
            for value, color in PHASE_COLORS.items():
                sel = ph == value
                if sel.any():
                    size = 30 if value == 0 else 4  # turns happen on the spot: bigger dots
                    ax.scatter(traj[sel, 0], traj[sel, 1], s=size, color=color,
                               label=PHASE_NAMES[value], zorder=3)  # fmt: skip
    if pose is not None:
        x, y, h = pose
        ax.arrow(x, y, 3 * math.cos(h), 3 * math.sin(h), width=0.5, color="red", zorder=5)
    ax.set_xlim(x0 - 1, x1 + 1)
    ax.set_ylim(y0 - 1, y1 + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax


def figure4(
    renderer: PanoramaRenderer,
    pose: tuple[float, float, float],
    trajectory: np.ndarray | torch.Tensor | None = None,
    phases: np.ndarray | torch.Tensor | None = None,
) -> Figure:
    """The paper's Figure 4: top view with the robot's pose, and the 320 x 40 image it sees."""
    world = renderer.world
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(8, 7.2), gridspec_kw={"height_ratios": [4, 1.2]}
    )
    floor = renderer.atlas.images["floor"].numpy()
    draw_top_view(top, world, trajectory, phases, pose, floor=floor)
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, markerscale=0.6)
    top.set_title(f"world {world.layout.name!r} (top view)")
    x, y, h = pose
    img = renderer.render(torch.tensor([[x, y]]), torch.tensor([h]))[0].cpu().numpy()
    fov = renderer.fov_h / 2
    bottom.imshow(img, extent=(fov, -fov, -renderer.fov_v / 2, renderer.fov_v / 2), aspect="auto")
    bottom.set_xlabel("azimuth relative to heading (deg; left of the robot is on the left)")
    bottom.set_title(f"panorama at x={x:.1f}, y={y:.1f}, heading={math.degrees(h):.0f} deg")
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save a figure as PNG atomically (temporary file, then rename) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
    return path
