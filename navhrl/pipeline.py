"""Pipeline stages run by the ``navhrl`` app; each takes the composed config and a run folder."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navhrl.collectors.exploration import (
    FORMAT_VERSION,
    ExplorationSpec,
    collect_exploration,
    load_dataset,
    save_dataset,
)
from navhrl.config import layout_from_config
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.envs.world import World
from navhrl.io import write_json
from navhrl.viz import figure4, save_figure

__all__ = ["STAGES", "run_stage", "make_renderer", "exploration_dataset"]

log = logging.getLogger(__name__)


def make_renderer(cfg: DictConfig) -> PanoramaRenderer:
    """World + camera from the ``world`` and ``camera`` config groups."""
    world = World(layout_from_config(cfg.world), cfg.world.wall_height, device=cfg.device)
    return PanoramaRenderer(world, **OmegaConf.to_container(cfg.camera, resolve=True))


def _cache_key(cfg: DictConfig, *groups: str) -> str:
    payload = {g: OmegaConf.to_container(cfg[g], resolve=True) for g in groups}
    payload["format_version"] = FORMAT_VERSION
    text = json.dumps(payload, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def exploration_dataset(cfg: DictConfig) -> tuple[dict, dict, Path]:
    """The exploration dataset for this config: loaded from the cache if it was rendered before,
    otherwise rendered and cached (``paths.cache_dir/exploration/<layout>-<hash>``)."""
    key = _cache_key(cfg, "world", "camera", "explore")
    root = Path(cfg.paths.cache_dir) / "exploration" / f"{cfg.world.layout}-{key}"
    if (root / "dataset.json").is_file():
        splits, info = load_dataset(root)
        log.info("exploration dataset loaded from cache: %s", root)
        return splits, {**info, "cache_hit": True}, root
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


def explore_stage(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Explore the world; write Figure 4 (top view + panorama) and the dataset summary."""
    splits, info, root = exploration_dataset(cfg)
    renderer = make_renderer(cfg)
    # the trajectory of explorer 0 across both phases, in time order
    parts = [splits[k] for k in ("turning", "forward") if k in splits] or list(splits.values())
    parts = [td[td["robot"] == 0] for td in parts]
    steps = torch.cat([p["step"] for p in parts])
    order = torch.argsort(steps)
    pose = torch.cat([p["pose"] for p in parts])[order]
    phase = torch.cat([p["phase"] for p in parts])[order]
    last = tuple(float(v) for v in pose[-1])
    save_figure(
        figure4(renderer, last, pose[:, :2].numpy(), phase.numpy()), run_dir / "figure4.png"
    )
    img = renderer.render(torch.tensor([last[:2]]), torch.tensor([last[2]]))[0].cpu().numpy()
    big = cv2.resize(img, (img.shape[1] * 4, img.shape[0] * 4), interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(run_dir / "panorama.png"), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    link = run_dir / "dataset"
    if not link.exists():
        link.symlink_to(root.resolve(), target_is_directory=True)
    summary = {
        "stage": "explore",
        "dataset": str(root),
        "counts": info["counts"],
        "cache_hit": info["cache_hit"],
        "collect_seconds": info.get("collect_seconds"),
        "frames_per_second": info.get("frames_per_second"),
        "figures": ["figure4.png", "panorama.png"],
    }
    write_json(run_dir / "summary.json", summary)
    log.info("explore: %s", json.dumps(summary))
    return summary


STAGES: dict[str, Callable[[DictConfig, Path], dict[str, Any]]] = {"explore": explore_stage}


def run_stage(cfg: DictConfig, run_dir: str | Path | None = None) -> dict[str, Any]:
    """Run ``cfg.stage`` in ``run_dir`` (default: Hydra's output folder)."""
    if cfg.stage not in STAGES:
        raise ValueError(f"unknown stage {cfg.stage!r}; known stages: {sorted(STAGES)}")
    if run_dir is None:
        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    return STAGES[cfg.stage](cfg, run_dir)
