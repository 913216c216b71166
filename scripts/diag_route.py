"""Diagnostic (issue 5): can the trained low level follow a planned route to the target?

Loads the latest checkpoint of a hierarchical agent (``experiment=paper stage=navigate`` with the
given overrides; the agent's cache entry, as the stage finds it) and runs the stage's greedy
evaluation (the fixed start, ``agent.eval_episodes`` headings) twice: with the trained H_DQN, and
with H_DQN replaced by a planner that picks the next node on the shortest path over the PC-GWR's
edges whose straight centroid line stays in free space (lengths: the distances between the
node regions' centroids; an oracle's use of the arena) to the target's node. If the
planner reaches the target and H_DQN does not, the high level is the bottleneck. ``--eps`` makes
the low level act at random now and then (not the greedy evaluation): if that helps, the greedy
low level is caught in loops.

    python scripts/diag_route.py [--agent-dir outputs/cache/agents/<name>] [--eps 0.05] \
        agent=hrl_her agent.action_repeat=8 agent.neighbour_subgoals=true
"""

import json
import sys
from pathlib import Path

import torch
from tensordict import TensorDict

from navhrl.cli import compose_config
from navhrl.collectors.options import OptionTracker
from navhrl.map_analysis import _blocked
from navhrl.stages.navigate import load_trained


def next_hops(centroid: torch.Tensor, edges: torch.Tensor, target: int) -> torch.Tensor:
    """``[N]`` the next node on a shortest path (Floyd-Warshall) from each node to ``target``
    (``target`` itself at the target)."""
    n = len(centroid)
    dist = torch.full((n, n), float("inf"), dtype=torch.float64)
    dist.fill_diagonal_(0.0)
    e = torch.as_tensor(edges, dtype=torch.long)
    length = (centroid[e[:, 0]] - centroid[e[:, 1]]).norm(dim=-1).double()
    dist[e[:, 0], e[:, 1]] = length
    dist[e[:, 1], e[:, 0]] = length
    for k in range(n):
        dist = torch.minimum(dist, dist[:, k : k + 1] + dist[k : k + 1, :])
    adj = torch.zeros(n, n, dtype=torch.bool)
    adj[e[:, 0], e[:, 1]] = adj[e[:, 1], e[:, 0]] = True
    hop = torch.full((n,), target, dtype=torch.long)
    for i in range(n):
        if i != target:
            via = torch.where(adj[i], (centroid[i] - centroid).norm(dim=-1).double(), torch.inf)
            hop[i] = int((via + dist[:, target]).argmin())
    return hop


folder = None  # --agent-dir DIR: a run's agent folder (its config hash may predate new keys)
eps = 0.0  # --eps E: the low level acts at random with probability E (not greedy: a diagnostic)
overrides = sys.argv[1:]
while overrides and overrides[0] in ("--agent-dir", "--eps"):
    if overrides[0] == "--agent-dir":
        folder = Path(overrides[1])
    else:
        eps = float(overrides[1])
    overrides = overrides[2:]
cfg = compose_config(["experiment=paper", "progress=false", *overrides])
torch.set_num_threads(1)
trainer, setup, ckpt = load_trained(cfg, folder)
if eps > 0:
    greedy_low = trainer.low.act
    gen = torch.Generator().manual_seed(0)

    def _noisy(td, explore):
        a = greedy_low(td, False)
        flip = torch.rand(a.shape, generator=gen) < eps
        return torch.where(flip, torch.randint(8, a.shape, generator=gen), a)

    trainer.low.act = _noisy
res = {"checkpoint": str(ckpt), "episodes": trainer.episodes}
row = trainer.evaluate()
res["h_dqn"] = {k: row[k] for k in ("reward", "success", "length", "eval_option_success")}
target = int(setup["target_node"])
centroid, edges = setup["centroid"].float(), torch.as_tensor(setup["edges"], dtype=torch.long)
free = ~_blocked(centroid[edges[:, 0]], centroid[edges[:, 1]], setup["world"], 50)
hop = next_hops(centroid, edges[free], target)
res["route_edges"] = f"{int(free.sum())} of {len(edges)} edges (the others cross an obstacle)"
res["route_next_hop"] = hop.tolist()
trainer._high_obs = lambda cells, node, last=None: TensorDict(
    place_cells=cells, pc_node=node, batch_size=cells.shape[:1]
)
trainer.high.act = lambda td, explore: hop.to(td["pc_node"].device)[td["pc_node"]]
row = trainer.evaluate()
res["planner"] = {k: row[k] for k in ("reward", "success", "length", "eval_option_success")}
res["planner_nodes_robot0"] = sorted(set(trainer.last_trajectory["node"]))


def homing(batches: int = 8, radius: float = 12.0) -> dict:
    """The last leg alone: robots placed at random free poses within ``radius`` of the target
    whose node is the target's, the subgoal forced to that node, L_DQN greedy: how many reach
    the target point before the option times out (or they collide)."""
    env, world, n = trainer.eval_env, setup["world"], trainer.cfg.eval_episodes
    goal = torch.tensor(cfg.world.target, dtype=torch.float32)
    trainer.high.act = lambda td, explore: torch.full(
        td.shape, target, dtype=torch.long, device=td.device
    )
    gen = torch.Generator().manual_seed(1)
    tried = reached = collided = 0
    for _ in range(batches):
        env.reset()
        pool = world.sample_free(4000, 1.0, gen)
        pool = pool[(pool - goal).norm(dim=-1) <= radius]
        state = env.get_state()
        state["pos"] = pool[:n].to(state["pos"])
        state["heading"] = (torch.randint(8, (n,), generator=gen) * (torch.pi / 4)).to(
            state["heading"]
        )
        env.set_state(state)
        obs = env.observe()
        active = obs["pc_node"].reshape(-1) == target
        tried += int(active.sum())
        tracker = OptionTracker(
            n, trainer.n_cells, trainer.cfg.gamma, trainer.device, trainer.smdp,
            trainer.per_decision,
        )  # fmt: skip
        repeat = trainer._action_repeat(n)
        while bool(active.any()):
            info, obs = trainer._step(env, obs, tracker, False, repeat)
            reached += int((active & info["at_target"]).sum())
            collided += int((active & info["collided"]).sum())
            active &= ~(info["done"] | info["option_end"])
    return {"starts": tried, "reached_target": reached, "collided": collided}


res["homing"] = homing()
print(json.dumps(res, indent=1))
traj = trainer.last_trajectory
legs = [
    (traj["node"][t], traj["subgoal"][t])
    for t in range(len(traj["subgoal"]))
    if t == 0 or traj["subgoal"][t] != traj["subgoal"][t - 1]
]
print("robot 0 (node, subgoal) at each new subgoal:", legs, "end pose:", traj["pose"][-1])
