"""How far the Q-networks' input codes generalise in space: the centred cosine similarity of two
poses' codes by the distance between them, for the learned place cells (standardised, and through
the local code) and for the ideal cells, on the pose-grid caches of two maps stages.

    python docs/results/swings/code_locality.py LEARNED_MAPS_DIR IDEAL_MAPS_DIR [--out JSON]

LEARNED_MAPS_DIR / IDEAL_MAPS_DIR: ``<cache_dir>/maps/<key>`` of ``navhrl experiment=paper
stage=navigate`` and of the same with ``encoder.place_model=ideal`` (their
``place_cell_grid-<spacing>.safetensors`` and ``map_data.safetensors``). 3000 random free grid
poses, random compass headings, seed 0; the poses serve only to bin the pairs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from safetensors.torch import load_file

from navhrl.modules.local_code import LocalCode

BINS = [(0, 1), (1, 2), (2, 4), (4, 8), (8, 16), (16, 100)]


def profile(codes: torch.Tensor, pos: torch.Tensor, heading: torch.Tensor) -> dict:
    """Mean centred cosine similarity per distance bin, and within 1 unit at the same / another
    heading."""
    z = codes - codes.mean(0)
    n = z / z.norm(dim=1, keepdim=True).clamp(min=1e-12)
    sim, dist = n @ n.T, torch.cdist(pos, pos)
    same = heading[:, None] == heading[None, :]
    out = {f"{a}-{b}": round(sim[(dist > a) & (dist <= b)].mean().item(), 3) for a, b in BINS}
    near = dist <= 1
    out["within 1, same heading"] = round(sim[near & same].mean().item(), 3)
    out["within 1, other heading"] = round(sim[near & ~same].mean().item(), 3)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("learned", type=Path)
    p.add_argument("ideal", type=Path)
    p.add_argument("--spacing", type=float, default=0.25, help="the caches' grid step")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    grid = f"place_cell_grid-{args.spacing:g}.safetensors"
    learned, ideal = load_file(args.learned / grid), load_file(args.ideal / grid)
    explored = load_file(args.learned / "map_data.safetensors")["pc_cells"].double()
    ideal_explored = load_file(args.ideal / "map_data.safetensors")["pc_cells"].double()
    g = torch.Generator().manual_seed(0)
    ij = learned["free"].nonzero()
    ij = ij[torch.randperm(len(ij), generator=g)[:3000]]
    h = torch.randint(0, 8, (len(ij),), generator=g)
    pos = ij.double() * args.spacing
    x = learned["cells"][ij[:, 0], ij[:, 1], h].double()
    xi = ideal["cells"][ij[:, 0], ij[:, 1], h].double()
    rows = {
        "learned cells, standardised": profile((x - explored.mean(0)) / explored.std(0), pos, h)
    }
    for k, w in [(64, 1.0), (64, 0.5), (128, 1.0), (256, 0.5), (16, 1.0)]:
        code = LocalCode.fit(explored, k, w, 0).double()
        rows[f"local code, {k} centres, width {w:g}"] = profile(code(x), pos, h)
    rows["ideal cells, standardised"] = profile(
        (xi - ideal_explored.mean(0)) / ideal_explored.std(0), pos, h
    )
    for name, row in rows.items():
        print(f"{name:36s} " + " ".join(f"{k}: {v:.2f}" for k, v in row.items()))
    if args.out:
        command = (
            "python docs/results/swings/code_locality.py "
            f"{args.learned} {args.ideal} --spacing {args.spacing:g}"
        )
        args.out.write_text(json.dumps({"command": command, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
