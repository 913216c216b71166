"""Q-networks of the hierarchical agent (Section 4.3, Figure 8b) and of the flat D-DQN baseline.

* :class:`H_DQN` — high level: place-cell activities ``[..., n_cells]`` -> one Q-value per
  subgoal (PC-GWR node), ``Q_H(s, g)``.
* :class:`L_DQN` — low level: place cells and the one-hot subgoal ``[..., n_subgoals]`` -> one
  Q-value per compass action, ``Q_L(s, g, a)``.
* :class:`FlatDQN` — the baseline: place cells -> one Q-value per compass action.

The paper gives the inputs and outputs (30 place cells, 14 subgoals, 8 actions) but Figure 8b's
layer sizes are not in the text; here every network is an MLP with ReLU hidden layers whose sizes
are configurable (``hidden``). Defaults: ``(64, 64)`` for the high level (a small N-way choice),
``(128, 128)`` for the low level (it must learn one reaching policy per subgoal) and the flat
baseline. The output layer is linear (Q-values are unbounded).

Every network standardises its place-cell input with fixed statistics (:class:`Standardize`,
identity by default; the navigation stage sets the mean and standard deviation of the cells over
the exploration data). The cells' scale is arbitrary (ICA outputs, standard deviations of
0.04-0.2 across the arena), and an MLP learns faster from unit-scale inputs; the paper does not
say how it fed them.

With ``code`` (e.g. :class:`navhrl.modules.local_code.LocalCode`, ``agent.input_code=local``) a
network reads that module's output instead of the standardised cells: the module replaces
:class:`Standardize` as the input layer ``norm`` (its ``out_dim`` sets the MLP's input size).

Every network is a :class:`QNet`: :meth:`QNet.features` (the standardised, concatenated input)
then :attr:`QNet.net` (the MLP). A learner computes the features of a whole replayed sample once
and runs only the MLP per mini-batch (:meth:`navhrl.trainers.learner.DoubleDQN.learn`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["H_DQN", "L_DQN", "FlatDQN", "QNet", "Standardize", "mlp"]


def mlp(n_in: int, n_out: int, hidden: Sequence[int]) -> nn.Sequential:
    """``Linear -> ReLU`` for every hidden size, then a linear output layer."""
    if n_in < 1 or n_out < 1 or any(h < 1 for h in hidden):
        raise ValueError(
            f"layer sizes must be >= 1, got in={n_in}, hidden={list(hidden)}, out={n_out}"
        )
    layers: list[nn.Module] = []
    sizes = [n_in, *hidden]
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-1], n_out))
    return nn.Sequential(*layers)


class Standardize(nn.Module):
    """``clamp((x - mean) / std, -clip, clip)`` with fixed (non-learned) statistics, saved with
    the network. ``clip`` bounds the heavy tails of sparse (ICA) codes, whose rare large values
    (10-20 standard deviations near walls) otherwise make the Q-learning targets diverge."""

    mean: Tensor
    std: Tensor
    clip: Tensor

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("clip", torch.tensor(float("inf")))

    @torch.no_grad()
    def set(
        self, mean: Tensor, std: Tensor, clip: float | None = None, min_std: float = 1e-6
    ) -> Standardize:
        """Set the statistics (``std`` is clamped to ``min_std``; ``clip=None``: no clipping)."""
        self.mean.copy_(mean.reshape(self.mean.shape))
        self.std.copy_(std.reshape(self.std.shape).clamp(min=min_std))
        self.clip.fill_(float("inf") if clip is None else float(clip))
        return self

    def forward(self, x: Tensor) -> Tensor:
        z = (x - self.mean) / self.std
        return z.clamp(-self.clip, self.clip)


def _check_dim(x: Tensor, dim: int, name: str) -> None:
    if x.shape[-1] != dim:
        raise ValueError(f"{name} must have last dimension {dim}, got shape {tuple(x.shape)}")


class QNet(nn.Module):
    """``net(features(*inputs))``: Q-values from the place cells through the input layer
    ``norm`` (:class:`Standardize`, or a given ``code``), plus whatever :meth:`features`
    concatenates to them."""

    n_cells: int
    norm: nn.Module
    net: nn.Sequential

    def _set_input_layer(self, n_cells: int, code: nn.Module | None) -> int:
        """``norm`` = ``code`` or a :class:`Standardize`; returns its output size."""
        self.n_cells = int(n_cells)
        if code is None:
            self.norm = Standardize(self.n_cells)
            return self.n_cells
        if getattr(code, "n_cells", self.n_cells) != self.n_cells:
            raise ValueError(f"code reads {code.n_cells} place cells, the network {self.n_cells}")
        self.norm = code
        return int(code.out_dim)

    def features(self, cells: Tensor) -> Tensor:
        """The MLP's input: the place cells ``[..., n_cells]`` through ``norm``."""
        _check_dim(cells, self.n_cells, "place_cells")
        return self.norm(cells)

    def forward(self, *inputs: Tensor) -> Tensor:
        return self.net(self.features(*inputs))


class H_DQN(QNet):  # noqa: N801 (the paper's name)
    """``Q_H(s, g)``: place cells ``[..., n_cells]`` -> subgoal Q-values ``[..., n_subgoals]``."""

    def __init__(
        self,
        n_cells: int = 30,
        n_subgoals: int = 14,
        hidden: Sequence[int] = (64, 64),
        code: nn.Module | None = None,
    ):
        super().__init__()
        n_in = self._set_input_layer(n_cells, code)
        self.n_subgoals = int(n_subgoals)
        self.net = mlp(n_in, self.n_subgoals, hidden)


class L_DQN(QNet):  # noqa: N801 (the paper's name)
    """``Q_L(s, g, a)``: place cells ``[..., n_cells]`` and the one-hot subgoal
    ``[..., n_subgoals]`` (concatenated) -> action Q-values ``[..., n_actions]``."""

    def __init__(
        self,
        n_cells: int = 30,
        n_subgoals: int = 14,
        n_actions: int = 8,
        hidden: Sequence[int] = (128, 128),
        code: nn.Module | None = None,
    ):
        super().__init__()
        n_in = self._set_input_layer(n_cells, code)
        self.n_subgoals, self.n_actions = int(n_subgoals), int(n_actions)
        self.net = mlp(n_in + self.n_subgoals, self.n_actions, hidden)

    def features(self, cells: Tensor, subgoal: Tensor) -> Tensor:  # type: ignore[override]
        """The cells through ``norm`` and the one-hot subgoal, concatenated."""
        _check_dim(cells, self.n_cells, "place_cells")
        _check_dim(subgoal, self.n_subgoals, "subgoal (one-hot)")
        return torch.cat([self.norm(cells), subgoal.to(cells.dtype)], -1)


class FlatDQN(QNet):
    """The D-DQN baseline: place cells ``[..., n_cells]`` -> Q-values ``[..., n_actions]``."""

    def __init__(
        self,
        n_cells: int = 30,
        n_actions: int = 8,
        hidden: Sequence[int] = (128, 128),
        code: nn.Module | None = None,
    ):
        super().__init__()
        n_in = self._set_input_layer(n_cells, code)
        self.n_actions = int(n_actions)
        self.net = mlp(n_in, self.n_actions, hidden)
