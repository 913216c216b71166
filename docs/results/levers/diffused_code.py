"""A diffused code of the place cells as the Q-networks' input, built outside the package.

The exploration frames' cells (the PC-GWR's training data: turning then forward frames, every
``map.subsample``-th) are standardised and scaled to unit length (the PC-GWR's space); k-means
prototypes of them; a lazy random walk over the prototypes from consecutive frames of one
exploration sequence (a turn: the same place at other headings; a forward run: the next place);
the prototypes' mean cells diffused ``t`` steps along it. An input's code is the kernel-weighted
mean of the prototypes' diffused cells (Nadaraya-Watson, width = ``width`` x the median distance
between neighbouring prototypes), standardised over the exploration frames. No pose: the walk
uses only which frames followed each other in the robot's own record.

    python docs/results/levers/diffused_code.py profile MAPS_DIR DATASET_DIR t,prototypes,width...
    python docs/results/levers/diffused_code.py run T PROTOTYPES WIDTH <navhrl overrides>
    python docs/results/levers/diffused_code.py map T PROTOTYPES WIDTH <navhrl overrides>

``profile``: the code's locality profile (as ``docs/results/swings/code_locality.py``) on the
maps stage's pose-grid cache; ``run``: ``navhrl`` with ``agent.input_code=local``'s input layer
replaced by this code (add ``agent.input_code=local``; the agent folder gets a
``-diff<t>-<prototypes>-<width>`` suffix); ``map``: ``navhrl`` whose PC-GWR is fitted on this
code of the exploration frames (``map.nodes`` nodes, the maps stage's GWR constants and seed;
the code seeded by ``map.seed``): the node, the subgoal edges, the regions and Table 1's cells
come from it, while the Q-networks read the place cells as by default (the agent folder gets a
``-diffmap<t>-<prototypes>-<width>`` suffix).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from navhrl.modules.local_code import LocalCode


class DiffusedCode(nn.Module):
    """``[..., n_cells]`` place cells -> ``[..., n_cells]`` diffused, standardised code; the
    prototypes, their width and the cells' statistics are a :class:`LocalCode`'s."""

    def __init__(self, n_cells: int, n_protos: int) -> None:
        super().__init__()
        self.bumps = LocalCode(n_cells, n_protos)
        self.register_buffer("values", torch.zeros(n_protos, n_cells))
        self.register_buffer("out_mean", torch.zeros(n_cells))
        self.register_buffer("out_std", torch.ones(n_cells))

    @property
    def n_cells(self) -> int:
        return self.bumps.n_cells

    @property
    def out_dim(self) -> int:
        return self.values.shape[1]

    def raw(self, cells: Tensor) -> Tensor:
        """The kernel-weighted mean of the prototypes' diffused cells."""
        u, c = self.bumps.unit(cells), self.bumps.centres.to(cells.dtype)
        d2 = (u.square().sum(-1, keepdim=True) - 2 * u @ c.T + c.square().sum(-1)).clamp(min=0)
        w = torch.softmax(-d2 / (2 * self.bumps.sigma.to(u.dtype).square()), dim=-1)
        return w @ self.values.to(u.dtype)

    def forward(self, cells: Tensor) -> Tensor:
        return (self.raw(cells) - self.out_mean.to(cells.dtype)) / self.out_std.to(cells.dtype)

    @classmethod
    @torch.no_grad()
    def fit(
        cls, cells: Tensor, seq: np.ndarray, n_protos: int, t: int, width: float, seed: int
    ) -> DiffusedCode:
        """Prototypes as :meth:`LocalCode.fit`; ``t`` steps of the lazy walk between the
        prototypes of consecutive frames of one sequence (``seq``: one id per row of
        ``cells``)."""
        x = cells.double()
        out = cls(x.shape[1], n_protos).double()
        out.bumps = LocalCode.fit(cells, n_protos, width, seed).double()
        u, centres = out.bumps.unit(x), out.bumps.centres
        lab = torch.cdist(u, centres).argmin(1)
        z = (x - out.bumps.mean) / out.bumps.std
        counts = torch.bincount(lab, minlength=n_protos).double().clamp(min=1)
        values = torch.zeros(n_protos, x.shape[1], dtype=torch.double).index_add_(0, lab, z)
        values /= counts[:, None]
        seq_t = torch.as_tensor(seq)
        link = seq_t[1:] == seq_t[:-1]
        a, b = lab[:-1][link], lab[1:][link]
        trans = torch.zeros(n_protos, n_protos, dtype=torch.double)
        trans.index_put_((a, b), torch.ones(len(a), dtype=torch.double), accumulate=True)
        trans = trans + trans.T
        trans.fill_diagonal_(0)
        deg = trans.sum(1, keepdim=True)
        eye = torch.eye(n_protos, dtype=torch.double)
        walk = 0.5 * eye + 0.5 * torch.where(deg > 0, trans / deg.clamp(min=1e-12), eye)
        for _ in range(t):
            values = walk @ values
        out.values = values
        r = out.raw(x)
        out.out_mean, out.out_std = r.mean(0), r.std(0).clamp(min=1e-12)
        return out.float()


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


