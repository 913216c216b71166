"""Pipeline stages run by the ``navhrl`` app; each takes the composed config and a run folder.

``stage=all`` (the default) runs explore -> cells -> maps -> navigate (``agent``, and the
``pipeline.baseline_agent`` for comparison) -> report, each stage in its own sub-folder of the
run folder; every stage loads what the earlier ones cached under ``paths.cache_dir``. With
``pipeline.parallel`` the agents' pose-grid cache is built in a second process while the maps
are fitted, and the baseline trains in a second process beside the main agent, each with half
the threads.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navhrl.checkpoints import refuse_fresh_start
from navhrl.io import write_json
from navhrl.stages.cells import cells_stage
from navhrl.stages.common import torch_threads
from navhrl.stages.explore import explore_stage
from navhrl.stages.maps import maps_stage
from navhrl.stages.navigate import agent_folder, build_pose_cache, navigate_stage
from navhrl.tracking import Recording, Tracker, log_metrics, log_summary, sweep_group, tracking
from navhrl.validation import validate_config

__all__ = ["STAGES", "run_stage", "run_pipeline", "baseline_config"]

log = logging.getLogger(__name__)


def report_stage(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Stage ``report``: the results page of every run under the run folder."""
    from navhrl.report import build_report

    return build_report([run_dir], run_dir / "report")


