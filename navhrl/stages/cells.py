"""Stage ``cells``: train the place-cell, head-direction-cell and baseline networks and analyse
them (Section 4.1 / 5.2: Figure 5, Figure 6, Eq. 8)."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from safetensors.torch import save_file
from tensordict import TensorDict
from torch import nn

from navhrl.checkpoints import load_module, save_module
from navhrl.io import cache_lock, write_json
from navhrl.modules import HierarchicalSFA, IdealPlaceCells, PixelPCA
from navhrl.modules.sfa import PAIRS
from navhrl.stages.cells_analysis import (
    cells_headline,
    entropies,
    knn_decoding_error,
    pose_grid,
    probe,
    separation,
)
from navhrl.stages.cells_figures import figure5, figure6
from navhrl.stages.common import (
    HD_ONLY,
    cache_key,
    exploration_dataset,
    hd_variant,
    load_or_rebuild,
    make_renderer,
)
from navhrl.viz import save_figure

__all__ = [
    "NETWORKS",
    "cells_stage",
    "make_encoder",
    "sequence_key",
    "slowness_pairs",
    "trained_encoders",
]

log = logging.getLogger(__name__)

#: network name -> (training split, config key of its number of cells)
NETWORKS = {
    "place_cells": ("turning", "place_cells"),
    "hd_cells": ("forward", "hd_cells"),
    "baseline": ("random_walk", "baseline_cells"),
}


def make_encoder(
    enc: DictConfig,
    output_dim: int,
    image_shape: tuple[int, int, int],
    pairs: str = "consecutive",
) -> HierarchicalSFA:
    """An untrained hierarchical SFA network from the ``encoder`` config group whose SFA nodes
    compare the frame ``pairs`` given (see :class:`navhrl.modules.SFA`)."""
    return HierarchicalSFA(
        output_dim,
        image_shape=image_shape,
        layers=OmegaConf.to_container(enc.layers, resolve=True),
        noise_var=enc.noise_var,
        use_ica=enc.use_ica,
        ica=OmegaConf.to_container(enc.ica, resolve=True),
        rank_tol=enc.rank_tol,
        chunk_size=enc.chunk_size,
        seed=enc.seed,
        pairs=pairs,
    )


#: how a split's frames are cut into SFA training sequences
SEQUENCE_KEYS = ("segment", "robot")


def _sequences(split: TensorDict, by: str = "segment") -> list[torch.Tensor]:
    """The split's frames cut into sequences (shorter than 2 frames dropped): at ``segment``
    boundaries (each run of consecutive frames of one robot) or per ``robot`` (its frames of the
    split in time order, across the gaps where it did something else)."""
    if by not in SEQUENCE_KEYS:
        raise ValueError(f"sequences must be cut by one of {SEQUENCE_KEYS}, got {by!r}")
    _, counts = torch.unique_consecutive(split[by], return_counts=True)
    seqs = torch.split(split["pixels"], counts.tolist())
    return [s for s in seqs if s.shape[0] >= 2]


def _network_option(cfg: DictConfig, name: str, owner: str, key: str, choices, others: str) -> str:
    """``encoder.<key>`` (one of ``choices``) for network ``owner``, ``others`` for the rest."""
    if name != owner:
        return others
    value = str(cfg.encoder[key])
    if value not in choices:
        raise ValueError(f"encoder.{key} must be one of {choices}, got {value!r}")
    return value


def sequence_key(cfg: DictConfig, name: str) -> str:
    """How network ``name``'s training frames are cut into sequences: the place-cell network by
    ``encoder.place_sequences``, the others at segment boundaries."""
    return _network_option(cfg, name, "place_cells", "place_sequences", SEQUENCE_KEYS, "segment")


def slowness_pairs(cfg: DictConfig, name: str) -> str:
    """Which frame pairs of a sequence network ``name``'s slowness compares: the HD-cell
    network's by ``encoder.hd_pairs``, the others consecutive frames (Eq. 1)."""
    return _network_option(cfg, name, "hd_cells", "hd_pairs", PAIRS, "consecutive")


