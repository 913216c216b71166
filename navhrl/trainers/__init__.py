"""Trainers: the hierarchical and the flat agent's training loop (:class:`NavigationTrainer`),
its options, action repeat and the Double-DQN learner of one level."""

from navhrl.trainers.learner import DoubleDQN
from navhrl.trainers.navigation import NavigationTrainer

__all__ = ["DoubleDQN", "NavigationTrainer"]
