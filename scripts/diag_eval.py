"""Diagnostic (issue 5): a trained agent's success beyond the stage's 8 greedy episodes.

Loads the latest checkpoint of a navigation agent (``experiment=paper stage=navigate`` with the
given overrides, or ``--agent-dir``) and runs the stage's evaluation (``evaluate``: episodes in
parallel, one per robot) in four settings: greedy and epsilon-greedy (``--eps``, both levels;
DQN's evaluation uses 0.05, Mnih et al. 2015), each from the fixed start (random compass
headings, a new draw per episode) and from random free poses (as in training). A policy that
succeeds from random starts but not greedily from the fixed start is caught in a deterministic
loop there; one that succeeds with a little noise only is caught in loops in general.

    python scripts/diag_eval.py [--agent-dir outputs/cache/agents/<name>] [--episodes 64] \
        [--eps 0.05] agent=ddqn_fast agent.action_repeat=8 ...
"""

import argparse
import dataclasses
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from navhrl.collectors.navigation import latest_checkpoint
from navhrl.config import register_configs
from navhrl.stages.navigate import agent_config, agent_folder, make_trainer, navigation_setup

p = argparse.ArgumentParser()
p.add_argument("--agent-dir", type=Path, default=None)  # a run's agent folder
p.add_argument("--episodes", type=int, default=64)  # episodes per setting (robots in parallel)
p.add_argument("--eps", type=float, default=0.05)  # epsilon of the noisy settings
p.add_argument("--seed", type=int, default=0)  # start poses, headings and noise
args, overrides = p.parse_known_args()
register_configs()
with initialize_config_dir(
    config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base=None
):
    cfg = compose("config", overrides=["experiment=paper", "progress=false", *overrides])
torch.set_num_threads(1)
folder = args.agent_dir or agent_folder(cfg)  # before eval_episodes changes: it is in the key
agent = dataclasses.replace(agent_config(cfg), eval_episodes=args.episodes)
setup = navigation_setup(cfg)
trainer = make_trainer(cfg, agent, setup, False)
ckpt = latest_checkpoint(folder / "checkpoints")
if ckpt is None:
    raise SystemExit(f"no checkpoint under {folder}")
trainer.load(ckpt)
gen = torch.Generator().manual_seed(args.seed)
greedy = {"low": trainer.low.act, "high": trainer.high.act if trainer.hierarchical else None}


def noisy(level: str, eps: float, n_choices: int):
    """``level``'s greedy choice, replaced by a uniform one with probability ``eps`` (for the
    high level: among the subgoals its mask allows)."""

    def act(td, explore):
        a = greedy[level](td, False)
        flip = torch.rand(a.shape, generator=gen) < eps
        if level == "high" and "action_mask" in td.keys():
            pick = torch.multinomial(td["action_mask"].float().cpu(), 1, generator=gen)
            other = pick.reshape(a.shape).to(a.device)
        else:
            other = torch.randint(n_choices, a.shape, generator=gen).to(a.device)
        return torch.where(flip.to(a.device), other, a)

    return act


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
print(json.dumps(res, indent=1))