#: options that shape only the place-cell network: its file name carries them (``_variant``),
#: so that changing them retrains neither the HD network nor the baseline beside it
PLACE_ONLY = frozenset({("encoder", "place_model")})


def _variant(cfg: DictConfig, name: str) -> str:
    """File-name suffix of network ``name``: :func:`hd_variant` for the HD network, the place-cell
    model for the place cells when it is not the SFA network (``".place_model-pca"``)."""
    if name == "hd_cells":
        return hd_variant(cfg, ("encoder",))
    if name == "place_cells" and cfg.encoder.place_model != "sfa":
        return f".place_model-{cfg.encoder.place_model}"
    return ""


def trained_encoders(cfg: DictConfig) -> tuple[dict[str, nn.Module], dict[str, Any], Path]:
    """The stage's networks, trained once per config and cached as safetensors checkpoints
    (``<name>.safetensors``; the HD network's and a PCA place-cell model's names carry their
    variants)."""
    splits, _, _ = exploration_dataset(cfg)
    key = cache_key(cfg, "world", "camera", "explore", "encoder", ignore=HD_ONLY | PLACE_ONLY)
    folder = Path(cfg.paths.cache_dir) / "encoders" / f"{cfg.world.layout}-{key}"
    with cache_lock(folder):
        nets, timings = _trained_encoders(cfg, splits, folder)
    return nets, timings, folder


def _trained_encoders(
    cfg: DictConfig, splits: dict, folder: Path
) -> tuple[dict[str, nn.Module], dict[str, Any]]:
    nets, timings = {}, {}
    for name, (split_name, dim_key) in NETWORKS.items():
        if name == "baseline" and not cfg.encoder.baseline:
            continue
        if split_name not in splits:
            raise ValueError(
                f"network {name!r} trains on the {split_name!r} frames, but the exploration "
                f"dataset has none (set explore.{split_name}_frames > 0)"
            )
        nets[name], timing = _encoder(cfg, name, splits[split_name], int(cfg.encoder[dim_key]),
                                      folder)  # fmt: skip
        if timing is not None:
            timings[name] = timing
    return nets, timings


def _untrained(cfg: DictConfig, name: str, dim: int) -> nn.Module:
    """Network ``name`` before training: the hierarchical SFA network, or for the place cells
    the model ``encoder.place_model`` names."""
    c = cfg.camera
    image_shape = (c.height, c.width, 3)
    model = cfg.encoder.place_model if name == "place_cells" else "sfa"
    if model == "ideal":
        return IdealPlaceCells(dim)
    if model == "pca":
        return PixelPCA(dim, image_shape, seed=int(cfg.encoder.seed))
    return make_encoder(cfg.encoder, dim, image_shape, slowness_pairs(cfg, name))


def _encoder(
    cfg: DictConfig, name: str, split: Any, dim: int, folder: Path
) -> tuple[nn.Module, dict[str, Any] | None]:
    """Network ``name`` loaded from ``folder``, or trained on its ``split`` of the exploration
    frames (ideal place cells: placed over the free space) and saved there; the timing of a
    training (``None`` when loaded)."""
    c = cfg.camera
    net = _untrained(cfg, name, dim).to(cfg.device)
    path = folder / f"{name}{_variant(cfg, name)}.safetensors"
    meta = {"kind": name, "output_dim": dim, "image_shape": [c.height, c.width, 3]}
    loaded = load_or_rebuild(cfg, path, load_module, net, path, expect=meta)
    if loaded is not None:
        log.info("loaded %s from %s", name, path)
        return loaded, None
    if isinstance(net, IdealPlaceCells):  # no frames: the fields are spread over the free space
        net.place(make_renderer(cfg).world, seed=int(cfg.encoder.seed))
        save_module(net, path, {**meta, "frames": 0, "train_seconds": 0.0})
        log.info("placed %d ideal place cells (an upper bound) -> %s", dim, path)
        return net, None
    seqs = _sequences(split, sequence_key(cfg, name))
    n_frames = sum(s.shape[0] for s in seqs)
    log.info("training %s on %d frames (%d sequences)", name, n_frames, len(seqs))
    start = time.perf_counter()
    net.fit(seqs)
    _check_trained(net, name, path)
    seconds = time.perf_counter() - start
    timing = {"frames": n_frames, "seconds": seconds, "ms_per_frame": 1e3 * seconds / n_frames}
    save_module(net, path, {**meta, "frames": n_frames, "train_seconds": seconds})
    log.info(
        "trained %s in %.0f s (%.1f ms/frame) -> %s", name, seconds, timing["ms_per_frame"], path
    )
    return net, timing


