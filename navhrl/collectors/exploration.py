"""Exploration datasets: rendered frames labelled with phase and true pose (Section 4.1, 5.2).

The phase-separated exploration yields ``turning`` frames (train the place-cell network; paper:
8000) and ``forward`` frames (train the head-direction network; paper: 10,000). A plain RatLab
walk yields ``random_walk`` frames for the baseline of Figure 6a. Each split is a TensorDict with
``pixels [N, 40, 320, 3] uint8``, ``pose [N, 3]`` (x, y, heading in radians), ``phase``,
``robot``, ``step`` and ``segment`` (consecutive frames of one robot in one phase share a segment;
SFA must not take time differences across segments). Frames are ordered robot by robot, in time.

Datasets are written as memory-mapped TensorDicts, atomically (to a temporary folder that is
renamed when complete) with a manifest of every file's size and digest, and load without
re-rendering, verified and copy-on-write.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from navhrl.config import ExploreConfig as ExplorationSpec
from navhrl.envs.motion import PHASES, PhaseSeparatedWalk, RatWalk
from navhrl.envs.renderer import PanoramaRenderer
from navhrl.io import (
    MANIFEST,
    DamagedFileError,
    read_json,
    read_memmap_tensordict,
    verify_manifest,
    write_manifest,
)

__all__ = ["ExplorationSpec", "collect_exploration", "save_dataset", "load_dataset"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 2  # bump whenever the same config would produce different frames


def _segments(robot: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
    """Segment ids: a new segment wherever the robot changes or time is not consecutive."""
    if len(robot) == 0:
        return robot.clone()
    new = torch.ones_like(robot, dtype=torch.bool)
    new[1:] = (robot[1:] != robot[:-1]) | (step[1:] != step[:-1] + 1)
    return torch.cumsum(new.long(), 0) - 1


def _select(phase: torch.Tensor, wanted: int, limit: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The first ``limit`` frames of phase ``wanted`` in time order (``phase [T, B]``), returned
    robot-major as ``(t, b)`` index tensors so that each robot's frames are contiguous in time."""
    t_idx, b_idx = (phase == wanted).nonzero(as_tuple=True)  # time-major order
    t_idx, b_idx = t_idx[:limit], b_idx[:limit]
    order = torch.argsort(b_idx * phase.shape[0] + t_idx)
    return t_idx[order], b_idx[order]


def _render_split(
    renderer: PanoramaRenderer,
    pose: torch.Tensor,
    phase: torch.Tensor,
    t_idx: torch.Tensor,
    b_idx: torch.Tensor,
    desc: str,
    progress: bool,
    chunk: int = 256,
) -> TensorDict:
    """Render the selected poses of a walk (``pose [T, B, 3]``) in large batches."""
    sel = pose[t_idx, b_idx]
    pixels = torch.empty((len(sel), renderer.height, renderer.width, 3), dtype=torch.uint8)
    for start in tqdm(range(0, len(sel), chunk), desc=desc, unit="batch", disable=not progress,
                      leave=False):  # fmt: skip
        part = sel[start : start + chunk].to(renderer.device)
        pixels[start : start + chunk] = renderer.render(part[:, :2], part[:, 2]).cpu()
    return TensorDict(
        pixels=pixels,
        pose=sel,
        phase=phase[t_idx, b_idx],
        robot=b_idx,
        step=t_idx,
        segment=_segments(b_idx, t_idx),
        batch_size=[len(sel)],
    )


def _start_poses(world, spec: ExplorationSpec, gen: torch.Generator):
    pos = world.sample_free(spec.robots, spec.wall_offset + spec.speed, gen)
    heading = (torch.rand(spec.robots, generator=gen) * 2 - 1) * math.pi
    return pos, heading.to(world.device)


