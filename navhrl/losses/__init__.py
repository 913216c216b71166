"""Losses and learners: the Double-DQN learner of one level (Section 4.3, Eq. 6-7)."""

from navhrl.losses.ddqn import DoubleDQN

__all__ = ["DoubleDQN"]
