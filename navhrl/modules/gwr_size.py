"""The size search behind :meth:`navhrl.modules.gwr.GWR.fit_to_size`: a GWR of exactly
``n_nodes`` nodes, found by searching the insertion threshold ``a_T`` (as a radius, in log space).
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

from torch import Tensor

from navhrl.modules.gwr_data import as_data, check

#: the GWR class (or a subclass) whose maps the search fits
Map = TypeVar("Map")

__all__ = ["fit_to_size"]

_COLLAPSED = 0.02  # log-radius bracket width (2 %) at which the seed changes
_REOPEN = 0.1  # ... and the half-width (10 % in radius) of the bracket searched with it


def fit_to_size(
    cls: type[Map], data: Tensor, n_nodes: int, *, max_fits: int = 40, **kwargs: Any
) -> Map:
    """A ``cls`` map fitted to ``data`` with exactly ``n_nodes`` nodes (see
    :meth:`navhrl.modules.gwr.GWR.fit_to_size`, which calls this)."""
    if "a_T" in kwargs:
        raise TypeError("fit_to_size chooses a_T itself; do not pass a_T")
    n_nodes = int(n_nodes)
    check(n_nodes >= 2, f"n_nodes must be >= 2, got {n_nodes}")
    kwargs.setdefault("max_nodes", 2 * n_nodes + 10)
    check(
        kwargs["max_nodes"] >= n_nodes,
        f"max_nodes={kwargs['max_nodes']} is below the requested n_nodes={n_nodes}",
    )
    seed = int(kwargs.pop("seed", 0))
    x = as_data(data)
    diameter = 2.0 * float((x - x.mean(0)).norm(dim=1).max())
    check(diameter > 0.0, "all samples are identical: no map with more than 2 nodes exists")
    probe = cls(**kwargs)  # validates kwargs; maps radii to a_T
    # Bracket on u = log(radius). At r >= diameter nothing is ever inserted (nodes stay in
    # the data's convex hull), so the map keeps 2 nodes; 1e-3 diameter is assumed to give
    # too many nodes (size unknown: None).
    lo, hi = math.log(1e-3 * diameter), math.log(diameter)
    n_lo: int | None = None
    n_hi: int | None = 2
    tried: list[tuple[int, float, int]] = []  # (size, a_T, seed)
    for _ in range(max_fits):
        u = _next_log_radius(lo, hi, n_lo, n_hi, n_nodes)
        a_T = _threshold_at(probe, math.exp(u))
        gwr = cls(**{**kwargs, "a_T": a_T, "seed": seed}).fit(x)
        tried.append((gwr.n_nodes, a_T, seed))
        if gwr.n_nodes == n_nodes:
            gwr.search = tried
            return gwr
        if gwr.n_nodes > n_nodes:  # radius too small
            lo, n_lo = u, gwr.n_nodes
        else:
            hi, n_hi = u, gwr.n_nodes
        if hi - lo < _COLLAPSED:  # the size jumps over n_nodes here: reopen, next seed
            seed += 1
            lo, hi, n_lo, n_hi = u - _REOPEN, u + _REOPEN, None, None
    raise _no_fit(tried, n_nodes, max_fits)


def _threshold_at(probe: Map, radius: float) -> float:
    """The insertion threshold ``a_T`` whose activity is reached at ``radius`` (in (0, 1))."""
    a_T = float(probe.activity_at(radius))  # float64: exact far into the tails
    if not 0.0 < a_T < 1.0:
        raise ValueError(
            f"insertion radius {radius:.4g} needs a_T = {a_T} outside (0, 1) with "
            f"activity={probe.activity!r}, delta={probe.delta}: rescale the data or "
            "use activity='paper' with a delta of the order of sqrt(data diameter)"
        )
    return a_T


def _no_fit(tried: list[tuple[int, float, int]], n_nodes: int, max_fits: int) -> ValueError:
    """The error of a size search that failed, naming the closest sizes below and above."""
    below = [t for t in tried if t[0] < n_nodes]
    above = [t for t in tried if t[0] > n_nodes]
    closest = []
    if below:
        s = max(below, key=lambda t: t[0])
        closest.append(f"{s[0]} nodes (a_T={s[1]:.6g}, seed={s[2]})")
    if above:
        s = min(above, key=lambda t: t[0])
        closest.append(f"{s[0]} nodes (a_T={s[1]:.6g}, seed={s[2]})")
    return ValueError(
        f"could not grow a GWR with exactly {n_nodes} nodes in {max_fits} fits; closest "
        f"sizes found: {', '.join(closest)}. Try more max_fits, more max_epochs or a "
        "different seed"
    )


def _next_log_radius(lo: float, hi: float, n_lo: int | None, n_hi: int | None, n: int) -> float:
    """Next trial log-radius in ``(lo, hi)`` for target size ``n``.

    Both end sizes known: log-log interpolation, kept within the middle half of the bracket.
    One end known: extrapolation with ``size ~ radius^-2`` (a 2-D sheet), at most half-way.
    """
    mid = 0.5 * (lo + hi)
    if n_lo is not None and n_hi is not None and n_lo > n_hi:
        frac = (math.log(n_lo) - math.log(n)) / (math.log(n_lo) - math.log(n_hi))
        return lo + min(max(frac, 0.25), 0.75) * (hi - lo)
    if n_hi is not None:
        return max(hi - 0.5 * math.log(n / n_hi), mid)
    if n_lo is not None:
        return min(lo + 0.5 * math.log(n_lo / n), mid)
    return mid
