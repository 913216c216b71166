"""The training loop of the navigation agents (Algorithm 1), batched over robots, resumable.

:class:`NavigationTrainer` trains either the hierarchical agent (``kind="hrl"``: H_DQN picks a
PC-GWR node as subgoal, L_DQN moves towards it, Section 4.3) or the flat D-DQN baseline
(``kind="ddqn"``: one Q-network from place cells to the 8 actions, extrinsic rewards only) with
one loop. Each iteration steps all ``B`` robots of the training env once:

1. robots without an option get a subgoal ``g`` from H_DQN (epsilon-greedy; ``eps_H = 1`` during
   phase 1) and their option starts in ``s_0`` (:class:`OptionTracker`);
2. L_DQN picks an action for ``(s, g)`` (epsilon-greedy), the env steps;
3. the low-level transition ``({s, g}, a, r^i, {s', g})`` goes to ``D_L`` (terminal when ``g`` is
   reached, on a collision, or at the target), the extrinsic reward ``r^e`` is added to the
   option's return; options that end store ``(s_0, g, R, s_M, M)`` in ``D_H``;
4. the learners run their mini-batch updates (:class:`DoubleDQN`; the high level only in phase 2);
5. robots whose episode ended (target, collision, ``max_steps``) are reset by the env and the
   epsilon schedules advance by the number of finished episodes.

Two-phase training (Section 5.4.1): during the first ``phase1_episodes`` only the low level
learns, subgoals are uniformly random and an option lasts at most ``phase1_option_steps``; then
both levels learn with options of up to ``option_steps`` (100).

The agent knows only what the robot perceives (place cells and their PC-GWR node) and the env's
reward, collision and termination signals: an episode that terminates without a collision has
reached the target. With ``target_subgoal`` it learns the target's node from experience, as the
node it was in whenever it got there (:attr:`target_node`); the true pose that the env reports
for analysis (``pose``, Figure 10's trajectory) never reaches a network or the option logic.

Every ``eval_every`` finished training episodes (and before training) :meth:`evaluate`
(:mod:`navhrl.trainers.greedy_evaluation`) runs the greedy policy (epsilon 0 at both levels) from
the fixed start in a separate env and appends a row to :attr:`history`; every
``checkpoint_every`` episodes :meth:`save` (:mod:`navhrl.trainers.trainer_state`) writes
everything needed to continue the same run: networks, target networks, optimisers, replay
memories, epsilon and counters, the in-flight episodes and options, the env state and the random
generators. Where a core is free the evaluations run in a forked process beside training
(:mod:`navhrl.trainers.background_evaluation`); with ``pipelined_learning`` the learners do
(:mod:`navhrl.trainers.pipelined_learning`).
"""

from __future__ import annotations

import copy
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from tqdm.auto import tqdm

from navhrl.config import AgentConfig
from navhrl.envs.motion import COMPASS_NAMES
from navhrl.modules.local_code import LocalCode
from navhrl.modules.qnets import H_DQN, L_DQN, FlatDQN
from navhrl.trainers.action_repeat import ActionRepeat
from navhrl.trainers.agent_step import AgentStep, low_transitions
from navhrl.trainers.background_evaluation import EvaluationRunner
from navhrl.trainers.best_policy import BestPolicy
from navhrl.trainers.evaluation import count_options, new_option_counts
from navhrl.trainers.forked_worker import can_fork, cores_for
from navhrl.trainers.greedy_evaluation import GreedyEvaluation
from navhrl.trainers.hindsight import RecentSteps, relabel_decisions
from navhrl.trainers.learner import input_noise, learner_for
from navhrl.trainers.no_reverse import LastMoves, allowed_after
from navhrl.trainers.options import OptionTracker, Rewards
from navhrl.trainers.pipelined_learning import LearnerProcess, PipelinedLearning
from navhrl.trainers.subgoals import SubgoalRules
from navhrl.trainers.trainer_state import TrainerCheckpoints

__all__ = ["NavigationTrainer", "latest_checkpoint"]

log = logging.getLogger(__name__)


