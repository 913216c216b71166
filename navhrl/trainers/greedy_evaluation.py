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

from navhrl.trainers.best_policy import copy_weights
from navhrl.trainers.evaluation import (
    EpisodeTally,
    count_options,
    new_option_counts,
    option_statistics,
    success_ratio,
)
from navhrl.trainers.options import OptionTracker
from navhrl.trainers.trainer_state import base_env, select_obs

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

    @property
    def eval_seed(self) -> int:
        """The seed of the fixed-start evaluations' start headings."""
        return self.cfg.seed + 10_000

    @property
    def validation_seed(self) -> int:
        """The seed of the validation starts: neither the fixed-start evaluations'
        (``seed + 10000``) nor the final evaluation's (``seed + 20000``)."""
        return self.cfg.seed + 30_000

    def keep_best_policy(self) -> dict[str, Any]:
        """Load the best validated policy (:attr:`best`) into the networks, to be evaluated
        as the run's result; return its evaluation (episode, validation success and reward).
        Without validation (``validation_episodes = 0``) the networks stay the last ones."""
        if self.validation_env is None:
            return {"episode": self.episodes, "success": None, "reward": None}
        self.goal_visits = self.best.restore(self._policy_nets())
        return self.best.summary()

    def _evaluation_request(self) -> dict[str, Any]:
        """An evaluation of the current policy: what it needs (``request``: counts, weights,
        the target's node counts; copies) and what its row records beside it, taken now
        (learning and training statistics, Table 1's subgoals; the training counters restart)."""
        weights = {name: copy_weights(net) for name, net in self._policy_nets().items()}
        request = {
            "episode": self.episodes,
            "env_steps": self.env_steps,
            "weights": weights,
            "goal_visits": self.goal_visits.clone(),
        }
        subgoals = self.subgoals() if self.hierarchical and self.node_cells is not None else None
        self.next_eval = self.episodes - self.episodes % self.cfg.eval_every + self.cfg.eval_every
        return {
            "request": request,
            "learning": self._learning_statistics(),
            "training": self._training_statistics(),
            "subgoals": subgoals,
        }

    @torch.no_grad()
    def _evaluation_result(self, request: dict[str, Any]) -> dict[str, Any]:
        """The greedy episodes of a request (:meth:`_evaluation_request`), run as of it: its
        weights, node counts and counts in the trainer meanwhile, the trainer's own put back
        after. Each evaluation's figures, the fixed start's trajectory and episodes, the
        seconds it took."""
        start = time.perf_counter()
        nets = self._policy_nets()
        own = {name: copy_weights(net) for name, net in nets.items()}
        counts = (self.goal_visits.clone(), self.episodes, self.env_steps)
        try:
            for name, net in nets.items():
                net.load_state_dict(request["weights"][name])
            self.goal_visits = request["goal_visits"].clone()
            self.episodes, self.env_steps = request["episode"], request["env_steps"]
            if self.validation_env is None:
                obs = _reset(self.eval_env, self.eval_seed)
                size = [int(self.eval_env.batch_size[0])]
                parts = self._greedy_episodes(self.eval_env, obs, size, True)
            else:
                parts = self._validated_episodes()
        finally:
            for name, net in nets.items():
                net.load_state_dict(own[name])
            self.goal_visits, self.episodes, self.env_steps = counts
        return {
            "parts": parts,
            "last_trajectory": self.last_trajectory,
            "last_episodes": self.last_episodes,
            "seconds": time.perf_counter() - start,
        }

    def _record_evaluation(
        self, pending: dict[str, Any], result: dict[str, Any], on_eval, bar
    ) -> None:
        """Append an evaluation's row to the learning curve (the fixed start's figures, the
        statistics taken with the request, the validation's success and reward), offer its
        policy to :attr:`best`, record Table 1's column, report the row (``bar``, ``on_eval``)."""
        request = pending["request"]
        rows = [
            {
                "episode": request["episode"],
                "env_steps": request["env_steps"],
                **figures,
                **pending["learning"],
                **options,
            }
            for figures, options in result["parts"]
        ]
        row = {**rows[0], **pending["training"]}
        if len(rows) > 1:
            val = rows[1]
            self.best.offer(
                request["episode"],
                val["success"],
                val["reward"],
                request["weights"],
                request["goal_visits"],
            )
            row.update({"val_success": val["success"], "val_reward": val["reward"]})
        self.history.append(row)
        if pending["subgoals"] is not None:
            column = {"episode": request["episode"], "subgoals": pending["subgoals"]}
            self.subgoal_table.append(column)
        self.last_trajectory = result["last_trajectory"]
        self.last_episodes = result["last_episodes"]
        self.timings["eval"] += result["seconds"]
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
        start = time.perf_counter()
        env = self.eval_env if env is None else env
        obs = _reset(env, self.eval_seed if seed is None else int(seed))
        parts = self._greedy_episodes(env, obs, [int(env.batch_size[0])], once_per_start)
        self.timings["eval"] += time.perf_counter() - start
        return self._row(*parts[0])

    def _row(self, figures: dict[str, float], options: dict[str, float]) -> dict[str, Any]:
        """A learning-curve row of an evaluation's figures at the current state."""
        return {
            "episode": self.episodes,
            "env_steps": self.env_steps,
            **figures,
            **self._learning_statistics(),
            **options,
        }

    @torch.no_grad()
    def _validated_episodes(self) -> list[tuple[dict[str, float], dict[str, float]]]:
        """:meth:`_greedy_episodes` of the fixed start and of the validation starts, the two
        batches stepped as one (:attr:`joint_eval_env`, the robots of both in its poses): each
        robot's episode is the one it has in its own env, at the cost of one loop instead of
        two."""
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
        obs = torch.cat([select_obs(fixed), select_obs(val)])
        sizes = [fixed.shape[0], val.shape[0]]
        return self._greedy_episodes(self.joint_eval_env, obs, sizes, True)

    def _greedy_episodes(
        self, env: EnvBase, obs: TensorDictBase, sizes: list[int], once_per_start: bool
    ) -> list[tuple[dict[str, float], dict[str, float]]]:
        """Greedy episodes of the robots of ``env`` from ``obs``, in consecutive groups of
        ``sizes`` robots: each group's figures (reward, success, length; :meth:`evaluate`) and
        option statistics; the first group's trajectory and episodes are kept."""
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
        return [
            (tally.summary(), option_statistics("eval", counts))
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
