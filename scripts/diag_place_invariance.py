"""Diagnostic (issues 3 and 5): how much of each place cell's variance comes from the heading?

Trains (or loads) the place-cell network of ``experiment=paper`` plus the given Hydra overrides
(e.g. ``explore.turning_frames=24000``), then reports, per cell, the share of its variance that
changes with the heading at a fixed position (the mean over positions of the variance over the 8
compass headings, over the total variance), median and quartiles over the cells:

- ``grid``: free raster points (step 0.5) at least ``explore.wall_offset`` from every wall,
- ``grid_all``: every free raster point (the navigation uses them all),
- ``train``: within each training turn (the poses of one turning segment share a position).

It also writes the pose-grid cache of these cells (``pose_cache-0.5.safetensors``, nodes all 0:
pair with ``diag_low_level.py --nodesrc kmeans``) and a JSON summary to ``--out``.

    python scripts/diag_place_invariance.py --out outputs/diag/inv-24k explore.turning_frames=24000
"""

import json

import torch
from diag_encoder import setup, trained_network
from torch import nn

from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.stages.cells import _sequences
from navhrl.stages.common import make_renderer

a, cfg, out, splits = setup()
net, train_s = trained_network(cfg, "place_cells", splits)
turning = splits["turning"]


class NoNodes(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[:-1], dtype=torch.long)


renderer = make_renderer(cfg)
cache = PoseCodeCache.build(renderer, net, NoNodes(), 0.5)
cache.save(out / "pose_cache-0.5.safetensors", {"overrides": a.overrides})
grid, _ = PoseCodeCache.grid_positions(renderer.world, 0.5)
clear = renderer.world.clearance(grid.reshape(-1, 2)).reshape(grid.shape[:2])


def heading_share(x: torch.Tensor) -> torch.Tensor:
    """Per cell: mean within-group variance / total variance, ``x [groups, members, C]``."""
    x = x.double()
    within = x.var(1, unbiased=False).mean(0)
    total = x.reshape(-1, x.shape[-1]).var(0, unbiased=False)
    return (within / total).float()


def summary(share: torch.Tensor) -> dict:
    q = torch.quantile(share, torch.tensor([0.25, 0.5, 0.75]))
    return {"q25": float(q[0]), "median": float(q[1]), "q75": float(q[2])}


res = {"overrides": a.overrides, "train_seconds": train_s, "frames": int(turning.shape[0])}
res["grid"] = summary(heading_share(cache.cells[clear >= cfg.explore.wall_offset]))
res["grid_all"] = summary(heading_share(cache.cells[cache.free]))
# within training turns: centre each turn's outputs, compare to the total variance
acts = torch.cat([net(s) for s in _sequences(turning)]).double()
_, counts = torch.unique_consecutive(turning["segment"], return_counts=True)
counts = counts[counts >= 2]
seg = torch.repeat_interleave(torch.arange(len(counts)), counts)
mean = torch.zeros(len(counts), acts.shape[1], dtype=torch.float64).index_add_(0, seg, acts)
mean /= counts[:, None]
within = ((acts - mean[seg]) ** 2).mean(0)
res["train"] = summary((within / acts.var(0, unbiased=False)).float())
print(json.dumps(res, indent=1), flush=True)
(out / "invariance.json").write_text(json.dumps(res, indent=1))
