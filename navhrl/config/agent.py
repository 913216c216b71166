"""The navigation agent and its training run (``agent`` group; Sections 4.3 and 5.4)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from navhrl.choices import (
    AgentKind,
    Encoding,
    InputCode,
    LossFunction,
    NodeChangePer,
    RepeatUnit,
)

__all__ = ["AgentConfig", "AgentRewardsConfig", "LevelConfig"]


@dataclass
class LevelConfig:
    """One Double-DQN learner (a level of the hierarchical agent, or the flat baseline; Eq. 6-7).
    :class:`AgentConfig` sets each level's values: these are what a level it leaves unset gets."""

    #: hidden layer sizes of the MLP (Figure 8b's are not in the text)
    hidden: list[int] = field(default_factory=lambda: [128, 128])
    #: Adam learning rate
    lr: float = 1e-4
    #: replay memory capacity
    buffer_size: int = 8000
    #: mini-batch size (paper: 32)
    batch_size: int = 32
    #: C: the target network is copied every C + 1 optimiser steps (not given)
    target_update: int = 1000
    #: epsilon-greedy from 1 ... (paper)
    eps_init: float = 1.0
    #: ... to 0.1 (paper)
    eps_end: float = 0.1
    #: ... over this many training episodes, counted from phase 2
    eps_anneal_episodes: int = 40000
    #: mini-batch updates per stored transition (Algorithm 1: 1)
    updates_per_transition: float = 1.0
    #: transitions in the memory before the first update
    warmup: int = 32
    #: updates_per_transition and target_update times this: a schedule knob that keeps a
    #: preset's samples per target copy (experiment=laptop gives the low level a quarter)
    update_scale: float = 1.0


@dataclass
class AgentRewardsConfig:
    """The agent's rewards on top of the env's (Section 5.4.1)."""

    #: extrinsic, per high-level state change (PC-GWR node change)
    node_change: float = -0.05
    #: intrinsic, the subgoal node is reached
    subgoal: float = 0.2
    #: intrinsic, collision
    collision: float = -1.0
    #: intrinsic, every other step
    step: float = -0.01


