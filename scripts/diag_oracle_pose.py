"""Diagnostic (issue 5): the real NavigationTrainer on an oracle state.

The pose-grid cache's "place cells" are replaced by an oracle code of the true pose (24 Gaussian
bumps over the arena + cos/sin of the heading) and its nodes by the Voronoi regions of k-means
centroids of free space, so the hierarchical agent can be tested without the encoders. Config
overrides after the options (``experiment=laptop`` is composed), e.g.

    python scripts/diag_oracle_pose.py --episodes 3000 agent.hindsight=1
"""

import argparse
import json
import math
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from navhrl.collectors.navigation import NavigationTrainer
from navhrl.config import register_configs
from navhrl.envs.pose_cache import N_HEADINGS, CachedNavigationEnv, PoseCodeCache
from navhrl.stages.common import make_renderer
from navhrl.stages.navigate import agent_config

p = argparse.ArgumentParser()
p.add_argument("--nodes", type=int, default=14)
p.add_argument("--episodes", type=int, default=3000)
p.add_argument("--kind", default="hrl")
p.add_argument("--spacing", type=float, default=0.5)
p.add_argument("--out", default="outputs/diag/oracle.json")
p.add_argument("overrides", nargs="*")
a = p.parse_args()
torch.set_num_threads(1)
register_configs()
with initialize_config_dir(
    config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base=None
):
    cfg = compose(
        "config",
        overrides=[
            f"agent={'hrl' if a.kind == 'hrl' else 'ddqn'}",
            "experiment=laptop",
            f"agent.episodes={a.episodes}",
            f"agent.cache_spacing={a.spacing}",
            *a.overrides,
        ],
    )
agent = agent_config(cfg)
renderer = make_renderer(cfg)
world = renderer.world
grid, (nx, ny) = PoseCodeCache.grid_positions(world, a.spacing)
flat = grid.reshape(-1, 2)
free = world.clearance(flat) > 0
# oracle features: RBF over a 6 x 4 grid of centres + heading cos/sin
x0, y0, x1, y1 = world.bounds
cx = torch.linspace(x0 + 5, x1 - 5, 6)
cy = torch.linspace(y0 + 5, y1 - 5, 4)
centres = torch.stack(torch.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)
sig = float(cx[1] - cx[0])
rbf = torch.exp(-(torch.cdist(flat, centres) ** 2) / (2 * sig**2))  # [P, 24]
ang = torch.arange(N_HEADINGS) * (2 * math.pi / N_HEADINGS)
feat = torch.cat(
    [
        rbf[:, None, :].expand(-1, N_HEADINGS, -1),
        torch.stack([ang.cos(), ang.sin()], -1)[None].expand(len(flat), -1, -1),
    ],
    -1,
)
# nodes: k-means on free positions
g = torch.Generator().manual_seed(0)
pts = flat[free]
c = pts[torch.randperm(len(pts), generator=g)[: a.nodes]].clone()
for _ in range(50):
    lab = torch.cdist(pts, c).argmin(1)
    for k in range(a.nodes):
        if (lab == k).any():
            c[k] = pts[lab == k].mean(0)
node = torch.cdist(flat, c).argmin(1)
cells = feat.reshape(nx, ny, N_HEADINGS, -1).contiguous()
nodes = node[:, None].expand(-1, N_HEADINGS).reshape(nx, ny, N_HEADINGS).contiguous()
cache = PoseCodeCache((x0, y0), a.spacing, cells, nodes, free.reshape(nx, ny))
env_kw = {
    k: cfg.env[k]
    for k in (
        "step_size",
        "body_radius",
        "max_steps",
        "target_radius",
        "goal_reward",
        "collision_reward",
    )
}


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


ti = torch.cdist(torch.tensor([list(world.layout.target)]), flat).argmin()
target_node = int(node[ti])
print("target node", target_node)
states = cells[free.reshape(nx, ny)].reshape(-1, cells.shape[-1])
tr = NavigationTrainer(
    agent,
    make_env,
    cells.shape[-1],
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
