"""Learning test: on a small corridor, with place cells from SFA trained on a quick exploration
there and a 4-node PC-GWR, both agents of the default recipe (``agent=hrl``'s rules, the flat
baseline in the same units) learn to reach the target from the fixed start, judged on the
training env's evaluations and, at the end, through the live chain (rendered panorama -> place
cells -> PC-GWR at exact poses). One run passed or failed on numerically tiny changes elsewhere
(a renderer change), so the criterion (:func:`learned`) looks at the last 3 evaluations, not the
last one, and a majority of the first 3 informative seeds must pass (seeds whose untrained
networks already walk to the target, which one action does here, are skipped: they cannot show
learning). The same criterion fails for agents that never update (the control). Small networks
and buffers and a coarse step (0.5) keep it to seconds of training.

The off-grid test checks the pose-grid cache against the live chain with moves in all 8
directions from random starts, on the same network."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs import Compose, TransformedEnv

from navhrl.collectors.exploration import ExplorationSpec, collect_exploration
from navhrl.config import AgentConfig, AgentRewardsConfig, LevelConfig
from navhrl.envs import PanoramaRenderer, World
from navhrl.envs.navigation_env import NavigationEnv
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.modules import GWR, HierarchicalSFA
from navhrl.stages.cells_analysis import encode_frames
from navhrl.stages.common import one_thread
from navhrl.stages.navigate import env_factory, final_evaluation, make_trainer
from navhrl.stages.navigate_analysis import node_mean_cells
from navhrl.trainers.navigation import NavigationTrainer
from navhrl.transforms import EncoderTransform, MapTransform, PoseCacheTransform
from tests.nav_worlds import CORRIDOR

EPISODES = 400
ENV = {"step_size": 0.5, "max_steps": 200, "target_radius": 1.5}
#: a majority of these seeds must learn (a single seed passed or failed on numerically tiny
#: changes elsewhere, e.g. in the renderer)
SEEDS = (0, 1, 2, 3, 4)

LAYERS = [
    {"grid": (63, 9), "field": (10, 8), "stride": (5, 4), "sfa_dim": 8, "output_dim": 8},
    {"grid": (8, 2), "field": (14, 6), "stride": (7, 3), "sfa_dim": 8, "output_dim": 8},
    {"grid": (1, 1), "field": (8, 2), "sfa_dim": 8},
]


@pytest.fixture(scope="module")
def corridor_setup():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: one thread is faster on a shared 2-core machine
    try:
        world = World(CORRIDOR)
        renderer = PanoramaRenderer(world)
        spec = ExplorationSpec(
            turning_frames=1000, forward_frames=0, random_walk_frames=0, robots=16, wall_offset=1.0
        )
        frames = collect_exploration(renderer, spec)["turning"]
        _, counts = torch.unique_consecutive(frames["segment"], return_counts=True)
        seqs = [s for s in torch.split(frames["pixels"], counts.tolist()) if len(s) >= 2]
        net = HierarchicalSFA(12, layers=LAYERS).fit(seqs)
        cells = encode_frames(net, frames["pixels"])
        gwr = GWR.fit_to_size(cells, 4, max_epochs=5)
        cache = PoseCodeCache.build(renderer, net, spacing=0.5)
        yield renderer, net, gwr, cache, cells
    finally:
        torch.set_num_threads(threads)


def _setup(corridor_setup) -> dict:
    """What the navigate stage hands the trainer (``navigation_setup``), for the corridor."""
    renderer, net, gwr, cache, cells = corridor_setup
    cfg = OmegaConf.create(
        {
            "device": "cpu",
            "env": {**ENV, "body_radius": 0.5, "goal_reward": 2.0, "collision_reward": -1.0},
        }
    )
    return {
        "make_env": env_factory(cfg, renderer, cache, gwr),
        "make_live_env": env_factory(cfg, renderer, net, gwr),
        "cache": cache,
        "n_cells": cache.n_cells,
        "n_nodes": gwr.n_nodes,
        "node_cells": node_mean_cells(cells, gwr(cells), gwr.n_nodes),
        "cell_stats": (cells.mean(0), cells.std(0)),  # the exploration frames'
        "edges": gwr.edges,
    }


def _agent(kind: str, seed: int, episodes: int = EPISODES, learn: bool = True) -> AgentConfig:
    level = {
        "batch_size": 64,
        "updates_per_transition": 0.25 if learn else 0.0,  # 0: no update ever (the control)
        "warmup": 256,
        "target_update": 100,
    }
    return AgentConfig(  # the default recipe's rules (the schema's defaults), small sizes
        kind=kind,
        episodes=episodes,
        envs=16,
        phase1_episodes=episodes // 5 if kind == "hrl" else 0,
        phase1_option_steps=10,
        option_steps=30,
        hindsight=1 if kind == "hrl" else 0,
        high=LevelConfig(
            hidden=[64, 64],
            lr=5e-4,
            buffer_size=3000,
            eps_anneal_episodes=int(episodes * 0.4),
            **level,
        ),
        low=LevelConfig(
            hidden=[128, 128], lr=1e-4, buffer_size=8000, eps_anneal_episodes=episodes // 2, **level
        ),
        # the flat baseline: extrinsic rewards only (no -0.05 per node change)
        rewards=AgentRewardsConfig(node_change=-0.05 if kind == "hrl" else 0.0),
        eval_every=episodes // 8,
        eval_episodes=8,
        validation_episodes=16,
        checkpoint_every=10**9,
        seed=seed,
    )


def _train(corridor_setup, kind: str, seed: int, learn: bool = True):
    with one_thread():
        cfg = _agent(kind, seed, learn=learn)
        setup = _setup(corridor_setup)
        trainer = make_trainer(cfg, setup)
        history = trainer.train()
    assert history[0]["episode"] == 0 and history[-1]["episode"] >= cfg.episodes
    return trainer, history, setup


def informative(history: list[dict]) -> bool:
    """The untrained networks' greedy policy (the evaluation before training) does not already
    reach the target: one action everywhere (east) solves the corridor from the fixed start, and
    a seed whose initialisation happens to pick it can show nothing about learning."""
    return history[0]["success"] < 0.9


def learned(trainer: NavigationTrainer, history: list[dict]) -> tuple[bool, str]:
    """The run learned the task: the untrained networks' greedy policy failed (it is
    :func:`informative`), at least 2 of the last 3 greedy evaluations (8 episodes each from the
    fixed start) reach the target in >= 90% of the episodes with a reward > 1.5 and a length < 40
    (the corridor is ~9 steps long), and training returns from random starts rise to mostly the
    target (mean of the last 50 episodes > 1, and 0.5 above the first 50)."""
    returns = torch.tensor(trainer.train_returns)
    first, last = float(returns[:50].mean()), float(returns[-50:].mean())
    good = [r["success"] >= 0.9 and r["reward"] > 1.5 and r["length"] < 40 for r in history[-3:]]
    checks = {
        "the untrained policy fails": informative(history),
        "2 of the last 3 evaluations succeed": sum(good) >= 2,
        "returns rise": last > max(1.0, first + 0.5),
    }
    failed = [k for k, ok in checks.items() if not ok]
    curve = [(r["episode"], r["success"], round(r["reward"], 2), r["length"]) for r in history]
    return not failed, (
        f"failed: {failed}; returns {first:.2f} -> {last:.2f}; "
        f"(episode, success, reward, length): {curve}"
    )


@pytest.mark.parametrize("kind", ["ddqn", "hrl"])
def test_agent_learns_to_reach_the_target(corridor_setup, kind) -> None:
    """A majority of the first 3 informative seeds (see :func:`informative`) must learn; it stops
    as soon as the outcome is decided (2 runs when the first two agree)."""
    need, runs = 2, 3
    passed, tried, reports = 0, 0, []
    for seed in SEEDS:
        trainer, history, setup = _train(corridor_setup, kind, seed)
        if not informative(history):
            reports.append(f"seed {seed}: skipped, the untrained policy already succeeds")
            continue
        ok, why = learned(trainer, history)
        if ok:  # and through the live chain, at exact poses, from the fixed start
            final = final_evaluation(trainer, setup, 16, seed + 100)
            live = final["success"]["live_fixed"]
            ok, why = live >= 0.9, f"live fixed-start success {live:.2f}: {final['success']}"
            if kind == "hrl":  # the target's node was learned, not given
                assert trainer.target_node is not None and int(trainer.goal_visits.sum()) > 0
                assert history[0]["target_node"] == 0  # unknown before the first arrival
                assert history[-1]["target_node"] == trainer.target_node + 1  # 1-based
        passed, tried = passed + ok, tried + 1
        # every training episode is counted by exactly one evaluation row (the last one is at
        # the end); the flat agent's rewards are the env's only, so a target episode returns +2
        assert sum(r["train_episodes"] for r in history) == trainer.episodes
        if kind == "ddqn":
            hits = sum(r["train_success"] * r["train_episodes"] for r in history[1:])
            assert round(hits) == sum(x > 1.5 for x in trainer.train_returns)
        reports.append(f"seed {seed}: {'ok' if ok else why}")
        if kind == "hrl" and ok:
            assert trainer.high.updates > 0 and len(trainer.subgoal_table) == len(history)
        if ok:  # the evaluation's discounted sums: the +2 arrives on the last of T steps
            ep = trainer.last_episodes
            # gamma per decision (the recipe's discount_unit) or per env step
            unit = ep["decisions"] if trainer.per_decision else ep["length"]
            won, steps = ep["success"], unit[ep["success"]].double()
            assert bool(won.any())
            expected = 2.0 * trainer.cfg.gamma ** (steps - 1)
            torch.testing.assert_close(
                ep["discounted_env_return"][won].double(), expected, rtol=1e-5, atol=1e-6
            )
            most = (1 - trainer.cfg.gamma**steps) / (1 - trainer.cfg.gamma)  # a change per step
            changes = ep["discounted_node_changes"][won].double()
            assert bool((changes >= 0).all() and (changes <= most + 1e-6).all())
        if passed >= need or passed + runs - tried < need:
            break
    print(f"{kind}:", "; ".join(r[:200] for r in reports))
    assert passed >= need, "\n".join(reports)


def test_the_criterion_fails_for_an_agent_that_does_not_learn(corridor_setup) -> None:
    """The control: the same runs without a single update (networks stay at initialisation)."""
    for kind in ("ddqn", "hrl"):
        for seed in SEEDS[:1]:
            trainer, history, _ = _train(corridor_setup, kind, seed, learn=False)
            assert trainer.low.updates == 0
            ok, why = learned(trainer, history)
            assert not ok, why


def test_cache_follows_the_live_chain_off_the_grid(corridor_setup) -> None:
    """Moves of 0.2 in all 8 directions (diagonals leave the 0.5 grid) from random starts: the
    interpolated cells are closer to the rendered and encoded ones than the nearest grid pose's,
    every move changes them, and the PC-GWR node agrees at most poses (the place cells of a real
    network vary on a finer scale than the grid, so the cache is an approximation: the final
    evaluation runs live)."""
    renderer, net, gwr, cache, _ = corridor_setup
    world = renderer.world
    kw = {"batch_size": 8, "seed": 5, "step_size": 0.2, "start_mode": "random"}
    live = TransformedEnv(
        NavigationEnv(world, renderer=renderer, **kw),
        Compose(EncoderTransform(net), MapTransform(gwr)),
    )
    cached = TransformedEnv(
        NavigationEnv(world, renderer=renderer, pixels=False, **kw),
        Compose(PoseCacheTransform(cache), MapTransform(gwr)),
    )
    a = live.reset()
    cached.base_env.set_state(live.base_env.get_state())
    b = cached.transform(cached.base_env.observe())
    gen = torch.Generator().manual_seed(0)
    errors, nearest_errors, same_node, unchanged, n = [], [], 0, 0, 0
    scale = float(cache.cells[cache.free].std())
    for _ in range(25):
        action = torch.randint(0, 8, (8,), generator=gen)
        before = b["place_cells"].clone()
        a = live.step(a.set("action", action))["next"]
        b = cached.step(b.set("action", action))["next"]
        ok = ~a["collided"].reshape(-1)
        assert torch.equal(a["pose"], b["pose"])
        err = (a["place_cells"] - b["place_cells"]).norm(dim=-1) / scale
        snap = PoseCodeCache.grid_positions(world, cache.spacing)[0]  # nearest grid pose
        ij = torch.round((a["pose"][:, :2] - torch.tensor(cache.origin)) / cache.spacing).long()
        near = cache.lookup(snap[ij[:, 0], ij[:, 1]], a["pose"][:, 2])
        errors.append(err[ok])
        nearest_errors.append(((a["place_cells"] - near).norm(dim=-1) / scale)[ok])
        same_node += int((a["pc_node"] == b["pc_node"])[ok].sum())
        unchanged += int(((b["place_cells"] - before).abs().amax(-1) == 0)[ok].sum())
        n += int(ok.sum())
        if bool(a["done"].any()):
            a = live.reset()
            cached.base_env.set_state(live.base_env.get_state())
            b = cached.transform(cached.base_env.observe())
    err, near_err = torch.cat(errors), torch.cat(nearest_errors)
    print(
        f"cell error / std: interpolated {float(err.median()):.3f}, nearest grid pose "
        f"{float(near_err.median()):.3f}; node agreement {same_node / n:.3f} of {n}"
    )
    assert n > 100
    assert float(err.median()) < float(near_err.median())
    assert same_node / n > 0.7
    assert unchanged == 0  # every move changes the observation (a nearest-pose cache: not so)


@pytest.mark.parametrize("kind", ["ddqn", "hrl"])
def test_live_chain_runs_each_distinct_start_once(corridor_setup, kind) -> None:
    """Through the live chain (rendered, encoded, localized at exact poses) the greedy episodes
    of robots that share a start pose are stepped once and copied: episode by episode the same
    figures as rendering every robot, and only the distinct starts are rendered."""
    setup = _setup(corridor_setup)
    with one_thread():
        trainer = make_trainer(_agent(kind, 0, episodes=32), setup)
        trainer.train()
        for start in ("fixed", "random"):
            runs = []
            for once in (True, False):
                env = setup["make_live_env"](24, start, 7)
                row = trainer.evaluate(env, seed=7, once_per_start=once)
                stepped = int((env.base_env.get_state()["steps"] > 0).sum())
                runs.append((row, trainer.last_episodes, trainer.last_trajectory, stepped))
            (row, episodes, traj, stepped), (row_all, episodes_all, traj_all, stepped_all) = runs
            distinct = len(torch.unique(episodes["start"], dim=0))
            assert stepped == distinct and stepped_all == 24
            assert repr(row) == repr(row_all)  # repr: NaN statistics compare equal
            assert traj == traj_all
            for key, value in episodes.items():
                assert torch.equal(value, episodes_all[key]), key
            if start == "fixed":
                assert distinct <= 8