@dataclass
class AgentConfig:
    """The navigation agent and its training run (``agent`` group; Section 4.3 / 5.4, Algorithm
    1). The defaults are ``agent=hrl``, the hierarchical agent: H_DQN picks a PC-GWR node as the
    subgoal, L_DQN moves towards it with the 8 compass actions. The paper's networks, learning
    rates, buffers, discount and rewards (+2 at the target, -1 on collision, 1000 steps and step
    0.2 are :class:`~navhrl.config.world.EnvConfig`'s), with the changes that make it reach the
    target; docs/method.md gives each one's reason and measured effect. ``agent=paper`` is the
    paper's recipe as printed, ``agent=ddqn`` the flat baseline.

    The agent's rules, as :class:`navhrl.trainers.navigation.NavigationTrainer` applies them:

        mask_current_node: H_DQN never picks the node the robot is in (greedy, random and in
            the Double-DQN target's ``argmax``). Otherwise that choice is a one-step option with
            ``R = 0`` ("stay"), an absorbing choice of value 0 that a greedy H_DQN whose other
            values are still negative (the target not yet found) repeats for the whole
            episode; Figure 10 too generates a new subgoal on every node change.
        timeout_ends_episode: an option that times out without reaching its subgoal is a
            failure (Section 5.4.1: "the episode terminates without a positive reward. This
            encourages the high-level policy to always select the nearby subgoals"): terminal for
            H_DQN's transition, and outside phase 1 it ends the training episode (the robot
            restarts). A greedy evaluation's episode goes on with a new option until the target,
            a collision or ``max_steps``. L_DQN's transition still bootstraps (a time limit is
            not a state of the option). False: only the option ends.
        hindsight: relabel up to this many of each robot's latest low-level steps with the node
            it has just entered (with a known ``target_node``: the target's node when it
            reached the target, not when it entered that node) as their subgoal (reached on the
            entering step, +0.2 and terminal; -0.01 before), stored in D_L next to the real
            transitions without extra updates (more positive examples for L_DQN; after
            Andrychowicz et al.'s hindsight experience replay). Not in the paper; 0: off.
        target_subgoal: learn the target's PC-GWR node from experience (``target_node``: the
            node most often current when a training episode reached the target; unknown until
            one did). The target is a point (within ``target_radius``) inside that node's region,
            so entering the node does not reach it: once the node is known, an option whose
            subgoal is the target's node ends at the target instead (L_DQN gets the subgoal
            reward there), and H_DQN may pick that node while the robot is in it (the
            current-node mask exempts it). False: every subgoal is reached by
            entering its node.
        target_entry: with ``target_subgoal``, an option towards the target's node that starts
            *outside* it ends on entering it, like any other; only one that starts inside it
            (H_DQN picks the node it is in) ends at the target. Otherwise (False)
            every option towards that node ends at the target, so from a neighbouring node one
            option has to cover the whole way to the target point. Needs ``hindsight`` <= 1.
        neighbour_subgoals: H_DQN may pick only the map neighbours of the robot's node along
            ``subgoal_edges`` (and the target's node from itself, once known): the topological
            map says which subgoals one option can reach. Not in the paper (its H_DQN learns
            that from failed options); needs ``mask_current_node``.
        no_return: H_DQN never picks the node the robot was in before it entered its current
            node (unless no other subgoal is allowed): no two-node ping-pong across a region
            border, where each option takes one step. Not in the paper; needs
            ``mask_current_node``.
        no_reverse: the low level (and the flat baseline) never chooses the exact reverse of
            the robot's last move, greedy, random and in the Double-DQN target's ``argmax``
            (:mod:`navhrl.trainers.no_reverse`): no two-step loops at region borders. Not in the
            paper.
        action_repeat: the low level (and the flat baseline) repeats each chosen compass move
            for up to this many steps, stopping early when the PC-GWR node changes or L_DQN's
            episode, the option or the episode ends; one decision is one transition discounted
            by ``gamma^n`` (:mod:`navhrl.trainers.action_repeat`; frame-skip, Mnih et al.
            2015). Not in the paper; 1: a decision every step. Hindsight then
            relabels the last decision only (``hindsight`` must be 0 or 1).
        smdp: discount the high level's bootstrap by ``gamma^M`` (M = the option's steps, the
            semi-MDP form of Eq. 4), else by ``gamma`` once per option
            (Eq. 6 as printed; see :mod:`navhrl.trainers.options` for why it matters here).
        discount_unit: with ``action_repeat > 1``, ``"step"`` discounts by ``gamma``
            per env step; ``"decision"`` by ``gamma`` per L_DQN decision (a repeated move's
            rewards are summed, as in Mnih et al. 2015's frame-skip), and ``M`` in ``gamma^M``
            counts decisions. Not in the paper (which has no action repeat).
        option_unit: with ``action_repeat > 1``, an option times out after ``option_steps`` env
            steps (``"step"``) or L_DQN decisions (``"decision"``).
        node_change_per: the extrinsic ``-0.05`` of a "high-level state change" (Sec. 5.4.1) on
            every step whose PC-GWR node differs from the previous step's (``"step"``),
            or once per option, on its last step, when its end node differs from its start node
            (``"option"``: the high level's state as the high level sees it, at its decisions;
            not the jitter of the best-matching node at region borders). HRL only.
    """

    #: hrl: H_DQN picks PC-GWR nodes as subgoals, L_DQN reaches them
    kind: AgentKind = AgentKind.hrl
    #: training episodes (the length of Figure 9's curves)
    episodes: int = 44000
    #: robots trained in parallel, one batched env step each: at the same updates per transition
    #: 1.6-2.1x the env steps/s of 64 with as good a policy (512: 55% live from random starts;
    #: findings.md)
    envs: int = 256
    #: discount of both levels (paper)
    gamma: float = 0.99
    #: an option times out after 100 L_DQN decisions (paper: steps)
    option_steps: int = 100
    #: two-phase training: phase 1 length (not given; ~5% of the run)
    phase1_episodes: int = 2000
    #: phase 1 limits an option's steps (paper: "we limit", value not given)
    phase1_option_steps: int = 30
    #: Huber TD loss (the squared loss diverged at this replay ratio)
    loss_function: LossFunction = LossFunction.smooth_l1
    #: gradient-norm clip (same reason)
    max_grad_norm: Any = 10.0
    #: what the Q-networks read: cells (the place cells, standardised as below) or local (Gaussian
    #: bumps around `local_code_centres` k-means prototypes of the exploration frames' cells,
    #: navhrl/modules/local_code.py; not in the paper; no pose)
    input_code: InputCode = InputCode.cells
    #: local code: number of prototypes
    local_code_centres: int = 64
    #: local code: the bumps' width, in median distances between neighbouring prototypes
    local_code_width: float = 1.0
    #: place cells filtered over the robot's own steps: 0 = each frame's own; k > 0 = the mean cells
    #: of a belief over k prototypes of the exploration frames' cells, updated every step with the
    #: exploration walk as motion model (PlaceFilter in navhrl/modules/place_filter.py; read by the
    #: Q-networks and the PC-GWR; not in the paper; no pose)
    place_filter: int = 0
    #: the filter's floor: the belief's share spread evenly over all prototypes after each step
    place_filter_floor: float = 0.001
    #: standardise place cells by their exploration mean/std (not in paper; input_code=cells)
    normalize_inputs: bool = True
    #: ... and clip them to +-5 std (ICA tails; null: no clip)
    input_clip: Any = 5.0
    #: Gaussian noise on the place cells of replayed transitions, in exploration std: the cache's
    #: interpolation differs from the live network by 0.1-0.2 std on average (not in the paper; 0:
    #: none)
    input_noise: float = 0.2
    #: training observations: cache (the real place-cell network on a pose grid, interpolated) or
    #: live (render + encode every step); the final evaluation always runs live
    encoding: Encoding = Encoding.cache
    #: pose-grid step (x 8 compass headings); step size is 0.2
    cache_spacing: float = 0.25
    #: H_DQN bootstraps with gamma^M, M = the option's decisions (Eq. 4)
    smdp: bool = True
    #: H_DQN never picks the node it is in (a one-step "stay" option)
    mask_current_node: bool = True
    #: a timed-out option fails: terminal for H_DQN, ends the episode ("the episode terminates
    #: without a positive reward", Sec. 5.4.1)
    timeout_ends_episode: bool = True
    #: the decision entering a node is stored again with that node as its subgoal (hindsight
    #: experience replay; not in the paper)
    hindsight: int = 1
    #: a compass move repeats up to 8 steps, stopping when the PC-GWR node changes (frame-skip, Mnih
    #: et al. 2015; not in the paper)
    action_repeat: int = 8
    #: gamma per L_DQN decision; M in gamma^M counts decisions
    discount_unit: RepeatUnit = RepeatUnit.decision
    #: option_steps and phase1_option_steps count L_DQN decisions
    option_unit: RepeatUnit = RepeatUnit.decision
    #: the -0.05 high-level state change: once per option that ends in another node than it started
    #: in (step: every node change)
    node_change_per: NodeChangePer = NodeChangePer.option
    #: the target's node, learned as the node the robot is in when it reaches the target: an option
    #: towards it ends at the target
    target_subgoal: bool = True
    #: ... but an option from another node ends on entering that node
    target_entry: bool = True
    #: H_DQN picks only map neighbours of its node (PC-GWR edges; the paper's H_DQN learns
    #: reachability from failed options)
    neighbour_subgoals: bool = True
    #: ... and not the node the robot came from (no ping-pong)
    no_return: bool = True
    #: L_DQN never reverses its last move (no two-step loops at borders)
    no_reverse: bool = True
    #: H_DQN: 30 place cells -> one Q-value per subgoal (Eq. 6)
    high: LevelConfig = field(
        default_factory=lambda: LevelConfig(
            # Figure 8b's layer sizes are not in the text
            hidden=[64, 64],
            # Adam learning rate (paper)
            lr=5e-4,
            # replay memory D_H (paper)
            buffer_size=3000,
            # 4 x the paper's 32 ...
            batch_size=128,
            # ... every 4th option transition: 32 samples per transition
            updates_per_transition=0.25,
            # C: a target copy every C + 1 optimiser steps (not given)
            target_update=25,
            # over the rest of training, counted from phase 2
            eps_anneal_episodes=42000,
        )
    )
    #: L_DQN: 30 place cells + one-hot subgoal -> 8 Q-values (Eq. 7)
    low: LevelConfig = field(
        default_factory=lambda: LevelConfig(
            # Figure 8b's layer sizes are not in the text
            hidden=[128, 128],
            # Adam learning rate (paper)
            lr=1e-4,
            # replay memory D_L (paper)
            buffer_size=8000,
            # 8 x the paper's 32 ...
            batch_size=256,
            # ... every 8th decision: 32 samples per decision (paper)
            updates_per_transition=0.125,
            # C: a target copy every C + 1 optimiser steps (not given)
            target_update=1000,
            # over the duration of training (paper)
            eps_anneal_episodes=44000,
        )
    )
    #: the agent's own rewards
    rewards: AgentRewardsConfig = field(default_factory=AgentRewardsConfig)
    #: greedy evaluation every this many training episodes (and at 0)
    eval_every: int = 500
    #: greedy episodes from the fixed start per evaluation (random compass headings; on the training
    #: env)
    eval_episodes: int = 64
    #: ... and from fixed random starts (a seed of their own): the run keeps the policy best on
    #: these as its result (0: the last policy)
    validation_episodes: int = 64
    #: greedy episodes per setting of the final evaluation (live chain and cache, fixed and random
    #: starts)
    final_eval_episodes: int = 256
    #: training episodes between checkpoints (and at the end)
    checkpoint_every: int = 500
    #: run the training-time evaluations in a forked process beside training (the same figures;
    #: on a CPU under Linux where a second process of `threads` threads has cores of its own,
    #: else inline; :mod:`navhrl.trainers.background_evaluation`)
    background_evaluation: bool = True
    #: run each step's updates in a forked process while the next step acts (two cores; the
    #: policy acts one step staler; CPU under Linux; :mod:`navhrl.trainers.pipelined_learning`)
    pipelined_learning: bool = False
    #: continue from the agent's checkpoints if there are any
    resume: bool = True
    #: converged: reward stays within 10% of its final plateau ...
    convergence_tol: float = 0.1
    #: ... the mean of the last 5 evaluations ...
    convergence_window: int = 5
    #: ... whose success rate is at least 90% (else: not converged)
    success_threshold: float = 0.9
    #: training points shown in Table 1 (paper: 0.2K ... 40K)
    table1_columns: int = 6
    #: the global seed: network init, replay, start poses
    seed: int = 0
