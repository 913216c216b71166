"""Stage ``explore``: render the exploration dataset and the pictures of the world (Figure 4)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import cv2
import torch
from omegaconf import DictConfig

from navhrl.io import write_json
from navhrl.stages.common import exploration_dataset, make_renderer
from navhrl.viz import figure4, save_figure

__all__ = ["explore_stage"]

log = logging.getLogger(__name__)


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
