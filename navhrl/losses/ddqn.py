"""The Double-DQN loss of Eq. 6-7 on the tensors of a sampled batch (Section 4.3).

``double_dqn_loss`` is what TorchRL's ``DQNLoss(double_dqn=True, delay_value=True)`` with its
TD(0) estimator computes, written on the batch's tensors so that an update costs little more than
its arithmetic: ``mean(distance(Q(s, a), y))`` with ``y = r + gamma^n (1 - terminated)
Q(s', argmax_{a' allowed} Q(s', a'); theta^-)``. ``n`` is the transition's ``steps_to_next_obs``
(an option's length, Eq. 4/6; 1 without the key), as in TorchRL's estimator.

:class:`ReplayedBatch` holds a sample's tensors with the online network's input features
computed once, so that a run of mini-batch updates (:func:`replayed_loss`) costs each mini-batch
only the MLP passes; both paths give the same loss to the bit (tested).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torch.nn import functional as F

__all__ = ["DISTANCES", "ReplayedBatch", "double_dqn_loss", "replayed_batch", "replayed_loss"]

#: the TD-error distances of ``DQNLoss``'s ``loss_function``, reduced by the mean
DISTANCES: dict[str, Callable[[Tensor, Tensor], Tensor]] = {
    "l2": F.mse_loss,
    "smooth_l1": F.smooth_l1_loss,
    "l1": F.l1_loss,
}


class ReplayedBatch(NamedTuple):
    """A replayed sample's tensors as the loss reads them (``N`` rows)."""

    features: Tensor  #: ``[N, F]`` the online network's input features at ``s``
    action: Tensor  #: ``[N, 1]`` the action taken, as an index
    next_features: Tensor  #: ``[N, F]`` the online network's input features at ``s'``
    next_blocked: Tensor | None  #: ``[N, A]`` True where an action is not allowed at ``s'``
    reward: Tensor  #: ``[N]``
    bootstrap: Tensor  #: ``[N]`` ``gamma^n (1 - terminated)``, the weight of ``Q(s', a*)``

    def rows(self, start: int, stop: int) -> ReplayedBatch:
        """Rows ``start:stop`` of every tensor (views)."""
        return ReplayedBatch(*(None if t is None else t[start:stop] for t in self))


def replayed_batch(
    features: Callable[..., Tensor],
    batch: TensorDictBase,
    in_keys: Sequence[str],
    gamma: float,
    action_mask_key: str | None = None,
) -> ReplayedBatch:
    """:class:`ReplayedBatch` of ``batch`` (the keys of :func:`double_dqn_loss`), with
    ``features`` (the online network's input transform) applied to the ``in_keys`` tensors at
    ``s`` and ``s'``."""
    return ReplayedBatch(
        features(*(batch.get(key) for key in in_keys)),
        batch.get("action").unsqueeze(-1),
        features(*(batch.get(("next", key)) for key in in_keys)),
        *_target_terms(batch, gamma, action_mask_key),
    )


def replayed_loss(
    head: nn.Module, batch: ReplayedBatch, target_values: Tensor, distance: str = "smooth_l1"
) -> Tensor:
    """The Double-DQN loss of ``batch`` where ``head`` maps the online features to Q-values
    and ``target_values`` ``[N, A]`` are the target network's Q-values at ``s'``."""
    q = head(batch.features).gather(-1, batch.action).squeeze(-1)
    with torch.no_grad():
        choice = head(batch.next_features)
    return _td_loss(q, choice, target_values, batch, distance)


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
        choice, target_values = online(*following), target(*following)
    terms = _target_terms(batch, gamma, action_mask_key)
    return _td_loss(q, choice, target_values, terms, distance)


class _TargetTerms(NamedTuple):
    next_blocked: Tensor | None
    reward: Tensor
    bootstrap: Tensor


def _target_terms(batch: TensorDictBase, gamma: float, action_mask_key: str | None) -> _TargetTerms:
    """What the target ``y`` needs besides the Q-values: the actions blocked at ``s'``, ``r``
    and ``gamma^n (1 - terminated)``."""
    alive = ~batch.get(("next", "terminated")).reshape(-1)
    steps = batch.get("steps_to_next_obs", None)
    discount = gamma if steps is None else gamma ** steps.reshape(-1)
    mask = batch.get(("next", action_mask_key)) if action_mask_key is not None else None
    return _TargetTerms(
        None if mask is None else ~mask,
        batch.get(("next", "reward")).reshape(-1),
        discount * alive,
    )


def _td_loss(
    q: Tensor,
    choice: Tensor,
    target_values: Tensor,
    terms: ReplayedBatch | _TargetTerms,
    distance: str,
) -> Tensor:
    """``distance(Q(s, a), r + gamma^n (1 - terminated) Q(s', argmax_allowed choice; theta^-))``
    given ``Q(s, a)``, the online Q-values at ``s'`` and the target's."""
    with torch.no_grad():
        if terms.next_blocked is not None:
            choice = choice.masked_fill(terms.next_blocked, -torch.inf)
        best = choice.argmax(-1, keepdim=True)
        value = target_values.gather(-1, best).squeeze(-1)
        y = terms.reward + terms.bootstrap * value
    return DISTANCES[distance](q, y)
