"""Diagnostic (issue 5): the real NavigationTrainer on an oracle state.

The pose-grid cache's "place cells" are replaced by an oracle code of the true pose (24 Gaussian
bumps over the arena + cos/sin of the heading) and its nodes by the Voronoi regions of k-means
centroids of free space, so the hierarchical agent can be tested without the encoders. Config
overrides after the options (``experiment=laptop`` is composed), e.g.

    python scripts/diag_oracle_pose.py --episodes 3000 agent.hindsight=1
"""

import argparse
import json
import time
from pathlib import Path

import torch
from oracle_code import oracle_cache

from navhrl.cli import compose_config
from navhrl.collectors.navigation import NavigationTrainer
from navhrl.envs.pose_cache import CachedNavigationEnv
from navhrl.stages.common import make_renderer
from navhrl.stages.navigate import agent_config, navigation_env_kwargs

p = argparse.ArgumentParser()
p.add_argument("--nodes", type=int, default=14)
p.add_argument("--episodes", type=int, default=3000)
p.add_argument("--kind", default="hrl")
p.add_argument("--spacing", type=float, default=0.5)
p.add_argument("--out", default="outputs/diag/oracle.json")
p.add_argument("overrides", nargs="*")
a = p.parse_args()
torch.set_num_threads(1)
cfg = compose_config(
    [
        f"agent={'hrl' if a.kind == 'hrl' else 'ddqn'}",
        "experiment=laptop",
        f"agent.episodes={a.episodes}",
        f"agent.cache_spacing={a.spacing}",
        *a.overrides,
    ]
)
agent = agent_config(cfg)
renderer = make_renderer(cfg)
world = renderer.world
cache = oracle_cache(world, a.spacing, a.nodes)
env_kw = navigation_env_kwargs(cfg)


def make_env(batch, start_mode, seed):
    return CachedNavigationEnv(
        cache,
        a.nodes,
        world,
        batch_size=batch,
        device="cpu",
        seed=seed,
        start_mode=start_mode,
        renderer=renderer,
        **env_kw,
    )


_, target_nodes = cache.lookup(torch.tensor([world.layout.target]), torch.zeros(1))
target_node = int(target_nodes[0])  # k-means nodes do not depend on the heading
print("target node", target_node)
states = cache.cells[cache.free].reshape(-1, cache.n_cells)
tr = NavigationTrainer(
    agent,
    make_env,
    cache.n_cells,
    a.nodes,
    None,
    (states.mean(0), states.std(0)),
    smdp=agent.smdp,
    mask_current_node=agent.mask_current_node,
    timeout_ends_episode=agent.timeout_ends_episode,
    hindsight=agent.hindsight,
    explore_repeat=agent.explore_repeat,
    target_node=target_node if agent.target_subgoal else None,
)
t0 = time.time()


def on_eval(row):
    keys = [
        k
        for k in row
        if any(s in k for s in ("episode", "reward", "success", "length", "option", "eps_low"))
    ]
    print(
        json.dumps(
            {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items() if k in keys}
        ),
        f"t={time.time() - t0:.0f}",
        flush=True,
    )


hist = tr.train(agent.episodes, None, on_eval)
Path(a.out).write_text(json.dumps(hist))
