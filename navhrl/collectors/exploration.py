"""Exploration datasets: rendered frames labelled with phase and true pose (Section 4.1, 5.2).

The phase-separated exploration yields ``turning`` frames (train the place-cell network; paper:
8000) and ``forward`` frames (train the head-direction network; paper: 10,000). A plain RatLab
walk yields ``random_walk`` frames for the baseline of Figure 6a. Each split is a TensorDict with
``pixels [N, 40, 320, 3] uint8``, ``pose [N, 3]`` (x, y, heading in radians), ``phase``,
``robot``, ``step`` and ``segment`` (consecutive frames of one robot in one phase share a segment;
SFA must not take time differences across segments). Frames are ordered robot by robot, in time.

Datasets are written as memory-mapped TensorDicts, atomically (to a temporary folder that is
renamed when complete), and load without re-rendering.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from navhrl.envs.motion import PHASES, PhaseSeparatedWalk, RatWalk
from navhrl.envs.renderer import PanoramaRenderer

__all__ = ["ExplorationSpec", "collect_exploration", "save_dataset", "load_dataset"]

FORMAT_VERSION = 1


@dataclass
class ExplorationSpec:
    """What to collect; the numbers of Section 5.2 by default."""

    turning_frames: int = 8000
    forward_frames: int = 10000
    random_walk_frames: int = 0
    robots: int = 64
    seed: int = 0
    speed: float = 0.4
    wall_offset: float = 5.0
    run_steps: tuple[int, int] = (10, 60)
    turn_deg: tuple[float, float] = (180.0, 360.0)
    turn_rate_deg: float = 8.0
    heading_jitter_deg: float = 1.0
    momentum: float = 0.55
    arc_deg: float = 320.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("turning_frames", "forward_frames", "random_walk_frames"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.turning_frames + self.forward_frames + self.random_walk_frames == 0:
            raise ValueError("an exploration must collect at least one frame")
        if self.robots < 1:
            raise ValueError(f"robots must be >= 1, got {self.robots}")


def _segments(robot: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
    """Segment ids: a new segment wherever the robot changes or time is not consecutive."""
    if len(robot) == 0:
        return robot.clone()
    new = torch.ones_like(robot, dtype=torch.bool)
    new[1:] = (robot[1:] != robot[:-1]) | (step[1:] != step[:-1] + 1)
    return torch.cumsum(new.long(), 0) - 1


def _split(
    frames: torch.Tensor, pose: torch.Tensor, phase: torch.Tensor, keep: torch.Tensor, limit: int
) -> TensorDict:
    """Frames ``[T, B, ...]`` where ``keep [T, B]``, robot-major, the first ``limit`` of them."""
    t_idx, b_idx = keep.T.nonzero(as_tuple=True)[::-1]  # nonzero of [B, T]: robot-major order
    t_idx, b_idx = t_idx[:limit], b_idx[:limit]
    return TensorDict(
        pixels=frames[t_idx, b_idx],
        pose=pose[t_idx, b_idx],
        phase=phase[t_idx, b_idx],
        robot=b_idx,
        step=t_idx,
        segment=_segments(b_idx, t_idx),
        batch_size=[len(t_idx)],
    )


def _start_poses(renderer: PanoramaRenderer, spec: ExplorationSpec, gen: torch.Generator):
    world = renderer.world
    pos = world.sample_free(spec.robots, spec.wall_offset + spec.speed, gen)
    heading = (torch.rand(spec.robots, generator=gen) * 2 - 1) * math.pi
    return pos, heading.to(world.device)


def _run(walk, renderer, n_steps: int, desc: str, progress: bool, phase_label: int | None = None):
    frames, poses, phases = [], [], []
    for _ in tqdm(range(n_steps), desc=desc, unit="step", disable=not progress, leave=False):
        out = walk.step()
        pos, heading = out[0], out[1]
        phase = out[2] if phase_label is None else torch.full_like(heading, phase_label).long()
        frames.append(renderer.render(pos, heading).cpu())
        poses.append(torch.cat([pos, heading[:, None]], -1).cpu())
        phases.append(phase.cpu())
    return torch.stack(frames), torch.stack(poses), torch.stack(phases)


def collect_exploration(
    renderer: PanoramaRenderer, spec: ExplorationSpec, progress: bool = True
) -> dict[str, TensorDict]:
    """Render an exploration of ``renderer.world`` as specified. Same spec and seed, same frames."""
    gen = torch.Generator().manual_seed(spec.seed)
    world, out = renderer.world, {}
    if spec.turning_frames or spec.forward_frames:
        pos, heading = _start_poses(renderer, spec, gen)
        walk = PhaseSeparatedWalk(
            world, pos, heading, gen, speed=spec.speed, wall_offset=spec.wall_offset,
            run_steps=tuple(spec.run_steps), turn_deg=tuple(spec.turn_deg),
            turn_rate_deg=spec.turn_rate_deg, heading_jitter_deg=spec.heading_jitter_deg,
        )  # fmt: skip
        frames, poses, phases = [], [], []
        n_turn = n_fwd = 0
        bar = tqdm(total=spec.turning_frames + spec.forward_frames, desc="exploring",
                   unit="frame", disable=not progress, leave=False)  # fmt: skip
        while n_turn < spec.turning_frames or n_fwd < spec.forward_frames:
            f, p, ph = _run(walk, renderer, 16, "", False)
            frames.append(f), poses.append(p), phases.append(ph)
            t, fw = int((ph == PHASES["turning"]).sum()), int((ph == PHASES["forward"]).sum())
            bar.update(min(t, max(spec.turning_frames - n_turn, 0))
                       + min(fw, max(spec.forward_frames - n_fwd, 0)))  # fmt: skip
            n_turn, n_fwd = n_turn + t, n_fwd + fw
        bar.close()
        frames, poses, phases = torch.cat(frames), torch.cat(poses), torch.cat(phases)
        for name, limit in (("turning", spec.turning_frames), ("forward", spec.forward_frames)):
            if limit:
                out[name] = _split(frames, poses, phases, phases == PHASES[name], limit)
        del frames
    if spec.random_walk_frames:
        pos, heading = _start_poses(renderer, spec, gen)
        walk = RatWalk(world, pos, heading, gen, speed=spec.speed, momentum=spec.momentum,
                       arc_deg=spec.arc_deg, wall_offset=spec.wall_offset)  # fmt: skip
        n_steps = math.ceil(spec.random_walk_frames / spec.robots)
        frames, poses, phases = _run(
            walk, renderer, n_steps, "random walk", progress, PHASES["random_walk"]
        )
        keep = torch.ones(phases.shape, dtype=torch.bool)
        out["random_walk"] = _split(frames, poses, phases, keep, spec.random_walk_frames)
    return out


def save_dataset(splits: dict[str, TensorDict], root: str | Path, meta: dict[str, Any]) -> Path:
    """Write the splits as memory-mapped TensorDicts under ``root``, atomically.

    Everything goes to a temporary sibling folder first, which is renamed to ``root`` only when
    complete: an interrupted write never leaves a half dataset that looks whole.
    """
    root = Path(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}-{time.time_ns()}"
    try:
        for name, td in splits.items():
            td.memmap(prefix=tmp / name, copy_existing=True)  # the caller keeps its copy
        counts = {name: int(td.shape[0]) for name, td in splits.items()}
        info = {"format_version": FORMAT_VERSION, "counts": counts, **meta}
        (tmp / "dataset.json").write_text(json.dumps(info, indent=2, default=str))
        if root.exists():
            shutil.rmtree(root)
        os.replace(tmp, root)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return root


def load_dataset(root: str | Path) -> tuple[dict[str, TensorDict], dict[str, Any]]:
    """Load a dataset written by :func:`save_dataset` (memory-mapped, nothing re-rendered)."""
    root = Path(root)
    info_file = root / "dataset.json"
    if not info_file.is_file():
        raise FileNotFoundError(f"no exploration dataset at {root} (missing {info_file.name})")
    try:
        info = json.loads(info_file.read_text())
        if info.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"format_version {info.get('format_version')} != {FORMAT_VERSION}")
        splits = {}
        for name, count in info["counts"].items():
            td = TensorDict.load_memmap(root / name)
            if td.shape[0] != count:
                raise ValueError(f"split {name!r} has {td.shape[0]} frames, expected {count}")
            splits[name] = td
    except (ValueError, KeyError, OSError, RuntimeError, json.JSONDecodeError) as err:
        raise ValueError(f"exploration dataset at {root} is corrupt or incomplete: {err}") from err
    return splits, info
