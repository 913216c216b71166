"""The typed config schema (Hydra structured configs): every setting and its one default.

Each dataclass field is a key of the composed config, with its default and a ``#:`` comment that
says what it does (the paper's value, or why navhrl deviates). The files under ``conf/`` select
and combine: the ``experiment`` files change sizes and schedules, ``agent=paper`` / ``ddqn`` and
the ``ablation`` and ``paradigm`` files change a recipe; the default groups set nothing (the
paper world's file writes out its layout's geometry, navhrl/envs/layouts.py), so a default lives
here alone. A typo in a key (``explore.turnig_frames=10``) is an error that names it; settings
with a fixed set of values are typed by the enums of :mod:`navhrl.choices`, so Hydra rejects any
other value when it composes the config. ``navhrl --cfg job`` prints the composed config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from navhrl.choices import Stage, TrackingMode
from navhrl.config.agent import AgentConfig, AgentRewardsConfig, LevelConfig
from navhrl.config.perception import AnalysisConfig, EncoderConfig, GWRConfig, MapConfig
from navhrl.config.world import (
    CameraConfig,
    EnvConfig,
    ExploreConfig,
    WorldConfig,
    layout_fields,
    layout_from_config,
)

__all__ = [
    "AgentConfig",
    "AgentRewardsConfig",
    "AnalysisConfig",
    "CameraConfig",
    "EncoderConfig",
    "EnvConfig",
    "ExploreConfig",
    "GWRConfig",
    "LevelConfig",
    "MapConfig",
    "NavhrlConfig",
    "PathsConfig",
    "PipelineConfig",
    "TrackingConfig",
    "WorldConfig",
    "layout_fields",
    "layout_from_config",
    "register_configs",
]


@dataclass
class PathsConfig:
    #: datasets, encoders, maps and agents shared between runs
    cache_dir: str = "outputs/cache"
    #: true: a damaged dataset, network, map or pose-grid cache is moved aside as <name>.damaged and
    #: built again (false: the run stops and names the file; agent checkpoints fall back to an
    #: intact one)
    rebuild_damaged: bool = False


@dataclass
class TrackingConfig:
    #: offline | online | disabled (CSV only)
    mode: TrackingMode = TrackingMode.offline
    #: wandb project
    project: str = "navhrl"
    #: wandb entity (team or user); null: your default
    entity: Any = None
    #: wandb group; null: the sweep folder's name in multirun, else none
    group: Any = None
    #: extra wandb tags
    tags: list = field(default_factory=list)


@dataclass
class PipelineConfig:
    #: conf/agent/<name>.yaml trained next to `agent` for comparison (the main agent's values with
    #: that file's changes; null: none)
    baseline_agent: Any = "ddqn"
    #: with half of `threads` (or of the cores) each: build the pose-grid cache in a second process
    #: while the maps are fitted (its log: maps/pose_cache.log), and train the baseline beside the
    #: main agent (its log: navigate-<kind>/navigate.log)
    parallel: bool = True


@dataclass
class NavhrlConfig:
    #: which pipeline stage to run: all (explore -> cells -> maps -> navigate -> report), or one of
    #: explore, cells, maps, navigate, report; each loads what the earlier ones cached
    stage: Stage = Stage.all
    #: torch device for rendering and learning: cpu, cuda, cuda:1, ...
    device: str = "cpu"
    #: torch CPU threads per job (null: torch's default); in a local parallel sweep, cores / jobs
    threads: Any = None
    #: global seed (stages derive their own seeds from it where they have none)
    seed: int = 0
    #: show progress bars
    progress: bool = True
    world: WorldConfig = MISSING
    #: RatLab's camera (Section 5.1): a 320 x 40 RGB panorama, 320 deg horizontal field of view
    camera: CameraConfig = field(default_factory=CameraConfig)
    #: the navigation task (Section 5.4.1)
    env: EnvConfig = field(default_factory=EnvConfig)
    explore: ExploreConfig = MISSING
    encoder: EncoderConfig = MISSING
    map: MapConfig = MISSING
    agent: AgentConfig = MISSING
    paths: PathsConfig = field(default_factory=PathsConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    #: stage=all: what it trains and reports
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (``navhrl_schema``)."""
    cs = ConfigStore.instance()
    cs.store(name="navhrl_schema", node=NavhrlConfig)
