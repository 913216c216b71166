"""What do the topological maps know about the arena? (Section 4.2 / 5.3, Figure 7)

Self-localization: the best-matching PC-GWR node of a place-cell vector; each node's region is
the set of true positions it wins. Orientation detection: the best-matching HD-GWR node; each
node's preferred heading is the circular mean of the headings it wins.
"""

from __future__ import annotations

import math

import torch

from navhrl.envs.world import World

__all__ = [
    "node_regions",
    "node_degrees",
    "localization_error",
    "preferred_headings",
    "orientation_error",
    "edge_geometry",
    "region_contact",
    "classical_mds",
    "maps_headline",
]


def node_regions(
    nodes: torch.Tensor, positions: torch.Tensor, n_nodes: int
) -> dict[str, torch.Tensor]:
    """Centroid ``[N, 2]``, spread (RMS distance to the centroid) ``[N]`` and count ``[N]`` of the
    true positions each node wins (NaN for a node that wins nothing)."""
    count = torch.bincount(nodes, minlength=n_nodes).double()
    total = torch.zeros(n_nodes, 2, dtype=torch.float64).index_add_(0, nodes, positions.double())
    centroid = total / count[:, None]
    sq = ((positions.double() - centroid[nodes]) ** 2).sum(-1)
    spread = (torch.zeros(n_nodes, dtype=torch.float64).index_add_(0, nodes, sq) / count).sqrt()
    return {"centroid": centroid.float(), "spread": spread.float(), "count": count.long()}


def node_degrees(edges: torch.Tensor, n_nodes: int) -> torch.Tensor:
    """How many edges ``[E, 2]`` (each once) end at each of ``n_nodes`` nodes: ``[n_nodes]``
    (a ring, the ideal HD-GWR, has degree 2 everywhere). A PC-GWR node linked to most others
    while its region is wide is an aliased "hub": through it the neighbour-only subgoals of
    Section 4.3 offer far-away nodes as neighbours."""
    ends = edges.reshape(-1).long()
    return torch.bincount(ends, minlength=n_nodes)


def localization_error(
    nodes: torch.Tensor, positions: torch.Tensor, centroid: torch.Tensor
) -> torch.Tensor:
    """Distance between each true position and the centroid of its best-matching node."""
    return (positions - centroid[nodes]).norm(dim=-1)


def preferred_headings(nodes: torch.Tensor, headings: torch.Tensor, n_nodes: int) -> torch.Tensor:
    """Circular mean of the headings (radians) each node wins; NaN for a node that wins none."""
    s = torch.zeros(n_nodes, dtype=torch.float64).index_add_(0, nodes, torch.sin(headings).double())
    c = torch.zeros(n_nodes, dtype=torch.float64).index_add_(0, nodes, torch.cos(headings).double())
    count = torch.bincount(nodes, minlength=n_nodes)
    pref = torch.atan2(s, c).float()
    return torch.where(count > 0, pref, torch.full_like(pref, float("nan")))


def orientation_error(
    nodes: torch.Tensor, headings: torch.Tensor, preferred: torch.Tensor
) -> torch.Tensor:
    """Absolute angular difference (radians) between each heading and its node's preference."""
    diff = torch.remainder(headings - preferred[nodes] + math.pi, 2 * math.pi) - math.pi
    return diff.abs()


def _blocked(a: torch.Tensor, b: torch.Tensor, world: World, samples: int) -> torch.Tensor:
    """Whether the straight segments ``a[k] -> b[k]`` (``[E, 2]``) leave the free space."""
    t = torch.linspace(0, 1, samples)[None, :, None]
    line = a[:, None, :] + (b - a)[:, None, :] * t  # [E, samples, 2]
    return ~world.is_free(line.reshape(-1, 2)).reshape(len(a), samples).all(-1)


