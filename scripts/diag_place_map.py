"""Diagnostic (issue 5): the PC-GWR a place-cell variant gives, without the HD network.

Trains (or loads) the place-cell network of ``experiment=paper`` plus the given Hydra overrides
(e.g. ``encoder.place_sequences=robot``), fits a PC-GWR of exactly ``map.nodes`` nodes on the place
cells of every ``map.subsample``-th turning + forward frame (as the maps stage does), and writes to
``--out``: the pose-grid cache of these cells and nodes (``pose_cache-0.5.safetensors``, for
``diag_regions.py`` and ``diag_low_level.py --nodesrc cache``) and
``place_map.json`` with the median localization error on that grid (distance from each free grid
pose to the centroid of the grid poses its node wins; the maps stage measures the same on its
coarser analysis grid, from the exploration's centroids).

    python scripts/diag_place_map.py --out outputs/diag/pm-robot encoder.place_sequences=robot
"""

import json

from diag_encoder import setup, trained_network

from navhrl.cell_analysis import encode_frames
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.map_analysis import localization_error, node_regions
from navhrl.modules import TopologicalMap
from navhrl.stages.common import make_renderer
from navhrl.stages.maps import _frames, gwr_constants

a, cfg, out, splits = setup()
net, train_s = trained_network(cfg, "place_cells", splits)
pixels, pose = _frames(splits, ("turning", "forward"), int(cfg.map.subsample))
cells = encode_frames(net, pixels)
pc_kwargs, _ = gwr_constants(cfg)
pc = TopologicalMap.fit_to_size(
    cells, int(cfg.map.nodes), cfg.map.normalise, max_fits=int(cfg.map.max_fits), **pc_kwargs
)
renderer = make_renderer(cfg)
cache = PoseCodeCache.build(renderer, net, pc, 0.5)
cache.save(out / "pose_cache-0.5.safetensors", {"overrides": " ".join(a.overrides)})
grid, _ = PoseCodeCache.grid_positions(renderer.world, 0.5)
free = cache.free.reshape(-1)
positions = grid.reshape(-1, 2)[free][:, None, :].expand(-1, 8, 2).reshape(-1, 2)
nodes = cache.nodes.reshape(-1, 8)[free].reshape(-1)
train_regions = node_regions(pc(cells), pose[:, :2], pc.n_nodes)
grid_regions = node_regions(nodes, positions, pc.n_nodes)
res = {
    "overrides": a.overrides,
    "train_seconds": train_s,
    "a_T": pc.config()["a_T"],
    "localization_median_train_centroids": float(
        localization_error(nodes, positions, train_regions["centroid"]).nanmedian()
    ),
    "localization_median_grid_centroids": float(
        localization_error(nodes, positions, grid_regions["centroid"]).nanmedian()
    ),
}
print(json.dumps(res, indent=1), flush=True)
(out / "place_map.json").write_text(json.dumps(res, indent=1))
