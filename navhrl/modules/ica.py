"""Symmetric FastICA: the sparse-coding top layer (Zhou et al. 2019, Section 4.1, Figure 1)."""

from __future__ import annotations

import warnings

import torch
from torch import Tensor, nn

from navhrl.modules.sfa import _as_tensor, as_features, check_finite, load_resizable_buffers

__all__ = ["ICA", "amari_index"]

_F64 = torch.float64
_NONLINEARITIES = ("logcosh", "cube")
_PATIENCE = 20


def amari_index(p: Tensor) -> float:
    """Amari index of the global system ``p`` (mixing followed by unmixing), in ``[0, 1]``;
    0 iff ``p`` is a scaled permutation (sources recovered up to order, sign and scale)."""
    p = p.abs().to(_F64)
    k = p.shape[0]
    rows = (p.sum(1) / p.max(1).values - 1).sum()
    cols = (p.sum(0) / p.max(0).values - 1).sum()
    return float((rows + cols) / (2 * k * (k - 1)))


def _sym_decorrelate(w: Tensor) -> Tensor:
    """``(W W^T)^{-1/2} W``: makes the rows of ``w`` orthonormal."""
    evals, evecs = torch.linalg.eigh(w @ w.T)
    return evecs @ torch.diag(evals.clamp_min(1e-30).rsqrt()) @ evecs.T @ w


