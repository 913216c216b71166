"""Stage ``navigate``: goal-directed navigation with the hierarchical D-DQN over the PC-GWR
(``agent=hrl``) or the flat D-DQN baseline (``agent=ddqn``) (Section 4.3 / 5.4).

It builds the place-cell network and the PC-GWR (cached by the ``cells`` and ``maps`` stages),
the observation path (``agent.encoding``: ``cache`` = the pose-grid cache of the real encoder,
``live`` = render + encode every step), trains the agent with periodic greedy evaluations from
the fixed start, and writes to the run folder:

* ``learning_curve.csv`` and ``figure9.png``: evaluation reward (and success rate) vs episodes;
* ``table1.md`` / ``table1.csv``: H_DQN's subgoal at each PC-GWR node at several training points;
* ``table2.md``: convergence episode, final reward, average trajectory length (and success);
* ``figure10.png`` and ``trajectory.json``: the last greedy trajectory over the arena and map;
* ``checkpoints/``: resumable training state (rerun with the same ``hydra.run.dir`` to continue);
* ``summary.json``: all of the above plus timings and throughput.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import Compose, EnvBase, TransformedEnv

from navhrl.checkpoints import refuse_fresh_start
from navhrl.config import AgentConfig
from navhrl.envs.navigation_env import NavigationEnv
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.io import atomic_write_text, cache_lock, write_json
from navhrl.modules.local_code import LocalCode
from navhrl.modules.place_filter import PlaceFilter
from navhrl.stages.cells import trained_encoders
from navhrl.stages.cells_analysis import reads_pose
from navhrl.stages.common import (
    HD_ONLY,
    cache_key,
    idle_map_options,
    load_or_rebuild,
    make_renderer,
)
from navhrl.stages.maps import map_data_segments, maps_folder, trained_maps
from navhrl.stages.maps_analysis import node_regions
from navhrl.stages.navigate_analysis import (
    failure_anatomy,
    node_mean_cells,
    table1_columns,
    table1_markdown,
    table2_row,
)
from navhrl.stages.navigate_figures import figure9, figure10
from navhrl.stages.navigate_table2 import aggregate, table2_markdown
from navhrl.tracking import log_figures, log_metrics, log_summary
from navhrl.trainers.navigation import NavigationTrainer, latest_checkpoint
from navhrl.transforms import (
    EncoderTransform,
    MapTransform,
    PlaceFilterTransform,
    PoseCacheTransform,
)
from navhrl.viz import save_figure

__all__ = [
    "build_pose_cache",
    "navigate_stage",
    "navigation_setup",
    "env_factory",
    "make_trainer",
    "final_evaluation",
    "navigation_env_kwargs",
    "agent_config",
    "agent_folder",
    "paradigm_label",
    "PAPER_EPISODES",
]

log = logging.getLogger(__name__)

#: the length of Figure 9's curves
PAPER_EPISODES = 44_000


def agent_config(cfg: DictConfig) -> AgentConfig:
    """The typed ``agent`` config group (an :class:`AgentConfig`)."""
    agent = OmegaConf.to_object(cfg.agent)
    if isinstance(agent, AgentConfig):
        return agent
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(AgentConfig), cfg.agent))


def pose_cache(cfg: DictConfig, renderer, encoder, folder: Path) -> PoseCodeCache:
    """The pose-grid cache of this place-cell network, built once and stored next to the map."""
    spacing = float(cfg.agent.cache_spacing)
    path = folder / f"place_cell_grid-{spacing:g}.safetensors"
    with cache_lock(path):
        return _pose_cache(cfg, renderer, encoder, spacing, path)


def _pose_cache(cfg, renderer, encoder, spacing: float, path: Path) -> PoseCodeCache:
    cache = load_or_rebuild(cfg, path, PoseCodeCache.load, path)
    if cache is not None:
        log.info("pose-grid cache loaded from %s", path)
        return cache
    start = time.perf_counter()
    cache = PoseCodeCache.build(renderer, encoder, spacing, progress=cfg.progress)
    seconds = time.perf_counter() - start
    cache.save(path, {"build_seconds": f"{seconds:.1f}"})
    frames = int(cache.free.sum()) * 8
    log.info("pose-grid cache: %d frames in %.0f s -> %s", frames, seconds, path)
    return cache


def agent_folder(cfg: DictConfig) -> Path:
    """The agent's cache entry, ``paths.cache_dir/agents/<layout>-<kind>-<hash>``: its checkpoints,
    keyed by everything that shapes the training run (the map too: it defines the hierarchical
    agent's subgoals, and where any agent's repeated move stops; not the options in
    ``HD_ONLY``, nor the diffused code's settings while it is off), so a rerun of the same job,
    in any run folder or sweep, resumes from the last checkpoint instead of starting over."""
    groups = ["world", "camera", "explore", "encoder", "map", "env", "agent"]
    key = cache_key(cfg, *groups, ignore=HD_ONLY | idle_map_options(cfg))
    return Path(cfg.paths.cache_dir) / "agents" / f"{cfg.world.layout}-{cfg.agent.kind}-{key}"


def paradigm_label(kind: str, subgoals: int) -> str:
    """Table 2's paradigm name of a run: ``HRL-14`` (14 subgoals) or ``D-DQN``."""
    return f"HRL-{subgoals}" if kind == "hrl" else "D-DQN"


#: the ``env`` config entries that parametrise the navigation task (RatLabEnv's arguments)
ENV_KEYS = (
    "step_size",
    "body_radius",
    "max_steps",
    "target_radius",
    "goal_reward",
    "collision_reward",
)


def navigation_env_kwargs(cfg: DictConfig) -> dict[str, Any]:
    """The task's dynamics, rewards and termination from ``cfg.env`` (keyword arguments of
    :class:`NavigationEnv`)."""
    return {k: cfg.env[k] for k in ENV_KEYS}


def build_pose_cache(cfg: DictConfig) -> PoseCodeCache | None:
    """The pose-grid cache of ``cfg``'s place-cell network, built once (or found) before agents
    that share it start; ``None`` when the agent encodes live. It needs the place cells only,
    so it can be built while the maps are fitted (stored in the maps' cache entry)."""
    if cfg.agent.encoding != "cache":
        return None
    nets, _, _ = trained_encoders(cfg)
    folder = maps_folder(cfg)
    folder.mkdir(parents=True, exist_ok=True)
    return pose_cache(cfg, make_renderer(cfg), nets["place_cells"], folder)


def navigation_setup(cfg: DictConfig) -> dict[str, Any]:
    """Everything the trainer needs from the earlier stages: the training and live env
    factories, the sizes, each node's typical place cells, the cell statistics (all from the
    exploration frames: what the robot has seen) and the map for the figures."""
    nets, _, _ = trained_encoders(cfg)
    maps, data, folder = trained_maps(cfg)
    pc_net, gwr = nets["place_cells"], maps["pc_gwr"]
    renderer = make_renderer(cfg)
    world = renderer.world
    encoding = cfg.agent.encoding
    if encoding not in ("cache", "live"):
        raise ValueError(f"agent.encoding must be 'cache' or 'live', got {encoding!r}")
    cache = pose_cache(cfg, renderer, pc_net, folder) if encoding == "cache" else None
    cells = data["pc_cells"].float()
    segments = map_data_segments(cfg, len(cells)) if cfg.agent.place_filter else None
    filt = place_filter(cfg, cells, segments)
    make_live_env = env_factory(cfg, renderer, pc_net, gwr, filt)
    nodes = gwr(cells)
    regions = node_regions(nodes, data["pc_pose"][:, :2].float(), gwr.n_nodes)
    seen = cells  # what the networks read along the exploration: with the filter, its output
    if filt is not None:
        seen = filt.filter_sequences(cells, segments)
    return {
        "make_env": make_live_env
        if cache is None
        else env_factory(cfg, renderer, cache, gwr, filt),
        "make_live_env": make_live_env,
        "n_cells": int(cells.shape[-1]),
        "n_nodes": int(gwr.n_nodes),
        "node_cells": node_mean_cells(seen, gwr(seen), gwr.n_nodes),
        "cell_stats": (cells.mean(0), cells.std(0)),
        "local_code": local_code(cfg.agent, cells),
        "world": world,
        "centroid": regions["centroid"],
        "edges": gwr.edges,
        "cache": cache,
    }


def local_code(agent: DictConfig, cells: torch.Tensor) -> LocalCode | None:
    """The networks' local code of the exploration frames' place ``cells`` (seeded by the
    agent's seed), or ``None`` unless ``agent.input_code=local``."""
    if agent.input_code != "local":
        return None
    return LocalCode.fit(
        cells, int(agent.local_code_centres), float(agent.local_code_width), int(agent.seed)
    )


def place_filter(
    cfg: DictConfig, cells: torch.Tensor, segments: torch.Tensor | None = None
) -> PlaceFilter | None:
    """The :class:`PlaceFilter` of the exploration frames' place ``cells`` (the maps' training
    frames, their exploration sequences ``segments``, :func:`map_data_segments` if not given;
    prototypes seeded by ``map.seed``), or ``None`` while ``agent.place_filter`` is 0."""
    k = int(cfg.agent.place_filter)
    if not k:
        return None
    if segments is None:
        segments = map_data_segments(cfg, len(cells))
    floor = float(cfg.agent.place_filter_floor)
    return PlaceFilter.fit(cells, segments, k, floor, int(cfg.map.seed))


def env_factory(
    cfg: DictConfig,
    renderer,
    place_cells: torch.nn.Module | PoseCodeCache,
    gwr: torch.nn.Module,
    place_filter: PlaceFilter | None = None,
):
    """``make_env(batch, start_mode, seed)`` of the navigation chain: ``NavigationEnv`` ->
    ``EncoderTransform(place-cell network)`` -> ``MapTransform(PC-GWR)`` (live: every step
    rendered and encoded), or with a :class:`PoseCodeCache` in the network's place
    ``NavigationEnv(pixels=False)`` -> ``PoseCacheTransform(cache)`` -> ``MapTransform(PC-GWR)``
    (the same chain and map on the network's cells interpolated from the pose grid); with a
    ``place_filter`` a :class:`PlaceFilterTransform` between the cells and the map."""
    env_kw = navigation_env_kwargs(cfg)
    world = renderer.world

    def make_env(batch: int, start_mode: str, seed: int) -> EnvBase:
        common = {
            "batch_size": batch,
            "device": cfg.device,
            "seed": seed,
            "start_mode": start_mode,
            "renderer": renderer,
            **env_kw,
        }
        to_node = MapTransform(gwr, "place_cells", "pc_node")
        cached = isinstance(place_cells, PoseCodeCache)
        if cached:
            encode = PoseCacheTransform(place_cells, "pose", "place_cells")
        elif reads_pose(place_cells):  # the ideal place cells (an upper bound): from the pose
            encode = EncoderTransform(place_cells, "pose", "place_cells", input_dims=1)
        else:
            encode = EncoderTransform(place_cells, "pixels", "place_cells")
        env = NavigationEnv(world, pixels=not (cached or reads_pose(place_cells)), **common)
        steps = [encode] if place_filter is None else [encode, PlaceFilterTransform(place_filter)]
        return TransformedEnv(env, Compose(*steps, to_node))

    return make_env


def _csv(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    buf = io.StringIO()
    # the union of the columns in order of appearance: rows from a checkpoint written before a
    # column existed leave it empty
    fields = list(dict.fromkeys(k for row in rows for k in row))
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def navigate_stage(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Train (or resume) the agent, evaluate it, write Figures 9-10 and Tables 1-2."""
    agent = agent_config(cfg)
    setup = navigation_setup(cfg)
    folder = agent_folder(cfg)
    with cache_lock(folder):
        return _navigate(cfg, agent, setup, folder, run_dir)


def make_trainer(
    agent: AgentConfig, setup: dict[str, Any], device: str = "cpu", progress: bool = False
) -> NavigationTrainer:
    """The stage's :class:`NavigationTrainer` for ``agent`` on ``setup`` (from
    :func:`navigation_setup`: ``make_env``, ``n_cells``, ``n_nodes``, ``node_cells``,
    ``cell_stats``, ``edges``, and ``local_code`` for ``agent.input_code=local``), with every
    ``agent.*`` rule the config sets."""
    return NavigationTrainer(
        agent,
        setup["make_env"],
        setup["n_cells"],
        setup["n_nodes"],
        setup["node_cells"],
        setup["cell_stats"],
        device,
        progress,
        subgoal_edges=setup["edges"],
        local_code=setup.get("local_code"),
    )


#: the final evaluation's settings: the chain and the starts
FINAL_SETTINGS = (("live", "fixed"), ("live", "random"), ("cache", "fixed"), ("cache", "random"))


def final_evaluation(
    trainer: NavigationTrainer, setup: dict[str, Any], episodes: int, seed: int
) -> dict[str, Any]:
    """The trained agent's greedy episodes, ``episodes`` per setting: through the live chain
    (rendered panorama -> place cells -> PC-GWR, at exact poses) from the fixed start (random
    compass headings) and from random free starts, and the same starts (same ``seed``) through
    the training env's pose-grid cache where there is one; the gap between cache and live in
    success points; how the failed episodes failed (:func:`failure_anatomy`: collisions, loops
    by period, time-outs without a loop). Robot 0's live fixed-start trajectory is Figure 10's."""
    factories = {"live": setup["make_live_env"]}
    if setup["cache"] is not None:
        factories["cache"] = setup["make_env"]
    rows, trajectory = {}, {}
    for chain, start in FINAL_SETTINGS:
        if chain not in factories:
            continue
        began = time.perf_counter()
        env = factories[chain](episodes, start, seed)
        row = trainer.evaluate(env, seed=seed)
        episodes_run = trainer.last_episodes
        rows[f"{chain}_{start}"] = {
            **{k: row[k] for k in ("success", "reward", "length")},
            "failures": failure_anatomy(
                episodes_run["paths"],
                episodes_run["length"],
                episodes_run["success"],
                episodes_run["collided"],
            ),
            "seconds": time.perf_counter() - began,
        }
        if (chain, start) == ("live", "fixed"):
            trajectory = trainer.last_trajectory
        env.close()
    success = {k: v["success"] for k, v in rows.items()}
    gap = {
        start: 100 * (success[f"cache_{start}"] - success[f"live_{start}"])
        for start in ("fixed", "random")
        if f"cache_{start}" in success
    }
    return {
        "episodes": episodes,
        "seed": seed,
        "success": success,
        "settings": rows,
        "cache_minus_live_points": gap,
        "trajectory": trajectory,
    }


def _navigate(
    cfg: DictConfig, agent: AgentConfig, setup: dict[str, Any], folder: Path, run_dir: Path
) -> dict[str, Any]:
    trainer = make_trainer(agent, setup, cfg.device, cfg.progress)
    ckpt_dir = folder / "checkpoints"
    label = paradigm_label(cfg.agent.kind, setup["n_nodes"])
    tag = f"navigate/{label}"
    resumed_from = _resume(trainer, agent, ckpt_dir, run_dir)
    start_episodes, start_steps = trainer.episodes, trainer.env_steps
    start = time.perf_counter()
    history = trainer.train(agent.episodes, ckpt_dir, _eval_logger(trainer, run_dir, tag))
    wall = time.perf_counter() - start
    atomic_write_text(run_dir / "learning_curve.csv", _csv(history))
    t = dict(trainer.timings)  # the training run's own (the final evaluation is timed apart)
    clock_final = time.perf_counter()
    kept = trainer.keep_best_policy()  # the run's result: the best policy on validation starts
    log.info(
        "kept the policy of episode %s (validation success %s)", kept["episode"], kept["success"]
    )
    final = final_evaluation(trainer, setup, agent.final_eval_episodes, agent.seed + 20_000)
    final["seconds"] = time.perf_counter() - clock_final
    log.info("final evaluation: %s", json.dumps(final["success"]))
    n_sub = setup["n_nodes"] if trainer.hierarchical else 0
    table2 = table2_row(
        history, n_sub, agent.convergence_tol, agent.convergence_window, agent.success_threshold
    )
    table2["success_rate_evaluations"] = table2["success_rate"]
    table2["success_rate"] = final["success"]["live_fixed"]  # Table 2: the live chain's
    table2["success_rate_random_starts"] = final["success"]["live_random"]
    columns = _write_results(trainer, agent, setup, label, table2, kept, final, run_dir)
    new_steps, new_episodes = trainer.env_steps - start_steps, trainer.episodes - start_episodes
    summary = {
        "stage": "navigate",
        "paradigm": label,
        "seed": agent.seed,
        "agent": cfg.agent.kind,
        "checkpoints": str(ckpt_dir),
        "encoding": agent.encoding,
        "resumed_from": None if resumed_from is None else str(resumed_from),
        "subgoals": setup["n_nodes"],
        # learned from experience, numbered from 1 as in Tables 1 and Figure 10 (null: unknown)
        "target_node": None if trainer.target_node is None else trainer.target_node + 1,
        "table2": table2,
        # the policy the final evaluation judges (navhrl/trainers/best_policy.py)
        "kept_policy": kept,
        "final_evaluation": final,
        "last_training_eval": history[-1] if history else None,
        "table1_episodes": [c["episode"] for c in columns],
        "throughput": _throughput(wall, new_episodes, new_steps, t),
        "figures": ["figure9.png", "figure10.png"],
        "tables": ["table1.md", "table2.md"],
        "files": ["learning_curve.csv", "table1.csv", "trajectory.json", "checkpoints/"],
    }
    write_json(run_dir / "summary.json", summary)
    log_summary(tag, {"table2": table2, "throughput": summary["throughput"]})
    log_figures(tag, run_dir, summary["figures"])
    log.info("navigate: %s", table2)
    return summary


def _resume(trainer, agent: AgentConfig, ckpt_dir: Path, run_dir: Path) -> Path | None:
    """Link the run folder to the agent's checkpoints and continue from the newest intact one
    (``agent.resume``); a fresh start over existing checkpoints is refused."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    link = run_dir / "checkpoints"
    if not link.exists() and not link.is_symlink():
        link.symlink_to(ckpt_dir.resolve(), target_is_directory=True)
    if not agent.resume:
        refuse_fresh_start(ckpt_dir)
        return None
    resumed_from = latest_checkpoint(ckpt_dir)
    if resumed_from is not None:
        trainer.load(resumed_from)
    return resumed_from


def _eval_logger(trainer, run_dir: Path, tag: str):
    """The training loop's ``on_eval``: the learning curve so far, tracked metrics (with the
    env steps per second since the last evaluation) and a log line."""
    clock = {"t": time.perf_counter(), "steps": trainer.env_steps}

    def on_eval(row: dict[str, Any]) -> None:
        atomic_write_text(run_dir / "learning_curve.csv", _csv(trainer.history))
        now = time.perf_counter()
        rate = (trainer.env_steps - clock["steps"]) / max(now - clock["t"], 1e-9)
        clock.update(t=now, steps=trainer.env_steps)
        log_metrics(tag, {**row, "env_steps_per_s": rate}, step=int(row["episode"]))
        log.info(
            "eval @%d: reward %.2f success %.2f length %.0f eps %.2f",
            row["episode"],
            row["reward"],
            row["success"],
            row["length"],
            row["eps_low"],
        )

    return on_eval


def _write_results(
    trainer, agent: AgentConfig, setup, label, table2, kept, final, run_dir: Path
) -> list[dict[str, Any]]:
    """Figure 9, Tables 1 and 2, the trajectory and Figure 10; returns Table 1's columns."""
    save_figure(
        figure9(
            trainer.history,
            label,
            table2["convergence_episode"],
            agent.phase1_episodes if trainer.hierarchical else 0,
            kept["episode"],
        ),
        run_dir / "figure9.png",
    )
    columns = table1_columns(trainer.subgoal_table, agent.table1_columns)
    atomic_write_text(run_dir / "table1.md", table1_markdown(columns))
    rows = [
        {"episode": c["episode"], **{f"node_{k + 1}": g + 1 for k, g in enumerate(c["subgoals"])}}
        for c in trainer.subgoal_table
    ]
    atomic_write_text(run_dir / "table1.csv", _csv(rows))
    run = {"paradigm": label, "table2": table2, "curve": trainer.history, "seed": agent.seed}
    atomic_write_text(run_dir / "table2.md", table2_markdown(aggregate([run])))
    write_json(run_dir / "trajectory.json", final["trajectory"])
    save_figure(
        figure10(setup["world"], final["trajectory"], setup["centroid"], setup["edges"]),
        run_dir / "figure10.png",
    )
    return columns


def _throughput(
    wall: float, new_episodes: int, new_steps: int, t: dict[str, float]
) -> dict[str, Any]:
    """Wall time, episodes and env steps of this call's training, and where the time went
    (``learn``: with ``pipelined_learning`` the time acting waited for the learner process;
    ``eval``: the evaluations' own seconds, also where they ran beside training)."""
    train_s = t["act_env"] + t["learn"]
    out = {
        "wall_seconds": wall,
        "new_episodes": new_episodes,
        "new_env_steps": new_steps,
        "env_steps_per_s": new_steps / wall if wall > 0 else math.nan,
        "seconds_per_episode": wall / new_episodes if new_episodes else math.nan,
        "timings_total_s": t,
        "train_fraction_learning": t["learn"] / train_s if train_s > 0 else math.nan,
    }
    if new_episodes:
        out["estimated_hours_for_paper_run"] = PAPER_EPISODES * out["seconds_per_episode"] / 3600
    return out
