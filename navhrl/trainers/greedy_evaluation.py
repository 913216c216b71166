"""The navigation trainer's greedy evaluations (Section 5.4.2): the fixed-start evaluation and
the validation behind every row of the learning curve, the learning and training statistics
beside them, and Table 1's subgoal choices.

:class:`GreedyEvaluation` is a part of :class:`navhrl.trainers.navigation.NavigationTrainer`
(mixed into it); it reads the trainer's learners, envs and step function and writes its records
(``history``, ``subgoal_table``, ``last_trajectory``, ``last_episodes``).
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from navhrl.trainers.evaluation import (
    EpisodeTally,
    count_options,
    new_option_counts,
    option_statistics,
    success_ratio,
)
from navhrl.trainers.options import OptionTracker
from navhrl.trainers.trainer_state import OBS_KEYS, base_env

__all__ = ["GreedyEvaluation"]

#: the per-robot entries of a step's ``info`` that the option statistics read
_PER_ROBOT = ("option_end", "goal", "start", "reached")
#: ... and those that an :class:`EpisodeTally` reads
_TALLIED = ("pose", "next_node", "r_e", "env_reward", "node_changed", "at_target", "collided",
            "done")  # fmt: skip


def _reset(env: EnvBase, seed: int) -> TensorDictBase:
    """``env`` reset with its start generator seeded by ``seed``."""
    env.set_seed(seed)
    return env.reset()


class GreedyEvaluation:
    """Greedy evaluations of the trainer's policy (epsilon 0 at both levels) and their records."""

    def _evaluate_and_record(self, on_eval, bar) -> None:
        if self.validation_env is None:
            row, val = self.evaluate(), None
        else:
            row, val = self._evaluate_with_validation()
        row.update(self._training_statistics())
        if val is not None:
            self.best.offer(
                self.episodes, val["success"], val["reward"], self._policy_nets(), self.goal_visits
            )
            row.update({"val_success": val["success"], "val_reward": val["reward"]})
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
        env = self.eval_env if env is None else env
        obs = _reset(env, self.eval_seed if seed is None else int(seed))
        return self._greedy_episodes(env, obs, [int(env.batch_size[0])], once_per_start)[0]

    @torch.no_grad()
    def _evaluate_with_validation(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """:meth:`evaluate` of the fixed start and of the validation starts, the two batches
        stepped as one (:attr:`joint_eval_env`, the robots of both in its poses): each robot's
        episode is the one it has in its own env, at the cost of one loop instead of two."""
        fixed = _reset(self.eval_env, self.eval_seed)
        val = _reset(self.validation_env, self.validation_seed)
        parts = [base_env(self.eval_env).get_state(), base_env(self.validation_env).get_state()]
        joint = base_env(self.joint_eval_env)
        joint.set_state(
            {
                **{k: torch.cat([p[k] for p in parts]) for k in ("pos", "heading", "steps")},
                "rng": joint.rng.get_state(),
            }
        )
        obs = torch.cat([fixed.select(*OBS_KEYS), val.select(*OBS_KEYS)])
        sizes = [fixed.shape[0], val.shape[0]]
        fixed_row, val_row = self._greedy_episodes(self.joint_eval_env, obs, sizes, True)
        return fixed_row, val_row

    def _greedy_episodes(
        self, env: EnvBase, obs: TensorDictBase, sizes: list[int], once_per_start: bool
    ) -> list[dict[str, Any]]:
        """Greedy episodes of the robots of ``env`` from ``obs``, in consecutive groups of
        ``sizes`` robots: each group's figures (:meth:`evaluate`); the first group's trajectory
        and episodes are kept."""
        start = time.perf_counter()
        n = sum(sizes)
        tracker = OptionTracker(
            n, self.n_cells, self.cfg.gamma, self.device, self.smdp, self.per_decision
        )
        repeat, moves = self._action_repeat(n), self._last_moves(n)
        bounds = list(itertools.pairwise(itertools.accumulate([0, *sizes])))
        tallies = [
            EpisodeTally(
                obs["pose"][a:b],
                obs["pc_node"][a:b],
                self.cfg.gamma,
                self.per_decision,
                once_per_start,
            )
            for a, b in bounds
        ]
        options = [new_option_counts() for _ in sizes]
        while any(t.running for t in tallies):
            active = torch.cat([t.active for t in tallies])
            info, obs = self._step(env, obs, tracker, False, repeat, active, moves)
            if moves is not None:
                moves.record(info["action"], info["done"])
            decided = info["decision_end"] if repeat is not None else None
            for (a, b), tally, counts in zip(bounds, tallies, options, strict=True):
                group = {k: v[a:b] for k, v in info.items() if k in _PER_ROBOT + _TALLIED}
                if self.hierarchical:
                    running = tally.active
                    per_robot = {k: v[running] for k, v in group.items() if k in _PER_ROBOT}
                    count_options(per_robot, counts, tally.copies[running])
                tally.add(group, None if decided is None else decided[a:b])
        self.last_trajectory = tallies[0].trajectory
        self.last_episodes = tallies[0].episodes()
        self.timings["eval"] += time.perf_counter() - start
        return [
            {
                "episode": self.episodes,
                "env_steps": self.env_steps,
                **tally.summary(),
                **self._learning_statistics(),
                **option_statistics("eval", counts),
            }
            for tally, counts in zip(tallies, options, strict=True)
        ]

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
        the first): how many ended, the fraction that reached the target, their option
        statistics, and the target's node as learned so far (1-based, 0: not known yet); the
        counters start again."""
        ended = self._episodes_ended
        target = self.target_node if self.hierarchical else None
        row = {
            "train_episodes": ended["ended"],
            "train_success": success_ratio(ended["at_target"], ended["ended"]),
            **option_statistics("train", self._options),
            "target_node": 0 if target is None else target + 1,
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
