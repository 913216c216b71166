"""Stage ``maps``: PC-GWR and HD-GWR topological maps over the learned cells, and how well they
localize the robot and detect its orientation (Section 4.2 / 5.3, Figure 7)."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from navhrl.checkpoints import check_finite, load_module, save_module
from navhrl.io import cache_lock, load_tensors, save_tensors, write_json
from navhrl.modules import CodedMap, DiffusedCode, TopologicalMap
from navhrl.modules.topological_map import consecutive_changes, turn_vs_run_directions
from navhrl.stages.cells import trained_encoders
from navhrl.stages.cells_analysis import encode_frames, pose_grid, probe, reads_pose
from navhrl.stages.common import (
    HD_ONLY,
    PC_GWR_ONLY,
    cache_key,
    exploration_dataset,
    hd_variant,
    load_or_rebuild,
    make_renderer,
    one_thread,
    pc_variant,
)
from navhrl.stages.maps_analysis import (
    edge_geometry,
    localization_error,
    maps_headline,
    node_degrees,
    node_regions,
    orientation_error,
    preferred_headings,
    region_contact,
)
from navhrl.stages.maps_figures import figure7
from navhrl.viz import save_figure

__all__ = ["gwr_constants", "maps_folder", "maps_stage", "trained_maps"]

log = logging.getLogger(__name__)


HD_FRAMES = ("forward", "all")


def _frames(splits: dict, names: tuple[str, ...], step: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Every ``step``-th frame and pose of the named exploration splits, concatenated."""
    parts = [splits[k] for k in names if k in splits]
    pixels = torch.cat([td["pixels"][::step] for td in parts])
    return pixels, torch.cat([td["pose"][::step] for td in parts])


PC_DATA, HD_DATA = ("pc_cells", "pc_pose"), ("hd_cells", "hd_pose")


def _map_data(cfg: DictConfig, nets: dict, folder: Path) -> dict[str, torch.Tensor]:
    """Cell activities along the exploration trajectories (cached). PC-GWR learns from the place
    cells of all exploration frames; HD-GWR from the HD cells of ``map.hd_frames``: ``forward``
    (the HD network's own forward runs) or ``all`` (turning + forward: every turn sweeps 180-360
    deg on the spot, so all headings are seen at every place, Section 5.3).

    Stored in ``map_data.safetensors``, the HD part of an :func:`hd_variant` in
    ``map_data<variant>.safetensors``."""
    if cfg.map.hd_frames not in HD_FRAMES:
        raise ValueError(f"map.hd_frames must be one of {HD_FRAMES}, got {cfg.map.hd_frames!r}")
    pc_path = folder / "map_data.safetensors"
    hd_path = folder / f"map_data{hd_variant(cfg, ('encoder',))}.safetensors"
    pc, hd = _stored(cfg, pc_path), _stored(cfg, hd_path)
    data = {k: pc[k] for k in PC_DATA if k in pc} | {k: hd[k] for k in HD_DATA if k in hd}
    if len(data) == len(PC_DATA) + len(HD_DATA):
        return data
    splits, _, _ = exploration_dataset(cfg)
    step = int(cfg.map.subsample)
    pixels, pose = _frames(splits, ("turning", "forward"), step)
    if "pc_cells" not in data:
        cells = encode_frames(nets["place_cells"], pixels, pose=pose)
        data |= {"pc_cells": cells, "pc_pose": pose}
    if "hd_cells" not in data:
        if cfg.map.hd_frames == "all":
            hd_cells, hd_pose = encode_frames(nets["hd_cells"], pixels), pose.clone()
        else:
            hd_pixels, hd_pose = _frames(splits, ("forward",), step)
            hd_cells = encode_frames(nets["hd_cells"], hd_pixels)
        data |= {"hd_cells": hd_cells, "hd_pose": hd_pose}
    folder.mkdir(parents=True, exist_ok=True)
    for path, keys in ((pc_path, PC_DATA), (hd_path, HD_DATA)):  # may be one file: two writes
        stored = _stored(cfg, path)
        if any(k not in stored for k in keys):
            save_tensors(path, stored | {k: data[k].contiguous() for k in keys})
    return data


def _stored(cfg: DictConfig, path: Path) -> dict[str, torch.Tensor]:
    """The cell activities cached in ``path`` (verified against the digest recorded when they
    were written, and finite), or ``{}`` when there is no such file (or a damaged one was set
    aside, see :func:`load_or_rebuild`)."""
    return load_or_rebuild(cfg, path, _verified_tensors, path) or {}


