"""The Double-DQN loss of Eq. 6-7 on the tensors of a sampled batch (Section 4.3).

``double_dqn_loss`` is what TorchRL's ``DQNLoss(double_dqn=True, delay_value=True)`` with its
TD(0) estimator computes, written on the batch's tensors so that an update costs little more than
its arithmetic: ``mean(distance(Q(s, a), y))`` with ``y = r + gamma^n (1 - terminated)
Q(s', argmax_{a' allowed} Q(s', a'); theta^-)``. ``n`` is the transition's ``steps_to_next_obs``
(an option's length, Eq. 4/6; 1 without the key), as in TorchRL's estimator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torch.nn import functional as F

__all__ = ["DISTANCES", "double_dqn_loss"]

#: the TD-error distances of ``DQNLoss``'s ``loss_function``, reduced by the mean
DISTANCES: dict[str, Callable[[Tensor, Tensor], Tensor]] = {
    "l2": F.mse_loss,
    "smooth_l1": F.smooth_l1_loss,
    "l1": F.l1_loss,
}


def double_dqn_loss(
    online: nn.Module,
    target: nn.Module,
    batch: TensorDictBase,
    in_keys: Sequence[str],
    gamma: float,
    distance: str = "smooth_l1",
    action_mask_key: str | None = None,
) -> Tensor:
    """The Double-DQN loss of ``batch`` (``in_keys``, ``action`` as an index, ``("next",
    in_keys | reward | terminated)``, optionally ``steps_to_next_obs`` and ``("next",
    action_mask_key)``, True where an action is allowed at ``s'``). ``online`` and ``target``
    map the ``in_keys`` tensors, in order, to Q-values ``[B, n_actions]``."""
    if distance not in DISTANCES:
        raise ValueError(f"distance must be one of {sorted(DISTANCES)}, got {distance!r}")
    state = [batch.get(key) for key in in_keys]
    following = [batch.get(("next", key)) for key in in_keys]
    q = online(*state).gather(-1, batch.get("action").unsqueeze(-1)).squeeze(-1)
    with torch.no_grad():
        choice = online(*following)
        if action_mask_key is not None:
            choice = choice.masked_fill(~batch.get(("next", action_mask_key)), -torch.inf)
        best = choice.argmax(-1, keepdim=True)
        value = target(*following).gather(-1, best).squeeze(-1)
        reward = batch.get(("next", "reward")).reshape(q.shape)
        alive = ~batch.get(("next", "terminated")).reshape(q.shape)
        steps = batch.get("steps_to_next_obs", None)
        discount = gamma if steps is None else gamma ** steps.reshape(q.shape)
        y = reward + discount * alive * value
    return DISTANCES[distance](q, y)
