"""What the stages share: the world from the config, cache keys, the cached dataset."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any, TypeVar

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from navhrl.collectors.exploration import (
    FORMAT_VERSION,
    ExplorationSpec,
    collect_exploration,
    load_dataset,
    save_dataset,
)
from navhrl.config import layout_fields, layout_from_config
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World
from navhrl.io import DamagedFileError, cache_lock, set_aside

__all__ = [
    "HD_ONLY",
    "PC_GWR_ONLY",
    "make_renderer",
    "cache_key",
    "hd_variant",
    "idle_map_options",
    "pc_variant",
    "exploration_dataset",
    "load_or_rebuild",
    "one_thread",
    "torch_threads",
]

log = logging.getLogger(__name__)

T = TypeVar("T")

#: how a user asks for damaged cache entries to be built again
REBUILD_FLAG = "paths.rebuild_damaged=true"


def load_or_rebuild(
    cfg: DictConfig, entry: Path, load: Callable[..., T], *args: Any, **kwargs: Any
) -> T | None:
    """``load(*args, **kwargs)`` of the cache entry ``entry`` (file or folder); ``None`` if there is
    none, or if it is damaged and ``paths.rebuild_damaged`` set it aside for the caller to rebuild.
    Otherwise a damaged entry's error is raised, naming the flag."""
    if not entry.exists():
        return None
    try:
        return load(*args, **kwargs)
    except DamagedFileError as err:
        if not cfg.paths.rebuild_damaged:
            rebuild = f"run with {REBUILD_FLAG} to move it aside as {entry.name}.damaged and build "
            rebuild += "it again"
            advice = f"{err.advice}, or {rebuild}" if err.advice else rebuild
            raise type(err)(err.path, err.problem, advice) from None
        moved = set_aside(entry)
        log.warning("%s %s: moved %s to %s, building it again", err.path, err.problem, entry, moved)
        return None


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch threads, then restore the count."""
    previous = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def one_thread() -> AbstractContextManager[None]:
    """:func:`torch_threads` with one: CPU matmuls round differently with different thread
    counts, so an artefact computed inside is the same whatever ``threads`` the job has."""
    return torch_threads(1)


def make_renderer(cfg: DictConfig) -> PanoramaRenderer:
    """World + camera from the ``world`` and ``camera`` config groups."""
    world = World(layout_from_config(cfg.world), cfg.world.wall_height, device=cfg.device)
    return PanoramaRenderer(world, **OmegaConf.to_container(cfg.camera, resolve=True))


#: config entries that never change a cached artefact (how results are analysed, whether a run
#: resumes, how many episodes the final evaluation of a trained agent runs, where the
#: training-time evaluations run)
ANALYSIS_KEYS = ("analysis", "resume", "final_eval_episodes", "background_evaluation")
#: options added after artefacts were cached, at the value that reproduces what was there
#: before: left out of the hash, so adding an option does not orphan the caches and checkpoints
NEUTRAL = {
    ("camera", "wall_landmarks"): 0.0,
    ("encoder", "place_sequences"): "segment",
    ("encoder", "place_model"): "sfa",
    ("encoder", "hd_pairs"): "consecutive",
    ("map", "hd_projection"): 0,
    ("map", "pc_diffusion"): 0,
    ("agent", "neighbour_subgoals"): False,
    ("agent", "no_return"): False,
    ("agent", "no_reverse"): False,
    ("agent", "validation_episodes"): 0,
    ("agent", "target_entry"): False,
    ("agent", "action_repeat"): 1,
    ("agent", "input_noise"): 0.0,
    ("agent", "discount_unit"): "step",
    ("agent", "option_unit"): "step",
    ("agent", "node_change_per"): "step",
    ("agent", "pipelined_learning"): False,
    ("agent", "place_filter"): 0,
    ("agent", "place_filter_floor"): 0.001,
}
#: options that shape only the head-direction network and the HD-GWR: left out of the keys of
#: the folders they share with the place-cell artefacts (encoders, maps) and of the agent's,
#: which reads only the place cells and the PC-GWR, so changing them retrains nothing else;
#: the HD artefacts carry them in their file names instead (``hd_variant``). The HD options
#: older than this list stay in the keys, so the caches made before it keep their folders.
HD_ONLY = frozenset({("encoder", "hd_pairs"), ("map", "hd_projection")})
#: options that shape only the PC-GWR: left out of the maps folder's key (the exploration frames'
#: cells and the pose-grid caches there do not depend on them); the PC-GWR's file name carries
#: them instead (``pc_variant``)
PC_GWR_ONLY = frozenset({("map", "pc_diffusion"), ("map", "pc_prototypes"), ("map", "pc_width")})
_ABSENT = object()


def _plain(value: Any) -> Any:
    """Nested tuples as lists and integral floats as ints: a geometry as a YAML file spells it."""
    if isinstance(value, list | tuple | ListConfig):
        return [_plain(v) for v in value]
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _world_geometry(world: dict[str, Any]) -> dict[str, Any]:
    """A ``world`` config with its layout's geometry written out (:func:`layout_fields`): the
    key depends on the arena, not on whether the config names a layout or spells it out."""
    fields = layout_fields(OmegaConf.create(world))
    geometry = {k: _plain(v) for k, v in fields.items() if k != "name"}
    return {**world, **geometry}


def cache_key(cfg: DictConfig, *groups: str, ignore: frozenset = frozenset()) -> str:
    """A short hash of the config groups that determine a cached artefact (their ``analysis``
    sub-configs and ``resume`` flags left out: changing a plot grid must not retrain a network;
    ``ignore``: further ``(group, key)`` pairs that do not shape this artefact)."""
    payload = {}
    for g in groups:
        values = OmegaConf.to_container(cfg[g], resolve=True)
        if g == "world":
            values = _world_geometry(values)
        payload[g] = {
            k: v
            for k, v in values.items()
            if k not in ANALYSIS_KEYS and NEUTRAL.get((g, k), _ABSENT) != v and (g, k) not in ignore
        }
    payload["format_version"] = FORMAT_VERSION
    text = json.dumps(payload, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def hd_variant(cfg: DictConfig, groups: tuple[str, ...] = ("encoder", "map")) -> str:
    """File-name suffix of the artefacts the ``HD_ONLY`` options of ``groups`` shape (HD network
    and HD-GWR data: ``encoder``; HD-GWR: both): ``""`` at their neutral values, else e.g.
    ``".hd_pairs-all"``."""
    parts = []
    for group, key in sorted(HD_ONLY):
        if group not in groups:
            continue
        value = cfg[group][key]
        if NEUTRAL.get((group, key), _ABSENT) != value:
            parts.append(f".{key}-{value}")
    return "".join(parts)


def pc_variant(cfg: DictConfig) -> str:
    """File-name suffix of the PC-GWR: ``""`` for a map of the place cells themselves, else
    e.g. ``".diffused-20-512-1.0"`` (``map.pc_diffusion``, ``pc_prototypes``, ``pc_width``)."""
    steps = int(cfg.map.pc_diffusion)
    if not steps:
        return ""
    return f".diffused-{steps}-{int(cfg.map.pc_prototypes)}-{float(cfg.map.pc_width)!r}"


def idle_map_options(cfg: DictConfig) -> frozenset[tuple[str, str]]:
    """The PC-GWR options that shape nothing in ``cfg`` (the diffused code's prototypes and
    width while ``map.pc_diffusion`` is 0): left out of the agents' keys."""
    if int(cfg.map.pc_diffusion):
        return frozenset()
    return frozenset({("map", "pc_prototypes"), ("map", "pc_width")})