def _verified_tensors(path: Path) -> dict[str, torch.Tensor]:
    advice = f"delete {path} to encode the exploration again"
    tensors, _ = load_tensors(path, advice)
    check_finite(tensors, path, advice)
    return tensors


def gwr_constants(cfg: DictConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """GWR constants of the PC-GWR (``map.gwr``) and of the HD-GWR (``map.gwr`` updated with
    ``map.hd_gwr``), with the map seed."""
    base = {**OmegaConf.to_container(cfg.map.gwr, resolve=True), "seed": int(cfg.map.seed)}
    override = OmegaConf.to_container(cfg.map.hd_gwr, resolve=True)
    unknown = sorted(set(override) - set(base))
    if unknown:
        raise ValueError(f"map.hd_gwr: unknown GWR constants {unknown}; known: {sorted(base)}")
    return base, {**base, **override}


def maps_folder(cfg: DictConfig) -> Path:
    """The maps' cache entry, ``paths.cache_dir/maps/<layout>-<hash>`` (whether or not the maps
    are trained yet)."""
    key = cache_key(
        cfg, "world", "camera", "explore", "encoder", "map", ignore=HD_ONLY | PC_GWR_ONLY
    )
    return Path(cfg.paths.cache_dir) / "maps" / f"{cfg.world.layout}-{key}"


def trained_maps(
    cfg: DictConfig,
) -> tuple[dict[str, TopologicalMap | CodedMap], dict[str, torch.Tensor], Path]:
    """PC-GWR with exactly ``map.nodes`` nodes and HD-GWR with ``map.hd_nodes``, cached. The
    maps and their data (the exploration frames' cells) are computed with one torch thread, so
    they, and the agents' inputs that come from them, are the same with any ``threads`` or
    ``pipeline.parallel``. GWR fitting is sequential, so one thread costs it nothing; encoding
    the exploration frames is slower than with many threads (seconds at laptop scale)."""
    nets, _, _ = trained_encoders(cfg)
    folder = maps_folder(cfg)
    with cache_lock(folder), one_thread():
        maps, data = _trained_maps(cfg, nets, folder)
    return maps, data, folder


def segment_ids(split, step: int, phase: int) -> torch.Tensor:
    """``[N, 3]`` (robot, segment, phase) of every ``step``-th frame of one exploration split."""
    robot, seg = split["robot"][::step].reshape(-1), split["segment"][::step].reshape(-1)
    return torch.stack([robot, seg, torch.full_like(seg, phase)], -1)


def map_data_segments(cfg: DictConfig, n_frames: int) -> torch.Tensor:
    """``[n_frames, 3]`` (robot, segment, phase: 0 turning, 1 forward) of the maps' training
    frames (every ``map.subsample``-th turning, then forward frame), checked against their
    number."""
    splits, _, _ = exploration_dataset(cfg)
    step = int(cfg.map.subsample)
    phases = enumerate(("turning", "forward"))
    segment = torch.cat([segment_ids(splits[k], step, phase) for phase, k in phases])
    if len(segment) != n_frames:
        raise ValueError(f"{len(segment)} segment ids for {n_frames} map frames: stale cache?")
    return segment


def hd_projection(cfg: DictConfig, n_frames: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """``map.hd_projection`` > 0: the HD-GWR's input projection, fitted on its (normalised)
    training frames: the ``k`` directions that change most within a turn on the spot relative
    to within a straight run (:func:`turn_vs_run_directions`, consecutive frames of one turn /
    run). Needs ``map.hd_frames=all`` (the turning frames)."""
    dims = int(cfg.map.hd_projection)
    if cfg.map.hd_frames != "all":
        raise ValueError(
            f"map.hd_projection={dims} needs the turning frames: map.hd_frames=all, "
            f"got '{cfg.map.hd_frames}'"
        )

    def directions(z: torch.Tensor) -> torch.Tensor:  # called only when the HD-GWR is fitted
        segment = map_data_segments(cfg, n_frames)
        turning = segment[:, 2] == 0
        turn = consecutive_changes(z, segment, turning)
        run = consecutive_changes(z, segment, ~turning)
        w, ratios = turn_vs_run_directions(turn, run)
        if dims > len(ratios):
            raise ValueError(f"map.hd_projection={dims} exceeds the {len(ratios)} HD cells")
        log.info("HD-GWR projection: turn / run change ratios %s", ratios[:dims].tolist())
        return w[:, :dims]

    return directions


def _trained_maps(
    cfg: DictConfig, nets: dict, folder: Path
) -> tuple[dict[str, TopologicalMap | CodedMap], dict[str, torch.Tensor]]:
    data = _map_data(cfg, nets, folder)
    pc_kwargs, hd_kwargs = gwr_constants(cfg)
    if int(cfg.map.hd_projection) < 0:
        raise ValueError(f"map.hd_projection must be >= 0 (0: none), got {cfg.map.hd_projection}")
    if int(cfg.map.hd_projection):
        hd_kwargs = {**hd_kwargs, "projection_of": hd_projection(cfg, len(data["hd_cells"]))}
    maps = {}
    for name, cells, size, gwr_kwargs in (
        ("pc_gwr", data["pc_cells"], int(cfg.map.nodes), pc_kwargs),
        ("hd_gwr", data["hd_cells"], int(cfg.map.hd_nodes), hd_kwargs),
    ):
        variant = hd_variant(cfg) if name == "hd_gwr" else pc_variant(cfg)
        path = folder / f"{name}{variant}.safetensors"
        meta = {"kind": name, "n_nodes": size, "dim": int(cells.shape[-1])}
        diffused = name == "pc_gwr" and bool(int(cfg.map.pc_diffusion))
        if diffused:
            meta |= _diffusion_meta(cfg, len(cells))
            empty = CodedMap(
                DiffusedCode(meta["dim"], meta["prototypes"]), TopologicalMap(cfg.map.normalise)
            )
        else:
            empty = TopologicalMap(cfg.map.normalise)
        loaded = load_or_rebuild(cfg, path, load_module, empty, path, expect=meta)
        if loaded is not None:
            maps[name] = loaded
            continue
        log.info("fitting %s with %d nodes on %d samples", name, size, len(cells))
        fit_kwargs = {"max_fits": int(cfg.map.max_fits), **gwr_kwargs}
        if diffused:
            code = DiffusedCode.fit(
                cells.float(),
                map_data_segments(cfg, len(cells)),
                meta["prototypes"],
                meta["steps"],
                meta["width"],
                int(cfg.map.seed),
            )
            gwr = CodedMap.fit_to_size(code, cells.float(), size, cfg.map.normalise, **fit_kwargs)
        else:
            gwr = TopologicalMap.fit_to_size(cells, size, cfg.map.normalise, **fit_kwargs)
        save_module(gwr, path, {**meta, "a_T": gwr.config()["a_T"], "search": gwr.search})
        maps[name] = gwr
    return maps, data


def _diffusion_meta(cfg: DictConfig, n_frames: int) -> dict[str, Any]:
    """The diffused code's settings (``map.pc_diffusion`` > 0), checked against the PC-GWR's
    ``n_frames`` training frames."""
    steps, prototypes = int(cfg.map.pc_diffusion), int(cfg.map.pc_prototypes)
    width = float(cfg.map.pc_width)
    if steps < 0:
        raise ValueError(f"map.pc_diffusion must be >= 0 (0: none), got {steps}")
    if not 2 <= prototypes <= n_frames:
        raise ValueError(
            f"map.pc_prototypes must be in [2, {n_frames}] (the PC-GWR's training frames), "
            f"got {prototypes}"
        )
    if not width > 0:
        raise ValueError(f"map.pc_width must be > 0, got {width}")
    return {"input": "diffused", "steps": steps, "prototypes": prototypes, "width": width}


def maps_stage(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Fit (or load) the maps, measure localization and orientation on held-out poses, Figure 7."""
    maps, data, folder = trained_maps(cfg)
    nets, _, _ = trained_encoders(cfg)
    pc, hd = maps["pc_gwr"], maps["hd_gwr"]
    renderer = make_renderer(cfg)
    world = renderer.world
    # regions and preferred headings from the training data
    train_nodes = pc(data["pc_cells"])
    regions = node_regions(train_nodes, data["pc_pose"][:, :2], pc.n_nodes)
    preferred = preferred_headings(hd(data["hd_cells"]), data["hd_pose"][:, 2], hd.n_nodes)
    # held-out poses: the analysis grid (positions and headings not in the exploration)
    a = cfg.encoder.analysis
    grid = pose_grid(world, a.spacing, a.headings, a.clearance)
    act = probe({k: nets[k] for k in ("place_cells", "hd_cells")}, renderer, grid, cfg.progress)
    n_pos, n_dir = len(grid.positions), len(grid.headings)
    pos = grid.positions[:, None, :].expand(n_pos, n_dir, 2).reshape(-1, 2)
    heading = grid.headings[None, :].expand(n_pos, n_dir).reshape(-1)
    pc_test = pc(act["place_cells"].reshape(n_pos * n_dir, -1))
    hd_test = hd(act["hd_cells"].reshape(n_pos * n_dir, -1))
    loc_err = localization_error(pc_test, pos, regions["centroid"])
    chance = (pos - data["pc_pose"][:, :2].mean(0)).norm(dim=-1)
    ori_err = torch.rad2deg(orientation_error(hd_test, heading, preferred))
    metrics = {
        "pc_gwr": _pc_metrics(cfg, pc, loc_err, chance, regions, train_nodes, data, world),
        "hd_gwr": _hd_metrics(cfg, hd, ori_err, preferred, len(data["hd_cells"])),
        "held_out": {"positions": n_pos, "headings": n_dir},
    }
    start = torch.tensor(world.layout.start, dtype=torch.float32)
    pose = (float(start[0]), float(start[1]), math.radians(45.0))
    view = renderer.render(start[None], torch.tensor([pose[2]]))
    pc_input = torch.tensor([pose]) if reads_pose(nets["place_cells"]) else view
    cells_now = nets["place_cells"](pc_input)[0], nets["hd_cells"](view)[0]
    train_pos = data["pc_pose"][:, :2]
    fig = figure7(
        pc, hd, world, regions["centroid"], train_pos, train_nodes, preferred, *cells_now, pose
    )
    save_figure(fig, run_dir / "figure7.png")
    summary = {"stage": "maps", "maps": str(folder), "metrics": metrics, "figures": ["figure7.png"]}
    write_json(run_dir / "summary.json", summary)
    for name, line in maps_headline(metrics):
        log.info("maps: %s: %s", name, line)
    return summary


def _pc_metrics(cfg, pc, loc_err, chance, regions, train_nodes, data, world) -> dict[str, Any]:
    """PC-GWR: localization error on held-out poses against chance, region spread, edges."""
    contact = float(cfg.explore.speed) * int(cfg.map.subsample)
    steps = int(cfg.map.pc_diffusion)
    return {
        "nodes": pc.n_nodes,
        "a_T": pc.config()["a_T"],
        # what the GWR was fitted on: the place cells, or their code diffused `steps` steps
        "input": f"diffused code, {steps} steps" if steps else "place cells",
        "localization_error_median": float(loc_err.median()),
        "localization_error_mean": float(loc_err.mean()),
        "localization_error_p90": float(loc_err.quantile(0.9)),
        "chance_error_median": float(chance.median()),
        "region_spread_median": float(regions["spread"].nanmedian()),
        # per node, in node order: RMS distance of its exploration frames to their centroid,
        # and its edges (a wide region linked to most nodes is an aliased hub)
        "region_spread": [round(float(x), 2) for x in regions["spread"]],
        "node_degree": node_degrees(pc.edges, pc.n_nodes).tolist(),
        "edges": {
            **edge_geometry(pc.edges, regions["centroid"], world),
            # regions within one step of the (subsampled) exploration path of each other
            **region_contact(pc.edges, train_nodes, data["pc_pose"][:, :2], world, contact),
        },
    }


def _hd_metrics(cfg, hd, ori_err, preferred, samples: int) -> dict[str, Any]:
    """HD-GWR: orientation error on held-out poses, and its graph (degrees, heading gaps)."""
    hd_edges = hd.edges
    degree = node_degrees(hd_edges, hd.n_nodes)
    pref_gap = torch.rad2deg(
        orientation_error(hd_edges[:, 0], preferred[hd_edges[:, 1]], preferred)
    )
    return {
        "nodes": hd.n_nodes,
        "a_T": hd.config()["a_T"],
        "frames": cfg.map.hd_frames,
        "training_samples": samples,
        "orientation_error_deg_median": float(ori_err.nanmedian()),
        "orientation_error_deg_p90": float(ori_err.nanquantile(0.9)),
        "frames_at_nodes_without_preference": float(ori_err.isnan().float().mean()),
        "edges": len(hd_edges),
        "degree_2_fraction": float((degree == 2).float().mean()),
        "edge_heading_gap_deg_median": float(pref_gap.nanmedian()) if len(hd_edges) else 0.0,
    }
