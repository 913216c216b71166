"""Quadratic expansion used inside each SFA node (Zhou et al. 2019, Section 4.1, Figure 1)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["QuadraticExpansion"]

_GATHER_MAX_ROWS = 256  # below this, one gather beats n small feature-major products


class QuadraticExpansion(nn.Module):
    """Map ``x`` of shape ``[..., n]`` to ``[x_i] + [x_i * x_j for i <= j]``.

    The monomials follow ``torch.triu_indices(n, n)`` (row-major upper triangle:
    ``x0*x0, x0*x1, ..., x0*x_{n-1}, x1*x1, ...``), output dimension ``n + n(n+1)/2``
    (like MDP's ``QuadraticExpansionNode``: it makes the following linear SFA quadratic).

    Small batches (``N <= 256`` rows) gather with the triu indices (``index_select``); large
    ones compute the products feature-major (``[n, N]``, one contiguous block per row of the
    upper triangle), several times faster on CPU than gathering. Both give identical values.

    Args:
        input_dim: ``n``; if given, inputs are checked against it.
    """

    def __init__(self, input_dim: int | None = None) -> None:
        super().__init__()
        if input_dim is not None and (int(input_dim) != input_dim or input_dim < 1):
            raise ValueError(
                f"QuadraticExpansion: input_dim must be a positive integer, got {input_dim!r}"
            )
        self.input_dim = None if input_dim is None else int(input_dim)
        n = 0 if input_dim is None else self.input_dim
        rows, cols = torch.triu_indices(n, n)
        self.register_buffer("rows", rows, persistent=False)
        self.register_buffer("cols", cols, persistent=False)

    @staticmethod
    def output_dim_for(input_dim: int) -> int:
        """Output dimension ``n + n(n+1)/2`` for ``n = input_dim``."""
        return input_dim + input_dim * (input_dim + 1) // 2

    @property
    def output_dim(self) -> int | None:
        return None if self.input_dim is None else self.output_dim_for(self.input_dim)

    def _check(self, x: Tensor) -> int:
        if x.ndim == 0:
            raise ValueError("QuadraticExpansion: expected input of shape [..., n], got a scalar")
        n = x.shape[-1]
        if self.input_dim is not None and n != self.input_dim:
            raise ValueError(
                f"QuadraticExpansion: expected input of shape [..., {self.input_dim}], "
                f"got {tuple(x.shape)}"
            )
        return n

    def forward(self, x: Tensor) -> Tensor:
        n = self._check(x)
        lead, flat = x.shape[:-1], x.reshape(-1, n)
        if flat.shape[0] <= _GATHER_MAX_ROWS:
            if self.input_dim is None:
                rows, cols = torch.triu_indices(n, n, device=x.device)
            else:
                rows, cols = self.rows, self.cols
            prods = flat.index_select(1, rows) * flat.index_select(1, cols)
            return torch.cat([flat, prods], 1).reshape(*lead, -1)
        out = self.feature_major(flat.T.contiguous())
        # The transposed view reshapes without a copy; matmuls accept it as is.
        return out.T.reshape(*lead, out.shape[0])

    def feature_major(self, xt: Tensor, out: Tensor | None = None) -> Tensor:
        """The expansion of feature-major ``xt [n, N]`` as ``[n + n(n+1)/2, N]`` (into ``out``
        if given): one contiguous block of products per row of the upper triangle."""
        n = xt.shape[0]
        if out is None:
            out = xt.new_empty(self.output_dim_for(n), xt.shape[1])
        out[:n] = xt
        row = n
        for i in range(n):
            torch.mul(xt[i : i + 1], xt[i:], out=out[row : row + n - i])
            row += n - i
        return out

    @staticmethod
    def reference(x: Tensor) -> Tensor:
        """Same result via triu-index gathering (slower; for tests and clarity)."""
        n = x.shape[-1]
        rows, cols = torch.triu_indices(n, n, device=x.device)
        return torch.cat([x, x[..., rows] * x[..., cols]], dim=-1)

    def extra_repr(self) -> str:
        return f"input_dim={self.input_dim}, output_dim={self.output_dim}"