#: ``make_env(batch_size, start_mode, seed) -> env`` whose observations carry ``place_cells``,
#: ``pc_node``, ``collided`` and ``pose`` (a ``TransformedEnv`` of :class:`NavigationEnv` with
#: the encoder and map transforms, or with the pose-grid cache in the encoder's place).
EnvFactory = Callable[[int, str, int], EnvBase]


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The newest intact checkpoint under ``folder`` (``latest.json``, verified; else the newest
    intact earlier one, logged), or ``None``: :func:`navhrl.checkpoints.latest_checkpoint`."""
    from navhrl.checkpoints import latest_checkpoint as newest_intact

    return newest_intact(folder)


class NavigationTrainer(GreedyEvaluation, PipelinedLearning, TrainerCheckpoints):
    """Train and evaluate a navigation agent (hierarchical or flat) on place-cell states.

    Args:
        cfg: the ``agent`` config (:class:`AgentConfig`).
        make_env: builds the training env (``cfg.envs`` robots, ``"random"`` starts) and the
            evaluation env (``cfg.eval_episodes`` robots, ``"fixed"`` start).
        n_cells: number of place cells (state size).
        n_nodes: number of PC-GWR nodes (subgoals).
        node_cells: ``[n_nodes, n_cells]`` a typical place-cell vector of each node (the mean
            of the exploration frames it wins, with ``agent.place_filter`` of the filter's
            output along them, :func:`navhrl.stages.navigate_analysis.node_mean_cells`): the
            states at which Table 1 reads H_DQN's subgoal choice.
        cell_stats: ``(mean, std)`` of the place cells for the networks' input standardisation
            (used when ``cfg.normalize_inputs``; clipped to ``cfg.input_clip`` std): over the
            exploration frames, what the robot has seen.
        device: device of the networks and replay memories.
        progress: show a tqdm progress bar.
        subgoal_edges: ``[E, 2]`` edges of the PC-GWR (with ``cfg.neighbour_subgoals``).
        local_code: the networks' input layer with ``cfg.input_code == "local"``
            (:meth:`navhrl.modules.local_code.LocalCode.fit` on the exploration frames' cells);
            each network gets its own copy.

    The agent's rules (``mask_current_node``, ``hindsight``, ``action_repeat``, ...) are
    ``cfg``'s fields, documented once, in :class:`navhrl.config.AgentConfig`.
    """

    def __init__(
        self,
        cfg: AgentConfig,
        make_env: EnvFactory,
        n_cells: int,
        n_nodes: int,
        node_cells: torch.Tensor | None = None,
        cell_stats: tuple[torch.Tensor, torch.Tensor] | None = None,
        device: torch.device | str = "cpu",
        progress: bool = False,
        subgoal_edges: torch.Tensor | None = None,
        local_code: LocalCode | None = None,
    ) -> None:
        if cfg.kind not in ("hrl", "ddqn"):
            raise ValueError(f"agent.kind must be 'hrl' or 'ddqn', got {cfg.kind!r}")
        self.cfg, self.device, self.progress = cfg, torch.device(device), progress
        if cfg.pipelined_learning and not can_fork(self.device):
            raise ValueError(
                f"agent.pipelined_learning=true needs a CPU trainer on Linux (fork), got device "
                f"{self.device} on {sys.platform}: set agent.pipelined_learning=false"
            )
        #: the learners in a forked process while :meth:`train` runs (``pipelined_learning``)
        self._learner_process: LearnerProcess | None = None
        self.hierarchical = cfg.kind == "hrl"
        self.n_cells, self.n_nodes, self.n_actions = int(n_cells), int(n_nodes), len(COMPASS_NAMES)
        self._set_rules(cfg, subgoal_edges)
        self._set_repeats(int(cfg.action_repeat), cfg.discount_unit, cfg.option_unit)
        self._build_learners(cfg, cell_stats, local_code)
        self.step_logic = AgentStep(
            self.low, self.high, self.subgoal_rules, self.rewards, self.n_nodes,
            cfg.option_steps, cfg.phase1_option_steps, self.mask_current_node,
            self.timeout_ends_episode, self.change_per_option, self.options_in_decisions,
        )  # fmt: skip
        self.node_cells = None if node_cells is None else node_cells.float().to(self.device)
        self._build_envs(cfg, make_env)
        self.tracker = OptionTracker(
            cfg.envs, self.n_cells, cfg.gamma, self.device, self.smdp, self.per_decision
        )
        self.repeat = self._action_repeat(cfg.envs)
        self.moves = self._last_moves(cfg.envs)
        self.recent = (
            RecentSteps(cfg.envs, self.hindsight, self.n_cells, self.device)
            if self.hindsight
            else None
        )
        self.episodes = 0  # finished training episodes
        self.env_steps = 0
        self.history: list[dict[str, Any]] = []
        self.subgoal_table: list[dict[str, Any]] = []
        self.last_trajectory: dict[str, list] = {}
        #: the last evaluation per episode: start poses ``[n, 3]``, success, length, and the
        #: ``gamma^t``-discounted sums of the env's rewards and of the PC-GWR node changes
        self.last_episodes: dict[str, torch.Tensor] = {}
        self.next_eval = 0
        self.next_checkpoint = cfg.checkpoint_every
        self._obs: TensorDictBase | None = None
        zeros = torch.zeros(cfg.envs, device=self.device)
        self._ep_return, self._ep_length = zeros.clone(), zeros.clone().long()
        self.train_returns: list[float] = []
        self.timings = {"act_env": 0.0, "learn": 0.0, "eval": 0.0, "checkpoint": 0.0}
        self._global_rng_seeded = False
        self._options = new_option_counts()  # training options since the last evaluation
        #: the evaluations of the current :meth:`train` call
        self._evaluations: EvaluationRunner | None = None
        #: an evaluation a loaded checkpoint held in flight: :meth:`train` runs it first
        self.resumed_evaluation: dict[str, Any] | None = None
        # training episodes since the last evaluation: ended, ended at the target
        self._episodes_ended = {"ended": 0, "at_target": 0}

    def _set_rules(self, cfg: AgentConfig, subgoal_edges: torch.Tensor | None) -> None:
        """Check and keep the agent's option and subgoal rules (the class docstring)."""
        hrl = self.hierarchical
        self.smdp = bool(cfg.smdp)
        self.mask_current_node = bool(cfg.mask_current_node) and hrl
        self.timeout_ends_episode = bool(cfg.timeout_ends_episode)
        self.hindsight = int(cfg.hindsight) if hrl else 0
        target_subgoal = bool(cfg.target_subgoal) and hrl
        if target_subgoal and cfg.target_entry and self.hindsight > 1:
            raise ValueError(f"target_entry works with hindsight 0 or 1, got {self.hindsight}")
        use_edges = cfg.neighbour_subgoals and hrl
        if use_edges and subgoal_edges is None:
            raise ValueError("agent.neighbour_subgoals needs the map's edges (subgoal_edges)")
        if use_edges and not self.mask_current_node:
            raise ValueError(
                "subgoal_edges restricts H_DQN's choice by its mask: set mask_current_node=True"
            )
        no_return = bool(cfg.no_return) and hrl
        if no_return and not self.mask_current_node:
            raise ValueError(
                "no_return restricts H_DQN's choice by its mask: set mask_current_node"
            )
        self.subgoal_rules = SubgoalRules(
            self.n_nodes, self.device, subgoal_edges if use_edges else None, no_return,
            target_subgoal, bool(cfg.target_entry),
        )  # fmt: skip
        if cfg.node_change_per not in ("step", "option"):
            raise ValueError(
                f"node_change_per must be 'step' or 'option', got {cfg.node_change_per!r}"
            )
        self.change_per_option = cfg.node_change_per == "option" and hrl
        self.no_reverse = bool(cfg.no_reverse)
        self.rewards = Rewards(
            **{k: getattr(cfg.rewards, k) for k in ("node_change", "subgoal", "collision", "step")}
        )

    def _build_learners(
        self,
        cfg: AgentConfig,
        cell_stats: tuple[torch.Tensor, torch.Tensor] | None,
        local_code: LocalCode | None,
    ) -> None:
        """The Q-networks (seeded by ``cfg.seed``; inputs standardised by ``cell_stats``, or
        through ``local_code``) and their Double-DQN learners."""
        if cfg.input_code not in ("cells", "local"):
            raise ValueError(f"agent.input_code must be 'cells' or 'local', got {cfg.input_code}")
        use_code = cfg.input_code == "local"
        if use_code and local_code is None:
            raise ValueError(
                "agent.input_code=local needs the local code of the exploration frames' cells "
                "(local_code=LocalCode.fit(...))"
            )

        def code() -> LocalCode | None:
            return copy.deepcopy(local_code) if use_code else None

        torch.manual_seed(cfg.seed)  # network initialisation
        if self.hierarchical:
            high_net = H_DQN(self.n_cells, self.n_nodes, cfg.high.hidden, code())
            low_net = L_DQN(self.n_cells, self.n_nodes, self.n_actions, cfg.low.hidden, code())
        else:
            high_net = None
            low_net = FlatDQN(self.n_cells, self.n_actions, cfg.low.hidden, code())
        if cfg.normalize_inputs and cell_stats is not None and not use_code:
            for net in (high_net, low_net):
                if net is not None:
                    net.norm.set(*cell_stats, clip=cfg.input_clip)
        low_keys = ["place_cells", "subgoal"] if self.hierarchical else ["place_cells"]
        noise = input_noise(cfg, cell_stats)
        low_mask = "action_mask" if self.no_reverse else None
        self.low = learner_for(
            cfg.low, low_net, low_keys, self.n_actions, cfg, self.device, cfg.seed, low_mask, noise
        )
        self.high = None
        if self.hierarchical:
            high_mask = "action_mask" if self.mask_current_node else None
            self.high = learner_for(
                cfg.high, high_net, ["place_cells"], self.n_nodes, cfg, self.device,
                cfg.seed + 1, high_mask, noise,
            )  # fmt: skip

    def _build_envs(self, cfg: AgentConfig, make_env: EnvFactory) -> None:
        """The training env (random starts), the fixed-start evaluation env and the validation
        env (fixed random starts of their own seed; the best policy on them is kept), and one
        env for the robots of both."""
        self.env = make_env(cfg.envs, "random", cfg.seed)
        self.eval_env = make_env(cfg.eval_episodes, "fixed", self.eval_seed)
        if cfg.validation_episodes < 0:
            raise ValueError(f"validation_episodes must be >= 0, got {cfg.validation_episodes}")
        self.validation_env = self.joint_eval_env = None
        if cfg.validation_episodes:
            self.validation_env = make_env(cfg.validation_episodes, "random", self.validation_seed)
            #: both evaluations' robots in one env, stepped together (their poses set each time)
            self.joint_eval_env = make_env(
                cfg.eval_episodes + cfg.validation_episodes, "random", self.validation_seed
            )
        #: the best greedy policy on the validation starts (:mod:`navhrl.trainers.best_policy`)
        self.best = BestPolicy()

    def _set_repeats(self, action_repeat: int, discount_unit: str, option_unit: str) -> None:
        """Check and keep the action repeat, the discount unit and the unit of the option's
        step limit."""
        if action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat}")
        if action_repeat > 1 and self.hindsight > 1:
            raise ValueError(
                f"action_repeat > 1 works with hindsight 0 or 1, got hindsight={self.hindsight}"
            )
        for name, unit in (("discount_unit", discount_unit), ("option_unit", option_unit)):
            if unit not in ("step", "decision"):
                raise ValueError(f"{name} must be 'step' or 'decision', got {unit!r}")
        self.action_repeat = action_repeat
        self.per_decision = discount_unit == "decision" and action_repeat > 1
        self.options_in_decisions = option_unit == "decision" and action_repeat > 1

    # ------------------------------------------------------------------ one step, train or eval
    def _action_repeat(self, batch: int) -> ActionRepeat | None:
        if self.action_repeat == 1:
            return None
        nodes = self.n_nodes if self.hierarchical else None
        return ActionRepeat(
            batch, self.n_cells, self.action_repeat, self.cfg.gamma, nodes, self.device,
            self.per_decision,
        )  # fmt: skip

    @property
    def policy(self) -> TensorDictModuleBase:
        """The agent's acting as a TensorDict module (:mod:`navhrl.agents.policies`; with an
        action repeat followed by :class:`~navhrl.agents.policies.HeldMove`): greedy under
        TorchRL's ``DETERMINISTIC`` exploration type, epsilon-greedy under ``RANDOM``. The
        caller keeps the option's and the move's state from step to step, as :meth:`_step`
        does."""
        if self.action_repeat > 1:
            return self.step_logic.held_policy
        return self.step_logic.policy

    def _policy_nets(self) -> dict[str, torch.nn.Module]:
        nets = {"low": self.low.qnet}
        if self.hierarchical:
            nets["high"] = self.high.qnet
        return nets

    def _last_moves(self, batch: int) -> LastMoves | None:
        return LastMoves(batch, self.n_actions, self.device) if self.no_reverse else None

    @property
    def phase(self) -> int:
        return 1 if self.episodes < self.cfg.phase1_episodes else 2

    @property
    def target_node(self) -> int | None:
        """The target's PC-GWR node as learned (``target_subgoal``): the node most often current
        when a training episode reached the target; ``None`` before the first or without
        ``target_subgoal`` (:attr:`SubgoalRules.target_node`)."""
        return self.subgoal_rules.target_node

    @property
    def goal_visits(self) -> torch.Tensor:
        """How often each node was current when a training episode reached the target."""
        return self.subgoal_rules.goal_visits

    @goal_visits.setter
    def goal_visits(self, visits: torch.Tensor) -> None:
        self.subgoal_rules.goal_visits = visits

    @property
    def target_subgoal(self) -> bool:
        return self.subgoal_rules.target_subgoal

    def _step(
        self,
        env: EnvBase,
        obs: TensorDictBase,
        tracker: OptionTracker,
        explore: bool,
        repeat: ActionRepeat | None = None,
        active: torch.Tensor | None = None,
        moves: LastMoves | None = None,
    ) -> tuple[dict[str, torch.Tensor], TensorDictBase]:
        """One step of every robot (:class:`AgentStep`) in the current phase."""
        return self.step_logic(env, obs, tracker, explore, self.phase, repeat, active, moves)

    # ------------------------------------------------------------------ training
    def _train_step(self) -> None:
        start = time.perf_counter()
        info, self._obs = self._step(
            self.env, self._obs, self.tracker, True, self.repeat, moves=self.moves
        )
        if self.moves is not None:  # the episodes' ends as final (timed-out options included)
            self.moves.record(info["action"], info["done"])
        phase = self.phase
        own = (
            info["decisions"]
            if self.repeat is not None
            else low_transitions(info, self.hierarchical)
        )
        credited = None
        if self.hindsight:  # stored after the robots' own transitions, in the same call
            relabeled = self._hindsight(info)
            own, credited = torch.cat([own, relabeled]), own.shape[0]
        if self.no_reverse:  # the moves allowed at s': all but the reverse of the last one
            own["next", "action_mask"] = allowed_after(own["action"], self.n_actions)
        if self.hierarchical:
            count_options(info, self._options)
        self.subgoal_rules.visit_goal(info["next_node"][info["at_target"]])
        self.env_steps += info["action"].shape[0]
        self._ep_return += info["r_e"]
        self._ep_length += 1
        done = info["done"]
        n_done = int(done.sum())
        if n_done:
            self.train_returns += self._ep_return[done].tolist()
            self._episodes_ended["ended"] += n_done
            self._episodes_ended["at_target"] += int(info["at_target"][done].sum())
            self._ep_return[done] = 0.0
            self._ep_length[done] = 0
            self.episodes += n_done
            self.low.anneal(n_done)
            if self.hierarchical and phase == 2:
                self.high.anneal(n_done)
        mid = time.perf_counter()
        parts = {"low": {"transitions": own, "extend": {"credited": credited}, "learn": True}}
        if self.hierarchical:  # H_DQN's option transitions earn updates in phase 2 only
            high = {"credit": phase == 2}
            parts["high"] = {
                "transitions": info["high"].exclude("pc_node"),
                "extend": high,
                "learn": phase == 2,
            }
        self._learn(parts)
        self.timings["act_env"] += mid - start
        self.timings["learn"] += time.perf_counter() - mid

    def _hindsight(self, info: dict[str, torch.Tensor]) -> TensorDict:
        """This step's low-level transitions relabeled in hindsight (:mod:`.hindsight`): the
        decisions, or with single steps the robots' recent steps, that entered a new node."""
        if self.repeat is not None:
            gamma = 1.0 if self.per_decision else self.cfg.gamma  # within the decision
            return relabel_decisions(info, self.subgoal_rules, self.rewards, gamma)
        return self.recent.relabel(info, self.subgoal_rules, self.rewards)

    def _evaluates_in_background(self) -> bool:
        """``background_evaluation``, where a forked process of the trainer's torch threads
        has a core beside the trainer (with ``pipelined_learning`` it shares the acting
        trainer's, which waits for the learner process most of each step)."""
        ok = self.cfg.background_evaluation and can_fork(self.device) and cores_for(2)
        if self.cfg.background_evaluation and not ok:
            log.info("training-time evaluations inline: no core to spare for a second process")
        return ok

    def _checkpoint_if_due(self, checkpoint_dir: str | Path | None) -> None:
        """At every ``checkpoint_every`` episodes: the learners settled (whether or not a
        checkpoint is written, so that the run does not depend on it) and, with a folder, the
        checkpoint written."""
        if self.episodes < self.next_checkpoint:
            return
        self._settle_learning(whole_state=checkpoint_dir is not None)
        if checkpoint_dir is not None:
            self.save(checkpoint_dir)
        every = self.cfg.checkpoint_every
        self.next_checkpoint = self.episodes - self.episodes % every + every

    def run_steps(self, n: int) -> None:
        """Run ``n`` iterations of the training loop (all robots step once each; acting,
        storing, learning) without evaluations or checkpoints: for benchmarks."""
        if self._obs is None:
            self._obs = self.env.reset()
        with self._learning_beside_acting():
            for _ in range(int(n)):
                self._train_step()

    def train(
        self,
        episodes: int | None = None,
        checkpoint_dir: str | Path | None = None,
        on_eval: Callable[[dict[str, Any]], None] | None = None,
    ) -> list[dict[str, Any]]:
        """Train until ``episodes`` (default ``cfg.episodes``) training episodes have finished,
        evaluating every ``eval_every`` and checkpointing every ``checkpoint_every`` episodes
        (and at the end). Continues from the current state (e.g. after :meth:`load`)."""
        total = int(self.cfg.episodes if episodes is None else episodes)
        if not self._global_rng_seeded:
            torch.manual_seed(self.cfg.seed + 1)  # exploration draws (EGreedyModule)
            self._global_rng_seeded = True
        if self._obs is None:
            self._obs = self.env.reset()
        bar = tqdm(
            total=total,
            initial=min(self.episodes, total),
            desc=f"train {self.cfg.kind}",
            disable=not self.progress,
            unit="ep",
            dynamic_ncols=True,
        )
        evaluations = self._evaluations = EvaluationRunner(
            self, self._evaluates_in_background(), on_eval, bar
        )
        try:
            with self._learning_beside_acting():
                if self.resumed_evaluation is not None:  # in flight when it was checkpointed
                    evaluations.submit(self.resumed_evaluation)
                    self.resumed_evaluation = None
                while True:
                    evaluations.collect()
                    if self.episodes >= self.next_eval:
                        self._settle_learning()
                        evaluations.start()
                    self._checkpoint_if_due(checkpoint_dir)  # with the evaluation in flight
                    if self.episodes >= total:
                        break
                    before = self.episodes
                    self._train_step()
                    bar.update(min(self.episodes, total) - min(before, total))
            evaluations.collect(wait=True)
            evaluations.bar = None
            if not self.history or self.history[-1]["episode"] != self.episodes:
                evaluations.start()
                evaluations.collect(wait=True)
        finally:
            evaluations.close()
            self._evaluations = None
            bar.close()
        if checkpoint_dir is not None:
            self.save(checkpoint_dir)
        return self.history
