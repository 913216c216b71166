"""Pipeline stages run by the ``navhrl`` app; each takes the composed config and a run folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from navhrl.stages.cells import cells_stage
from navhrl.stages.explore import explore_stage
from navhrl.stages.maps import maps_stage
from navhrl.stages.navigate import navigate_stage

__all__ = ["STAGES", "run_stage"]

STAGES: dict[str, Callable[[DictConfig, Path], dict[str, Any]]] = {
    "explore": explore_stage,
    "cells": cells_stage,
    "maps": maps_stage,
    "navigate": navigate_stage,
}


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
