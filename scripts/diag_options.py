"""Diagnostic (issue 5): how a trained hierarchical agent's options end, by (start node, subgoal).

Loads the latest checkpoint of a hierarchical agent (``experiment=paper stage=navigate`` with the
given overrides, or ``--agent-dir``) and runs it greedily (both levels) on ``--robots`` robots
from random free poses for ``--steps`` env steps; a robot whose episode ends starts again at a
random pose. Every option that ends is counted by its start node and subgoal (Figure 7's
numbering, from 1), by where it started (west or east of ``--split-x``), and by how it ended:
the subgoal was reached, a collision, a time-out (``agent.option_steps``), the target, or
another end of the episode (its step limit). A subgoal that the low level cannot reach within
the option's limit shows up as a row of time-outs; a high level that keeps picking it, as a
large count.

    python scripts/diag_options.py [--agent-dir outputs/cache/agents/<name>] [--steps 1500] \\
        agent=hrl_her agent.neighbour_subgoals=true agent.no_return=true ...
"""

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path

import torch

from navhrl.cli import compose_config
from navhrl.collectors.options import OptionTracker
from navhrl.stages.navigate import load_trained

OUTCOMES = ("reached", "collision", "timeout", "target", "other")

p = argparse.ArgumentParser()
p.add_argument("--agent-dir", type=Path, default=None)  # a run's agent folder
p.add_argument("--robots", type=int, default=256)  # robots in parallel
p.add_argument("--steps", type=int, default=1500)  # env steps of every robot
p.add_argument("--split-x", type=float, default=20.0)  # west / east of this x
p.add_argument("--rows", type=int, default=40)  # (start, subgoal) rows printed, most frequent
p.add_argument("--seed", type=int, default=30_000)  # start poses (offset from cfg.seed)
args, overrides = p.parse_known_args()
cfg = compose_config(["experiment=paper", "progress=false", *overrides])
torch.set_num_threads(1)
trainer, setup, ckpt = load_trained(cfg, args.agent_dir)
if not trainer.hierarchical:
    raise SystemExit(f"{ckpt} is a flat agent: it has no options")
n = args.robots
env = setup["make_env"](n, "random", cfg.seed + args.seed)
obs = env.reset()
tracker = OptionTracker(
    n, trainer.n_cells, trainer.cfg.gamma, trainer.device, trainer.smdp, trainer.per_decision
)
repeat = trainer._action_repeat(n)
counts: dict[tuple[int, int, str], Counter] = defaultdict(Counter)
start_x = obs["pose"][:, 0].clone()
for _ in range(args.steps):
    begins = ~tracker.active  # options that start this step, at this pose
    start_x = torch.where(begins, obs["pose"][:, 0], start_x)
    info, obs = trainer._step(env, obs, tracker, False, repeat)
    outcome = torch.full((n,), OUTCOMES.index("other"), dtype=torch.long)
    for name, mask in (
        ("target", info["at_target"]),
        ("timeout", info["failed"]),
        ("collision", info["collided"]),
        ("reached", info["reached"]),
    ):  # later ones win: a reached subgoal is a success whatever else happened
        outcome = torch.where(mask.cpu(), OUTCOMES.index(name), outcome)
    for i in info["option_end"].nonzero()[:, 0].tolist():
        side = "west" if float(start_x[i]) < args.split_x else "east"
        key = (int(info["start"][i]) + 1, int(info["goal"][i]) + 1, side)
        counts[key][OUTCOMES[int(outcome[i])]] += 1


def shares(c: Counter) -> dict:
    total = sum(c.values())
    return {"options": total, **{k: round(c[k] / total, 3) for k in OUTCOMES}}


res = {"checkpoint": str(ckpt), "episodes_trained": trainer.episodes}
for side in ("west", "east"):
    total = Counter()
    for (_, _, s), c in counts.items():
        if s == side:
            total.update(c)
    res[f"{side} of x = {args.split_x:g}"] = shares(total) if total else None
rows = sorted(counts.items(), key=lambda kv: -sum(kv[1].values()))[: args.rows]
res["by_start_subgoal"] = [
    f"{s:2d} -> {g:2d} {side}: {sum(c.values()):5d} options, "
    + ", ".join(f"{k} {v:.2f}" for k, v in shares(c).items() if k != "options")
    for (s, g, side), c in rows
]
print(json.dumps(res, indent=1))