def _check_trained(net: nn.Module, name: str, path: Path) -> None:
    """A network that trained to NaN or infinite weights fails here, before it is saved."""
    for key, value in net.state_dict().items():
        if isinstance(value, torch.Tensor) and value.is_floating_point():
            bad = int((~torch.isfinite(value)).sum())
            if bad:
                raise ValueError(
                    f"the {name} network trained to {bad} NaN or infinite values in {key!r}; "
                    f"it was not saved to {path}: check the exploration frames and encoder.*"
                )


def cells_stage(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Train (or load) the networks, probe them on a pose grid, write Figures 5 and 6."""
    nets, timings, folder = trained_encoders(cfg)
    renderer = make_renderer(cfg)
    a = cfg.encoder.analysis
    grid = pose_grid(renderer.world, a.spacing, a.headings, a.clearance)
    activity = probe(nets, renderer, grid, progress=cfg.progress)
    save_file(
        {k: v.contiguous() for k, v in activity.items()}, str(run_dir / "cell_activity.safetensors")
    )
    n_pos, n_dir = len(grid.positions), len(grid.headings)
    pos = grid.positions[:, None, :].expand(n_pos, n_dir, 2).reshape(-1, 2)
    heading = grid.headings[None, :].expand(n_pos, n_dir).reshape(-1)
    metrics: dict[str, Any] = {"grid": {"positions": n_pos, "headings": n_dir}}
    ent = {}
    for name, act in activity.items():
        h_dir, h_pos = entropies(act)
        ent[name] = (h_dir, h_pos)
        flat = act.reshape(n_pos * n_dir, -1)
        metrics[name] = {
            "H_dir_median": float(h_dir.median()),
            "H_pos_median": float(h_pos.median()),
            "position_error_knn": knn_decoding_error(flat, pos),
            "heading_error_deg_knn": float(torch.rad2deg(torch.tensor(
                knn_decoding_error(flat, heading, circular=True)))),
        }  # fmt: skip
    metrics["H_dir_max"] = float(torch.log(torch.tensor(float(n_dir))))
    metrics["H_pos_max"] = float(torch.log(torch.tensor(float(n_pos))))
    if "place_cells" in ent and "hd_cells" in ent:
        metrics["separation"] = {
            "place_H_dir_above_all_hd": separation(ent["place_cells"][0], ent["hd_cells"][0]),
            "hd_H_pos_above_all_place": separation(ent["hd_cells"][1], ent["place_cells"][1]),
        }
    gen = torch.Generator().manual_seed(cfg.seed)
    shown = {}
    for name in ("place_cells", "hd_cells"):
        if name in activity:
            k = min(int(a.cells_shown), activity[name].shape[-1])
            shown[name] = sorted(
                torch.randperm(activity[name].shape[-1], generator=gen)[:k].tolist()
            )
    save_figure(
        figure5({n: activity[n] for n in shown}, grid, renderer.world, shown),
        run_dir / "figure5.png",
    )
    panels = {
        "phase-separated SFA (ours)": {n: ent[n] for n in ("place_cells", "hd_cells") if n in ent}
    }
    if "baseline" in ent:
        panels = {"standard SFA (one RatLab walk)": {"cells": ent["baseline"]}, **panels}
    save_figure(figure6(panels), run_dir / "figure6.png")
    summary = {
        "stage": "cells",
        "encoders": str(folder),
        "training": timings,
        "metrics": metrics,
        "figures": ["figure5.png", "figure6.png"],
    }
    write_json(run_dir / "summary.json", summary)
    for name, line in cells_headline(metrics):
        log.info("cells: %s: %s", name, line)
    return summary
