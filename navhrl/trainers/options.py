"""Rewards of Section 5.4.1 and the bookkeeping of options (subgoals, Eq. 4) for B robots.

Rewards (:class:`Rewards`):

* extrinsic ``r^e`` (what the whole agent maximises): the env's ``+2`` at the target and ``-1``
  on a collision (both end the episode, :class:`RatLabEnv`), plus ``node_change = -0.05`` on
  every step whose best-matching PC-GWR node differs from the previous step's
  (:func:`extrinsic_reward`);
* intrinsic ``r^i`` (what the low level maximises for its subgoal ``g``): ``-1`` on a collision,
  else ``+0.2`` when the step ends in node ``g``, else ``-0.01`` (:func:`intrinsic_reward`).
  The three cases are exclusive: a collision leaves the robot where it was, so it could
  otherwise count as "reaching" a subgoal that is the current node.

An option (:class:`OptionTracker`) starts when the high level picks ``g`` in state ``s_0`` and
runs at least one low-level step. It ends when a step ends in node ``g`` (reached), when the
episode ends (target, collision, ``max_steps``), or after ``option_steps`` (100) steps without
reaching ``g``. Its high-level transition is ``(s_0, g, R, s_M)`` with
``R = sum_{k<M} gamma^k r^e_k``. The bootstrap of ``Q_H(s_M, .)`` is discounted by ``gamma^M``
(``smdp=True``, the default: the semi-MDP form of Eq. 4,
``steps_to_next_obs = M``; see :mod:`navhrl.trainers.learner`), or by ``gamma`` once per option as
Eq. 6 is printed (``smdp=False``, ``steps_to_next_obs = 1``). With ``gamma^M`` the target's +2
after ~400 steps is worth ``2 * 0.99^400 = 0.04`` at the start, less than the -0.05 node-change
penalties on the way; "never leave the current node" is then optimal unless H_DQN cannot pick
the current node (``NavigationTrainer(mask_current_node=True)``, the default). The option length
``M`` is stored as ``option_steps`` either way. With the low level's action repeat and
``per_decision`` (``agent.discount_unit=decision``), ``k`` and ``M`` count L_DQN's decisions (one
repeated compass move each) instead of env steps: the option's discount is ``gamma`` per
low-level transition, as the low level's own. ``s_0`` is copied when the option starts and
never overwritten by later states.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from navhrl.state_io import TensorFields

__all__ = ["Rewards", "extrinsic_reward", "intrinsic_reward", "OptionTracker"]


@dataclass(frozen=True)
class Rewards:
    """The reward numbers of Section 5.4.1 that the agent adds to the env's ``+2 / -1``."""

    node_change: float = -0.05  # extrinsic, per high-level state change
    subgoal: float = 0.2  # intrinsic, subgoal node reached
    collision: float = -1.0  # intrinsic, collision
    step: float = -0.01  # intrinsic, every other step


def extrinsic_reward(
    env_reward: torch.Tensor, node: torch.Tensor, next_node: torch.Tensor, rewards: Rewards
) -> torch.Tensor:
    """``r^e [B]``: the env's reward ``[B]`` (+2 target, -1 collision, else 0) plus
    ``rewards.node_change`` where the PC-GWR node changed."""
    return env_reward + rewards.node_change * (next_node != node).to(env_reward.dtype)


def intrinsic_reward(
    reached: torch.Tensor, collided: torch.Tensor, rewards: Rewards
) -> torch.Tensor:
    """``r^i [B]``: ``collision`` if collided, else ``subgoal`` if reached, else ``step``."""
    out = torch.full(reached.shape, rewards.step, dtype=torch.float32, device=reached.device)
    out = torch.where(reached, torch.full_like(out, rewards.subgoal), out)
    return torch.where(collided, torch.full_like(out, rewards.collision), out)


