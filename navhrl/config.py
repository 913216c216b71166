"""Typed config schemas behind ``conf/`` (Hydra structured configs).

The YAML files under ``conf/`` hold the values (every number of the paper, with a comment); these
dataclasses define which keys exist, so a typo such as ``explore.turnig_frames=10`` fails with an
error that names the key instead of being silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from navhrl.envs.layouts import LAYOUTS, Layout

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
    "WorldConfig",
    "layout_fields",
    "layout_from_config",
    "register_configs",
]


@dataclass
class WorldConfig:
    layout: str = "two_boxes"
    boundary: Any = None
    walls: Any = None
    boxes: Any = None
    start: Any = None
    target: Any = None
    wall_height: float = 10.0


@dataclass
class ExploreConfig:
    """What the exploration collects (``explore`` group; :mod:`navhrl.collectors.exploration`
    calls it ``ExplorationSpec``); the numbers of Section 5.2 by default."""

    turning_frames: int = 8000
    forward_frames: int = 10000
    random_walk_frames: int = 0
    robots: int = 64
    seed: int = 0
    speed: float = 0.4
    wall_offset: float = 1.0
    run_steps: list[int] = field(default_factory=lambda: [10, 60])
    turn_deg: list[float] = field(default_factory=lambda: [360.0, 720.0])
    turn_rate_deg: float = 90.0
    heading_jitter_deg: float = 1.0
    momentum: float = 0.55
    arc_deg: float = 320.0

    def __post_init__(self) -> None:
        for name in ("turning_frames", "forward_frames", "random_walk_frames"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.turning_frames + self.forward_frames + self.random_walk_frames == 0:
            raise ValueError("an exploration must collect at least one frame")
        if self.robots < 1:
            raise ValueError(f"robots must be >= 1, got {self.robots}")


@dataclass
class CameraConfig:
    camera_height: float = 3.0
    width: int = 320
    height: int = 40
    fov_h: float = 320.0
    fov_v: float = 40.0
    texture_seed: int = 0
    texels_per_unit: float = 6.4
    floor_texels_per_unit: float = 4.0
    wall_landmarks: float = 0.0


@dataclass
class EnvConfig:
    step_size: float = 0.2
    body_radius: float = 0.5
    max_steps: int = 1000
    target_radius: float = 2.0
    goal_reward: float = 2.0
    collision_reward: float = -1.0


@dataclass
class AnalysisConfig:
    spacing: float = 2.0
    headings: int = 36
    clearance: float = 2.0
    cells_shown: int = 9


@dataclass
class EncoderConfig:
    layers: Any = None
    noise_var: float = 0.05
    use_ica: bool = True
    ica: Any = None
    rank_tol: float = 1e-8
    chunk_size: int = 64
    place_cells: int = 30
    hd_cells: int = 50
    baseline: bool = True
    baseline_cells: int = 30
    place_sequences: str = "segment"
    place_model: str = "sfa"
    hd_pairs: str = "all"
    seed: int = 0
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)


@dataclass
class GWRConfig:
    h_T: float = 0.1
    eps_b: float = 0.1
    eps_n: float = 0.01
    tau_b: float = 0.3
    tau_n: float = 0.1
    alpha: float = 1.05
    h_0: float = 1.0
    S: float = 1.0
    a_max: int = 100
    max_epochs: int = 5
    activity: str = "paper"


@dataclass
class MapConfig:
    nodes: int = 14
    hd_nodes: int = 36
    max_fits: int = 40
    subsample: int = 2
    seed: int = 0
    normalise: str = "unit"
    hd_frames: str = "all"
    hd_projection: int = 0
    gwr: GWRConfig = field(default_factory=GWRConfig)
    hd_gwr: dict[str, Any] = field(default_factory=dict)


@dataclass
class LevelConfig:
    """One Double-DQN learner (a level of the hierarchical agent, or the flat baseline)."""

    hidden: list[int] = field(default_factory=lambda: [128, 128])
    lr: float = 1e-4
    buffer_size: int = 8000
    batch_size: int = 32
    target_update: int = 1000
    eps_init: float = 1.0
    eps_end: float = 0.1
    eps_anneal_episodes: int = 40000
    updates_per_transition: float = 1.0
    warmup: int = 32


@dataclass
class AgentRewardsConfig:
    node_change: float = -0.05
    subgoal: float = 0.2
    collision: float = -1.0
    step: float = -0.01


@dataclass
class AgentConfig:
    """The navigation agent and its training run (Section 4.3 / 5.4, Algorithm 1); the defaults
    are ``agent=hrl``'s recipe (conf/agent/hrl.yaml explains each value)."""

    kind: str = "hrl"
    episodes: int = 44000
    envs: int = 64
    gamma: float = 0.99
    option_steps: int = 100
    phase1_episodes: int = 2000
    phase1_option_steps: int = 30
    loss_function: str = "smooth_l1"
    max_grad_norm: Any = 10.0
    normalize_inputs: bool = True
    input_clip: Any = 5.0
    input_noise: float = 0.2
    encoding: str = "cache"
    cache_spacing: float = 0.25
    smdp: bool = True
    mask_current_node: bool = True
    timeout_ends_episode: bool = True
    hindsight: int = 1
    action_repeat: int = 8
    discount_unit: str = "decision"
    option_unit: str = "decision"
    node_change_per: str = "option"
    target_subgoal: bool = True
    target_entry: bool = True
    neighbour_subgoals: bool = True
    no_return: bool = True
    no_reverse: bool = True
    high: LevelConfig = field(
        default_factory=lambda: LevelConfig(
            hidden=[64, 64],
            lr=5e-4,
            buffer_size=3000,
            batch_size=128,
            updates_per_transition=0.25,
            target_update=25,
            eps_anneal_episodes=42000,
        )
    )
    low: LevelConfig = field(
        default_factory=lambda: LevelConfig(
            hidden=[128, 128],
            lr=1e-4,
            buffer_size=8000,
            batch_size=256,
            updates_per_transition=0.125,
            target_update=1000,
            eps_anneal_episodes=44000,
        )
    )
    rewards: AgentRewardsConfig = field(default_factory=AgentRewardsConfig)
    eval_every: int = 500
    eval_episodes: int = 64
    validation_episodes: int = 64
    final_eval_episodes: int = 256
    checkpoint_every: int = 500
    resume: bool = True
    convergence_tol: float = 0.1
    convergence_window: int = 5
    success_threshold: float = 0.9
    table1_columns: int = 6
    seed: int = 0


