"""Losses: the Double-DQN loss of each level (Section 4.3, Eq. 6-7)."""

from navhrl.losses.ddqn import DISTANCES, double_dqn_loss

__all__ = ["DISTANCES", "double_dqn_loss"]
