"""The navigation agents' policies as TensorDict modules (Section 4.3, Algorithm 1's acting).

:class:`HierarchicalPolicy` is the two levels: where a robot's option has ended, H_DQN picks a
PC-GWR node as its subgoal among those the map allows; L_DQN then picks a compass move for the
place cells and the one-hot subgoal. :class:`FlatPolicy` is the flat D-DQN. :class:`HeldMove`
keeps the move of a decision in flight (the action repeat):
``TensorDictSequential(HierarchicalPolicy(...), HeldMove())`` is one step of the agent's acting.

The option's state travels in the tensordict, under ``"option"``: ``active`` (an option is in
flight), ``subgoal`` (its node) and ``last_node`` (the node the robot came from, ``-1``: none);
the move's under ``"move"``: ``allowed`` (the moves L_DQN may pick) and ``held`` /
``held_action`` (a decision in flight and its move). The policies read that state and say what
begins (``("option", "begin")``, ``("move", "begin")``); keeping it from step to step (an option
ends when its subgoal's node is entered, at the target, at a collision or at its time limit; a
decision ends at a node change or after its repeats) is the caller's, as
:class:`navhrl.trainers.agent_step.AgentStep` does with its trackers. Epsilon-greedy or greedy
follows TorchRL's exploration type (:func:`torchrl.envs.utils.set_exploration_type`):
``DETERMINISTIC``, ``MODE`` or ``MEAN`` act greedily, ``RANDOM`` or none set explores. Every key
read is one the robot has: its place cells, its PC-GWR node and its own past choices.
"""

from __future__ import annotations

from typing import Protocol

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch.nn import functional as F
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = ["FlatPolicy", "HeldMove", "HierarchicalPolicy", "exploring"]

OPTION = "option"
OPTION_ACTIVE = ("option", "active")
OPTION_SUBGOAL = ("option", "subgoal")
OPTION_BEGIN = ("option", "begin")
LAST_NODE = ("option", "last_node")
ALLOWED_MOVES = ("move", "allowed")
HELD = ("move", "held")
HELD_ACTION = ("move", "held_action")
HOLD_BEGIN = ("move", "begin")


class Acting(Protocol):
    """A level's learner as the policies use it (:class:`navhrl.trainers.learner.DoubleDQN`)."""

    def act(self, td: TensorDictBase, explore: bool) -> torch.Tensor: ...


class SubgoalMask(Protocol):
    """The map's subgoal rules as H_DQN's policy uses them
    (:class:`navhrl.trainers.subgoals.SubgoalRules`)."""

    def mask(self, node: torch.Tensor, last: torch.Tensor | None = None) -> torch.Tensor: ...


def exploring() -> bool:
    """Whether the current TorchRL exploration type asks for exploration: ``RANDOM``, or none
    set (``exploration_type()`` is ``None`` outside any ``set_exploration_type``)."""
    return exploration_type() in (None, ExplorationType.RANDOM)


def _moves_input(td: TensorDictBase, cells: torch.Tensor, masked: bool) -> TensorDict:
    out = TensorDict(place_cells=cells, batch_size=cells.shape[:1])
    if masked:
        out["action_mask"] = td.get(ALLOWED_MOVES)
    return out


class HierarchicalPolicy(TensorDictModuleBase):
    """H_DQN and L_DQN as one policy.

    Reads ``place_cells``, ``pc_node``, ``("option", "active" | "subgoal" | "last_node")`` and,
    with ``masked_moves``, ``("move", "allowed")``; writes ``("option", "begin")`` (the robots
    whose option starts now), ``("option", "subgoal")`` (each robot's subgoal this step),
    ``subgoal`` (its one-hot, L_DQN's input) and ``action`` (L_DQN's compass move).

    Args:
        high, low: the levels' learners (:class:`Acting`), whose ``act`` picks (epsilon-greedy
            or greedy) among the allowed subgoals and moves.
        rules: the map's subgoal rules (:class:`SubgoalMask`); with ``mask_subgoals`` H_DQN
            picks only what their ``mask`` allows (not the current node; map neighbours; no
            return).
        n_nodes: the number of PC-GWR nodes (subgoals).
        masked_moves: L_DQN picks only the ``("move", "allowed")`` moves (``agent.no_reverse``).
    """

    def __init__(
        self,
        high: Acting,
        low: Acting,
        rules: SubgoalMask,
        n_nodes: int,
        mask_subgoals: bool,
        masked_moves: bool,
    ) -> None:
        super().__init__()
        self.high, self.low, self.rules = high, low, rules
        self.n_nodes, self.mask_subgoals = int(n_nodes), bool(mask_subgoals)
        self.masked_moves = bool(masked_moves)
        self.in_keys = ["place_cells", "pc_node", OPTION_ACTIVE, OPTION_SUBGOAL, LAST_NODE]
        if self.masked_moves:
            self.in_keys.append(ALLOWED_MOVES)
        self.out_keys = [OPTION_BEGIN, OPTION_SUBGOAL, "subgoal", "action"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        explore = exploring()
        cells, node = td.get("place_cells"), td.get("pc_node")
        begin, subgoal = ~td.get(OPTION_ACTIVE), td.get(OPTION_SUBGOAL)
        if bool(begin.any()):  # H_DQN acts only when some option ends (its random draws too)
            high_in = TensorDict(place_cells=cells, batch_size=cells.shape[:1])
            if self.mask_subgoals:
                high_in["action_mask"] = self.rules.mask(node, td.get(LAST_NODE))
            subgoal = torch.where(begin, self.high.act(high_in, explore), subgoal)
        one_hot = F.one_hot(subgoal, self.n_nodes).float()
        low_in = _moves_input(td, cells, self.masked_moves)
        low_in["subgoal"] = one_hot
        td.set(OPTION_BEGIN, begin)
        td.set(OPTION_SUBGOAL, subgoal)
        td.set("subgoal", one_hot)
        td.set("action", self.low.act(low_in, explore))
        return td


class FlatPolicy(TensorDictModuleBase):
    """The flat D-DQN (Section 5.4.2) as a policy: ``place_cells`` (and, with
    ``masked_moves``, ``("move", "allowed")``) -> ``action``, epsilon-greedy or greedy."""

    def __init__(self, low: Acting, masked_moves: bool) -> None:
        super().__init__()
        self.low, self.masked_moves = low, bool(masked_moves)
        self.in_keys = ["place_cells", *([ALLOWED_MOVES] if self.masked_moves else [])]
        self.out_keys = ["action"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        low_in = _moves_input(td, td.get("place_cells"), self.masked_moves)
        td.set("action", self.low.act(low_in, exploring()))
        return td


class HeldMove(TensorDictModuleBase):
    """The action repeat's side of acting: where a decision is in flight (``("move", "held")``)
    the robot keeps its move (``("move", "held_action")``), elsewhere it takes the policy's
    ``action`` and a decision begins (``("move", "begin")``)."""

    def __init__(self) -> None:
        super().__init__()
        self.in_keys = ["action", HELD, HELD_ACTION]
        self.out_keys = ["action", HOLD_BEGIN]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        held = td.get(HELD)
        td.set(HOLD_BEGIN, ~held)
        td.set("action", torch.where(held, td.get(HELD_ACTION), td.get("action")))
        return td
