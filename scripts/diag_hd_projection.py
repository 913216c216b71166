"""Diagnostic (issue 4): does an unsupervised "turn vs run" projection of the HD cells bring the
36-node HD-GWR's orientation error down?

The default maps (``experiment=paper`` plus the given Hydra overrides; ``navhrl stage=maps``
builds them) tile position *and* heading with their 36 HD-GWR nodes. This projects the
z-scored, unit-length HD cells of the map's training frames onto the generalised eigenvectors of
``(A, B)``, largest ratio first: ``A`` the covariance of the frame-to-frame changes within one
turn on the spot (heading changes, position does not), ``B`` that of the changes over ``--lag``
frames within one straight run (position changes, heading does not). No pose is used to fit it.
For each number of dimensions it fits an HD-GWR of exactly ``map.hd_nodes`` nodes on the
projection (standardised, and standardised then unit length) and reports the held-out orientation
error on the analysis grid (preferred headings from the training frames, as the maps stage does)
and a k-NN read-out of the heading (5 nearest training frames) in the same space, the map's
floor.

    python scripts/diag_hd_projection.py --dims 2,3,4 --lag 1
"""

import argparse
import json
from pathlib import Path

import torch

from navhrl.cell_analysis import pose_grid, probe
from navhrl.cli import compose_config
from navhrl.map_analysis import orientation_error, preferred_headings
from navhrl.modules.gwr import GWR
from navhrl.modules.topological_map import consecutive_changes, turn_vs_run_directions
from navhrl.stages.cells import trained_encoders
from navhrl.stages.common import exploration_dataset, make_renderer
from navhrl.stages.maps import gwr_constants, segment_ids, trained_maps


def unit(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def heading_error_deg(predicted: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(orientation_error(torch.arange(len(true)), true, predicted))


def knn_heading(train_x, train_heading, test_x, k: int = 5) -> torch.Tensor:
    """Circular mean heading of the ``k`` nearest training frames."""
    idx = torch.cdist(test_x, train_x).topk(k, largest=False).indices
    s, c = torch.sin(train_heading)[idx].mean(1), torch.cos(train_heading)[idx].mean(1)
    return torch.atan2(s, c)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", default="2,3,4", help="projection sizes, comma-separated")
    p.add_argument("--lag", type=int, default=1, help="frames between the run frames compared")
    p.add_argument("--out", default="outputs/diag/hd_projection")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("overrides", nargs="*")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = compose_config(["experiment=paper", "progress=false", *args.overrides])
    maps, data, _ = trained_maps(cfg)
    nets, _, _ = trained_encoders(cfg)
    splits, _, _ = exploration_dataset(cfg)
    if cfg.map.hd_frames != "all":
        raise SystemExit(f"needs map.hd_frames=all (turning + forward), got {cfg.map.hd_frames}")
    step, phases = int(cfg.map.subsample), ("turning", "forward")
    cells, heading = data["hd_cells"], data["hd_pose"][:, 2]
    # (robot, segment, phase) of the map's frames, in order: turning[::step], forward[::step]
    segment = torch.cat([segment_ids(splits[k], step, phase) for phase, k in enumerate(phases)])
    if len(segment) != len(cells):
        raise SystemExit(f"{len(segment)} segment ids for {len(cells)} map frames: stale cache?")
    turning = segment[:, 2] == 0

    a = cfg.encoder.analysis
    renderer = make_renderer(cfg)
    grid = pose_grid(renderer.world, a.spacing, a.headings, a.clearance)
    test = probe({"hd_cells": nets["hd_cells"]}, renderer, grid)["hd_cells"]
    test = test.reshape(-1, test.shape[-1])
    test_heading = grid.headings.repeat(len(grid.positions))

    hd = maps["hd_gwr"]
    preferred = preferred_headings(hd(cells), heading, hd.n_nodes)
    rows = [
        {
            "input": f"map.normalise={hd.normalise} (the maps stage)",
            "dims": int(cells.shape[-1]),
            "median_deg": float(heading_error_deg(preferred[hd(test)], test_heading).nanmedian()),
            "knn5_deg": float(
                heading_error_deg(
                    knn_heading(hd.transform(cells), heading, hd.transform(test)), test_heading
                ).median()
            ),
        }
    ]
    mean, std = cells.mean(0), cells.std(0).clamp(min=1e-12)
    z, z_test = unit((cells - mean) / std), unit((test - mean) / std)
    turn_changes = consecutive_changes(z, segment, turning)
    run_changes = consecutive_changes(z, segment, ~turning, args.lag)
    w, ratios = turn_vs_run_directions(turn_changes, run_changes)
    print("turn / run variance ratios:", [round(float(r), 1) for r in ratios[:8]])
    _, hd_kwargs = gwr_constants(cfg)
    for k in (int(d) for d in args.dims.split(",")):
        proj, proj_test = z @ w[:, :k], z_test @ w[:, :k]
        m, s = proj.mean(0), proj.std(0)
        for scale in ("std", "std+unit"):
            x, x_test = (proj - m) / s, (proj_test - m) / s
            if scale == "std+unit":
                x, x_test = unit(x), unit(x_test)
            row = {"input": f"turn-vs-run, lag {args.lag}, {scale}", "dims": k}
            row["knn5_deg"] = float(
                heading_error_deg(knn_heading(x, heading, x_test), test_heading).median()
            )
            try:
                gwr = GWR.fit_to_size(x, hd.n_nodes, max_fits=int(cfg.map.max_fits), **hd_kwargs)
            except ValueError as err:
                print(f"{row['input']}, {k} dims: no {hd.n_nodes}-node map ({err})")
                continue
            pref = preferred_headings(gwr(x), heading, gwr.n_nodes)
            err = heading_error_deg(pref[gwr(x_test)], test_heading)
            degree = torch.bincount(gwr.edges.reshape(-1), minlength=gwr.n_nodes)
            row |= {
                "median_deg": float(err.nanmedian()),
                "p90_deg": float(err.nanquantile(0.9)),
                "edges": len(gwr.edges),
                "degree_2_share": float((degree == 2).float().mean()),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"lag{args.lag}.json").write_text(json.dumps(rows, indent=1))
    print(f"{'input':42s} {'dims':>4s} {'median':>7s} {'p90':>6s} {'knn5':>6s} {'deg2':>5s}")
    for r in rows:
        print(
            f"{r['input']:42s} {r['dims']:4d} {r.get('median_deg', float('nan')):7.2f} "
            f"{r.get('p90_deg', float('nan')):6.1f} {r['knn5_deg']:6.2f} "
            f"{r.get('degree_2_share', float('nan')):5.2f}"
        )


if __name__ == "__main__":
    main()