def region_contact(
    edges: torch.Tensor, nodes: torch.Tensor, positions: torch.Tensor, world: World,
    contact: float, samples: int = 50,
) -> dict[str, float]:  # fmt: skip
    """Do the *regions* (the positions each node wins) of an edge's two nodes meet?

    For every edge the closest pair of positions, one won by each end, is found. ``touching``:
    fraction of edges whose regions come within ``contact`` of each other (spatially adjacent
    regions); ``touching_free``: ... and the segment between that pair stays in free space (the
    robot can step from one region into the other). Unlike the centroid line of
    :func:`edge_geometry`, this does not count an edge between two adjacent regions as crossing an
    obstacle only because a region is non-convex or split by an obstacle (perceptual aliasing
    moves its centroid).
    """
    if len(edges) == 0:
        return {"touching": float("nan"), "touching_free": float("nan"), "gap_median": float("nan")}
    pa, pb, gap = [], [], []
    for i, j in edges.tolist():
        xi, xj = positions[nodes == i], positions[nodes == j]
        if len(xi) == 0 or len(xj) == 0:
            gap.append(float("inf"))
            pa.append(torch.zeros(2))
            pb.append(torch.zeros(2))
            continue
        d = torch.cdist(xi, xj)
        k = int(d.argmin())
        gap.append(float(d.reshape(-1)[k]))
        pa.append(xi[k // d.shape[1]])
        pb.append(xj[k % d.shape[1]])
    g = torch.tensor(gap)
    touch = g <= contact
    free = ~_blocked(torch.stack(pa), torch.stack(pb), world, samples)
    return {
        "touching": float(touch.float().mean()),
        "touching_free": float((touch & free).float().mean()),
        "gap_median": float(g.median()),
    }


def edge_geometry(
    edges: torch.Tensor, centroid: torch.Tensor, world: World, samples: int = 200
) -> dict[str, float]:
    """How the map's edges relate to the arena.

    ``through_obstacle``: fraction of edges whose straight line between node centroids crosses an
    obstacle or leaves the arena. ``mean_length`` vs ``mean_nearest``: mean edge length compared
    to the mean distance of each node's centroid to its nearest other centroid (edges between
    spatially adjacent regions are about as long as the nearest-neighbour distance).
    ``adjacent``: fraction of edges that join each node to one of its 4 spatially nearest nodes.
    See :func:`region_contact` for a test on the regions themselves rather than their centroids.
    """
    ok = torch.isfinite(centroid).all(-1)
    valid = ok[edges[:, 0]] & ok[edges[:, 1]] if len(edges) else torch.zeros(0, dtype=torch.bool)
    e = edges[valid]
    if len(e) == 0:
        return {"edges": 0, "through_obstacle": float("nan"), "mean_length": float("nan"),
                "mean_nearest": float("nan"), "adjacent": float("nan")}  # fmt: skip
    a, b = centroid[e[:, 0]], centroid[e[:, 1]]
    blocked = _blocked(a, b, world, samples)
    c = centroid[ok]
    dist = torch.cdist(c, c)
    dist.fill_diagonal_(float("inf"))
    idx = torch.full((len(centroid),), -1, dtype=torch.long)
    idx[ok] = torch.arange(int(ok.sum()))
    k = min(4, len(c) - 1)
    near = dist.topk(k, largest=False).indices
    i, j = idx[e[:, 0]], idx[e[:, 1]]
    adjacent = (near[i] == j[:, None]).any(-1) | (near[j] == i[:, None]).any(-1)
    return {
        "edges": len(e),
        "through_obstacle": float(blocked.float().mean()),
        "mean_length": float((b - a).norm(dim=-1).mean()),
        "mean_nearest": float(dist.min(-1).values.mean()),
        "adjacent": float(adjacent.float().mean()),
    }


def classical_mds(points: torch.Tensor, dim: int = 2) -> torch.Tensor:
    """Classical (Torgerson) multidimensional scaling of ``points [N, D]`` to ``[N, dim]``
    (the projection used for Figure 7): eigenvectors of the double-centred squared distances."""
    x = points.double()
    d2 = torch.cdist(x, x) ** 2
    n = len(x)
    j = torch.eye(n, dtype=x.dtype) - 1.0 / n
    b = -0.5 * j @ d2 @ j
    vals, vecs = torch.linalg.eigh(b)
    order = vals.argsort(descending=True)[:dim]
    return (vecs[:, order] * vals[order].clamp(min=0).sqrt()).float()


def maps_headline(metrics: dict) -> list[tuple[str, str]]:
    """The maps stage's headline numbers (its ``summary.json`` metrics) as ``(map, text)``
    lines: PC-GWR self-localization against chance, HD-GWR orientation detection."""
    pc, hd = metrics["pc_gwr"], metrics["hd_gwr"]
    return [
        ("PC-GWR", (
            f"{pc['nodes']} nodes on the {pc.get('input', 'place cells')}, "
            "localization error median "
            f"{pc['localization_error_median']:.1f} (chance {pc['chance_error_median']:.1f})"
        )),
        ("HD-GWR", (
            f"{hd['nodes']} nodes, orientation error median "
            f"{hd['orientation_error_deg_median']:.1f} deg"
        )),
    ]  # fmt: skip
