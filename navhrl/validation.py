"""Every setting checked once, at start-up, before any stage runs.

:func:`validate_config` raises :class:`ConfigError` for the first bad setting it finds, with
the key, the value and what is allowed: keys the schema does not know (also those added with
``+agent.<key>=...``), values out of range, a start or target inside an obstacle, outside the
arena or within ``env.body_radius`` of a wall, a device this machine does not have, and
exploration splits too small for the networks trained on them. Keys a config group does not
have (an older or newer schema) are skipped. Settings with a fixed set of values are enums in
the schema (:mod:`navhrl.config`): Hydra rejects any other value before this runs.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
import typing
from collections.abc import Callable, Iterator
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from navhrl.config import NavhrlConfig, layout_fields
from navhrl.envs.layouts import Layout

__all__ = ["ConfigError", "validate_config"]

_ABSENT = object()
_DEFAULT_POINTS = {
    "start": Layout.__dataclass_fields__["start"].default,
    "target": Layout.__dataclass_fields__["target"].default,
}


class ConfigError(ValueError):
    """A setting that is not allowed: names the key, the value and what is allowed."""

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        self.key, self.value, self.allowed = key, _plain(value), allowed
        super().__init__(f"{key}={self.value!r} is not allowed: {self.allowed}")

    def __reduce__(self):  # picklable, so that a sweep's launcher can report it
        return type(self), (self.key, self.value, self.allowed)


def _plain(value: Any) -> Any:
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    return value


# ------------------------------------------------------------------ rules
#: a rule: (test, what is allowed: a text, or a function of the value that gives it)
Rule = tuple[Callable[[Any], bool], str | Callable[[Any], str]]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def at_least(lo: int) -> Rule:
    return (lambda v: _is_int(v) and v >= lo), f"an integer >= {lo}"


def positive() -> Rule:
    return (lambda v: _is_num(v) and v > 0), "a number > 0"


def non_negative() -> Rule:
    return (lambda v: _is_num(v) and v >= 0), "a number >= 0"


def between(lo: float, hi: float, open_lo: bool = False) -> Rule:
    left = "(" if open_lo else "["
    return (
        lambda v: _is_num(v) and (v > lo if open_lo else v >= lo) and v <= hi,
        f"a number in {left}{lo:g}, {hi:g}]",
    )


def optional(rule: Rule) -> Rule:
    test, text = rule
    return (lambda v: v is None or test(v)), f"null or {text}"


def _nodes(name: str) -> Rule:
    test, text = at_least(2)
    return test, lambda v: f"{text} (the {name}'s n_nodes must be >= 2, got {v})"


def _range_pair(kind: Callable[[Any], bool], lo: float, text: str) -> Rule:
    def test(v: Any) -> bool:
        return len(v) == 2 and all(kind(x) and x >= lo for x in v) and v[0] <= v[1]

    return (lambda v: isinstance(v, list | tuple | ListConfig) and test(v)), text


_LEVEL: dict[str, Rule] = {
    "lr": positive(),
    "buffer_size": at_least(1),
    "batch_size": at_least(1),
    "target_update": at_least(1),
    "eps_init": between(0, 1),
    "eps_end": between(0, 1),
    "eps_anneal_episodes": at_least(1),
    "updates_per_transition": non_negative(),
    "warmup": at_least(0),
    "update_scale": positive(),
    "hidden": (
        lambda v: isinstance(v, list | ListConfig) and all(_is_int(h) and h >= 1 for h in v),
        "a list of integers >= 1",
    ),
}

RULES: dict[str, Rule] = {
    "threads": optional(at_least(1)),
    "env.step_size": positive(),
    "env.body_radius": positive(),
    "env.max_steps": at_least(1),
    "env.target_radius": positive(),
    "camera.width": at_least(1),
    "camera.height": at_least(1),
    "camera.fov_h": between(0, 360, open_lo=True),
    "camera.fov_v": between(0, 179, open_lo=True),
    "camera.camera_height": positive(),
    "explore.turning_frames": at_least(0),
    "explore.forward_frames": at_least(0),
    "explore.random_walk_frames": at_least(0),
    "explore.robots": at_least(1),
    "explore.speed": positive(),
    "explore.wall_offset": non_negative(),
    "explore.run_steps": _range_pair(_is_int, 1, "[min, max] integers with 1 <= min <= max"),
    "explore.turn_deg": _range_pair(_is_num, 0, "[min, max] numbers with 0 <= min <= max"),
    "explore.turn_rate_deg": positive(),
    "explore.momentum": between(0, 1),
    "explore.arc_deg": positive(),
    "encoder.place_cells": at_least(1),
    "encoder.hd_cells": at_least(1),
    "encoder.baseline_cells": at_least(1),
    "encoder.noise_var": non_negative(),
    "encoder.chunk_size": at_least(1),
    "map.nodes": _nodes("PC-GWR"),
    "map.hd_nodes": _nodes("HD-GWR"),
    "map.max_fits": at_least(1),
    "map.subsample": at_least(1),
    "map.hd_projection": at_least(0),
    "map.pc_diffusion": at_least(0),
    "map.pc_prototypes": at_least(2),
    "map.pc_width": positive(),
    "map.gwr.h_T": positive(),
    "map.gwr.eps_b": between(0, 1, open_lo=True),
    "map.gwr.eps_n": between(0, 1, open_lo=True),
    "map.gwr.a_max": at_least(1),
    "map.gwr.max_epochs": at_least(1),
    "agent.episodes": at_least(0),
    "agent.envs": at_least(1),
    "agent.gamma": between(0, 1, open_lo=True),
    "agent.option_steps": at_least(1),
    "agent.phase1_episodes": at_least(0),
    "agent.phase1_option_steps": at_least(1),
    "agent.max_grad_norm": optional(positive()),
    "agent.input_clip": optional(positive()),
    "agent.input_noise": non_negative(),
    "agent.place_filter": at_least(0),
    "agent.place_filter_floor": ((lambda v: _is_num(v) and 0 <= v < 1), "a number in [0, 1)"),
    "agent.cache_spacing": positive(),
    "agent.hindsight": at_least(0),
    "agent.action_repeat": at_least(1),
    "agent.eval_every": at_least(1),
    "agent.eval_episodes": at_least(1),
    "agent.validation_episodes": at_least(0),
    "agent.final_eval_episodes": at_least(1),
    "agent.checkpoint_every": at_least(1),
    "agent.convergence_tol": non_negative(),
    "agent.convergence_window": at_least(1),
    "agent.success_threshold": between(0, 1),
    "agent.table1_columns": at_least(1),
    **{f"agent.{lv}.{k}": rule for lv in ("high", "low") for k, rule in _LEVEL.items()},
}


def _select(cfg: DictConfig, key: str) -> Any:
    return OmegaConf.select(cfg, key, default=_ABSENT, throw_on_missing=False)


def _check_rules(cfg: DictConfig) -> None:
    for key, (test, allowed) in RULES.items():
        value = _select(cfg, key)
        if value is _ABSENT:
            continue
        try:
            ok = test(value)
        except TypeError:
            ok = False
        if not ok:
            raise ConfigError(key, value, allowed(value) if callable(allowed) else allowed)


def _check_relations(cfg: DictConfig) -> None:
    frames = [_select(cfg, f"explore.{k}_frames") for k in ("turning", "forward", "random_walk")]
    if all(_is_int(f) for f in frames) and sum(frames) == 0:
        raise ConfigError("explore.turning_frames", 0, "at least one frame in some split")
    for level in ("high", "low"):
        size = _select(cfg, f"agent.{level}.buffer_size")
        for key in ("batch_size", "warmup"):
            value = _select(cfg, f"agent.{level}.{key}")
            if _is_int(size) and _is_int(value) and value > size:
                allowed = f"at most agent.{level}.buffer_size={size}"
                raise ConfigError(f"agent.{level}.{key}", value, allowed)
    pipelined = _select(cfg, "agent.pipelined_learning")
    if pipelined is True and (str(_select(cfg, "device")) != "cpu" or sys.platform != "linux"):
        allowed = "false: the learner process needs a CPU trainer under Linux (fork)"
        raise ConfigError("agent.pipelined_learning", pipelined, allowed)


# ------------------------------------------------------------------ unknown keys
def _schema_fields(schema: type) -> dict[str, Any]:
    hints = typing.get_type_hints(schema)
    return {f.name: hints.get(f.name) for f in dataclasses.fields(schema)}


def _unknown_keys(node: DictConfig, schema: type, prefix: str) -> Iterator[tuple[str, list[str]]]:
    known = _schema_fields(schema)
    for key in node:
        key = str(key)
        if key not in known:
            yield f"{prefix}{key}", sorted(known)
            continue
        sub, kind = _select(node, key), known[key]
        if dataclasses.is_dataclass(kind) and isinstance(sub, DictConfig):
            yield from _unknown_keys(sub, kind, f"{prefix}{key}.")


def _check_keys(cfg: DictConfig) -> None:
    for key, known in _unknown_keys(cfg, NavhrlConfig, ""):
        if key.split(".")[0] == "hydra":
            continue
        near = difflib.get_close_matches(key.rsplit(".", 1)[-1], known, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        group = key.rsplit(".", 1)[0] if "." in key else "the config"
        allowed = f"not a setting of {group}{hint}; known: {', '.join(known)}"
        raise ConfigError(key, _select(cfg, key), allowed)


# ------------------------------------------------------------------ device, world, data
def _check_device(value: Any) -> None:
    if str(value) == "cpu":
        return
    import torch  # only for another device than the CPU: the other checks run without torch

    try:
        device = torch.device(str(value))
    except (RuntimeError, TypeError):
        raise ConfigError("device", value, "cpu, cuda, cuda:<index> or mps") from None
    if device.type == "cpu":
        return
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError("device", value, "cpu: this machine has no CUDA device")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ConfigError("device", value, f"cpu or cuda:0 .. cuda:{count - 1}")
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise ConfigError("device", value, "cpu: this machine has no MPS device")
    else:
        raise ConfigError("device", value, "cpu, cuda, cuda:<index> or mps")


def _point(value: Any, key: str) -> tuple[float, float]:
    if not (isinstance(value, list | tuple | ListConfig) and len(value) == 2):
        raise ConfigError(key, value, "a position [x, y]")
    if not all(_is_num(v) for v in value):
        raise ConfigError(key, value, "a position [x, y] of two numbers")
    return float(value[0]), float(value[1])


def _check_world(cfg: DictConfig) -> None:
    """The layout builds; start and target lie in free space, farther than the body radius
    from every wall and obstacle."""
    try:
        fields = layout_fields(cfg.world)
    except ValueError as err:
        raise ConfigError("world.layout", cfg.world.layout, str(err)) from None
    points = {k: _point(fields.pop(k, _DEFAULT_POINTS[k]), f"world.{k}") for k in _DEFAULT_POINTS}
    anchor = fields["boundary"][0]  # placeholders while the geometry alone is checked
    try:
        layout = Layout.from_config({**fields, "start": anchor, "target": anchor})
    except (ValueError, TypeError, IndexError) as err:
        raise ConfigError("world", cfg.world.layout, str(err)) from None
    radius = _select(cfg, "env.body_radius")
    radius = float(radius) if _is_num(radius) else 0.0
    for label, (x, y) in points.items():
        _check_point(layout, f"world.{label}", (x, y), radius)


def _check_point(layout: Layout, key: str, point: tuple[float, float], radius: float) -> None:
    x, y = point
    if not layout.is_free(point):
        for box in layout.boxes:
            if box[0] <= x <= box[2] and box[1] <= y <= box[3]:
                allowed = f"a free position: it lies inside the obstacle {list(box)}"
                raise ConfigError(key, [x, y], allowed)
        x0, y0, x1, y1 = layout.bounds
        allowed = f"a position inside the arena (x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}])"
        raise ConfigError(key, [x, y], allowed)
    clearance = layout.clearance(point)
    if clearance <= radius:
        allowed = (
            f"a position farther than env.body_radius={radius:g} from every wall and obstacle "
            f"(it is {clearance:.2f} away)"
        )
        raise ConfigError(key, [x, y], allowed)


#: exploration split -> (network, its number of cells, whether it is trained)
_SPLIT_NETWORKS = {
    "turning": ("place-cell", "place_cells", None),
    "forward": ("head-direction", "hd_cells", None),
    "random_walk": ("baseline", "baseline_cells", "baseline"),
}


def _top_sfa_dim(cfg: DictConfig) -> int:
    layers = _select(cfg, "encoder.layers")
    if isinstance(layers, ListConfig) and len(layers):
        return int(layers[-1].get("sfa_dim", 32))
    return 32


def _check_dataset_sizes(cfg: DictConfig) -> None:
    """Each network's top SFA node sees one sample per frame: it needs more frames than its
    ``sfa_dim`` slow features and than its cells."""
    top = _top_sfa_dim(cfg)
    for split, (network, cells_key, switch) in _SPLIT_NETWORKS.items():
        if switch is not None and not _select(cfg, f"encoder.{switch}"):
            continue
        frames = _select(cfg, f"explore.{split}_frames")
        cells = _select(cfg, f"encoder.{cells_key}")
        if not (_is_int(frames) and _is_int(cells)):
            continue
        need = max(top, cells) + 1
        if frames < need:
            allowed = (
                f"at least {need} frames: the {network} network's top SFA node learns {top} "
                f"slow features and {cells} cells (encoder.{cells_key}) from them"
            )
            raise ConfigError(f"explore.{split}_frames", frames, allowed)


def _check_encoder(cfg: DictConfig) -> None:
    """The encoder's layers fit the camera image (an untrained network is built: no weights)."""
    from navhrl.stages.cells import make_encoder

    layers = _select(cfg, "encoder.layers")
    shape = (int(cfg.camera.height), int(cfg.camera.width), 3)
    try:
        make_encoder(cfg.encoder, int(cfg.encoder.place_cells), shape)
    except (ValueError, TypeError, KeyError) as err:
        raise ConfigError("encoder.layers", layers, str(err)) from None


def _check_hd_gwr(cfg: DictConfig) -> None:
    """``map.hd_gwr`` changes only constants that ``map.gwr`` has."""
    override, base = _select(cfg, "map.hd_gwr"), _select(cfg, "map.gwr")
    if not isinstance(override, DictConfig) or not isinstance(base, DictConfig):
        return
    for key in override:
        if key not in base:
            allowed = f"a constant of map.gwr: {', '.join(str(k) for k in base)}"
            raise ConfigError(f"map.hd_gwr.{key}", override[key], allowed)


def validate_config(cfg: DictConfig) -> DictConfig:
    """Check every setting of a composed ``navhrl`` config; returns it unchanged, or raises
    :class:`ConfigError` naming the first bad key, its value and what is allowed."""
    _check_keys(cfg)
    _check_rules(cfg)
    _check_relations(cfg)
    _check_device(cfg.device)
    _check_world(cfg)
    _check_hd_gwr(cfg)
    _check_dataset_sizes(cfg)
    _check_encoder(cfg)  # last: the only check that imports torch (it builds the network)
    return cfg
