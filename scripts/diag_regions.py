"""Diagnostic (issues 4/5): the PC-GWR node regions over the arena at two headings.

Reads a navigation pose-grid cache (``<maps cache>/pose_cache-<spacing>.safetensors``, written by
the navigate stage) and draws each free grid point coloured by its best-matching PC-GWR node
(numbered from 1, as the figures), at headings 0 and 180 degrees.

    python scripts/diag_regions.py outputs/cache/maps/<hash>/pose_cache-0.25.safetensors out.png
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from navhrl.envs.pose_cache import PoseCodeCache

cache = PoseCodeCache.load(sys.argv[1])
(nx, ny), s, (x0, y0) = cache.shape, cache.spacing, cache.origin
extent = [x0, x0 + nx * s, y0, y0 + ny * s]
fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
for ax, h in zip(axes, (0, 4), strict=True):
    nodes = cache.nodes[:, :, h].float().clone()
    nodes[~cache.free] = float("nan")
    ax.imshow(nodes.T, origin="lower", extent=extent, cmap="tab20", interpolation="nearest")
    for k in range(int(cache.nodes.max()) + 1):
        won = (cache.nodes[:, :, h] == k) & cache.free
        if won.any():
            i, j = won.nonzero().float().mean(0).tolist()
            ax.text(x0 + i * s, y0 + j * s, str(k + 1), fontsize=11, weight="bold")
    ax.set_title(f"PC-GWR node regions, heading {45 * h} deg")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
fig.tight_layout()
fig.savefig(sys.argv[2], dpi=80)
print(sys.argv[2])
