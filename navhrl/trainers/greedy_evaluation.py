"""The navigation trainer's greedy evaluations (Section 5.4.2): the fixed-start evaluation and
the validation behind every row of the learning curve, the learning and training statistics
beside them, and Table 1's subgoal choices.

:class:`GreedyEvaluation` is a part of :class:`navhrl.trainers.navigation.NavigationTrainer`
(mixed into it); it reads the trainer's learners, envs and step function and writes its records
(``history``, ``subgoal_table``, ``last_trajectory``, ``last_episodes``).
"""

from __future__ import annotations

import time
from typing import Any

import torch
from torchrl.envs import EnvBase

from navhrl.trainers.evaluation import (
    EpisodeTally,
    count_options,
    new_option_counts,
    option_statistics,
    success_ratio,
)
from navhrl.trainers.options import OptionTracker

__all__ = ["GreedyEvaluation"]

#: the per-robot entries of a step's ``info`` that the option statistics read
_PER_ROBOT = ("option_end", "goal", "start", "reached")


class GreedyEvaluation:
    """Greedy evaluations of the trainer's policy (epsilon 0 at both levels) and their records."""

    def _evaluate_and_record(self, on_eval, bar) -> None:
        row = self.evaluate()
        row.update(self._training_statistics())
        if self.validation_env is not None:
            row.update(self._validate())
        self.history.append(row)
        if self.hierarchical and self.node_cells is not None:
            self.subgoal_table.append({"episode": self.episodes, "subgoals": self.subgoals()})
        self.next_eval = self.episodes - self.episodes % self.cfg.eval_every + self.cfg.eval_every
        if bar is not None:
            bar.set_postfix(
                reward=f"{row['reward']:.2f}",
                success=f"{row['success']:.2f}",
                eps=f"{row['eps_low']:.2f}",
            )
        if on_eval is not None:
            on_eval(row)

    def _validate(self) -> dict[str, float]:
        """Greedy episodes from the validation starts; offer the policy to :attr:`best`."""
        kept = (self.last_trajectory, self.last_episodes)
        val = self.evaluate(self.validation_env, seed=self.validation_seed)
        self.last_trajectory, self.last_episodes = kept
        self.best.offer(
            self.episodes, val["success"], val["reward"], self._policy_nets(), self.goal_visits
        )
        return {"val_success": val["success"], "val_reward": val["reward"]}

    @torch.no_grad()
    def evaluate(
        self, env: EnvBase | None = None, seed: int | None = None, once_per_start: bool = True
    ) -> dict[str, Any]:
        """Greedy episodes, one per robot of ``env`` (default: the evaluation env, the fixed
        start, the same start headings at every evaluation; another env, e.g. the live chain or
        random starts, gives the same figures for its starts, seeded by ``seed``): mean
        extrinsic reward, success rate, mean length; robot 0's trajectory is kept in
        :attr:`last_trajectory` (poses, nodes, subgoals), every episode's start pose, success,
        length, collisions, positions (``paths [n, T + 1, 2]``) and discounted returns in
        :attr:`last_episodes`.

        The greedy policy, the env and the chain are deterministic, so robots that start from
        the same pose run the same episode: with ``once_per_start`` only the first of them
        steps and the others get its episode (from the fixed start with compass headings, at
        most 8 robots step). On the live chain "the same" holds up to the encoder's float
        rounding, which on some CPUs depends on how many frames it encodes at once."""
        start = time.perf_counter()
        env = self.eval_env if env is None else env
        n = int(env.batch_size[0])
        env.set_seed(self.cfg.seed + 10_000 if seed is None else int(seed))
        obs = env.reset()
        tracker = OptionTracker(
            n, self.n_cells, self.cfg.gamma, self.device, self.smdp, self.per_decision
        )
        repeat, moves = self._action_repeat(n), self._last_moves(n)
        tally = EpisodeTally(
            obs["pose"], obs["pc_node"], self.cfg.gamma, self.per_decision, once_per_start
        )
        options = new_option_counts()
        while tally.running:
            active = tally.active
            info, obs = self._step(env, obs, tracker, False, repeat, active.clone(), moves)
            if moves is not None:
                moves.record(info["action"], info["done"])
            if self.hierarchical:
                per_robot = {k: v[active] for k, v in info.items() if k in _PER_ROBOT}
                count_options(per_robot, options, tally.copies[active])
            tally.add(info, info["decision_end"] if repeat is not None else None)
        self.last_trajectory = tally.trajectory
        self.last_episodes = tally.episodes()
        self.timings["eval"] += time.perf_counter() - start
        return {
            "episode": self.episodes,
            "env_steps": self.env_steps,
            **tally.summary(),
            **self._learning_statistics(),
            **option_statistics("eval", options),
        }

    def _learning_statistics(self) -> dict[str, float]:
        """Epsilon and last loss of each level, and the mean return of the last 100 training
        episodes (NaN where there is none)."""
        recent = self.train_returns[-100:]
        return {
            "eps_low": self.low.epsilon,
            "eps_high": self.high.epsilon if self.hierarchical else float("nan"),
            "train_return": sum(recent) / len(recent) if recent else float("nan"),
            "loss_low": self.low.last_loss,
            "loss_high": self.high.last_loss if self.hierarchical else float("nan"),
        }

    def _training_statistics(self) -> dict[str, Any]:
        """The training episodes from random starts since the previous evaluation (NaN before
        the first): how many ended, the fraction that reached the target, and their option
        statistics; the counters start again."""
        ended = self._episodes_ended
        row = {
            "train_episodes": ended["ended"],
            "train_success": success_ratio(ended["at_target"], ended["ended"]),
            **option_statistics("train", self._options),
        }
        self._episodes_ended = dict.fromkeys(ended, 0)
        self._options = new_option_counts()
        return row

    @torch.no_grad()
    def subgoals(self) -> list[int]:
        """H_DQN's greedy subgoal at each PC-GWR node, read at the node's typical place cells
        (``node_cells``; Table 1); ``-1`` for a node without them (NaN)."""
        if not self.hierarchical or self.node_cells is None:
            return []
        known = ~self.node_cells.isnan().any(-1)
        q = self.high.qnet(torch.nan_to_num(self.node_cells))
        if self.mask_current_node:  # node k's typical cells are a state in node k
            nodes = torch.arange(self.n_nodes, device=q.device)
            q = q.masked_fill(~self.subgoal_rules.mask(nodes), -torch.inf)
        return torch.where(known, q.argmax(-1), -1).tolist()