def map_data_sequences(cfg, n_frames: int) -> np.ndarray:
    """:func:`exploration_sequences` of the run's exploration dataset, checked against the
    ``n_frames`` rows of the maps stage's data."""
    from navhrl.stages.common import exploration_dataset

    seq = exploration_sequences(exploration_dataset(cfg)[2], int(cfg.map.subsample))
    if len(seq) != n_frames:
        raise ValueError(f"{len(seq)} sequence ids for {n_frames} exploration frames")
    return seq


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
        code = DiffusedCode.fit(explored.float(), seq, int(p), int(t), float(w), 0).double()
        rows[f"diffused t={t} prototypes={p} width={w}"] = profile(code(x), pos, h)
    print(json.dumps(rows, indent=1))


def run_main(t: int, protos: int, width: float) -> None:
    import navhrl.stages.navigate as nav
    from navhrl.cli import entry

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
        seq = map_data_sequences(seen["cfg"], len(cells))
        return DiffusedCode.fit(cells, seq, protos, t, width, int(agent.seed))

    nav.agent_folder, nav.navigation_setup, nav.local_code = (
        agent_folder,
        navigation_setup,
        local_code,
    )
    sys.argv = [sys.argv[0], *sys.argv[5:]]
    entry()


class CodedMap(nn.Module):
    """A PC-GWR over a code of the place cells: ``cells -> code -> map``, with the map's
    ``n_nodes``, ``edges`` and ``is_fitted`` (what ``MapTransform`` and the stage read)."""

    def __init__(self, code: nn.Module, topological_map: nn.Module) -> None:
        super().__init__()
        self.code, self.map = code, topological_map

    @property
    def n_nodes(self) -> int:
        return self.map.n_nodes

    @property
    def edges(self) -> Tensor:
        return self.map.edges

    @property
    def is_fitted(self) -> bool:
        return self.map.is_fitted

    @torch.no_grad()
    def forward(self, cells: Tensor) -> Tensor:
        return self.map(self.code(cells))


def map_main(t: int, protos: int, width: float) -> None:
    import navhrl.stages.navigate as nav
    from navhrl.cli import entry
    from navhrl.modules.topological_map import TopologicalMap
    from navhrl.stages.common import make_renderer
    from navhrl.stages.maps import gwr_constants, trained_maps
    from navhrl.stages.maps_analysis import node_degrees, node_regions
    from navhrl.stages.navigate_analysis import node_mean_cells

    folder_of, setup_of = nav.agent_folder, nav.navigation_setup

    def agent_folder(cfg):
        f = folder_of(cfg)
        return f.with_name(f"{f.name}-diffmap{t}-{protos}-{width:g}")

    def navigation_setup(cfg):
        base = setup_of(cfg)
        if base["cache"] is None:
            raise ValueError("diffused_code.py map needs agent.encoding=cache")
        _, data, _ = trained_maps(cfg)
        cells = data["pc_cells"].float()
        seq = map_data_sequences(cfg, len(cells))
        code = DiffusedCode.fit(cells, seq, protos, t, width, int(cfg.map.seed))
        pc_kwargs, _ = gwr_constants(cfg)
        with torch.no_grad():
            fitted = TopologicalMap.fit_to_size(
                code(cells),
                int(cfg.map.nodes),
                cfg.map.normalise,
                max_fits=int(cfg.map.max_fits),
                **pc_kwargs,
            )
        coded = CodedMap(code, fitted)
        nodes = coded(cells)
        regions = node_regions(nodes, data["pc_pose"][:, :2].float(), coded.n_nodes)
        print(
            "diffused-code PC-GWR:",
            json.dumps(
                {
                    "degree": node_degrees(coded.edges, coded.n_nodes).tolist(),
                    "spread": [round(v, 2) for v in regions["spread"].tolist()],
                }
            ),
            flush=True,
        )
        renderer = make_renderer(cfg)
        nets = nav.trained_encoders(cfg)[0]
        return {
            **base,
            "make_env": nav.env_factory(cfg, renderer, base["cache"], coded),
            "make_live_env": nav.env_factory(cfg, renderer, nets["place_cells"], coded),
            "n_nodes": int(coded.n_nodes),
            "node_cells": node_mean_cells(cells, nodes, coded.n_nodes),
            "centroid": regions["centroid"],
            "edges": coded.edges,
        }

    nav.agent_folder, nav.navigation_setup = agent_folder, navigation_setup
    sys.argv = [sys.argv[0], *sys.argv[5:]]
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
