"""Linear Slow Feature Analysis (Zhou et al. 2019, Section 3.2, Eq. 1)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

__all__ = ["SFA"]

_F64 = torch.float64
#: which frame pairs of a sequence the slowness compares (see :class:`SFA`)
PAIRS = ("consecutive", "all")

PIECE_BYTES = 8 << 20  # float64 bytes per time slice of a chunk (cache-sized copies) ...
PIECE_MIN_ROWS = 1024  # ... but enough rows per slice for efficient Gram products
GRAM_BLOCK = 140  # column block of add_gram's upper-triangle products (tuned on CPU, float64)


def _as_tensor(x: Any, name: str) -> Tensor:
    if not isinstance(x, Tensor):
        try:
            x = torch.as_tensor(x)
        except (TypeError, ValueError, RuntimeError) as err:
            raise TypeError(f"{name}: expected a tensor, got {type(x).__name__}") from err
    return x


def check_finite(x: Tensor, name: str) -> None:
    """Raise a ValueError if ``x`` holds NaN or inf (integer tensors always pass)."""
    if x.is_floating_point() and not bool(torch.isfinite(x).all()):
        n_bad = int((~torch.isfinite(x)).sum())
        raise ValueError(f"{name}: input contains {n_bad} NaN/inf values (shape {tuple(x.shape)})")


def check_finite_fast(x: Tensor, name: str) -> None:
    """:func:`check_finite` at the cost of one sum: only a non-finite sum (NaN/inf somewhere,
    or an overflow) triggers the full element-wise check."""
    if x.is_floating_point() and not bool(torch.isfinite(x.sum())):
        check_finite(x, name)


def as_features(x: Tensor, dim: int, name: str) -> Tensor:
    """Check that ``x`` is ``[..., dim]`` (the dimension a module was fitted on) and make it
    floating point; raise a ValueError naming the shape otherwise."""
    if x.ndim == 0 or x.shape[-1] != dim:
        raise ValueError(
            f"{name}: expected input of shape [..., {dim}] (the dimension it was fitted on), "
            f"got {tuple(x.shape)}"
        )
    return x if x.is_floating_point() else x.to(torch.get_default_dtype())


def load_resizable_buffers(
    module: nn.Module, state_dict: dict[str, Tensor], prefix: str, names: Sequence[str]
) -> None:
    """Resize ``module``'s empty (untrained) buffers to the shapes found in ``state_dict``.

    Lets a freshly constructed module load the state of a trained one. Only empty buffers are
    resized, and only along their zero-sized dims (``weight`` is ``[0, output_dim]`` until
    trained, so a state with another ``output_dim`` still fails with a size mismatch).
    """
    for name in names:
        key, old = prefix + name, module._buffers.get(name)
        if key not in state_dict or old is None or old.numel() > 0:
            continue
        new = state_dict[key].shape
        if len(new) == old.ndim and all(o in (0, n) for o, n in zip(old.shape, new, strict=True)):
            module._buffers[name] = old.new_empty(new)


def slice_steps(seqs: int, dim: int) -> int:
    """Time steps per slice of a ``[T, seqs, dim]`` chunk in :meth:`SFA.partial_fit`."""
    return max(1, PIECE_BYTES // (8 * seqs * dim), -(-PIECE_MIN_ROWS // seqs))


def gram_block_edges(dim: int, block: int | None = None) -> list[int]:
    """Column block boundaries :func:`add_gram` uses for ``dim`` features (``[0, dim]``: one
    full product); ``block`` defaults to ``GRAM_BLOCK``."""
    n_blocks = max(1, round(dim / (GRAM_BLOCK if block is None else block)))
    return [round(i * dim / n_blocks) for i in range(n_blocks + 1)]


def add_gram(acc: Tensor, x: Tensor, block: int | None = None) -> None:
    """``acc += x.T @ x`` on the upper triangle (and diagonal); the lower one is undefined.

    The Gram matrix is symmetric, so only the column blocks ``i <= j`` are multiplied, one
    ``addmm_`` per block row: with ``d / block`` blocks about ``(1 + block / d) / 2`` of the
    full product's FLOPs (torch has no ``syrk``). Read the result with
    :func:`symmetric_from_upper`. Inputs narrower than two blocks take one full product.
    """
    edges = gram_block_edges(x.shape[-1], block)
    if len(edges) == 2:
        acc.addmm_(x.T, x)
        return
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        acc[lo:hi, lo:].addmm_(x[:, lo:hi].T, x[:, lo:])


def symmetric_from_upper(a: Tensor) -> Tensor:
    """The symmetric matrix whose upper triangle (with the diagonal) is that of ``a``."""
    return torch.triu(a) + torch.triu(a, 1).T


class SFA(nn.Module):
    """Linear Slow Feature Analysis, solved as a generalized eigenproblem via whitening.

    Finds ``output_dim`` affine functions ``y = (x - mean) @ weight`` of the input that
    minimise the slowness ``Delta(y_j) = <dy_j^2>_t`` (Eq. 1) under zero mean, unit variance and
    decorrelation. Semantics follow MDP's ``SFANode``: the covariance of ``x`` is centred, the
    covariance of the time difference ``dx[t] = x[t+1] - x[t]`` is *not* centred (a linear trend
    has a slow but non-zero derivative). Statistics are accumulated in float64 with matmuls.

    Normalisation: temporal averages, i.e. ``cov = sum (x - mean)(x - mean)^T / T`` and
    ``dcov = sum dx dx^T / T_d`` with ``T`` samples and ``T_d`` differences. So on the training
    data ``y.T @ y / T = I`` and ``dy.T @ dy / T_d = diag(delta)``. (MDP divides both by
    ``tlen - 1``; its delta is ours times ``(T_d / (T_d - 1)) * ((T - 1) / T)``.)

    Data and streaming:

    * ``fit(x)``: ``x`` is ``[T, D]`` (one sequence), ``[T, S, D]`` (``S`` parallel sequences of
      equal length, time along dim 0, e.g. the patches of ``S`` image positions) or a list of
      such tensors (separate sequences: no difference is taken across their boundaries).
    * ``partial_fit(x, new_sequence=False)`` + ``finalize()``: stream chunks. A tensor chunk
      **continues** the sequence of the previous chunk: its last row is kept, so the difference
      between the last row of chunk ``k`` and the first row of chunk ``k + 1`` is included and
      chunked training equals one-shot training. Pass ``new_sequence=True`` to start a new
      sequence instead; each element of a list always starts a new sequence. After
      ``finalize()`` the statistics are freed; a further ``partial_fit`` starts a fresh
      accumulation (the trained state is kept until the next ``finalize``).

    Rank-deficient input (constant or linearly dependent dimensions) is handled by dropping
    whitening directions whose variance is below ``rank_tol`` times the largest one (with a
    warning saying how many were dropped).

    Which frame pairs the slowness compares (``pairs``):

    * ``"consecutive"`` (Eq. 1): ``dx[t] = x[t+1] - x[t]``, as above.
    * ``"all"``: every pair of frames of one sequence: ``dcov`` is twice the pooled
      within-sequence covariance, ``2 sum_seq sum_t (x_t - mean_seq)(x_t - mean_seq)^T /
      sum_seq (T_seq - 1)`` (for sequences of equal length, the mean of ``(x_i - x_j)
      (x_i - x_j)^T`` over all ordered pairs ``i != j`` of a sequence). This is graph-based SFA
      with a fully connected graph per sequence (Escalante-B. & Wiskott 2013, JMLR 14, the
      "clustered" training graph): the slowest features are the ones most constant within each
      sequence, whatever the order of its frames. For unit-variance white noise both give
      ``delta = 2``.

    Args:
        output_dim: number of slow features to keep.
        rank_tol: relative eigenvalue threshold below which input directions are dropped.
        pairs: ``"consecutive"`` or ``"all"`` (see above).
    """

    weight: Tensor
    bias: Tensor
    mean: Tensor
    delta: Tensor

    _BUFFERS = ("weight", "bias", "mean", "delta")

    def __init__(self, output_dim: int, rank_tol: float = 1e-8, pairs: str = "consecutive") -> None:
        super().__init__()
        if int(output_dim) != output_dim or output_dim < 1:
            raise ValueError(f"SFA: output_dim must be a positive integer, got {output_dim!r}")
        if not 0.0 <= rank_tol < 1.0:
            raise ValueError(f"SFA: rank_tol must be in [0, 1), got {rank_tol!r}")
        if pairs not in PAIRS:
            raise ValueError(f"SFA: pairs must be one of {PAIRS}, got {pairs!r}")
        self.output_dim = int(output_dim)
        self.rank_tol = float(rank_tol)
        self.pairs = pairs
        # Trained state (empty until fit); float64 for precision, cast to the input dtype on use.
        self.register_buffer("weight", torch.empty(0, self.output_dim, dtype=_F64))  # [D, out]
        self.register_buffer("bias", torch.empty(0, dtype=_F64))  # [out] = -mean @ weight
        self.register_buffer("mean", torch.empty(0, dtype=_F64))  # [D]
        self.register_buffer("delta", torch.empty(0, dtype=_F64))  # [out], ascending
        self.n_dropped = 0
        self._cast_cache: tuple[Any, Tensor, Tensor] | None = None
        self._reset_accumulators()

    # ------------------------------------------------------------------ state
    @property
    def is_trained(self) -> bool:
        return self.weight.numel() > 0

    @property
    def input_dim(self) -> int | None:
        """Feature dimension seen at fit time (``None`` while untrained)."""
        return self.weight.shape[0] if self.is_trained else None

    def _reset_accumulators(self) -> None:
        self._dim: int | None = None
        self._shift: Tensor | None = None  # first chunk's mean: shifted sums for precision
        self._sum: Tensor | None = None  # sum of (x - shift)
        # Gram sums, upper triangle only (see add_gram): sum (x - shift)(x - shift)^T and
        # sum dx dx^T (not centred).
        self._outer: Tensor | None = None
        self._dsum: Tensor | None = None
        self._n = 0
        self._n_diff = 0
        self._last: Tensor | None = None  # last row(s) of the open sequence, [S, D]
        self._open_len = 0
        # pairs="all": the open sequence's sums per parallel stream [S, D], and the closed
        # sequences' sum_seq sum sum^T / T_seq (outer minus this is the within-sequence scatter)
        self._open_sum: Tensor | None = None
        self._mean_outer: Tensor | None = None

    def reset(self) -> SFA:
        """Forget the trained state and any accumulated statistics."""
        for name in self._BUFFERS:
            old = self._buffers[name]
            shape = (0, self.output_dim) if name == "weight" else (0,)
            self._buffers[name] = old.new_empty(shape)
        self._reset_accumulators()
        return self

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        load_resizable_buffers(self, state_dict, prefix, self._BUFFERS)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def extra_repr(self) -> str:
        return (
            f"input_dim={self.input_dim}, output_dim={self.output_dim}, "
            f"rank_tol={self.rank_tol}, pairs={self.pairs!r}"
        )

    # --------------------------------------------------------------- training
    def fit(self, x: Tensor | Sequence[Tensor]) -> SFA:
        """Train on one sequence ``[T, D]``, parallel sequences ``[T, S, D]`` or a list of them."""
        self._reset_accumulators()
        seqs = list(x) if isinstance(x, (list, tuple)) else [x]
        if not seqs:
            raise ValueError("SFA.fit: got an empty list of sequences")
        for i, seq in enumerate(seqs):
            name = f"SFA.fit: sequence {i}"
            seq = self._check_chunk(seq, name)
            if seq.shape[0] < 2:
                raise ValueError(
                    f"SFA.fit: sequence {i} has length {seq.shape[0]}; "
                    "need at least 2 time steps to take a time difference"
                )
            self._accumulate(seq, True)
        return self.finalize()

    def partial_fit(self, x: Tensor | Sequence[Tensor], new_sequence: bool = False) -> SFA:
        """Accumulate statistics of a chunk; call :meth:`finalize` when all data is seen.

        A tensor chunk continues the previous chunk's sequence (the difference across the chunk
        boundary is included) unless ``new_sequence`` is true; list elements are separate
        sequences.
        """
        if isinstance(x, (list, tuple)):
            if not x:
                raise ValueError("SFA.partial_fit: got an empty list of sequences")
            for i, seq in enumerate(x):
                name = f"SFA.partial_fit: sequence {i}"
                self._accumulate(self._check_chunk(seq, name), True)
            return self
        self._accumulate(self._check_chunk(x, "SFA.partial_fit"), new_sequence)
        return self

    def _check_chunk(self, x: Any, name: str) -> Tensor:
        x = _as_tensor(x, name)
        if x.ndim not in (2, 3):
            raise ValueError(
                f"{name}: expected shape [T, D] (or [T, S, D] for S parallel sequences), "
                f"got {x.ndim}-d shape {tuple(x.shape)}"
            )
        if x.numel() == 0:
            raise ValueError(f"{name}: empty input of shape {tuple(x.shape)}")
        dim = self._dim
        if dim is not None and x.shape[-1] != dim:
            raise ValueError(
                f"{name}: feature dimension {x.shape[-1]} differs from earlier chunks ({dim})"
            )
        check_finite_fast(x, name)
        return x

    def _close_sequence(self) -> None:
        if self._open_len == 1:
            raise ValueError(
                "SFA: a sequence of length 1 was given; need at least 2 time steps "
                "to take a time difference"
            )
        if self._open_sum is not None:  # pairs="all": the sequence's mean part of its scatter
            s = self._open_sum
            self._mean_outer += s.T @ s / self._open_len
            self._n_diff += s.shape[0] * (self._open_len - 1)
            self._open_sum = None
        self._last = None
        self._open_len = 0

    def _accumulate(self, x: Tensor, new_sequence: bool) -> None:
        """Add a chunk ``[T, D]`` or ``[T, S, D]`` (continuing the open sequence unless
        ``new_sequence``) to the float64 statistics, in time slices of ~``PIECE_BYTES``."""
        if x.ndim == 2:
            x = x.unsqueeze(1)  # [T, 1, D]
        if self._last is not None and not new_sequence and self._last.shape[0] != x.shape[1]:
            raise ValueError(
                f"SFA.partial_fit: chunk has {x.shape[1]} parallel sequences but the open "
                f"sequence has {self._last.shape[0]}; pass new_sequence=True to start a new one"
            )
        if new_sequence or self._last is None:
            self._close_sequence()
        if self._shift is None:
            self._init_accumulators(x)
        # slices small enough for the float64 copies to stay in cache
        for piece in x.split(slice_steps(x.shape[1], x.shape[2])):
            self._accumulate_piece(piece)

    def _accumulate_piece(self, x: Tensor) -> None:
        """Statistics of one time slice ``[t, S, D]`` of the open sequence."""
        t, seqs, dim = x.shape
        bridged = self._last is not None  # the open sequence's last row goes first
        buf = torch.empty(t + bridged, seqs, dim, dtype=_F64, device=x.device)
        xs = buf[bridged:]
        torch.sub(x, self._shift, out=xs)  # one pass: cast to float64, shift for precision
        if bridged:
            buf[0] = self._last
        self._sum += xs.view(-1, dim).sum(0)
        add_gram(self._outer, xs.view(-1, dim))
        self._n += t * seqs
        if self.pairs == "all":
            piece_sum = xs.sum(0)
            self._open_sum = piece_sum if self._open_sum is None else self._open_sum + piece_sum
        elif buf.shape[0] > 1:  # differences along time, across the slice boundary too
            dx = torch.sub(buf[1:], buf[:-1])
            add_gram(self._dsum, dx.view(-1, dim))
            self._n_diff += dx.shape[0] * seqs
        self._last = buf[-1].clone()
        self._open_len += t

    def _init_accumulators(self, x: Tensor) -> None:
        dim = x.shape[-1]
        self._dim = dim
        self._shift = x.reshape(-1, dim).to(_F64).mean(0)
        self._sum = x.new_zeros(dim, dtype=_F64)
        self._outer = x.new_zeros(dim, dim, dtype=_F64)
        self._dsum = x.new_zeros(dim, dim, dtype=_F64)
        if self.pairs == "all":
            self._mean_outer = x.new_zeros(dim, dim, dtype=_F64)

    def finalize(self) -> SFA:
        """Solve the SFA problem from the accumulated statistics and free them."""
        if self._shift is None:
            raise ValueError("SFA.finalize: no data was accumulated; call partial_fit() first")
        self._close_sequence()
        if self._n_diff == 0:
            raise ValueError("SFA.finalize: no time differences (all sequences had length 1)")
        n, dim = self._n, self._dim
        mu = self._sum / n
        cov = symmetric_from_upper(self._outer) / n - torch.outer(mu, mu)
        if self.pairs == "all":  # 2 x the pooled within-sequence covariance
            scatter = symmetric_from_upper(self._outer) - self._mean_outer
            dcov = 2.0 * scatter / self._n_diff
        else:
            dcov = symmetric_from_upper(self._dsum) / self._n_diff
        mean = self._shift + mu
        weight, delta = self._solve(cov, dcov, n, dim)
        dev = self.weight.device
        self._buffers["weight"] = weight.to(dev, self.weight.dtype)
        self._buffers["mean"] = mean.to(dev, self.mean.dtype)
        self._buffers["bias"] = (-(mean @ weight)).to(dev, self.bias.dtype)
        self._buffers["delta"] = delta.to(dev, self.delta.dtype)
        self._reset_accumulators()
        return self

    def _solve(self, cov: Tensor, dcov: Tensor, n: int, dim: int) -> tuple[Tensor, Tensor]:
        """The generalized eigenproblem ``dcov w = delta cov w`` (Eq. 1), slowest first.

        Full-rank input (every covariance eigenvalue above ``rank_tol`` x the largest) is
        whitened with a Cholesky factor (:meth:`_solve_full_rank`); otherwise, or if that
        fails, with the eigenvectors of ``cov``, dropping the near-null directions.
        """
        solved = self._solve_full_rank(cov, dcov, dim)
        if solved is not None:
            self.n_dropped = 0
            return self._finish(*solved, n, dim)
        try:
            evals, evecs = torch.linalg.eigh(cov)
        except RuntimeError as err:  # torch.linalg.LinAlgError subclasses RuntimeError
            msg = f"SFA: eigendecomposition of the {dim}x{dim} input covariance failed"
            raise ValueError(msg) from err
        top = float(evals[-1])
        if not top > 0.0:
            raise ValueError(
                f"SFA: input has no variance (largest covariance eigenvalue {top:.3g}); "
                "is the input constant?"
            )
        keep = evals > self.rank_tol * top
        n_keep = int(keep.sum())
        self.n_dropped = dim - n_keep
        if self.n_dropped:
            warnings.warn(
                f"SFA: dropped {self.n_dropped} of {dim} input directions with variance below "
                f"rank_tol={self.rank_tol:g} x the largest (rank-deficient input: constant or "
                f"linearly dependent dimensions); {n_keep} remain",
                UserWarning,
                stacklevel=3,
            )
        if n_keep < self.output_dim:
            raise ValueError(
                f"SFA: output_dim={self.output_dim} but only {n_keep} of {dim} input directions "
                f"have non-negligible variance (n_samples={n}, rank_tol={self.rank_tol:g}); "
                "lower output_dim, add data or add noise"
            )
        whiten = evecs[:, keep] / evals[keep].sqrt()  # [D, k]
        dcov_w = whiten.T @ dcov @ whiten
        delta, rot = self._slowest(dcov_w)
        return self._finish(whiten @ rot, delta, n, dim)

    def _solve_full_rank(self, cov: Tensor, dcov: Tensor, dim: int) -> tuple[Tensor, Tensor] | None:
        """``(weight, delta)`` via ``cov = L L^T``: ``eigh(L^-1 dcov L^-T) = (delta, R)``,
        ``weight = L^-T R``; ``None`` if some direction would be dropped or ``cov`` is not
        numerically positive definite.

        The same solution as eigenvector whitening (``W^T cov W = I``, ``W^T dcov W`` diagonal)
        with one ``eigvalsh`` (for the rank test), a Cholesky factor and two triangular solves
        in place of an ``eigh`` and two products: a third less work for RatLab's 2688-D node.
        """
        if dim < self.output_dim:
            return None
        try:
            evals = torch.linalg.eigvalsh(cov)
        except RuntimeError:
            return None
        top = float(evals[-1])
        if not (top > 0.0 and float(evals[0]) > self.rank_tol * top):
            return None
        chol, info = torch.linalg.cholesky_ex(cov)
        if int(info) != 0:
            return None
        half = torch.linalg.solve_triangular(chol, dcov, upper=False)  # L^-1 dcov
        dcov_w = torch.linalg.solve_triangular(chol, half.T, upper=False)  # L^-1 dcov L^-T
        delta, rot = self._slowest(dcov_w)
        return torch.linalg.solve_triangular(chol.T, rot, upper=True), delta

    def _slowest(self, dcov_w: Tensor) -> tuple[Tensor, Tensor]:
        """The ``output_dim`` smallest eigenpairs ``(delta, R)`` of the whitened ``dcov``."""
        try:
            delta, rot = torch.linalg.eigh(0.5 * (dcov_w + dcov_w.T))
        except RuntimeError as err:
            raise ValueError("SFA: eigendecomposition of the whitened derivative failed") from err
        return delta[: self.output_dim].clamp_min(0.0), rot[:, : self.output_dim]

    def _finish(self, weight: Tensor, delta: Tensor, n: int, dim: int) -> tuple[Tensor, Tensor]:
        """Deterministic signs (the largest-magnitude weight of each output is positive), a
        contiguous (row-major) ``weight`` and a finiteness check of the solution."""
        idx = weight.abs().argmax(0)
        # contiguous: triangular solves return column-major results, and a transposed weight
        # would make the forward's float32 rounding depend on the batch size (BLAS paths)
        weight = (weight * weight.gather(0, idx.unsqueeze(0)).sign()).contiguous()
        if not (bool(torch.isfinite(weight).all()) and bool(torch.isfinite(delta).all())):
            raise ValueError(f"SFA: solution is not finite (input dim {dim}, {n} samples)")
        return weight, delta

    # ---------------------------------------------------------------- forward
    def forward(self, x: Tensor) -> Tensor:
        """Map ``[..., D]`` to the slow features ``[..., output_dim]`` (one affine map)."""
        if not self.is_trained:
            raise RuntimeError("SFA is not trained: call fit() or partial_fit() + finalize() first")
        dim = self.weight.shape[0]
        x = as_features(x, dim, "SFA")
        weight, bias = self._affine(x.dtype)
        y = torch.addmm(bias, x.reshape(-1, dim), weight)
        return y.reshape(*x.shape[:-1], self.output_dim)

    def _affine(self, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
        """``weight`` and ``bias`` cast to ``dtype``, cached until the buffers change."""
        w, b, cache = self.weight, self.bias, self._cast_cache
        # Holding the source tensors keeps them alive, so identity + version is a safe key
        # (replaced buffers, .to(), load_state_dict's in-place copy all invalidate it).
        if not (
            cache is not None
            and cache[0] is w
            and cache[1] is b
            and cache[2] == (w._version, b._version, dtype)
        ):
            cache = (w, b, (w._version, b._version, dtype), w.to(dtype), b.to(dtype))
            self._cast_cache = cache
        return cache[3], cache[4]
