"""Which subgoals H_DQN may pick, and when an option has reached its subgoal (Section 4.3).

A subgoal is a PC-GWR node. :class:`SubgoalRules` holds the agent's rules about them, each
read from what the robot perceives (its node, the node it came from, the map's edges) and from
the env's termination signal, never from its pose:

* the allowed subgoals (:meth:`SubgoalRules.mask`): every node but the current one, or only its
  map neighbours (``neighbour_subgoals``), and not the node the robot came from (``no_return``);
* the target's node, learned from experience (``target_subgoal``): the node most often current
  when a training episode reached the target (:attr:`SubgoalRules.target_node`); an option
  towards it ends at the target rather than on entering it (with ``target_entry`` only the
  options that start inside it);
* when a step reached the option's subgoal (:meth:`SubgoalRules.reached`) and which node a
  hindsight relabel credits (:meth:`SubgoalRules.relabel_goal`).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

__all__ = ["SubgoalRules", "neighbour_matrix"]


def neighbour_matrix(edges: torch.Tensor, n_nodes: int) -> torch.Tensor:
    """``[n_nodes, n_nodes]`` symmetric adjacency (no self-loops) of a map's ``edges [E, 2]``;
    every node must have a neighbour."""
    edges = torch.as_tensor(edges, dtype=torch.long)
    if edges.ndim != 2 or edges.shape[1] != 2 or len(edges) == 0:
        raise ValueError(f"subgoal_edges must be [E >= 1, 2], got {tuple(edges.shape)}")
    if edges.min() < 0 or edges.max() >= n_nodes:
        raise ValueError(
            f"subgoal_edges name nodes outside [0, {n_nodes - 1}]: "
            f"[{int(edges.min())}, {int(edges.max())}]"
        )
    adj = torch.zeros(n_nodes, n_nodes, dtype=torch.bool)
    adj[edges[:, 0], edges[:, 1]] = True
    adj[edges[:, 1], edges[:, 0]] = True
    adj.fill_diagonal_(False)
    lonely = (~adj.any(1)).nonzero()[:, 0].tolist()
    if lonely:
        raise ValueError(f"subgoal_edges leave nodes {lonely} without a neighbour")
    return adj


class SubgoalRules:
    """The subgoal rules of the hierarchical agent over ``n_nodes`` PC-GWR nodes.

    Args:
        n_nodes: number of map nodes (subgoals).
        device: device of the masks.
        edges: ``[E, 2]`` map edges: H_DQN picks only the neighbours of its node (``None``:
            every other node).
        no_return: never the node the robot was in before its current one, unless no other
            subgoal is allowed.
        target_subgoal: learn the target's node (:meth:`visit_goal`, :attr:`target_node`).
        target_entry: with ``target_subgoal``, an option towards the target's node that starts
            outside it ends on entering it; only one that starts inside it ends at the target.
    """

    def __init__(
        self,
        n_nodes: int,
        device: torch.device | str = "cpu",
        edges: torch.Tensor | None = None,
        no_return: bool = False,
        target_subgoal: bool = False,
        target_entry: bool = False,
    ) -> None:
        self.n_nodes = int(n_nodes)
        self.device = torch.device(device)
        self.neighbours = None if edges is None else neighbour_matrix(edges, n_nodes).to(device)
        self.no_return = bool(no_return)
        self.target_subgoal = bool(target_subgoal)
        self.target_entry = bool(target_entry) and self.target_subgoal
        #: how often each node was current when a training episode reached the target
        self.goal_visits = torch.zeros(self.n_nodes, dtype=torch.long)

    @property
    def target_node(self) -> int | None:
        """The target's node as learned: the node most often current when a training episode
        reached the target; ``None`` before the first or without ``target_subgoal``."""
        if not self.target_subgoal or int(self.goal_visits.sum()) == 0:
            return None
        return int(self.goal_visits.argmax())

    def visit_goal(self, nodes: torch.Tensor) -> None:
        """Count the nodes ``[k]`` in which training episodes have just reached the target."""
        if self.target_subgoal:
            self.goal_visits += torch.bincount(nodes.cpu(), minlength=self.n_nodes)

    def mask(self, node: torch.Tensor, last: torch.Tensor | None = None) -> torch.Tensor:
        """Allowed subgoals ``[n, n_nodes]`` for robots in ``node [n]``: every node but the
        current one, or with ``edges`` its map neighbours only (the target's node, once known,
        stays allowed from itself: reaching it means reaching the target); with ``no_return``,
        not the robots' ``last`` nodes either (``[n]``, ``-1``: none) where another remains."""
        if self.neighbours is not None:
            mask = self.neighbours[node]  # advanced indexing: a copy
        else:
            mask = F.one_hot(node, self.n_nodes) == 0
        target = self.target_node
        if target is not None:
            if self.neighbours is not None:
                mask[:, target] |= node == target
            else:
                mask[:, target] = True
        if self.no_return and last is not None:
            back = F.one_hot(last.clamp(min=0), self.n_nodes).bool() & (last >= 0)[:, None]
            kept = mask & ~back
            mask = torch.where(kept.any(1, keepdim=True), kept, mask)
        return mask

    def reached(
        self,
        next_node: torch.Tensor,
        subgoal: torch.Tensor,
        at_target: torch.Tensor,
        start: torch.Tensor,
    ) -> torch.Tensor:
        """Whether each robot's step reached its subgoal: entering the node, or for the
        target's node (once known) reaching the target (with ``target_entry`` only for the
        options that started in that node, ``start``; the others also by entering it)."""
        reached = next_node == subgoal
        target = self.target_node
        if target is not None:
            to_target = subgoal == target
            if self.target_entry:
                reached = reached | (to_target & at_target)
                to_target = to_target & (start == target)
            reached = torch.where(to_target, at_target, reached)
        return reached

    def relabel_goal(
        self,
        node: torch.Tensor,
        next_node: torch.Tensor,
        collided: torch.Tensor,
        at_target: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Hindsight's goal for robots that moved from ``node`` to ``next_node``: ``(entered,
        goal, to_target)``. A robot entered a goal when it reached a new node without a
        collision; with a known :attr:`target_node`, reaching the target counts as reaching the
        target's node, and entering that node counts only with ``target_entry``."""
        entered = (next_node != node) & ~collided
        to_target = torch.zeros_like(entered)
        target = self.target_node
        if target is not None:
            to_target = at_target & ~collided
            if not self.target_entry:  # entering the target's node does not reach it
                entered = entered & (next_node != target)
            entered = entered | to_target
            next_node = torch.where(to_target, target, next_node)
        return entered, next_node, to_target
