"""The place cells filtered over the robot's own steps: a forward (Bayes) filter whose states are
prototypes of the exploration frames' cells and whose motion model is the exploration walk.

One frame's learned place cells (SFA + ICA, Section 4.1) now and then match a distant place
better than the robot's own (docs/findings.md). :class:`PlaceFilter` keeps a belief ``b`` over
``k`` prototypes (:class:`LocalCode`'s k-means centres of the exploration frames' cells) and
updates it at every env step,

    b_0 ∝ w(x_0),        b_t ∝ (b_{t-1} P) * w(x_t),        b <- (1 - f) b + f / k,

with ``w(x)`` the prototypes' kernel weights of the step's cells (softmax of
``-||u(x) - c_j||^2 / (2 sigma^2)``, :class:`LocalCode`'s unit vectors and width), ``P`` the lazy
walk between the prototypes of consecutive frames of one exploration sequence
(:func:`navhrl.modules.diffused_code.sequence_walk`: a turn on the spot links the headings of a
place, a forward run the next place) and the floor ``f`` a chance of being anywhere. Its output
is the belief's mean cells ``b M`` (``M``: each prototype's mean exploration cells): a vector of
place cells that the Q-networks and the PC-GWR read as they read the frame's own. No pose. This
is an HMM's forward recursion (Rabiner 1989) on a graph of the robot's own observations; the
paper reads the cells of one frame.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from navhrl.modules.diffused_code import sequence_walk
from navhrl.modules.local_code import LocalCode

__all__ = ["PlaceFilter"]


class PlaceFilter(nn.Module):
    """Belief over ``n_prototypes`` prototypes of the place cells, updated step by step (see the
    module docstring). Build it with :meth:`fit`."""

    walk: Tensor
    means: Tensor

    def __init__(self, n_cells: int, n_prototypes: int, floor: float = 1e-3) -> None:
        super().__init__()
        if not 0 <= floor < 1:
            raise ValueError(f"PlaceFilter: floor must be in [0, 1), got {floor}")
        self.prototypes = LocalCode(n_cells, n_prototypes)
        self.register_buffer("walk", torch.eye(n_prototypes))
        self.register_buffer("means", torch.zeros(n_prototypes, n_cells))
        self.floor = float(floor)

    @property
    def n_cells(self) -> int:
        return self.prototypes.n_cells

    @property
    def n_prototypes(self) -> int:
        return self.prototypes.out_dim

    def weights(self, cells: Tensor) -> Tensor:
        """``[..., n_prototypes]`` kernel weights of the prototypes for ``cells`` (sum 1)."""
        return self.prototypes.weights(cells)

    def _floored(self, belief: Tensor) -> Tensor:
        return (1 - self.floor) * belief + self.floor / belief.shape[-1]

    def start(self, cells: Tensor) -> Tensor:
        """The belief after the first frame's ``cells`` of an episode."""
        return self._floored(self.weights(cells))

    def update(self, belief: Tensor, cells: Tensor) -> Tensor:
        """The belief after one step to a frame with ``cells``."""
        post = (belief @ self.walk.to(belief.dtype)) * self.weights(cells)
        return self._floored(post / post.sum(-1, keepdim=True).clamp(min=1e-30))

    def decode(self, belief: Tensor) -> Tensor:
        """``[..., n_cells]``: the belief's mean cells, the filter's output."""
        return belief @ self.means.to(belief.dtype)

    @torch.no_grad()
    def filter_sequences(self, cells: Tensor, sequence: Tensor) -> Tensor:
        """``[N, n_cells]``: the filter's output along recorded frames ``cells [N, n_cells]``,
        started (:meth:`start`) at each sequence's first frame and stepped (:meth:`update`)
        between consecutive frames of one sequence (``sequence``: one id per frame, ``[N]`` or
        ``[N, k]``, as in :meth:`fit`): what the networks read along the robot's own
        exploration."""
        if cells.ndim != 2 or len(sequence) != len(cells):
            raise ValueError(
                f"PlaceFilter.filter_sequences needs [N, n_cells] cells and one sequence id "
                f"per frame: cells {tuple(cells.shape)}, sequence ids {tuple(sequence.shape)}"
            )
        n = len(cells)
        ids = torch.as_tensor(sequence).reshape(n, -1)
        first = torch.ones(n, dtype=torch.bool)
        first[1:] = (ids[1:] != ids[:-1]).any(-1)
        index = torch.arange(n)
        step = index - torch.cummax(torch.where(first, index, 0), 0).values
        belief = torch.empty(n, self.n_prototypes, dtype=cells.dtype)
        for t in range(int(step.max()) + 1 if n else 0):
            at = (step == t).nonzero().squeeze(1)
            if t == 0:
                belief[at] = self.start(cells[at]).to(cells.dtype)
            else:
                belief[at] = self.update(belief[at - 1], cells[at])
        return self.decode(belief)

    @classmethod
    @torch.no_grad()
    def fit(
        cls,
        cells: Tensor,
        sequence: Tensor,
        n_prototypes: int = 512,
        floor: float = 1e-3,
        seed: int = 0,
    ) -> PlaceFilter:
        """Prototypes of ``cells`` ``[N, n_cells]`` (the exploration frames' place cells, in
        recording order) as :meth:`LocalCode.fit` (width 1, seeded by ``seed``), the walk
        between them over ``sequence`` (one id per frame, ``[N]`` or ``[N, k]``) and their mean
        cells."""
        if len(sequence) != len(cells):
            raise ValueError(
                f"PlaceFilter.fit: {len(sequence)} sequence ids for {len(cells)} frames"
            )
        prototypes = LocalCode.fit(cells, n_prototypes, 1.0, seed).double()
        x = cells.double()
        labels = torch.cdist(prototypes.unit(x), prototypes.centres).argmin(1)
        counts = torch.bincount(labels, minlength=n_prototypes).double().clamp(min=1)
        means = torch.zeros(n_prototypes, x.shape[1], dtype=torch.float64)
        means = means.index_add_(0, labels, x) / counts[:, None]
        out = cls(x.shape[1], n_prototypes, floor)
        out.prototypes = prototypes.float()
        out.walk = sequence_walk(labels, torch.as_tensor(sequence), n_prototypes).float()
        out.means = means.float()
        return out
