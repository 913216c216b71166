"""One pass of the GWR's steps 2-8 (Zhou et al. 2019, Section 3.3; Marsland et al. 2002) over
the data, on the preallocated graph arrays of :meth:`navhrl.modules.gwr.GWR.fit`.

The arrays hold ``cap`` node slots: ``weights [cap, D]``, firing counters ``firing [cap]`` and an
``int64`` age matrix ``ages [cap, cap]`` (:data:`NO_EDGE` where two nodes share no edge). Live
nodes always occupy slots ``0..n-1``; :func:`remove_nodes` compacts every array with one index
list, so weights, edges, ages and counters stay aligned.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["NO_EDGE", "grow", "remove_nodes"]

NO_EDGE = -1  # age-matrix entry for "no edge" during fitting


def grow(
    samples: Tensor,
    weights: Tensor,
    ages: Tensor,
    firing: Tensor,
    n: int,
    *,
    radius2: float,
    h_T: float,  # noqa: N803 (the paper's name)
    eps_b: float,
    eps_n: float,
    h_0: float,
    a_max: int,
    cap: int,
    h_star: float,
    k_b: float,
    k_n: float,
) -> tuple[int, int, int]:
    """Steps 2-8 for every row of ``samples``, in order, on the first ``n`` nodes, in place.

    ``radius2`` is the squared insertion radius (``a < a_T`` iff ``d^2 > radius2``); a node's
    counter habituates towards ``h_star`` by the factor ``k_b`` when it wins and ``k_n`` when it
    is a neighbour of the winner. Returns (n, nodes inserted, nodes removed).
    """
    h_star_t = firing.new_tensor(h_star)
    lerp_n = firing.new_tensor(1.0 - k_n)  # neighbour step towards h*, as a tensor weight
    inserted = removed = 0
    W, h = weights[:n], firing[:n]  # views of the live nodes, renewed when n changes
    for x in samples:  # step 2
        diff = x - W
        best_d2, best = torch.topk((diff * diff).sum(1), 2, largest=False)  # step 3
        b, t = best.tolist()
        db2 = best_d2.tolist()[0]
        h_b = float(firing[b])
        ages[b, t] = 0  # step 4: create the edge or reset its age
        ages[t, b] = 0
        if db2 > radius2 and h_b < h_T and n < cap:  # step 5: insert r between b and x
            r = n
            weights[r] = 0.5 * (weights[b] + x)
            firing[r] = h_0
            ages[b, t] = ages[t, b] = NO_EDGE
            ages[b, r] = ages[r, b] = ages[t, r] = ages[r, t] = 0
            n += 1
            inserted += 1
            W, h = weights[:n], firing[:n]
            row = ages[b, :n]
            nbr = row >= 0
        else:  # step 5 (else): adapt the winner and its neighbours
            row = ages[b, :n]
            nbr = row >= 0
            weights[b].add_(diff[b], alpha=eps_b * h_b)
            W.addcmul_((h * nbr).unsqueeze(1), diff, value=eps_n)
        row.add_(nbr)  # step 6: age edges with an end at b
        ages[:n, b].add_(nbr)
        h.lerp_(h_star_t, nbr * lerp_n)  # step 7: habituate the neighbours ...
        firing[b] = h_star + (h_b - h_star) * k_b  # ... and the winner
        if int(row.max()) > a_max:  # step 8: drop old edges, then isolated nodes
            old = (row > a_max).nonzero().squeeze(1)
            ages[b, old] = NO_EDGE
            ages[old, b] = NO_EDGE
            lonely = old[(ages[old, :n] < 0).all(1)]
            if lonely.numel():
                n = remove_nodes(lonely, n, weights, ages, firing)
                removed += lonely.numel()
                W, h = weights[:n], firing[:n]
    return n, inserted, removed


def remove_nodes(nodes: Tensor, n: int, weights: Tensor, ages: Tensor, firing: Tensor) -> int:
    """Delete ``nodes`` from the first ``n`` slots of the graph arrays, in place.

    The survivors are moved to slots ``0..m-1`` in their original order; rows and columns of
    ``ages`` are permuted with the same index list as ``weights`` and ``firing``, so every edge
    keeps its two end points. Edges touching a deleted node are dropped. Freed slots are reset
    (zero weights and counters, no edges). Returns the new node count ``m``.
    """
    keep = torch.ones(n, dtype=torch.bool, device=weights.device)
    keep[nodes] = False
    idx = keep.nonzero().squeeze(1)
    m = idx.numel()
    weights[:m] = weights[idx]
    firing[:m] = firing[idx]
    ages[:m, :m] = ages[idx.unsqueeze(1), idx]
    weights[m:n] = 0
    firing[m:n] = 0
    ages[m:n, :n] = NO_EDGE
    ages[:n, m:n] = NO_EDGE
    return m
