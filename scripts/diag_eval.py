"""Diagnostic (issue 5): a trained agent's success beyond the stage's 8 greedy episodes.

Loads the latest checkpoint of a navigation agent (``experiment=paper stage=navigate`` with the
given overrides, or ``--agent-dir``) and runs the stage's evaluation (``evaluate``: episodes in
parallel, one per robot) in four settings: greedy and epsilon-greedy (``--eps``, both levels;
DQN's evaluation uses 0.05, Mnih et al. 2015), each from the fixed start (random compass
headings, a new draw per episode) and from random free poses (as in training). A policy that
succeeds from random starts but not greedily from the fixed start is caught in a deterministic
loop there; one that succeeds with a little noise only is caught in loops in general. The
random-start settings also give the success by start position (10 x 10 squares) and, by the
start's distance to the target, what a successful route is worth to H_DQN under ``gamma^M``
(the env's ``+2`` discounted over the route against the ``-0.05`` node-change penalties).

    python scripts/diag_eval.py [--agent-dir outputs/cache/agents/<name>] [--episodes 64] \
        [--eps 0.05] agent=ddqn_fast agent.action_repeat=8 ...
"""

import argparse
import json
from pathlib import Path

import torch

from navhrl.cli import compose_config
from navhrl.stages.navigate import load_trained

p = argparse.ArgumentParser()
p.add_argument("--agent-dir", type=Path, default=None)  # a run's agent folder
p.add_argument("--episodes", type=int, default=64)  # episodes per setting (robots in parallel)
p.add_argument("--eps", type=float, default=0.05)  # epsilon of the noisy settings
p.add_argument("--seed", type=int, default=0)  # start poses, headings and noise
p.add_argument("--node-change", type=float, default=-0.05)  # H_DQN's penalty (paper) for values
args, overrides = p.parse_known_args()
cfg = compose_config(["experiment=paper", "progress=false", *overrides])
torch.set_num_threads(1)
trainer, setup, ckpt = load_trained(cfg, args.agent_dir, args.episodes)
gen = torch.Generator().manual_seed(args.seed)
greedy = {"low": trainer.low.act, "high": trainer.high.act if trainer.hierarchical else None}


def noisy(level: str, eps: float, n_choices: int):
    """``level``'s greedy choice, replaced by a uniform one with probability ``eps`` (for the
    high level: among the subgoals its mask allows)."""

    def act(td, explore):
        a = greedy[level](td, False)
        flip = torch.rand(a.shape, generator=gen) < eps
        if level == "high" and "action_mask" in td:
            pick = torch.multinomial(td["action_mask"].float().cpu(), 1, generator=gen)
            other = pick.reshape(a.shape).to(a.device)
        else:
            other = torch.randint(n_choices, a.shape, generator=gen).to(a.device)
        return torch.where(flip.to(a.device), other, a)

    return act


def success_grid(episodes: dict, cell: float = 10.0) -> list[str]:
    """Success rate (and episode count) by start position in ``cell`` x ``cell`` squares of
    the arena, top row first."""
    xy, ok = episodes["start"][:, :2].cpu(), episodes["success"].cpu().float()
    corners = torch.tensor(cfg.world.boundary, dtype=torch.float32)
    lo, hi = corners.min(0).values, corners.max(0).values
    ix = ((xy - lo) // cell).long()
    nx, ny = (((hi - lo) / cell).ceil().long()).tolist()
    rows = []
    for j in reversed(range(ny)):
        row = []
        for i in range(nx):
            m = (ix[:, 0] == i) & (ix[:, 1] == j)
            row.append(f"{ok[m].mean():.2f} ({int(m.sum())})" if m.any() else "-")
        rows.append(f"y {lo[1] + j * cell:g}-{lo[1] + (j + 1) * cell:g}: " + " | ".join(row))
    return rows


def route_values(episodes: dict, bins=(0, 15, 30, 45, 75)) -> list[dict]:
    """By the start's straight-line distance to the target: success rate, and for the episodes
    that reached it the median length and the high level's discounted extrinsic return
    ``G = sum_t gamma^t r^e_t`` split into the env's part (``2 gamma^T``) and the node-change
    penalties (``--node-change`` per change, counted as the agent's ``node_change_per`` counts
    them: every change of the best-matching node, or every option ending in another node). A greedy
    H_DQN prefers never reaching the target (``G = 0``: no node change, the option times out)
    wherever ``G < 0``."""
    goal = torch.tensor(cfg.world.target, dtype=torch.float32)
    dist = (episodes["start"][:, :2].cpu() - goal).norm(dim=-1)
    ok = episodes["success"].cpu()
    env_part = episodes["discounted_env_return"].cpu()
    penalty = args.node_change * episodes["discounted_node_changes"].cpu()
    out = []
    for lo, hi in zip(bins[:-1], bins[1:], strict=True):
        m = (dist >= lo) & (dist < hi)
        won = m & ok
        row = {"distance": f"{lo}-{hi}", "episodes": int(m.sum())}
        row["success"] = round(float(ok[m].float().mean()), 3) if m.any() else None
        if won.any():
            g = env_part[won] + penalty[won]
            row["length"] = float(episodes["length"].cpu()[won].float().median())
            row["env_part"] = round(float(env_part[won].median()), 3)
            row["penalty_part"] = round(float(penalty[won].median()), 3)
            row["share_G_below_0"] = round(float((g < 0).float().mean()), 3)
        out.append(row)
    return out


fixed_env = trainer.eval_env
random_env = setup["make_env"](args.episodes, "random", cfg.seed + 20_000)
res = {"checkpoint": str(ckpt), "episodes_trained": trainer.episodes, "episodes": args.episodes}
for starts, env in (("fixed", fixed_env), ("random", random_env)):
    for eps in (0.0, args.eps):
        trainer.low.act = noisy("low", eps, 8)
        if trainer.hierarchical:
            trainer.high.act = noisy("high", eps, trainer.n_nodes)
        trainer.eval_env = env
        row = trainer.evaluate()
        res[f"{starts}_eps{eps:g}"] = {
            k: round(float(row[k]), 3) for k in ("success", "reward", "length")
        }
        if starts == "random":
            res[f"{starts}_eps{eps:g}"]["by_start"] = success_grid(trainer.last_episodes)
            res[f"{starts}_eps{eps:g}"]["by_distance"] = route_values(trainer.last_episodes)
print(json.dumps(res, indent=1))
