"""Typed config schemas behind ``conf/`` (Hydra structured configs).

The YAML files under ``conf/`` hold the values (every number of the paper, with a comment); these
dataclasses define which keys exist, so a typo such as ``explore.turnig_frames=10`` fails with an
error that names the key instead of being silently ignored. Settings with a fixed set of values
are typed by the enums of :mod:`navhrl.choices`, so Hydra rejects any other value when it
composes the config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from navhrl.choices import (
    AgentKind,
    Encoding,
    GWRActivity,
    HdFrames,
    HdPairs,
    LossFunction,
    MapNormalise,
    NodeChangePer,
    PlaceModel,
    PlaceSequences,
    RepeatUnit,
    Stage,
    TrackingMode,
)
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
    random_walk_frames: int = 8000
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
    clearance: float = "${explore.wall_offset}"  # as far from the walls as the explorer kept
    cells_shown: int = 9


#: RatLab's three-layer network over the 320 x 40 panorama (Figure 1; conf/encoder/ratlab.yaml)
RATLAB_LAYERS = (
    {"grid": [63, 9], "field": [10, 8], "stride": [5, 4], "sfa_dim": 32, "output_dim": 32},
    {"grid": [8, 2], "field": [14, 6], "stride": [7, 3], "sfa_dim": 32, "output_dim": 32},
    {"grid": [1, 1], "field": [8, 2], "sfa_dim": 32},
)


@dataclass
class EncoderConfig:
    layers: Any = field(default_factory=lambda: [dict(layer) for layer in RATLAB_LAYERS])
    noise_var: float = 0.05
    use_ica: bool = True
    ica: Any = field(
        default_factory=lambda: {"nonlinearity": "logcosh", "max_iter": 1000, "tol": 1e-4}
    )
    rank_tol: float = 1e-8
    chunk_size: int = 64
    place_cells: int = 30
    hd_cells: int = 50
    baseline: bool = True
    baseline_cells: int = 30
    place_sequences: PlaceSequences = PlaceSequences.segment
    place_model: PlaceModel = PlaceModel.sfa
    hd_pairs: HdPairs = HdPairs.all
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
    activity: GWRActivity = GWRActivity.paper


@dataclass
class MapConfig:
    nodes: int = 14
    hd_nodes: int = 36
    max_fits: int = 40
    subsample: int = 2
    seed: int = 0
    normalise: MapNormalise = MapNormalise.unit
    hd_frames: HdFrames = HdFrames.all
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
    are ``agent=hrl``'s recipe (conf/agent/hrl.yaml explains each value).

    The agent's rules, as :class:`navhrl.trainers.navigation.NavigationTrainer` applies them:

        mask_current_node: H_DQN never picks the node the robot is in (greedy, random and in
            the Double-DQN target's ``argmax``). Otherwise that choice is a one-step option with
            ``R = 0`` ("stay"), an absorbing choice of value 0 that a greedy H_DQN whose other
            values are still negative (the target not yet found) repeats for the whole
            episode; Figure 10 too generates a new subgoal on every node change.
        timeout_ends_episode: an option that times out without reaching its subgoal is a
            failure (Section 5.4.1: "the episode terminates without a positive reward. This
            encourages the high-level policy to always select the nearby subgoals"): terminal for
            H_DQN's transition, and outside phase 1 it ends the training episode (the robot
            restarts). A greedy evaluation's episode goes on with a new option until the target,
            a collision or ``max_steps``. L_DQN's transition still bootstraps (a time limit is
            not a state of the option). False: only the option ends.
        hindsight: relabel up to this many of each robot's latest low-level steps with the node
            it has just entered (with a known ``target_node``: the target's node when it
            reached the target, not when it entered that node) as their subgoal (reached on the
            entering step, +0.2 and terminal; -0.01 before), stored in D_L next to the real
            transitions without extra updates (more positive examples for L_DQN; after
            Andrychowicz et al.'s hindsight experience replay). Not in the paper; 0: off.
        target_subgoal: learn the target's PC-GWR node from experience (``target_node``: the
            node most often current when a training episode reached the target; unknown until
            one did). The target is a point (within ``target_radius``) inside that node's region,
            so entering the node does not reach it: once the node is known, an option whose
            subgoal is the target's node ends at the target instead (L_DQN gets the subgoal
            reward there), and H_DQN may pick that node while the robot is in it (the
            current-node mask exempts it). False: every subgoal is reached by
            entering its node.
        target_entry: with ``target_subgoal``, an option towards the target's node that starts
            *outside* it ends on entering it, like any other; only one that starts inside it
            (H_DQN picks the node it is in) ends at the target. Otherwise (False)
            every option towards that node ends at the target, so from a neighbouring node one
            option has to cover the whole way to the target point. Needs ``hindsight`` <= 1.
        neighbour_subgoals: H_DQN may pick only the map neighbours of the robot's node along
            ``subgoal_edges`` (and the target's node from itself, once known): the topological
            map says which subgoals one option can reach. Not in the paper (its H_DQN learns
            that from failed options); needs ``mask_current_node``.
        no_return: H_DQN never picks the node the robot was in before it entered its current
            node (unless no other subgoal is allowed): no two-node ping-pong across a region
            border, where each option takes one step. Not in the paper; needs
            ``mask_current_node``.
        no_reverse: the low level (and the flat baseline) never chooses the exact reverse of
            the robot's last move, greedy, random and in the Double-DQN target's ``argmax``
            (:mod:`navhrl.trainers.no_reverse`): no two-step loops at region borders. Not in the
            paper.
        action_repeat: the low level (and the flat baseline) repeats each chosen compass move
            for up to this many steps, stopping early when the PC-GWR node changes or L_DQN's
            episode, the option or the episode ends; one decision is one transition discounted
            by ``gamma^n`` (:mod:`navhrl.trainers.action_repeat`; frame-skip, Mnih et al.
            2015). Not in the paper; 1: a decision every step. Hindsight then
            relabels the last decision only (``hindsight`` must be 0 or 1).
        smdp: discount the high level's bootstrap by ``gamma^M`` (M = the option's steps, the
            semi-MDP form of Eq. 4), else by ``gamma`` once per option
            (Eq. 6 as printed; see :mod:`navhrl.trainers.options` for why it matters here).
        discount_unit: with ``action_repeat > 1``, ``"step"`` discounts by ``gamma``
            per env step; ``"decision"`` by ``gamma`` per L_DQN decision (a repeated move's
            rewards are summed, as in Mnih et al. 2015's frame-skip), and ``M`` in ``gamma^M``
            counts decisions. Not in the paper (which has no action repeat).
        option_unit: with ``action_repeat > 1``, an option times out after ``option_steps`` env
            steps (``"step"``) or L_DQN decisions (``"decision"``).
        node_change_per: the extrinsic ``-0.05`` of a "high-level state change" (Sec. 5.4.1) on
            every step whose PC-GWR node differs from the previous step's (``"step"``),
            or once per option, on its last step, when its end node differs from its start node
            (``"option"``: the high level's state as the high level sees it, at its decisions;
            not the jitter of the best-matching node at region borders). HRL only.
    """

    kind: AgentKind = AgentKind.hrl
    episodes: int = 44000
    envs: int = 256
    gamma: float = 0.99
    option_steps: int = 100
    phase1_episodes: int = 2000
    phase1_option_steps: int = 30
    loss_function: LossFunction = LossFunction.smooth_l1
    max_grad_norm: Any = 10.0
    normalize_inputs: bool = True
    input_clip: Any = 5.0
    input_noise: float = 0.2
    encoding: Encoding = Encoding.cache
    cache_spacing: float = 0.25
    smdp: bool = True
    mask_current_node: bool = True
    timeout_ends_episode: bool = True
    hindsight: int = 1
    action_repeat: int = 8
    discount_unit: RepeatUnit = RepeatUnit.decision
    option_unit: RepeatUnit = RepeatUnit.decision
    node_change_per: NodeChangePer = NodeChangePer.option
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
    mode: TrackingMode = TrackingMode.offline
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
    stage: Stage = Stage.all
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
