"""Learning test: on a small corridor, with place cells from SFA trained on a quick exploration
there and a 4-node PC-GWR, both agents learn to reach the target from the fixed start (greedy
success >= 90%). The paper's learning rates, discount and loss; batched robots, fewer but larger
updates and a coarse step (0.5) keep it to seconds of training."""

from __future__ import annotations

import pytest
import torch

from navhrl.cell_analysis import encode_frames
from navhrl.collectors.exploration import ExplorationSpec, collect_exploration
from navhrl.collectors.navigation import NavigationTrainer
from navhrl.config import AgentConfig, AgentRewardsConfig, LevelConfig
from navhrl.envs import PanoramaRenderer, World
from navhrl.envs.pose_cache import PoseCodeCache
from navhrl.modules import GWR, HierarchicalSFA
from tests.nav_worlds import CORRIDOR, env_factory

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
        spec = ExplorationSpec(turning_frames=1000, forward_frames=0, robots=16, wall_offset=1.0)
        frames = collect_exploration(renderer, spec)["turning"]
        _, counts = torch.unique_consecutive(frames["segment"], return_counts=True)
        seqs = [s for s in torch.split(frames["pixels"], counts.tolist()) if len(s) >= 2]
        net = HierarchicalSFA(12, layers=LAYERS).fit(seqs)
        cells = encode_frames(net, frames["pixels"])
        gwr = GWR.fit_to_size(cells, 4, max_epochs=5)
        cache = PoseCodeCache.build(renderer, net, gwr, spacing=0.5)
        yield world, cache, gwr
    finally:
        torch.set_num_threads(threads)


def _agent(kind: str, episodes: int = 400) -> AgentConfig:
    level = {"batch_size": 64, "updates_per_transition": 0.25, "warmup": 256, "target_update": 100}
    return AgentConfig(
        kind=kind,
        episodes=episodes,
        envs=16,
        phase1_episodes=episodes // 5 if kind == "hrl" else 0,
        phase1_option_steps=10,
        option_steps=30,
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
        eval_every=episodes // 4,
        eval_episodes=8,
        checkpoint_every=10**9,
    )


@pytest.mark.parametrize("kind", ["ddqn", "hrl"])
def test_agent_learns_to_reach_the_target(corridor_setup, kind) -> None:
    world, cache, gwr = corridor_setup
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = _agent(kind)
        make_env = env_factory(
            cache, gwr.n_nodes, world, step_size=0.5, max_steps=200, target_radius=1.5
        )
        states = cache.cells[cache.free].reshape(-1, cache.n_cells)
        trainer = NavigationTrainer(
            cfg, make_env, cache.n_cells, gwr.n_nodes, gwr.weights, (states.mean(0), states.std(0))
        )
        history = trainer.train()
    finally:
        torch.set_num_threads(threads)
    last = history[-1]
    assert history[0]["episode"] == 0 and last["episode"] >= cfg.episodes
    # training episodes from random starts: mostly collisions at first, mostly the target at the end
    returns = torch.tensor(trainer.train_returns)
    assert returns[:50].mean() < 0.0 and returns[-50:].mean() > 1.0, returns
    assert last["success"] >= 0.9, history
    assert last["reward"] > 1.5 and last["length"] < 40  # the corridor is ~9 steps long
    if kind == "hrl":
        assert trainer.high.updates > 0 and len(trainer.subgoal_table) == len(history)