class OptionTracker(TensorFields):
    """The in-flight option of each of ``batch`` robots.

    Per robot: ``active``, the start state ``start_cells`` (s_0) and ``start_node``, the subgoal
    ``subgoal`` (g), the discounted extrinsic return ``ret`` (R), the length ``steps`` in env
    steps and ``decisions``, the low level's decisions that ended (:meth:`decided`);
    and ``last_node``, the node the robot was in before it entered its current one (``-1`` at
    the start of an episode; :meth:`moved`).
    """

    def __init__(
        self,
        batch: int,
        n_cells: int,
        gamma: float,
        device: torch.device | str = "cpu",
        smdp: bool = True,
        per_decision: bool = False,
    ):
        self.gamma = float(gamma)
        self.smdp = bool(smdp)
        #: M counts L_DQN's decisions (repeated moves, ``agent.discount_unit=decision``), not steps
        self.per_decision = bool(per_decision)
        dev = torch.device(device)
        self.active = torch.zeros(batch, dtype=torch.bool, device=dev)
        self.start_cells = torch.zeros(batch, n_cells, device=dev)
        self.start_node = torch.zeros(batch, dtype=torch.long, device=dev)
        self.subgoal = torch.zeros(batch, dtype=torch.long, device=dev)
        self.ret = torch.zeros(batch, device=dev)
        self.steps = torch.zeros(batch, dtype=torch.long, device=dev)
        self.decisions = torch.zeros(batch, dtype=torch.long, device=dev)
        self.last_node = torch.full((batch,), -1, dtype=torch.long, device=dev)

    def moved(self, node: torch.Tensor, next_node: torch.Tensor) -> None:
        """A step from ``node`` to ``next_node`` ``[B]``: where they differ, ``node`` becomes the
        robot's last node."""
        self.last_node = torch.where(next_node != node, node, self.last_node)

    def restart(self, done: torch.Tensor) -> None:
        """Robots whose episode ended (``done [B]``) start the next one without a last node."""
        self.last_node = torch.where(done, torch.full_like(self.last_node, -1), self.last_node)

    def begin(
        self, mask: torch.Tensor, cells: torch.Tensor, node: torch.Tensor, subgoal: torch.Tensor
    ) -> None:
        """Start options where ``mask``: copy ``s_0`` (cells ``[B, C]``, node ``[B]``), set
        ``g = subgoal[B]``, ``R = 0``, ``M = 0``."""
        if bool((self.active & mask).any()):
            raise RuntimeError("an option was started for a robot whose option has not ended")
        self.start_cells[mask] = cells[mask].detach().clone()
        self.start_node[mask] = node[mask]
        self.subgoal[mask] = subgoal[mask]
        self.ret[mask] = 0.0
        self.steps[mask] = 0
        self.decisions[mask] = 0
        self.active |= mask

    def record(self, extrinsic: torch.Tensor) -> None:
        """One env step of every active option: ``R += gamma^k * r^e``, ``k`` the steps so far
        (the decisions that ended so far with ``per_decision``); ``steps += 1``."""
        if not bool(self.active.all()):
            raise RuntimeError("every robot must have an option before it steps")
        k = self.decisions if self.per_decision else self.steps
        self.ret += extrinsic * self.gamma ** k.to(self.ret.dtype)
        self.steps += 1

    def decided(self, mask: torch.Tensor) -> None:
        """The low level's decisions of robots ``mask [B]`` ended this step (after :meth:`record`,
        before :meth:`end`)."""
        self.decisions += mask.long()

    def end(
        self,
        mask: torch.Tensor,
        next_cells: torch.Tensor,
        terminated: torch.Tensor,
        done: torch.Tensor,
    ) -> TensorDict:
        """End the options where ``mask``; return their high-level transitions ``[n]``:
        ``place_cells = s_0``, ``action = g``, ``option_steps`` (env steps), ``steps_to_next_obs``
        (``1``: the paper's one ``gamma`` per option; with ``smdp`` ``M``, the option's env steps
        or, with ``per_decision``, its decisions) and ``next``:
        ``place_cells = s_M``, ``reward = R``, ``terminated`` / ``done`` of the episode."""
        idx = mask.nonzero()[:, 0]
        n = len(idx)
        ones = torch.ones_like(self.steps[idx, None])
        m = (self.decisions if self.per_decision else self.steps)[idx, None].clone()
        out = TensorDict(
            place_cells=self.start_cells[idx].clone(),
            pc_node=self.start_node[idx].clone(),
            action=self.subgoal[idx].clone(),
            option_steps=self.steps[idx, None].clone(),
            steps_to_next_obs=m if self.smdp else ones,
            next=TensorDict(
                place_cells=next_cells[idx].detach().clone(),
                reward=self.ret[idx, None].clone(),
                terminated=terminated[idx].reshape(n, 1).clone(),
                done=done[idx].reshape(n, 1).clone(),
                batch_size=[n],
            ),
            batch_size=[n],
        )
        self.active[idx] = False
        return out

    def _missing(self, key: str) -> None:
        # checkpoints from before these existed: no last node, no decisions counted
        if key == "last_node":
            self.last_node.fill_(-1)
        elif key == "decisions":
            self.decisions.fill_(0)
        else:
            super()._missing(key)

    _FIELDS = (
        "active",
        "start_cells",
        "start_node",
        "subgoal",
        "ret",
        "steps",
        "decisions",
        "last_node",
    )
