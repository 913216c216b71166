"""How often one frame's place cells point to a distant place, and how much a filter over the
robot's own steps (``navhrl.modules.PlaceFilter``, ``agent.place_filter``) recovers, on the
pose-grid cache of a maps stage.

    python docs/results/swings/aliasing.py MAPS_DIR DATASET_DIR [--prototypes K] [--floor F]
        [--width W] [--out JSON]

MAPS_DIR: ``<cache_dir>/maps/<key>`` (its ``place_cell_grid-0.25.safetensors`` and
``map_data.safetensors``); DATASET_DIR: ``<cache_dir>/exploration/<key>``. The poses serve only
to score: K prototypes (512) of the exploration frames' cells (k-means, as ``LocalCode``; the
kernel width W (1) times the fitted one; the filter's floor F 0.001), each placed at the mean
position of the frames it wins; 512 robots walk 150 steps of one grid cell (0.25 units) over
the free grid, facing their move, keeping it with probability 0.8 (a blocked move picks
another); at each step the position read out of the single frame (the prototypes'
kernel-weighted position) and out of the filter's belief, from step 20 on. Beside it, on 3000
random free grid poses at random compass headings, how often a pose's nearest other pose in
code space (standardised) lies more than 8 units away, for the cells and for the diffused code
(``DiffusedCode``, 512 prototypes, 20 steps, width 1).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file

from navhrl.modules import DiffusedCode, PlaceFilter

sys.path.insert(0, str(Path(__file__).parents[1] / "levers"))
from diffused_code import exploration_sequences  # noqa: E402

MOVES = torch.tensor([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])


def errors(err: list[torch.Tensor]) -> dict[str, float]:
    e = torch.stack(err[20:]).flatten()
    return {
        "median": round(e.median().item(), 2),
        "p90": round(e.quantile(0.9).item(), 2),
        "share > 8 units": round((e > 8).double().mean().item(), 4),
    }


def far_nearest_neighbours(code: torch.Tensor, pos: torch.Tensor) -> float:
    """The share of poses whose nearest other pose in (standardised) code space lies more than
    8 units away."""
    z = (code - code.mean(0)) / code.std(0).clamp(min=1e-12)
    d = torch.cdist(z, z)
    d.fill_diagonal_(float("inf"))
    far = (pos[d.argmin(1)] - pos).norm(dim=1) > 8
    return round(far.double().mean().item(), 4)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("maps", type=Path)
    p.add_argument("dataset", type=Path)
    p.add_argument("--prototypes", type=int, default=512, help="the filter's prototypes")
    p.add_argument("--floor", type=float, default=0.001, help="the filter's floor")
    p.add_argument("--width", type=float, default=1.0, help="the kernel width, x the fitted width")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    torch.set_num_threads(1)
    grid = load_file(args.maps / "place_cell_grid-0.25.safetensors")
    data = load_file(args.maps / "map_data.safetensors")
    cells, pose = data["pc_cells"], data["pc_pose"][:, :2].double()
    segments = torch.as_tensor(exploration_sequences(args.dataset, 2))
    k = args.prototypes
    filt = PlaceFilter.fit(cells, segments, k, args.floor, 0)
    filt.prototypes.sigma *= args.width
    labels = torch.cdist(filt.prototypes.unit(cells), filt.prototypes.centres).argmin(1)
    counts = torch.bincount(labels, minlength=k).double().clamp(min=1)
    where = torch.zeros(k, 2, dtype=torch.float64).index_add_(0, labels, pose) / counts[:, None]
    spread = (pose - where[labels]).norm(dim=1)

    free, grid_cells = grid["free"], grid["cells"]
    g = torch.Generator().manual_seed(1)
    free_ij = free.nonzero()
    pos = free_ij[torch.randperm(len(free_ij), generator=g)[:512]]
    move = torch.randint(0, 8, (len(pos),), generator=g)
    belief = None
    single, filtered = [], []
    for _ in range(150):
        x = grid_cells[pos[:, 0], pos[:, 1], move]
        w = filt.weights(x).double()
        belief = w if belief is None else belief @ filt.walk.double() * w
        belief = belief / belief.sum(1, keepdim=True)
        belief = (1 - args.floor) * belief + args.floor / k
        true = pos.double() * 0.25
        single.append((w @ where - true).norm(dim=1))
        filtered.append((belief @ where - true).norm(dim=1))
        turn = torch.rand(len(pos), generator=g) < 0.2
        move = torch.where(turn, torch.randint(0, 8, (len(pos),), generator=g), move)
        nxt = (pos + MOVES[move]).clamp(
            min=torch.zeros(2, dtype=torch.long), max=torch.tensor(free.shape) - 1
        )
        ok = free[nxt[:, 0], nxt[:, 1]] & (nxt != pos).any(1)
        pos = torch.where(ok[:, None], nxt, pos)
        move = torch.where(ok, move, torch.randint(0, 8, (len(pos),), generator=g))
    g = torch.Generator().manual_seed(0)
    ij = free_ij[torch.randperm(len(free_ij), generator=g)[:3000]]
    heading = torch.randint(0, 8, (len(ij),), generator=g)
    x = grid_cells[ij[:, 0], ij[:, 1], heading].double()
    diffused = DiffusedCode.fit(cells, segments, 512, 20, 1.0, 0).double()
    grid_pos = ij.double() * 0.25
    out = {
        "command": "python docs/results/swings/aliasing.py " + " ".join(sys.argv[1:]),
        "exploration frames > 8 units from their prototype's mean position": round(
            (spread > 8).double().mean().item(), 4
        ),
        "position read out of one frame": errors(single),
        "position read out of the filter's belief": errors(filtered),
        "grid poses whose nearest pose in code space is > 8 units away": {
            "place cells": far_nearest_neighbours(x, grid_pos),
            "diffused code": far_nearest_neighbours(diffused(x), grid_pos),
        },
    }
    print(json.dumps(out, indent=1))
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