@dataclass
class PathsConfig:
    cache_dir: str = "outputs/cache"
    rebuild_damaged: bool = False


@dataclass
class TrackingConfig:
    mode: str = "offline"
    project: str = "navhrl"
    entity: Any = None
    group: Any = None
    tags: list = field(default_factory=list)


@dataclass
class PipelineConfig:
    baseline_agent: Any = "ddqn"
    parallel: bool = True


@dataclass
class NavhrlConfig:
    stage: str = "all"
    device: str = "cpu"
    threads: Any = None
    seed: int = 0
    progress: bool = True
    world: WorldConfig = MISSING
    camera: CameraConfig = field(default_factory=CameraConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    explore: ExploreConfig = MISSING
    encoder: EncoderConfig = MISSING
    map: MapConfig = MISSING
    agent: AgentConfig = MISSING
    paths: PathsConfig = field(default_factory=PathsConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)


def layout_fields(cfg: Any) -> dict[str, Any]:
    """The geometry a ``world`` config describes (keyword fields of :meth:`Layout.from_config`):
    a registered layout, with any geometry field that is set overriding it (``layout: custom``
    needs at least ``boundary``)."""
    fields = ("boundary", "walls", "boxes", "start", "target")
    given = {k: cfg[k] for k in fields if cfg.get(k) is not None}
    if cfg.layout in LAYOUTS:
        base = LAYOUTS[cfg.layout]
        merged = {
            "name": base.name,
            "boundary": base.boundary,
            "walls": base.walls,
            "boxes": base.boxes,
            "start": base.start,
            "target": base.target,
        }
    elif cfg.layout == "custom":
        if "boundary" not in given:
            raise ValueError("world.layout=custom needs world.boundary: [[x, y], ...]")
        merged = {"name": "custom"}
    else:
        raise ValueError(
            f"unknown world layout {cfg.layout!r}; known layouts: {sorted(LAYOUTS)} or 'custom'"
        )
    merged.update({k: list(v) if not isinstance(v, tuple) else v for k, v in given.items()})
    return merged


def layout_from_config(cfg: Any) -> Layout:
    """A :class:`Layout` from a ``world`` config (:func:`layout_fields`)."""
    return Layout.from_config(layout_fields(cfg))


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (``navhrl_schema``)."""
    cs = ConfigStore.instance()
    cs.store(name="navhrl_schema", node=NavhrlConfig)
