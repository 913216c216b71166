"""The place cells' diffused code (``navhrl.modules.DiffusedCode``) as the Q-networks' input,
built outside the package, and its locality profile.

The code: the exploration frames' cells (the PC-GWR's training data: turning then forward
frames, every ``map.subsample``-th) in the PC-GWR's space; k-means prototypes of them; a lazy
random walk over the prototypes from consecutive frames of one exploration sequence; the
prototypes' mean cells diffused ``t`` steps along it; an input's code the kernel-weighted mean of
the prototypes' diffused cells (width = ``width`` x the median distance between neighbouring
prototypes), standardised over the exploration frames. No pose.

    python docs/results/levers/diffused_code.py profile MAPS_DIR DATASET_DIR t,prototypes,width...
    python docs/results/levers/diffused_code.py run T PROTOTYPES WIDTH <navhrl overrides>
    python docs/results/levers/diffused_code.py map T PROTOTYPES WIDTH <navhrl overrides>

``profile``: the code's locality profile (as ``docs/results/swings/code_locality.py``) on the
maps stage's pose-grid cache; ``run``: ``navhrl`` with ``agent.input_code=local``'s input layer
replaced by this code (add ``agent.input_code=local``; the agent folder gets a
``-diff<t>-<prototypes>-<width>`` suffix); ``map``: ``navhrl`` with the PC-GWR fitted on this
code, which the package does itself: the same as ``navhrl map.pc_diffusion=T
map.pc_prototypes=PROTOTYPES map.pc_width=WIDTH <overrides>`` (records:
``diffused-map-paper.json``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from navhrl.modules import DiffusedCode


def exploration_sequences(dataset: str | Path, subsample: int) -> np.ndarray:
    """One id per map-data row (turning[::s], then forward[::s]); equal ids on consecutive rows:
    consecutive frames of one exploration sequence."""
    ids = []
    for offset, split in enumerate(("turning", "forward")):
        folder = Path(dataset) / split
        n = json.loads((folder / "meta.json").read_text())["robot"]["shape"][0]
        robot, segment = (
            np.asarray(np.memmap(folder / f"{k}.memmap", dtype=np.int64, mode="r", shape=(n,)))
            for k in ("robot", "segment")
        )
        ids.append((robot * 100_000 + segment)[::subsample] + offset * 10**9)
    return np.concatenate(ids)


def profile_main(maps: Path, dataset: str, variants: list[str]) -> None:
    sys.path.insert(0, str(Path(__file__).parents[1] / "swings"))
    from code_locality import profile
    from safetensors.torch import load_file

    grid = load_file(maps / "place_cell_grid-0.25.safetensors")
    explored = load_file(maps / "map_data.safetensors")["pc_cells"].double()
    seq = exploration_sequences(dataset, 2)
    g = torch.Generator().manual_seed(0)
    ij = grid["free"].nonzero()
    ij = ij[torch.randperm(len(ij), generator=g)[:3000]]
    h = torch.randint(0, 8, (len(ij),), generator=g)
    pos = ij.double() * 0.25
    x = grid["cells"][ij[:, 0], ij[:, 1], h].double()
    rows = {
        "learned cells, standardised": profile((x - explored.mean(0)) / explored.std(0), pos, h)
    }
    for v in variants:
        t, p, w = v.split(",")
        code = DiffusedCode.fit(
            explored.float(), torch.as_tensor(seq), int(p), int(t), float(w), 0
        ).double()
        rows[f"diffused t={t} prototypes={p} width={w}"] = profile(code(x), pos, h)
    print(json.dumps(rows, indent=1))


def run_main(t: int, protos: int, width: float) -> None:
    import navhrl.stages.navigate as nav
    from navhrl.cli import entry
    from navhrl.stages.maps import map_data_segments

    seen = {}
    folder_of, setup_of = nav.agent_folder, nav.navigation_setup

    def agent_folder(cfg):
        f = folder_of(cfg)
        return f.with_name(f"{f.name}-diff{t}-{protos}-{width:g}")

    def navigation_setup(cfg):
        seen["cfg"] = cfg
        return setup_of(cfg)

    def local_code(agent, cells):
        if agent.input_code != "local":
            return None
        seq = map_data_segments(seen["cfg"], len(cells))
        return DiffusedCode.fit(cells, seq, protos, t, width, int(agent.seed))

    nav.agent_folder, nav.navigation_setup, nav.local_code = (
        agent_folder,
        navigation_setup,
        local_code,
    )
    sys.argv = [sys.argv[0], *sys.argv[5:]]
    entry()


def map_main(t: int, protos: int, width: float) -> None:
    from navhrl.cli import entry

    settings = [f"map.pc_diffusion={t}", f"map.pc_prototypes={protos}", f"map.pc_width={width:g}"]
    sys.argv = [sys.argv[0], *sys.argv[5:], *settings]
    entry()


if __name__ == "__main__":
    if sys.argv[1] == "profile":
        profile_main(Path(sys.argv[2]), sys.argv[3], sys.argv[4:])
    elif sys.argv[1] == "run":
        run_main(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]))
    elif sys.argv[1] == "map":
        map_main(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]))
    else:
        raise SystemExit(__doc__)
