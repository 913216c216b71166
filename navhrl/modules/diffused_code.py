"""The place cells' code diffused along the robot's own exploration sequences (the PC-GWR's input).

The learned place cells (SFA + ICA, Section 4.1) vary with the heading at one place and alias
distant places; a GWR fitted on them directly grows a hub node linked to most others
(docs/findings.md). :class:`DiffusedCode` smooths them with what the robot itself recorded, no
pose: ``k`` prototypes are the k-means centres of the exploration frames' cells, standardised and
scaled to unit length (:class:`LocalCode`'s space); consecutive frames of one exploration
sequence (a turn on the spot: the same place at another heading; a forward run: the next place)
link their prototypes; a lazy random walk over those links,

    P = (I + D^-1 A) / 2,   A = T + T^T (diagonal dropped),   D = diag(A 1),

with ``T[i, j]`` the number of consecutive frames going from prototype ``i`` to ``j``, diffuses
the prototypes' mean standardised cells ``V`` for ``t`` steps: ``V_t = P^t V``. An input's code
is the kernel-weighted (Nadaraya-Watson) mean of the rows of ``V_t``, with the weights
``softmax(-||u(x) - c_j||^2 / (2 sigma^2))`` over the prototypes ``c_j`` (``sigma``:
:class:`LocalCode`'s width), standardised over the exploration frames. Diffusion on a graph of
observations is the diffusion-maps idea (Coifman & Lafon 2006); the paper fits the GWR on the
cells as they are.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from navhrl.modules.local_code import LocalCode

__all__ = ["DiffusedCode", "sequence_walk"]


def sequence_walk(labels: Tensor, sequence: Tensor, n_states: int) -> Tensor:
    """``[n_states, n_states]`` lazy random walk ``P = (I + D^-1 A) / 2`` between the states
    (``labels``, one per frame) of consecutive frames of one sequence (rows of ``sequence``
    equal: ``[N]`` or ``[N, k]`` ids), ``A`` the symmetrised transition counts without
    self-transitions; a state with no link to another stays where it is."""
    if labels.ndim != 1 or len(sequence) != len(labels):
        raise ValueError(
            f"sequence_walk needs one label and one sequence id per frame: labels "
            f"{tuple(labels.shape)}, sequence ids {tuple(sequence.shape)}"
        )
    if len(labels) and not 0 <= int(labels.min()) <= int(labels.max()) < n_states:
        raise ValueError(
            f"sequence_walk: labels must lie in [0, {n_states}), got "
            f"[{int(labels.min())}, {int(labels.max())}]"
        )
    ids = sequence.reshape(len(sequence), -1)
    linked = (ids[1:] == ids[:-1]).all(-1)
    src, dst = labels[:-1][linked], labels[1:][linked]
    counts = torch.zeros(n_states, n_states, dtype=torch.float64)
    counts.index_put_((src, dst), torch.ones(len(src), dtype=torch.float64), accumulate=True)
    adjacency = counts + counts.T
    adjacency.fill_diagonal_(0)
    degree = adjacency.sum(1, keepdim=True)
    eye = torch.eye(n_states, dtype=torch.float64)
    step = torch.where(degree > 0, adjacency / degree.clamp(min=1e-300), eye)
    return 0.5 * (eye + step)


class DiffusedCode(nn.Module):
    """``[..., n_cells]`` place cells -> ``[..., n_cells]`` diffused, standardised code (see the
    module docstring). Build it with :meth:`fit`; the prototypes (a :class:`LocalCode`), the
    diffused values and the output statistics are buffers, saved with the map that uses it."""

    values: Tensor
    out_mean: Tensor
    out_std: Tensor

    def __init__(self, n_cells: int, n_prototypes: int) -> None:
        super().__init__()
        self.prototypes = LocalCode(n_cells, n_prototypes)
        self.register_buffer("values", torch.zeros(n_prototypes, n_cells))
        self.register_buffer("out_mean", torch.zeros(n_cells))
        self.register_buffer("out_std", torch.ones(n_cells))

    @property
    def n_cells(self) -> int:
        return self.prototypes.n_cells

    @property
    def n_prototypes(self) -> int:
        return self.prototypes.out_dim

    @property
    def out_dim(self) -> int:
        """The code's size (one value per cell)."""
        return self.values.shape[1]

    def weights(self, cells: Tensor) -> Tensor:
        """``[..., n_prototypes]`` kernel weights of the prototypes (rows sum to 1)."""
        return self.prototypes.weights(cells)

    def raw(self, cells: Tensor) -> Tensor:
        """The kernel-weighted mean of the prototypes' diffused cells, before standardising."""
        return self.weights(cells) @ self.values.to(cells.dtype)

    def forward(self, cells: Tensor) -> Tensor:
        return (self.raw(cells) - self.out_mean.to(cells.dtype)) / self.out_std.to(cells.dtype)

    @classmethod
    @torch.no_grad()
    def fit(
        cls,
        cells: Tensor,
        sequence: Tensor,
        n_prototypes: int = 512,
        steps: int = 20,
        width: float = 1.0,
        seed: int = 0,
    ) -> DiffusedCode:
        """Prototypes of ``cells`` ``[N, n_cells]`` (the exploration frames' place cells, in
        recording order) as :meth:`LocalCode.fit` (seeded by ``seed``), their mean
        standardised cells diffused ``steps`` steps of :func:`sequence_walk` over ``sequence``
        (one id per frame, ``[N]`` or ``[N, k]``), and the output statistics over ``cells``."""
        if steps < 0:
            raise ValueError(f"DiffusedCode.fit: steps must be >= 0, got {steps}")
        if len(sequence) != len(cells):
            raise ValueError(
                f"DiffusedCode.fit: {len(sequence)} sequence ids for {len(cells)} frames"
            )
        prototypes = LocalCode.fit(cells, n_prototypes, width, seed).double()
        x = cells.double()
        labels = torch.cdist(prototypes.unit(x), prototypes.centres).argmin(1)
        z = (x - prototypes.mean) / prototypes.std
        counts = torch.bincount(labels, minlength=n_prototypes).double().clamp(min=1)
        values = torch.zeros(n_prototypes, x.shape[1], dtype=torch.float64)
        values = values.index_add_(0, labels, z) / counts[:, None]
        walk = sequence_walk(labels, torch.as_tensor(sequence), n_prototypes)
        for _ in range(steps):
            values = walk @ values
        out = cls(x.shape[1], n_prototypes).double()
        out.prototypes, out.values = prototypes, values
        code = out.raw(x)
        out.out_mean, out.out_std = code.mean(0), code.std(0).clamp(min=1e-12)
        return out.float()