def exploration_dataset(cfg: DictConfig) -> tuple[dict, dict, Path]:
    """The exploration dataset for this config: loaded from the cache if it was rendered before,
    otherwise rendered and cached (``paths.cache_dir/exploration/<layout>-<hash>``)."""
    key = cache_key(cfg, "world", "camera", "explore")
    root = Path(cfg.paths.cache_dir) / "exploration" / f"{cfg.world.layout}-{key}"
    with cache_lock(root):
        return _exploration_dataset(cfg, root)


def _exploration_dataset(cfg: DictConfig, root: Path) -> tuple[dict, dict, Path]:
    if (root / "dataset.json").is_file():
        loaded = load_or_rebuild(cfg, root, load_dataset, root)
        if loaded is not None:
            log.info("exploration dataset loaded from cache: %s", root)
            return loaded[0], {**loaded[1], "cache_hit": True}, root
    renderer = make_renderer(cfg)
    spec = ExplorationSpec(**OmegaConf.to_container(cfg.explore, resolve=True))
    start = time.perf_counter()
    splits = collect_exploration(renderer, spec, progress=cfg.progress)
    elapsed = time.perf_counter() - start
    frames = sum(td.shape[0] for td in splits.values())
    meta = {
        "config": {
            g: OmegaConf.to_container(cfg[g], resolve=True) for g in ("world", "camera", "explore")
        },
        "collect_seconds": elapsed,
        "frames_per_second": frames / elapsed,
    }
    save_dataset(splits, root, meta)
    splits, info = load_dataset(root)
    log.info(
        "rendered %d frames in %.1f s (%.0f frames/s) -> %s",
        frames,
        elapsed,
        frames / elapsed,
        root,
    )
    return splits, {**info, "cache_hit": False}, root
