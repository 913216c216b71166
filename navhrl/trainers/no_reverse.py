"""No immediate reversal: the low level never picks the exact opposite of the robot's last move.

A greedy policy on place cells can settle into a two-step loop at a region border: in one node
its best move is south-east, one 0.2 step later (the other node, the other heading) it is
north-west, and the robot swings between two poses until the option times out. Because the
place cells depend on the heading and every compass move turns the robot to its direction, the
two poses give different states and nothing in Double DQN breaks the tie. Such loops are the
greedy agent's main failure mode (docs/findings.md), and the observations' small differences
between the pose-grid cache and the live chain decide which start headings run into one.

Masking the reverse of the last move removes every two-step loop; the robot can still turn
back over two moves (the six other directions stay allowed). It uses only what the robot knows:
its own last motor command. Not in the paper; ``agent.no_reverse``.
"""

from __future__ import annotations

import torch

from navhrl.state_io import TensorFields

__all__ = ["LastMoves", "reverse_move", "allowed_after"]


def reverse_move(action: torch.Tensor, n_actions: int) -> torch.Tensor:
    """The compass move opposite ``action`` (``n_actions`` directions, evenly spaced)."""
    if n_actions % 2:
        raise ValueError(f"reversal needs an even number of directions, got {n_actions}")
    return (action + n_actions // 2) % n_actions


def allowed_after(action: torch.Tensor, n_actions: int) -> torch.Tensor:
    """``[..., n_actions]`` bool: every move but the reverse of ``action`` (``-1``: no move
    yet, all allowed)."""
    allowed = torch.ones(*action.shape, n_actions, dtype=torch.bool, device=action.device)
    moved = action >= 0
    back = reverse_move(action.clamp(min=0), n_actions)
    allowed.scatter_(-1, back.unsqueeze(-1), ~moved.unsqueeze(-1))
    return allowed


class LastMoves(TensorFields):
    """Each of ``batch`` robots' last compass move (``-1`` at the start of an episode)."""

    _FIELDS = ("move",)

    def __init__(self, batch: int, n_actions: int, device: torch.device | str = "cpu") -> None:
        self.n_actions = int(n_actions)
        self.move = torch.full((batch,), -1, dtype=torch.long, device=torch.device(device))

    def allowed(self) -> torch.Tensor:
        """``[batch, n_actions]`` bool: the moves each robot may choose now."""
        return allowed_after(self.move, self.n_actions)

    def record(self, action: torch.Tensor, done: torch.Tensor) -> None:
        """This step's moves; robots whose episode ``done`` start the next one with none."""
        self.move = torch.where(done, torch.full_like(action, -1), action)