class ICA(nn.Module):
    """Independent component analysis by symmetric FastICA (Hyvaerinen 1999) on whitened data.

    The paper uses MDP's CuBICA node on top of the last SFA layer to obtain sparse, localised
    place/head-direction cell codes; FastICA solves the same problem (maximal non-Gaussianity of
    the rotated whitened signal). ``y = (x - mean) @ unmixing``; outputs have unit variance and
    each output's sign is chosen so that its skewness is non-negative (sparse, positive bumps).

    Args:
        n_components: number of components (``None``: the input dimension).
        nonlinearity: ``"logcosh"`` (robust, default) or ``"cube"`` (kurtosis).
        max_iter: maximum fixed-point iterations.
        tol: convergence when ``max |1 - |<w_new, w_old>|| < tol`` over components.
        seed: seed of the ``torch.Generator`` drawing the initial rotation.
        rank_tol: relative eigenvalue threshold for near-null whitening directions.
    """

    unmixing: Tensor
    mean: Tensor

    _BUFFERS = ("unmixing", "mean")

    def __init__(
        self,
        n_components: int | None = None,
        nonlinearity: str = "logcosh",
        max_iter: int = 1000,
        tol: float = 1e-4,
        seed: int = 0,
        rank_tol: float = 1e-10,
    ) -> None:
        super().__init__()
        if nonlinearity not in _NONLINEARITIES:
            raise ValueError(
                f"ICA: nonlinearity must be one of {_NONLINEARITIES}, got {nonlinearity!r}"
            )
        if n_components is not None and n_components < 1:
            raise ValueError(f"ICA: n_components must be positive, got {n_components!r}")
        if max_iter < 1 or tol <= 0:
            raise ValueError(f"ICA: need max_iter >= 1 and tol > 0, got {max_iter!r}, {tol!r}")
        self.n_components = n_components
        self.nonlinearity = nonlinearity
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.seed = int(seed)
        self.rank_tol = float(rank_tol)
        k = 0 if n_components is None else int(n_components)
        self.register_buffer("unmixing", torch.empty(0, k, dtype=_F64))  # [D, k]
        self.register_buffer("mean", torch.empty(0, dtype=_F64))  # [D]
        self.n_iter = 0
        self.converged = False
        self.step_size = 1.0  # final damping of the last fit (1: plain FastICA)

    @property
    def is_trained(self) -> bool:
        return self.unmixing.numel() > 0

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        load_resizable_buffers(self, state_dict, prefix, self._BUFFERS)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def extra_repr(self) -> str:
        return f"n_components={self.n_components}, nonlinearity={self.nonlinearity!r}"

    def _check_fit_input(self, x: Tensor) -> Tensor:
        x = _as_tensor(x, "ICA.fit")
        if x.ndim != 2:
            raise ValueError(f"ICA.fit: expected shape [T, D], got {tuple(x.shape)}")
        if x.shape[0] < 2 or x.shape[1] < 1:
            raise ValueError(f"ICA.fit: need >= 2 samples and >= 1 feature, got {tuple(x.shape)}")
        check_finite(x, "ICA.fit")
        return x.to(_F64)

    def _whitening(self, xc: Tensor) -> Tensor:
        dim = xc.shape[1]
        k = dim if self.n_components is None else self.n_components
        evals, evecs = torch.linalg.eigh(xc.T @ xc / xc.shape[0])
        evals, evecs = evals.flip(0), evecs.flip(1)  # descending
        n_ok = int((evals > self.rank_tol * evals[0].clamp_min(0)).sum()) if evals[0] > 0 else 0
        if n_ok < k:
            raise ValueError(
                f"ICA: n_components={k} but the input (shape {tuple(xc.shape)}) has only {n_ok} "
                f"directions with non-negligible variance (rank_tol={self.rank_tol:g})"
            )
        return evecs[:, :k] / evals[:k].sqrt()  # [D, k]

    def _nonlin(self, u: Tensor) -> tuple[Tensor, Tensor]:
        if self.nonlinearity == "cube":
            return u**3, (3 * u**2).mean(0)
        g = torch.tanh(u)
        return g, (1 - g**2).mean(0)

    def _iterate(self, z: Tensor, w: Tensor) -> tuple[Tensor, int, float]:
        """Symmetric fixed-point iteration ``w <- orth(E[z g(w^T z)] - E[g'(w^T z)] w)``.

        Converged when the update no longer changes any direction (``|<w_new, w>| = 1``).
        FastICA can fall into 2-cycles on near-Gaussian components; when the change has not
        improved for ``_PATIENCE`` iterations, the step is damped,
        ``w <- orth((1 - mu) w + mu w_new)`` with ``mu`` halved each time (same fixed points;
        the convergence test always uses the undamped update).
        """
        mu, best, stall, change, it = 1.0, float("inf"), 0, float("inf"), 0
        n = z.shape[0]
        while it < self.max_iter:
            it += 1
            g, g_prime = self._nonlin(z @ w.T)
            w_new = _sym_decorrelate(g.T @ z / n - g_prime[:, None] * w)
            cos = (w_new * w).sum(1)
            change = float((1 - cos.abs()).abs().max())
            if change < self.tol:
                self.converged, self.step_size = True, mu
                return w_new, it, change
            w_new = w_new * torch.where(cos < 0, -1.0, 1.0).to(w_new)[:, None]
            w = w_new if mu == 1.0 else _sym_decorrelate((1 - mu) * w + mu * w_new)
            if change < 0.9 * best:
                best, stall = change, 0
            else:
                stall += 1
            if stall >= _PATIENCE:
                mu, best, stall = max(0.5 * mu, 1e-3), float("inf"), 0
        self.step_size = mu
        return w, it, change

    def fit(self, x: Tensor) -> ICA:
        """Fit on ``[T, D]`` samples (time order is irrelevant)."""
        x = self._check_fit_input(x)
        mean = x.mean(0)
        whiten = self._whitening(x - mean)
        z = (x - mean) @ whiten  # [T, k], white
        k = z.shape[1]
        gen = torch.Generator().manual_seed(self.seed)
        w = torch.randn(k, k, generator=gen, dtype=_F64).to(z.device)
        w = _sym_decorrelate(w)
        self.converged = False
        w, it, change = self._iterate(z, w)  # sets self.converged
        self.n_iter = it
        if not self.converged:
            warnings.warn(
                f"ICA: FastICA did not converge in max_iter={self.max_iter} iterations "
                f"(last change {change:.2e} > tol={self.tol:g}); increase max_iter or tol",
                UserWarning,
                stacklevel=2,
            )
        unmixing = whiten @ w.T  # [D, k]
        skew = (((x - mean) @ unmixing) ** 3).mean(0)
        unmixing = unmixing * torch.where(skew < 0, -1.0, 1.0).to(unmixing)
        dev = self.unmixing.device
        self._buffers["unmixing"] = unmixing.to(dev, self.unmixing.dtype)
        self._buffers["mean"] = mean.to(dev, self.mean.dtype)
        return self

    def forward(self, x: Tensor) -> Tensor:
        """Map ``[..., D]`` to the independent components ``[..., k]``."""
        if not self.is_trained:
            raise RuntimeError("ICA is not trained: call fit() first")
        dim = self.unmixing.shape[0]
        x = as_features(x, dim, "ICA")
        w = self.unmixing.to(x.dtype)
        bias = -(self.mean.to(x.dtype) @ w)
        y = torch.addmm(bias, x.reshape(-1, dim), w)
        return y.reshape(*x.shape[:-1], w.shape[1])
