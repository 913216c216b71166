"""A local code of the place cells: Gaussian bumps around prototypes of what the robot saw.

The learned place cells (SFA + ICA, Section 4.1) code the position in a few broad, overlapping
and partly aliased components; a Q-network fed them directly must learn a sharply nonlinear map
of them, and its greedy policy keeps changing while it learns (docs/findings.md). Ideal place
cells (Gaussian fields of the true position) do not show this. :class:`LocalCode` builds such a
code from the learned cells alone, with no pose: the exploration frames' cells are standardised
and scaled to unit length (the PC-GWR's input space, ``map.normalise=unit``), ``k`` prototypes are
the k-means centres of those frames, and each input becomes ``k`` activities

    a_j(x) = exp(-||u(x) - c_j||^2 / (2 sigma^2)),   u(x) = z(x) / ||z(x)||,

with ``z`` the standardised cells and ``sigma`` = ``width`` x the median distance from a centre
to its nearest other centre. It is a fixed (not learned) first layer of the Q-networks, in the
manner of an RBF network's hidden layer (Moody & Darken 1989); the paper feeds the cells as they
are.
"""

from __future__ import annotations

import torch
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits
from torch import Tensor, nn

from navhrl.modules.topological_map import standardised_unit

__all__ = ["LocalCode"]


class LocalCode(nn.Module):
    """``[..., n_cells]`` place cells -> ``[..., n_centres]`` Gaussian activities around fixed
    centres in the standardised, unit-length cell space (see the module docstring).

    Build it with :meth:`fit`; the statistics, centres and width are buffers, saved with the
    network that uses it.
    """

    mean: Tensor
    std: Tensor
    centres: Tensor
    sigma: Tensor

    def __init__(self, n_cells: int, n_centres: int) -> None:
        super().__init__()
        if n_cells < 1 or n_centres < 1:
            raise ValueError(
                f"LocalCode needs n_cells >= 1 and n_centres >= 1, got {n_cells} and {n_centres}"
            )
        self.register_buffer("mean", torch.zeros(n_cells))
        self.register_buffer("std", torch.ones(n_cells))
        self.register_buffer("centres", torch.zeros(n_centres, n_cells))
        self.register_buffer("sigma", torch.tensor(1.0))

    @property
    def n_cells(self) -> int:
        return self.centres.shape[1]

    @property
    def out_dim(self) -> int:
        """The number of activities (centres)."""
        return self.centres.shape[0]

    def unit(self, cells: Tensor) -> Tensor:
        """The standardised cells scaled to unit length, ``u(x)``."""
        if cells.shape[-1] != self.n_cells:
            raise ValueError(
                f"LocalCode: expected place cells [..., {self.n_cells}], got {tuple(cells.shape)}"
            )
        return standardised_unit(cells, self.mean.to(cells.dtype), self.std.to(cells.dtype))

    def squared_distances(self, cells: Tensor) -> Tensor:
        """``[..., n_centres]`` squared distances ``||u(x) - c_j||^2`` to the centres."""
        u = self.unit(cells)
        c = self.centres.to(u.dtype)
        # ||u - c||^2 = 2 - 2 u.c for unit u; centres (means of unit vectors) are shorter
        return (u.square().sum(-1, keepdim=True) - 2 * u @ c.T + c.square().sum(-1)).clamp(min=0)

    def forward(self, cells: Tensor) -> Tensor:
        d2 = self.squared_distances(cells)
        return torch.exp(-d2 / (2 * self.sigma.to(d2.dtype).square()))

    def weights(self, cells: Tensor) -> Tensor:
        """``[..., n_centres]`` the bumps normalised to sum 1 (a softmax of
        ``-d^2 / (2 sigma^2)``): the kernel weights of a lookup among the centres."""
        d2 = self.squared_distances(cells)
        return torch.softmax(-d2 / (2 * self.sigma.to(d2.dtype).square()), dim=-1)

    @classmethod
    @torch.no_grad()
    def fit(
        cls, cells: Tensor, n_centres: int = 64, width: float = 1.0, seed: int = 0
    ) -> LocalCode:
        """Statistics from ``cells`` ``[N, n_cells]`` (the exploration frames' place cells), then
        ``n_centres`` k-means centres of their unit vectors (scikit-learn, k-means++ seeded by
        ``seed``, one thread: the same centres on any machine load) and the bumps' width."""
        if cells.ndim != 2 or not cells.shape[0]:
            raise ValueError(
                f"LocalCode.fit needs place cells [N, n_cells], got {tuple(cells.shape)}"
            )
        if not 2 <= n_centres <= len(cells):
            raise ValueError(
                f"LocalCode.fit: n_centres must be in [2, {len(cells)}] (the frames given), "
                f"got {n_centres}"
            )
        if not width > 0:
            raise ValueError(f"LocalCode.fit: width must be > 0, got {width}")
        if not torch.isfinite(cells).all():
            raise ValueError("LocalCode.fit: the place cells contain NaN or inf")
        x = cells.double()
        out = cls(cells.shape[1], n_centres)
        out.mean = x.mean(0)
        out.std = x.std(0).clamp(min=1e-12)
        u = out.unit(x)
        with threadpool_limits(1):
            km = KMeans(n_centres, init="k-means++", n_init=1, random_state=seed).fit(u.numpy())
        centres = torch.from_numpy(km.cluster_centers_)
        gaps = torch.cdist(centres, centres) + torch.diag(torch.full((n_centres,), torch.inf))
        sigma = width * gaps.min(1).values.median()
        if not sigma > 0:
            raise ValueError("LocalCode.fit: the centres coincide (too few distinct frames)")
        out.centres, out.sigma = centres, sigma
        return out.float()
