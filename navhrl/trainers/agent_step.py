"""One batched step of the navigation agent in an env: acting, the env step, and the options'
bookkeeping (Algorithm 1's inner loop, Section 4.3).

:class:`AgentStep` acts for every robot (H_DQN picks a subgoal where an option must start, L_DQN
a compass move, an action repeat may hold it), steps the env, and works out what happened: the
extrinsic and intrinsic rewards, which robots reached their subgoal, which options end (reached,
episode over, timed out) and their H_DQN transitions, and with action repeat which decisions end
and their L_DQN transitions. Training and evaluation share it; evaluations step only the robots
still running (a partial step) and reset none.

It reads only what the robot perceives (``place_cells``, ``pc_node``, ``collided``) and the
env's reward and termination; ``pose`` is passed through for the records (Figure 10).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navhrl.agents.policies import (
    ALLOWED_MOVES,
    HELD,
    HELD_ACTION,
    HOLD_BEGIN,
    OPTION,
    OPTION_BEGIN,
    OPTION_SUBGOAL,
    FlatPolicy,
    HeldMove,
    HierarchicalPolicy,
)
from navhrl.trainers.action_repeat import ActionRepeat
from navhrl.trainers.learner import DoubleDQN
from navhrl.trainers.no_reverse import LastMoves
from navhrl.trainers.options import OptionTracker, Rewards, extrinsic_reward, intrinsic_reward
from navhrl.trainers.subgoals import SubgoalRules
from navhrl.trainers.trainer_state import OBS_KEYS, select_obs

__all__ = ["AgentStep", "low_transitions"]


class AgentStep:
    """The step of an agent with learners ``low`` (L_DQN, or the flat D-DQN) and ``high``
    (H_DQN; ``None``: flat).

    Args:
        low, high: the levels' learners (their epsilon-greedy and greedy policies act).
        rules: the subgoal rules (allowed subgoals, reaching them).
        rewards: the agent's reward numbers.
        n_nodes: number of PC-GWR nodes (subgoals).
        option_steps, phase1_option_steps: an option's limit after and during phase 1.
        mask_current_node, timeout_ends_episode, change_per_option: the agent's rules
            (:class:`navhrl.config.AgentConfig`; ``change_per_option`` is
            ``node_change_per="option"``).
        options_in_decisions: the option's limit counts L_DQN decisions (else env steps).
    """

    def __init__(
        self,
        low: DoubleDQN,
        high: DoubleDQN | None,
        rules: SubgoalRules,
        rewards: Rewards,
        n_nodes: int,
        option_steps: int,
        phase1_option_steps: int,
        mask_current_node: bool,
        timeout_ends_episode: bool,
        change_per_option: bool,
        options_in_decisions: bool,
    ) -> None:
        self.low, self.high = low, high
        self.hierarchical = high is not None
        self.subgoal_rules, self.rewards, self.n_nodes = rules, rewards, int(n_nodes)
        self.option_steps, self.phase1_option_steps = int(option_steps), int(phase1_option_steps)
        self.mask_current_node = bool(mask_current_node)
        self.timeout_ends_episode = bool(timeout_ends_episode)
        self.change_per_option = bool(change_per_option)
        self.options_in_decisions = bool(options_in_decisions)
        #: L_DQN's moves are masked (``no_reverse``): every call then needs the robots' moves
        self.masked_moves = masked_moves = low.action_mask_key is not None
        #: the agent's policy (:mod:`navhrl.agents`), and the same with the action repeat
        self.policy: TensorDictModuleBase = (
            HierarchicalPolicy(high, low, rules, n_nodes, self.mask_current_node, masked_moves)
            if self.hierarchical
            else FlatPolicy(low, masked_moves)
        )
        self.held_policy = TensorDictSequential(self.policy, HeldMove())

    def _option_limit(self, training: bool, phase: int) -> int:
        if training and phase == 1:
            return self.phase1_option_steps
        return self.option_steps

    def _option_used(
        self, tracker: OptionTracker, repeat: ActionRepeat | None, info: dict[str, torch.Tensor]
    ) -> torch.Tensor:
        """What each option has used of its limit after this step: env steps, or with
        ``option_unit="decision"`` its decisions, this one included if it ends by itself
        (its repeat is used up, the node changed, or L_DQN's episode ended)."""
        if not self.options_in_decisions or repeat is None:
            return tracker.steps + 1  # before this step is recorded
        return tracker.decisions + repeat.would_end(info["next_node"], info["low_terminated"])

    def _act(
        self,
        obs: TensorDictBase,
        tracker: OptionTracker,
        explore: bool,
        repeat: ActionRepeat | None,
        moves: LastMoves | None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The compass move of every robot and its one-hot subgoal (HRL; ``None`` for the flat
        agent) from :attr:`policy`, on the option's and the move's state as the trackers hold
        it; the options and decisions that begin are recorded in ``tracker`` and ``repeat``."""
        cells, node = obs["place_cells"], obs["pc_node"]
        td = TensorDict(place_cells=cells, pc_node=node, batch_size=cells.shape[:1])
        if self.hierarchical:
            td[OPTION] = TensorDict(
                active=tracker.active, subgoal=tracker.subgoal, last_node=tracker.last_node,
                batch_size=td.batch_size,
            )  # fmt: skip
        if self.masked_moves:
            if moves is None:
                raise ValueError("L_DQN's moves are masked (no_reverse): pass the robots' moves")
            td[ALLOWED_MOVES] = moves.allowed()
        if repeat is not None:
            td[HELD], td[HELD_ACTION] = repeat.active, repeat.action
        kind = ExplorationType.RANDOM if explore else ExplorationType.DETERMINISTIC
        with set_exploration_type(kind):
            td = self.policy(td) if repeat is None else self.held_policy(td)
        subgoal = None
        if self.hierarchical:
            begin = td[OPTION_BEGIN]
            if bool(begin.any()):
                tracker.begin(begin, cells, node, td[OPTION_SUBGOAL])
            subgoal = td["subgoal"]
        action = td["action"]
        if repeat is not None:
            goal = tracker.subgoal if self.hierarchical else None
            repeat.begin(td[HOLD_BEGIN], action, cells, node, goal)
        return action, subgoal

    def __call__(
        self,
        env: EnvBase,
        obs: TensorDictBase,
        tracker: OptionTracker,
        explore: bool,
        phase: int = 2,
        repeat: ActionRepeat | None = None,
        active: torch.Tensor | None = None,
        moves: LastMoves | None = None,
    ) -> tuple[dict[str, torch.Tensor], TensorDictBase]:
        """Act for every robot, step the env; return what happened and the next root obs.
        Robots whose episode ends start the next one (training); with ``active`` (an
        evaluation) only those robots step (a partial step: the others are neither moved nor
        rendered) and none is reset. With ``moves`` (``no_reverse``) a new decision never
        reverses the robot's last move (the caller records this step's moves in them)."""
        action, subgoal = self._act(obs, tracker, explore, repeat, moves)
        td = select_obs(obs).clone(False)
        td["action"] = action
        if active is None:
            td, next_obs = env.step_and_maybe_reset(td)
        else:
            td["_step"] = active
            td = env.step(td)
            next_obs = select_obs(td["next"])
        nxt = td["next"]
        node, next_node = obs["pc_node"], nxt["pc_node"]
        env_reward = nxt["reward"].reshape(-1)
        terminated, done = nxt["terminated"].reshape(-1), nxt["done"].reshape(-1)
        collided = nxt["collided"].reshape(-1)
        info = {
            "cells": obs["place_cells"],
            "node": node,
            "action": action,
            "next_cells": nxt["place_cells"],
            "next_node": next_node,
            "r_e": extrinsic_reward(env_reward, node, next_node, self.rewards),
            "node_changed": next_node != node,  # the high-level state changes r_e pays for
            "env_reward": env_reward,
            "terminated": terminated,
            "done": done,
            "collided": collided,
            "at_target": terminated & ~collided,  # the env ends episodes at the target or a wall
            "pose": nxt["pose"],
            "subgoal": subgoal,
        }
        if self.hierarchical:
            restart = active is None and not (explore and phase == 1)
            next_obs = self._option_step(
                info, env, next_obs, tracker, explore, phase, repeat, restart
            )
        elif repeat is not None:
            self.end_decisions(repeat, info)
        return info, next_obs

    def _option_step(
        self,
        info: dict[str, torch.Tensor],
        env: EnvBase,
        next_obs: TensorDictBase,
        tracker: OptionTracker,
        explore: bool,
        phase: int,
        repeat: ActionRepeat | None,
        restart: bool,
    ) -> TensorDictBase:
        """The options' side of a step (HRL): whether each robot reached its subgoal, the
        intrinsic reward, which options end (reached, episode over, timed out) and their
        H_DQN transitions (``info["high"]``). With ``timeout_ends_episode`` a timed-out option
        fails: terminal for H_DQN and, with ``restart``, the robot starts a new episode."""
        next_node, at_target = info["next_node"], info["at_target"]
        terminated, done, collided = info["terminated"], info["done"], info["collided"]
        reached = self.subgoal_rules.reached(
            next_node, tracker.subgoal, at_target, tracker.start_node
        )
        info["goal"] = tracker.subgoal.clone()
        info["start"] = tracker.start_node.clone()
        info["reached"] = reached
        info["r_i"] = intrinsic_reward(reached, collided, self.rewards)
        info["low_terminated"] = terminated | reached | collided
        timeout = self._option_used(tracker, repeat, info) >= self._option_limit(explore, phase)
        info["option_end"] = reached | done | timeout
        if self.change_per_option:  # r^e: the penalty once, where the option's node changed
            changed = info["option_end"] & (next_node != tracker.start_node)
            env_reward = info["env_reward"]
            info["r_e"] = env_reward + self.rewards.node_change * changed.to(env_reward.dtype)
            info["node_changed"] = changed
        tracker.record(info["r_e"])
        # an option that runs out of steps is a failure: "the episode terminates without a
        # positive reward. This encourages the high-level policy to always select the nearby
        # subgoals" (Section 5.4.1): terminal for H_DQN's transition and, outside phase 1
        # (whose short random options only pre-train L_DQN), the end of the episode
        failed = timeout & ~reached & ~done
        high_terminated, high_done = terminated, done
        if self.timeout_ends_episode:
            high_terminated, high_done = terminated | failed, done | failed
            if restart and bool(failed.any()):
                next_obs = self._reset_robots(env, next_obs, failed)
                info["terminated"], info["done"] = high_terminated, high_done
        info["failed"] = failed
        if repeat is not None:  # before the option ends: M may count the decisions
            self.end_decisions(repeat, info)
            tracker.decided(info["decision_end"])
        high = tracker.end(info["option_end"], info["next_cells"], high_terminated, high_done)
        tracker.moved(info["node"], next_node)
        if self.mask_current_node:
            ended = info["option_end"]
            high["action_mask"] = self.subgoal_rules.mask(high["pc_node"])
            last = tracker.last_node[ended]
            high["next", "action_mask"] = self.subgoal_rules.mask(next_node[ended], last)
        tracker.restart(info["done"])  # after the masks: a truncated episode bootstraps
        info["high"] = high
        return next_obs

    def end_decisions(self, repeat: ActionRepeat, info: dict[str, torch.Tensor]) -> None:
        """Add this step to every robot's repeated action; end the decisions that stop here and
        put their L_DQN transitions in ``info["decisions"]`` (and their start nodes and lengths,
        for hindsight)."""
        if self.hierarchical:
            reward, terminated = info["r_i"], info["low_terminated"]
            done = terminated | info["option_end"]
        else:
            reward, terminated, done = info["r_e"], info["terminated"], info["done"]
        repeat.record(reward)
        ending = repeat.ending(info["next_node"], done)
        info["decision_end"] = ending
        info["decision_node"] = repeat.start_node[ending].clone()
        info["decision_steps"] = repeat.steps[ending].clone()
        info["decisions"] = repeat.end(ending, info["next_cells"], terminated, done)

    @staticmethod
    def _reset_robots(env: EnvBase, next_obs: TensorDictBase, mask: torch.Tensor) -> TensorDictBase:
        """Start new episodes for the robots in ``mask`` (the env's partial reset); the others
        keep ``next_obs``."""
        n = mask.shape[0]
        fresh = env.reset(TensorDict(_reset=mask.reshape(n, 1), batch_size=[n], device=mask.device))
        out = next_obs.clone(False)
        for key in (k for k in OBS_KEYS if k in fresh):
            m = mask.reshape(n, *([1] * (fresh[key].ndim - 1)))
            out[key] = torch.where(m, fresh[key], next_obs[key])
        return out


def low_transitions(info: dict[str, torch.Tensor], hierarchical: bool) -> TensorDict:
    """A step's low-level transitions ``({s, g}, a, r^i, {s', g})`` (Section 4.3; flat:
    ``(s, a, r^e, s')``), one per robot, from the step's ``info``."""
    n = info["action"].shape[0]

    def col(x: torch.Tensor) -> torch.Tensor:
        return x.reshape(n, 1)

    if hierarchical:
        now = {"place_cells": info["cells"], "subgoal": info["subgoal"]}
        nxt = {
            "place_cells": info["next_cells"],
            "subgoal": info["subgoal"],
            "reward": col(info["r_i"]),
            "terminated": col(info["low_terminated"]),
            "done": col(info["low_terminated"] | info["option_end"]),
        }
    else:
        now = {"place_cells": info["cells"]}
        nxt = {
            "place_cells": info["next_cells"],
            "reward": col(info["r_e"]),
            "terminated": col(info["terminated"]),
            "done": col(info["done"]),
        }
    return TensorDict(
        **now, action=info["action"], next=TensorDict(**nxt, batch_size=[n]), batch_size=[n]
    )
