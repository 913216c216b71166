"""The fixed sets of values that settings take (the schema's enums, :mod:`navhrl.config`).

Each is a :class:`enum.StrEnum`: Hydra rejects any other value when it composes the config, with
an error that names the key, the value and the choices, and a member compares and hashes equal to
its string (``cfg.agent.kind == "hrl"``), so code and cache keys read them as plain strings; only
``repr()`` differs (``<AgentKind.hrl: 'hrl'>``): messages format them with ``{x}``, not ``{x!r}``.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "AgentKind",
    "Encoding",
    "GWRActivity",
    "HdFrames",
    "HdPairs",
    "InputCode",
    "LossFunction",
    "MapNormalise",
    "NodeChangePer",
    "PlaceModel",
    "PlaceSequences",
    "RepeatUnit",
    "Stage",
    "TrackingMode",
]


class Stage(StrEnum):
    """Which pipeline stage a run executes (``all``: every stage in order)."""

    all = "all"
    explore = "explore"
    cells = "cells"
    maps = "maps"
    navigate = "navigate"
    report = "report"


class PlaceSequences(StrEnum):
    """The place-cell network's SFA sequences: each turn alone, or each robot's turns in order."""

    segment = "segment"
    robot = "robot"


class PlaceModel(StrEnum):
    """What produces the place cells: hierarchical SFA + ICA, pixel PCA, or true-pose fields."""

    sfa = "sfa"
    pca = "pca"
    ideal = "ideal"


class HdPairs(StrEnum):
    """Frame pairs the HD network's slowness compares: consecutive ones, or all of a run."""

    consecutive = "consecutive"
    all = "all"


class GWRActivity(StrEnum):
    """The GWR's activity function (:mod:`navhrl.modules.gwr`)."""

    paper = "paper"
    gaussian = "gaussian"
    marsland = "marsland"


class MapNormalise(StrEnum):
    """How the maps scale their inputs before fitting (:mod:`navhrl.modules.topological_map`)."""

    none = "none"
    zscore = "zscore"
    unit = "unit"


class HdFrames(StrEnum):
    """Frames the HD-GWR is fitted on: the forward runs only, or every exploration frame."""

    forward = "forward"
    all = "all"


class AgentKind(StrEnum):
    """The navigation agent: hierarchical Double DQN, or the flat D-DQN baseline."""

    hrl = "hrl"
    ddqn = "ddqn"


class LossFunction(StrEnum):
    """The Double-DQN TD loss."""

    l2 = "l2"
    smooth_l1 = "smooth_l1"
    l1 = "l1"


class InputCode(StrEnum):
    """What the Q-networks read of the place cells: the cells (standardised), or a local code of
    them (Gaussian bumps around k-means prototypes of the exploration frames' cells)."""

    cells = "cells"
    local = "local"


class Encoding(StrEnum):
    """Training observations: the pose-grid cache, or rendering and encoding every step."""

    cache = "cache"
    live = "live"


class RepeatUnit(StrEnum):
    """What counts as one step of a discount or an option's time limit under action repeat."""

    step = "step"
    decision = "decision"


class NodeChangePer(StrEnum):
    """When the high level's node-change reward is given: every node change, or per option."""

    step = "step"
    option = "option"


class TrackingMode(StrEnum):
    """wandb's mode (``disabled``: CSV files only)."""

    offline = "offline"
    online = "online"
    disabled = "disabled"