def _walk(walk, n_steps: int | None, quotas: dict[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Step a batched walk (poses only, nothing rendered) for ``n_steps`` steps, or until every
    phase in ``quotas`` has that many frames. Returns ``pose [T, B, 3]`` and ``phase [T, B]``."""
    poses, phases = [], []
    counts = dict.fromkeys(quotas, 0)
    while (n_steps is None and any(counts[p] < q for p, q in quotas.items())) or (
        n_steps is not None and len(poses) < n_steps
    ):
        out = walk.step()
        pos, heading = out[0], out[1]
        phase = out[2] if len(out) > 2 else torch.full_like(heading, next(iter(quotas))).long()
        poses.append(torch.cat([pos, heading[:, None]], -1).cpu())
        phases.append(phase.cpu())
        for p in counts:
            counts[p] += int((phase == p).sum())
    return torch.stack(poses), torch.stack(phases)


def collect_exploration(
    renderer: PanoramaRenderer, spec: ExplorationSpec, progress: bool = True
) -> dict[str, TensorDict]:
    """Render an exploration of ``renderer.world`` as specified. Same spec and seed, same frames.

    The walks run first (poses only); the frames kept are then rendered in large batches.
    """
    gen = torch.Generator().manual_seed(spec.seed)
    world, out = renderer.world, {}
    quotas = {PHASES["turning"]: spec.turning_frames, PHASES["forward"]: spec.forward_frames}
    quotas = {p: q for p, q in quotas.items() if q}
    if quotas:
        walk = PhaseSeparatedWalk(
            world, *_start_poses(world, spec, gen), gen, speed=spec.speed,
            wall_offset=spec.wall_offset, run_steps=tuple(spec.run_steps),
            turn_deg=tuple(spec.turn_deg), turn_rate_deg=spec.turn_rate_deg,
            heading_jitter_deg=spec.heading_jitter_deg,
        )  # fmt: skip
        pose, phase = _walk(walk, None, quotas)
        for name in ("turning", "forward"):
            if PHASES[name] in quotas:
                t_idx, b_idx = _select(phase, PHASES[name], quotas[PHASES[name]])
                out[name] = _render_split(renderer, pose, phase, t_idx, b_idx, name, progress)
    if spec.random_walk_frames:
        walk = RatWalk(world, *_start_poses(world, spec, gen), gen, speed=spec.speed,
                       momentum=spec.momentum, arc_deg=spec.arc_deg,
                       wall_offset=spec.wall_offset)  # fmt: skip
        label = PHASES["random_walk"]
        pose, phase = _walk(walk, math.ceil(spec.random_walk_frames / spec.robots), {label: 0})
        t_idx, b_idx = _select(phase, label, spec.random_walk_frames)
        out["random_walk"] = _render_split(
            renderer, pose, phase, t_idx, b_idx, "random walk", progress
        )
    return out


def save_dataset(splits: dict[str, TensorDict], root: str | Path, meta: dict[str, Any]) -> Path:
    """Write the splits as memory-mapped TensorDicts under ``root``, atomically.

    Everything goes to a temporary sibling folder first, with a ``manifest.json`` of every
    file's size and digest, and is renamed to ``root`` only when complete: an interrupted write
    never leaves a half dataset that looks whole.
    """
    root = Path(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}-{time.time_ns()}"
    try:
        for name, td in splits.items():
            td.memmap(prefix=tmp / name, copy_existing=True)  # the caller keeps its copy
        counts = {name: int(td.shape[0]) for name, td in splits.items()}
        write_manifest(tmp)  # the frames; dataset.json's counts are checked against them
        info = {"format_version": FORMAT_VERSION, "counts": counts, **meta}
        (tmp / "dataset.json").write_text(json.dumps(info, indent=2, default=str))
        if root.exists():
            shutil.rmtree(root)
        os.replace(tmp, root)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return root


def _advice(root: Path) -> str:
    return f"delete {root} to render the exploration again, or restore it from a copy"


def load_dataset(root: str | Path) -> tuple[dict[str, TensorDict], dict[str, Any]]:
    """Load a dataset written by :func:`save_dataset` (memory-mapped copy-on-write: the files
    are never written to; nothing re-rendered).

    Every file is checked against the size and digest in ``manifest.json`` before use (datasets
    written before the manifest existed: each memmap's size against its shape). A damaged file
    raises :class:`~navhrl.io.DamagedFileError` naming it."""
    root = Path(root)
    info_file = root / "dataset.json"
    if not info_file.is_file():
        raise FileNotFoundError(f"no exploration dataset at {root} (missing {info_file.name})")
    advice = _advice(root)
    info = read_json(info_file, advice)
    if not isinstance(info, dict) or not isinstance(info.get("counts"), dict):
        raise DamagedFileError(info_file, "is corrupt: it has no 'counts' table", advice)
    if info.get("format_version") != FORMAT_VERSION:
        problem = f"has format_version {info.get('format_version')}, expected {FORMAT_VERSION}"
        raise DamagedFileError(info_file, problem, advice)
    if (root / MANIFEST).is_file():
        verify_manifest(root, advice)
    else:
        log.warning("%s has no %s (an older dataset): file sizes checked only", root, MANIFEST)
    splits = {}
    for name, count in info["counts"].items():
        td = read_memmap_tensordict(root / name, advice)
        if td.shape[0] != count:
            problem = (
                f"is corrupt or incomplete: split {name!r} has {td.shape[0]} frames, expected "
                f"{count} (dataset.json)"
            )
            raise DamagedFileError(root / name / "meta.json", problem, advice)
        splits[name] = td
    return splits, info
