"""Losses: the Double-DQN loss of each level (Section 4.3, Eq. 6-7)."""

from navhrl.losses.ddqn import (
    DISTANCES,
    ReplayedBatch,
    double_dqn_loss,
    replayed_batch,
    replayed_loss,
)

__all__ = ["DISTANCES", "ReplayedBatch", "double_dqn_loss", "replayed_batch", "replayed_loss"]