def run_pipeline(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Stage ``all``: every stage in order, in sub-folders of ``run_dir``, then the report
    (the baseline agent's settings are checked before the first stage runs)."""
    agents = [cfg]
    baseline = baseline_config(cfg)
    if baseline is not None:
        agents.append(validate_config(baseline))
    for agent_cfg in agents:  # a fresh start over a trained agent fails now, not stages later
        if not agent_cfg.agent.resume:
            refuse_fresh_start(agent_folder(agent_cfg) / "checkpoints")
    summaries: dict[str, Any] = {}
    for name in ("explore", "cells"):
        summaries[name] = _timed(name, STAGES[name], cfg, run_dir / name)
    threads = cfg.threads if cfg.threads is not None else os.cpu_count() or 1
    side_by_side = cfg.pipeline.parallel and threads >= 2
    if side_by_side and cfg.agent.encoding == "cache":
        summaries["maps"] = _maps_beside_pose_cache(cfg, run_dir, int(threads))
    else:
        summaries["maps"] = _timed("maps", STAGES["maps"], cfg, run_dir / "maps")
    if len(agents) == 2 and side_by_side:
        summaries.update(_navigate_side_by_side(agents, run_dir, int(threads)))
    else:
        for agent_cfg in agents:
            name = f"navigate-{agent_cfg.agent.kind}"
            summaries[name] = _timed(name, navigate_stage, agent_cfg, run_dir / name)
    summaries["report"] = _timed("report", report_stage, cfg, run_dir)
    page = summaries["report"]["html"]
    log.info("report: %s", page)
    print(f"navhrl: report written to {page}")
    return summaries


def _maps_beside_pose_cache(cfg: DictConfig, run_dir: Path, threads: int) -> dict[str, Any]:
    """The maps stage here and the agents' pose-grid cache (it needs the place cells only) in a
    spawned process, ``threads // 2`` torch threads each: GWR fitting is sequential, so the two
    together take little longer than the maps alone. The cache's log is in
    ``maps/pose_cache.log``. A failure of the cache is logged at once; its error is
    raised when the maps have ended."""
    half = max(1, threads // 2)
    folder = run_dir / "maps"
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=context) as pool:
        container = OmegaConf.to_container(cfg, resolve=True)
        container["progress"] = False
        future = pool.submit(_pose_cache_in_process, container, str(folder), half)
        future.add_done_callback(_log_failure("the pose-grid cache", "maps"))
        with torch_threads(half):
            summary = _timed("maps", STAGES["maps"], cfg, folder)
        seconds = future.result()
    log_metrics("timing", {"pose_cache_seconds": seconds})
    return summary


def _log_failure(worker: str, main: str) -> Callable[[Future], None]:
    """A done-callback for ``worker``'s future: if it failed, say so in this job's log at once
    (the ``main`` stage beside it goes on, its work is cached; the error is raised when it
    ends)."""

    def report(future: Future) -> None:
        error = None if future.cancelled() else future.exception()
        if error is not None:
            log.error(
                "%s failed beside %s: %s: %s (raised when %s ends)",
                worker, main, type(error).__name__, error, main,
            )  # fmt: skip

    return report


def _pose_cache_in_process(container: dict[str, Any], folder: str, threads: int) -> float:
    """:func:`build_pose_cache` in a worker process (its log in ``folder/pose_cache.log``);
    returns its wall time in seconds."""
    cfg = OmegaConf.create(container)
    _log_to(Path(folder), "pose_cache.log")
    torch.set_num_threads(threads)
    start = time.perf_counter()
    build_pose_cache(cfg)
    return time.perf_counter() - start


def _log_to(folder: Path, name: str) -> None:
    """Send this process's log records (INFO and up) to ``folder / name``."""
    folder.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(folder / name)
    handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
    logging.getLogger().addHandler(handler)
    logging.getLogger().setLevel(logging.INFO)


def _navigate_side_by_side(agents: list[DictConfig], run_dir: Path, threads: int) -> dict[str, Any]:
    """The main agent here and the baseline in a spawned process, ``threads // 2`` torch
    threads each (the pose-grid cache they share was built beside the maps, or is built here
    first); the baseline's metrics are recorded there and replayed to this job's tracker when it
    ends, its progress is in its log. A failure of the baseline is logged at once; its error is
    raised when the main agent has ended."""
    build_pose_cache(agents[0])  # shared by both agents: built once (found, after the maps)
    main, baseline = agents
    names = [f"navigate-{a.agent.kind}" for a in agents]
    half = max(1, threads // 2)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=context) as pool:
        container = OmegaConf.to_container(baseline, resolve=True)
        container["progress"] = False  # one progress bar on the terminal, the main agent's
        future = pool.submit(_navigate_in_process, container, str(run_dir / names[1]), half)
        future.add_done_callback(_log_failure(names[1], names[0]))
        with torch_threads(half):
            summaries = {names[0]: _timed(names[0], navigate_stage, main, run_dir / names[0])}
        summary, recording = future.result()
    recording.replay()
    summaries[names[1]] = summary
    return summaries


def _navigate_in_process(
    container: dict[str, Any], run_dir: str, threads: int
) -> tuple[dict[str, Any], Recording]:
    """A navigation stage in a worker process: its log in ``run_dir/navigate.log``, its
    metrics recorded for the parent job's tracker."""
    cfg = OmegaConf.create(container)
    folder = Path(run_dir)
    _log_to(folder, "navigate.log")
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    recording = Recording()
    with tracking(recording):
        summary = _timed(folder.name, navigate_stage, cfg, folder)
    return summary, recording


def _timed(
    name: str, fn: Callable[[DictConfig, Path], dict[str, Any]], cfg: DictConfig, run_dir: Path
) -> dict[str, Any]:
    run_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    out = fn(cfg, run_dir)
    log_metrics("timing", {f"{name}_seconds": time.perf_counter() - start})
    return out


def baseline_config(cfg: DictConfig) -> DictConfig | None:
    """The job's config with ``agent=<pipeline.baseline_agent>``, composed by Hydra with the
    job's other overrides (so ``agent.episodes=...`` and the experiment apply to both agents);
    None when there is no baseline or the main agent is already of that kind."""
    name = cfg.pipeline.baseline_agent
    if name is None:
        return None
    if not HydraConfig.initialized():
        raise RuntimeError(
            "pipeline.baseline_agent needs the Hydra app (run `navhrl`), or set it to null and "
            "run the baseline as its own job"
        )
    from hydra import compose

    def keep(override: str) -> bool:
        key = override.lstrip("+~").split("=", 1)[0]
        return key not in ("agent", "paradigm", "stage", "pipeline.baseline_agent")

    overrides = [o for o in HydraConfig.get().overrides.task if keep(o)]
    composed = compose(config_name="config", overrides=[*overrides, f"agent={name}"])
    if composed.agent.kind == cfg.agent.kind:
        return None
    return composed


STAGES: dict[str, Callable[[DictConfig, Path], dict[str, Any]]] = {
    "all": run_pipeline,
    "explore": explore_stage,
    "cells": cells_stage,
    "maps": maps_stage,
    "navigate": navigate_stage,
    "report": report_stage,
}


def run_stage(cfg: DictConfig, run_dir: str | Path | None = None) -> dict[str, Any]:
    """Run ``cfg.stage`` in ``run_dir`` (default: Hydra's output folder), tracked by
    ``cfg.tracking`` (CSV log always, wandb unless disabled)."""
    if cfg.stage not in STAGES:
        raise ValueError(f"unknown stage {cfg.stage!r}; known stages: {sorted(STAGES)}")
    if run_dir is None:
        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if cfg.threads is not None:
        torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    t = cfg.tracking
    tracker = Tracker(
        run_dir,
        OmegaConf.to_container(cfg, resolve=True),
        mode=t.mode,
        project=t.project,
        entity=t.entity,
        group=t.group if t.group is not None else sweep_group(),
        tags=[cfg.stage, *t.tags],
        name=f"{cfg.stage}-{run_dir.name}",
    )
    start = time.perf_counter()
    with tracking(tracker):
        summary = STAGES[cfg.stage](cfg, run_dir)
        log_summary("timing", {"total_seconds": time.perf_counter() - start})
    if cfg.stage == "all":
        write_json(run_dir / "pipeline.json", _index(summary))
    return summary


def _index(summaries: dict[str, Any]) -> dict[str, Any]:
    """What ``stage=all`` produced: each stage's folder and headline numbers."""
    return {
        "stage": "all",
        "stages": list(summaries),
        "report": summaries["report"]["html"],
        "table2": {k: v["table2"] for k, v in summaries.items() if k.startswith("navigate")},
    }
