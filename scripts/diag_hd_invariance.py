"""Diagnostic (issue 4): how much of each HD cell's variance comes from the position, and what
orientation error does a 36-node HD-GWR reach on these cells?

Trains (or loads) the head-direction network of ``experiment=paper`` plus the given Hydra
overrides (e.g. ``explore.speed=1.6``), then reports

- the position share of each HD cell's variance on a held-out pose grid (step 2, 36 headings):
  the mean over headings of the variance over positions, over the total variance (median and
  quartiles over the cells), for poses at least 5 from every wall and for all of them;
- the held-out median / p90 orientation error of an HD-GWR fitted to exactly ``map.hd_nodes``
  nodes on the HD cells of every ``map.subsample``-th frame of ``map.hd_frames`` (``all``: turning
  + forward, ``forward``: the HD network's own), as the maps stage does it.

    python scripts/diag_hd_invariance.py --out outputs/diag/hd-speed1.6 explore.speed=1.6
"""

import json

import torch
from diag_encoder import setup, trained_network

from navhrl.cell_analysis import encode_frames, pose_grid, probe
from navhrl.map_analysis import orientation_error, preferred_headings
from navhrl.modules import TopologicalMap
from navhrl.stages.common import make_renderer
from navhrl.stages.maps import _frames, gwr_constants

a, cfg, out, splits = setup()
net, train_s = trained_network(cfg, "hd_cells", splits)

renderer = make_renderer(cfg)
world = renderer.world
grid = pose_grid(world, 2.0, 36, 0.5)
act = probe({"hd": net}, renderer, grid)["hd"].double()  # [P, D, C]
far = world.clearance(grid.positions) >= 5.0


def position_share(x: torch.Tensor) -> dict:
    within = x.var(0, unbiased=False).mean(0)  # over positions, per heading, averaged
    share = (within / x.reshape(-1, x.shape[-1]).var(0, unbiased=False)).float()
    q = torch.quantile(share, torch.tensor([0.25, 0.5, 0.75]))
    return {"q25": float(q[0]), "median": float(q[1]), "q75": float(q[2])}


res = {"overrides": a.overrides, "train_seconds": train_s}
res["position_share_far"] = position_share(act[far])
res["position_share_all"] = position_share(act)
# HD-GWR as the maps stage fits it: every map.subsample-th frame of map.hd_frames
names = ("turning", "forward") if cfg.map.hd_frames == "all" else ("forward",)
pixels, pose = _frames(splits, names, int(cfg.map.subsample))
cells = encode_frames(net, pixels)
_, hd_kwargs = gwr_constants(cfg)
hd = TopologicalMap.fit_to_size(
    cells, int(cfg.map.hd_nodes), cfg.map.normalise, max_fits=int(cfg.map.max_fits), **hd_kwargs
)
preferred = preferred_headings(hd(cells), pose[:, 2], hd.n_nodes)
n_pos, n_dir = act.shape[:2]
heading = grid.headings[None, :].expand(n_pos, n_dir)
err = torch.rad2deg(
    orientation_error(hd(act.float().reshape(n_pos * n_dir, -1)), heading.reshape(-1), preferred)
).reshape(n_pos, n_dir)
res["hd_gwr"] = {
    "nodes": hd.n_nodes,
    "error_deg_median_far": float(err[far].nanmedian()),
    "error_deg_p90_far": float(err[far].reshape(-1).nanquantile(0.9)),
    "error_deg_median_all": float(err.nanmedian()),
}
print(json.dumps(res, indent=1), flush=True)
(out / "hd_invariance.json").write_text(json.dumps(res, indent=1))
