"""Known-answer tests for the GWR topological map (navhrl.modules.gwr, paper Section 3.3)."""

from __future__ import annotations

import io
import math

import pytest
import torch

from navhrl.modules.gwr import GWR
from navhrl.modules.gwr_steps import NO_EDGE, remove_nodes

# ---------------------------------------------------------------------- data and graph utilities


def _circle_50d(n: int = 3000, seed: int = 1) -> torch.Tensor:
    """Unit circle in a random orthonormal 2-D plane of R^50, plus small isotropic noise."""
    g = torch.Generator().manual_seed(seed)
    plane, _ = torch.linalg.qr(torch.randn(50, 2, generator=g))
    theta = 2 * math.pi * torch.rand(n, generator=g)
    ring = torch.stack([theta.cos(), theta.sin()], dim=1) @ plane.T
    return ring + 0.01 * torch.randn(n, 50, generator=g)


CENTRES = torch.tensor([[0.0, 0, 0, 0, 0], [10, 0, 0, 0, 0], [0, 10, 0, 0, 0]])


def _clusters(n: int = 3000, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    label = torch.randint(0, 3, (n,), generator=g)
    return CENTRES[label] + 0.5 * torch.randn(n, 5, generator=g)


def _place_cells(n: int = 1000, cells: int = 30, seed: int = 0) -> torch.Tensor:
    """Place-cell-like activities: Gaussian tuning curves along a random walk in a 60 x 40 arena.

    The walk moves one unit per sample with a slowly turning heading and reflects off the walls.
    """
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([60.0, 40.0])
    heading = 2 * math.pi * torch.rand(1, generator=g) + torch.cumsum(
        0.5 * torch.randn(n, generator=g), 0
    )
    free = size / 2 + torch.cumsum(torch.stack([heading.cos(), heading.sin()], 1), 0)
    pos = size - ((free % (2 * size)) - size).abs()  # fold the free walk into the box
    centres = torch.rand(cells, 2, generator=g) * size
    widths = 8 + 7 * torch.rand(cells, generator=g)
    d2 = ((pos[:, None, :] - centres[None]) ** 2).sum(-1)
    return torch.exp(-d2 / (2 * widths**2)) + 0.01 * torch.randn(n, cells, generator=g)


def _degrees(gwr: GWR) -> torch.Tensor:
    return gwr.adjacency.sum(1)


def _is_connected(n: int, edges: torch.Tensor) -> bool:
    neighbours: dict[int, set[int]] = {i: set() for i in range(n)}
    for i, j in edges.tolist():
        neighbours[i].add(j)
        neighbours[j].add(i)
    seen, stack = {0}, [0]
    while stack:
        for v in neighbours[stack.pop()] - seen:
            seen.add(v)
            stack.append(v)
    return len(seen) == n


def _crossings(points: torch.Tensor, edges: torch.Tensor) -> int:
    """Number of pairs of edges (without a shared end) that cross properly in the plane."""

    def orient(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
            c[..., 0] - a[..., 0]
        )

    i, j = torch.triu_indices(len(edges), len(edges), offset=1)
    ei, ej = edges[i], edges[j]
    disjoint = (ei[:, :, None] != ej[:, None, :]).all(-1).all(-1)
    a, b, c, d = points[ei[:, 0]], points[ei[:, 1]], points[ej[:, 0]], points[ej[:, 1]]
    cross = (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)
    return int((cross & disjoint).sum())


def _edge_pairs(weights: torch.Tensor, ages: torch.Tensor) -> dict[frozenset, int]:
    """Edges as {frozenset of the two end points' weight vectors: age}."""
    out = {}
    for i, j in torch.triu(ages >= 0, diagonal=1).nonzero().tolist():
        out[frozenset((tuple(weights[i].tolist()), tuple(weights[j].tolist())))] = int(ages[i, j])
    return out


@pytest.fixture(scope="module")
def place_cells() -> torch.Tensor:
    return _place_cells()


@pytest.fixture(scope="module")
def ring_map() -> tuple[GWR, torch.Tensor]:
    data = _circle_50d()
    return GWR(a_T=0.75, max_epochs=5).fit(data), data


# ---------------------------------------------------------------------- known answers: topology


def test_circle_in_50d_gives_a_ring(ring_map: tuple[GWR, torch.Tensor]) -> None:
    gwr, data = ring_map
    deg = _degrees(gwr)
    assert 12 <= gwr.n_nodes <= 40  # circumference 2 pi at insertion radius 0.29
    assert _is_connected(gwr.n_nodes, gwr.edges)
    assert (deg == 2).float().mean() >= 0.8
    assert int(deg.max()) <= 3
    # Nodes that represent data lie on the circle. (A node inserted between the two far-apart
    # initial nodes may linger inside as the second-best of a ring node: GWR prunes only by
    # edge age, and ages grow at the winner only.)
    wins = gwr(data).bincount(minlength=gwr.n_nodes)
    on_circle = (gwr.weights.norm(dim=1) - 1).abs() < 0.06
    assert bool(on_circle[wins > 0].all()) and on_circle.float().mean() >= 0.8
    assert gwr.quantisation_error(data) < 0.15


def test_separated_clusters_have_nodes_in_each_and_no_bridge() -> None:
    data = _clusters()
    gwr = GWR(a_T=0.2, max_epochs=5).fit(data)
    dist = torch.cdist(gwr.weights, CENTRES)
    cluster = dist.argmin(1)
    assert cluster.bincount(minlength=3).min() >= 5
    assert float(dist.min(1).values.max()) < 3.0  # no node stranded between clusters
    i, j = gwr.edges.T
    assert int((cluster[i] != cluster[j]).sum()) == 0  # bridges aged out (step 8)


def test_without_ageing_bridges_survive() -> None:
    # Control for the test above: the bridges exist and only edge ageing removes them.
    data = _clusters()
    gwr = GWR(a_T=0.2, max_epochs=5, a_max=10**9).fit(data)
    cluster = torch.cdist(gwr.weights, CENTRES).argmin(1)
    i, j = gwr.edges.T
    assert int((cluster[i] != cluster[j]).sum()) > 0


def test_uniform_square_gives_a_planar_looking_graph() -> None:
    data = torch.rand(3000, 2, generator=torch.Generator().manual_seed(0))
    gwr = GWR(a_T=0.85, max_epochs=5).fit(data)
    edges, w = gwr.edges, gwr.weights
    length = (w[edges[:, 0]] - w[edges[:, 1]]).norm(dim=1)
    assert 20 <= gwr.n_nodes <= 60
    assert 2.0 <= 2 * len(edges) / gwr.n_nodes <= 6.0
    assert _is_connected(gwr.n_nodes, edges)
    assert float(length.max()) < 0.35  # short relative to the unit square
    assert _crossings(w, edges) <= 0.02 * len(edges)
    assert bool(((w >= 0) & (w <= 1)).all())


# ---------------------------------------------------------------------- steps 3-8, by hand


def _graph(weights: list[list[float]], firing: list[float], cap: int = 8):
    n, dim = len(weights), len(weights[0])
    w = torch.zeros(cap, dim, dtype=torch.float64)
    w[:n] = torch.tensor(weights, dtype=torch.float64)
    h = torch.zeros(cap, dtype=torch.float64)
    h[:n] = torch.tensor(firing, dtype=torch.float64)
    ages = torch.full((cap, cap), NO_EDGE, dtype=torch.int64)
    return w, ages, h


def test_insertion_then_adaptation_by_hand() -> None:
    gwr = GWR()  # radius ln(1/0.35) = 1.05, eps_b = 0.1, eps_n = 0.01
    h_star, k_b, k_n = gwr._habituation_factors()
    w, ages, h = _graph([[0.0, 0.0], [1.0, 0.0]], [0.05, 0.05])  # both habituated
    x = torch.tensor([[0.0, 3.0], [0.1, 0.0]], dtype=torch.float64)

    n, inserted, removed = gwr._epoch(x[:1], w, ages, h, 2)  # far input: insert
    assert (n, inserted, removed) == (3, 1, 0)
    assert w[2].tolist() == [0.0, 1.5]  # (w_b + x) / 2
    assert ages[0, 1] == NO_EDGE and ages[0, 2] == 1 and ages[1, 2] == 0  # b-t -> b-r, r-t
    assert (ages[:3, :3] == ages[:3, :3].T).all()
    h_r = h_star + (1.0 - h_star) * k_n  # r is a neighbour of b at step 7
    assert h[:3].tolist() == pytest.approx([h_star + (0.05 - h_star) * k_b, 0.05, h_r])

    h_before = h[:3].clone()
    n, inserted, _ = gwr._epoch(x[1:], w, ages, h, n)  # near input: adapt b and neighbours
    assert (n, inserted) == (3, 0)
    assert w[0].tolist() == pytest.approx([0.1 * h_before[0].item() * 0.1, 0.0])
    assert w[1].tolist() == pytest.approx([1.0 - 0.01 * 0.05 * 0.9, 0.0])
    assert w[2].tolist() == pytest.approx([0.01 * h_r * 0.1, 1.5 - 0.01 * h_r * 1.5])
    assert ages[0, 1] == 1 and ages[0, 2] == 2 and ages[1, 2] == 0  # only edges at b age
    h_b, *h_nbr = h_before.tolist()
    expected = [h_star + (h_b - h_star) * k_b] + [h_star + (v - h_star) * k_n for v in h_nbr]
    assert h[:3].tolist() == pytest.approx(expected)


def test_old_edges_and_isolated_nodes_are_removed_in_the_loop() -> None:
    gwr = GWR(a_max=5)
    w, ages, h = _graph([[0.0, 0.0], [0.0, 5.0], [1.0, 0.0]], [0.5, 0.7, 0.9])
    ages[0, 1] = ages[1, 0] = 5
    x = torch.tensor([[0.1, 0.0]], dtype=torch.float64)  # b = 0, t = 2
    n, _, removed = gwr._epoch(x, w, ages, h, 3)
    # Edge 0-1 reached age 6 > a_max: removed, node 1 left isolated and deleted; node 2 -> 1.
    assert (n, removed) == (2, 1)
    assert w[1, 0].item() == pytest.approx(1.0 - 0.01 * 0.9 * 0.9)
    assert ages[0, 1] == 1 and ages[1, 0] == 1
    assert h[1].item() < 0.9 and h[2].item() == 0.0
    assert (ages[2] == NO_EDGE).all() and (ages[:, 2] == NO_EDGE).all()


@pytest.mark.parametrize("removed", [[3], [0], [9], [0, 5, 9], [1, 2, 3, 4]])
def test_remove_nodes_keeps_edges_on_the_same_nodes(removed: list[int]) -> None:
    g = torch.Generator().manual_seed(0)
    n, cap = 10, 12
    weights = torch.zeros(cap, 3)
    weights[:n] = torch.randn(n, 3, generator=g)
    firing = torch.zeros(cap)
    firing[:n] = torch.rand(n, generator=g)
    ages = torch.full((cap, cap), NO_EDGE, dtype=torch.int64)
    upper = torch.triu(torch.rand(n, n, generator=g) < 0.4, diagonal=1)
    age = torch.randint(0, 50, (n, n), generator=g)
    ages[:n, :n] = torch.where(upper | upper.T, torch.triu(age) + torch.triu(age, 1).T, NO_EDGE)

    gone = {tuple(weights[k].tolist()) for k in removed}
    before = {e: a for e, a in _edge_pairs(weights[:n], ages[:n, :n]).items() if not e & gone}
    node_firing = {tuple(weights[i].tolist()): firing[i].item() for i in range(n)}
    order = [tuple(weights[i].tolist()) for i in range(n) if i not in removed]

    m = remove_nodes(torch.tensor(removed), n, weights, ages, firing)

    assert m == n - len(removed)
    assert [tuple(weights[i].tolist()) for i in range(m)] == order  # survivors keep their order
    assert _edge_pairs(weights[:m], ages[:m, :m]) == before  # same end points, same ages
    assert all(firing[i].item() == node_firing[tuple(weights[i].tolist())] for i in range(m))
    assert (ages[m:] == NO_EDGE).all() and (ages[:, m:] == NO_EDGE).all()
    assert (weights[m:] == 0).all() and (firing[m:] == 0).all()


# ---------------------------------------------------------------------- habituation, activity


@pytest.mark.parametrize("habituation", ["closed_form", "euler"])
def test_firing_counters_follow_the_habituation_law(habituation: str) -> None:
    # Two far-apart points: each epoch every node wins once and is a neighbour once; the
    # weights never move (x = w) and no node is inserted (a_T tiny).
    data = torch.tensor([[0.0, 0.0], [100.0, 0.0]])
    gwr = GWR(a_T=1e-9, habituation=habituation, max_epochs=2, tol=0.0).fit(data)
    h_star, h_0, alpha = 1.0 - 1.0 / 1.05, 1.0, 1.05
    if habituation == "closed_form":  # h = h* + (h_0 - h*) exp(-alpha (tau_b n_b + tau_n n_n))
        expected = h_star + (h_0 - h_star) * math.exp(-alpha * (0.3 + 0.1) * 2)
    else:  # Euler: h <- h + tau (alpha (h_0 - h) - S), a factor (1 - alpha tau) on h - h*
        expected = h_star + (h_0 - h_star) * ((1 - alpha * 0.3) * (1 - alpha * 0.1)) ** 2
    assert gwr.n_nodes == 2 and len(gwr.history) == 2
    assert gwr.firing.tolist() == pytest.approx([expected, expected], rel=1e-5)


@pytest.mark.parametrize("activity", ["paper", "gaussian", "marsland"])
def test_activity_matches_formula_and_threshold_radius(activity: str) -> None:
    gwr = GWR(a_T=0.4, activity=activity, delta=0.8).fit(_clusters(300))
    x = _clusters(50, seed=5)
    d = torch.cdist(x, gwr.weights)
    formula = {
        "paper": torch.exp(-d / (2 * 0.8**2)),
        "gaussian": torch.exp(-(d**2) / (2 * 0.8**2)),
        "marsland": torch.exp(-d),
    }[activity]
    assert torch.allclose(gwr.activities(x), formula, rtol=1e-4, atol=1e-7)
    assert gwr.activity_at(gwr.insertion_radius) == pytest.approx(0.4)
    node, act = gwr(x, return_activities=True)
    assert torch.equal(node, act.argmax(-1)) and torch.equal(node, d.argmin(-1))


def test_forward_shapes_and_dtype(ring_map: tuple[GWR, torch.Tensor]) -> None:
    gwr, data = ring_map
    single = gwr(data[0])
    assert single.shape == () and single.dtype == torch.int64
    batch = data[:24].reshape(2, 3, 4, 50)
    node, act = gwr(batch, return_activities=True)
    assert node.shape == (2, 3, 4) and act.shape == (2, 3, 4, gwr.n_nodes)
    assert torch.equal(node.reshape(-1), gwr(data[:24]))
    assert gwr.edges.shape[1] == 2 and bool((gwr.edges[:, 0] < gwr.edges[:, 1]).all())


# ---------------------------------------------------------------------- determinism, state


def test_same_seed_same_map_and_other_seed_other_map() -> None:
    data = _circle_50d(1000)
    a = GWR(a_T=0.75, seed=3, max_epochs=3).fit(data)
    b = GWR(a_T=0.75, seed=3, max_epochs=3).fit(data)
    c = GWR(a_T=0.75, seed=4, max_epochs=3).fit(data)
    assert torch.equal(a.weights, b.weights) and torch.equal(a.edges, b.edges)
    assert torch.equal(a.firing, b.firing) and torch.equal(a.ages, b.ages)
    assert a.weights.shape != c.weights.shape or not torch.equal(a.weights, c.weights)


def test_state_dict_round_trip_into_a_fresh_gwr(ring_map: tuple[GWR, torch.Tensor]) -> None:
    gwr, data = ring_map
    buffer = io.BytesIO()
    torch.save(gwr.state_dict(), buffer)
    buffer.seek(0)
    fresh = GWR()  # other defaults, empty buffers
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    assert fresh.config() == gwr.config() and fresh.n_nodes == gwr.n_nodes
    for name in ("weights", "adjacency", "ages", "firing", "node_count", "fitted"):
        assert torch.equal(getattr(fresh, name), getattr(gwr, name)), name
    assert torch.equal(fresh(data), gwr(data))
    assert torch.equal(fresh.activities(data[:100]), gwr.activities(data[:100]))
    assert torch.equal(fresh.edges, gwr.edges)


def test_fitted_map_is_frozen_until_refit(ring_map: tuple[GWR, torch.Tensor]) -> None:
    gwr = GWR(a_T=0.75, max_epochs=1)
    data = ring_map[1][:500]
    assert gwr.fit(data) is gwr
    with pytest.raises(RuntimeError, match="already fitted"):
        gwr.fit(data)
    first = gwr.weights.clone()
    assert gwr.refit(data) is gwr and torch.equal(gwr.weights, first)  # same seed, same map


# ---------------------------------------------------------------------- sized maps


@pytest.mark.parametrize("size", [6, 14, 30])
def test_fit_to_size_hits_the_size_exactly(place_cells: torch.Tensor, size: int) -> None:
    gwr = GWR.fit_to_size(place_cells, size, max_epochs=3, seed=0)
    assert gwr.n_nodes == size and gwr.weights.shape == (size, 30)
    assert 0.0 < gwr.a_T < 1.0 and gwr.search[-1][0] == size
    again = GWR(**gwr.config()).fit(place_cells)  # reproducible from its config alone
    assert torch.equal(again.weights, gwr.weights)


def test_fit_to_size_reports_closest_sizes(place_cells: torch.Tensor) -> None:
    with pytest.raises(ValueError, match=r"exactly 14 nodes in 2 fits; closest sizes found: \d+"):
        GWR.fit_to_size(place_cells[:400], 14, max_fits=2, max_epochs=1)
    with pytest.raises(TypeError, match="a_T"):
        GWR.fit_to_size(place_cells, 14, a_T=0.5)


# ---------------------------------------------------------------------- bad input


def test_bad_input_errors(ring_map: tuple[GWR, torch.Tensor]) -> None:
    gwr, data = ring_map
    with pytest.raises(ValueError, match=r"last dimension 31 .* 50-dimensional .*\[\.\.\., 50\]"):
        gwr(torch.zeros(4, 31))
    with pytest.raises(ValueError, match="a scalar"):
        gwr(torch.tensor(1.0))
    bad = data[:10].clone()
    bad[3, 7] = float("nan")
    with pytest.raises(ValueError, match=r"input\[3, 7\] = nan is not finite"):
        gwr(bad)
    with pytest.raises(ValueError, match=r"data\[3, 7\] = nan is not finite"):
        GWR().fit(bad)
    with pytest.raises(ValueError, match=r"empty \(shape \(0, 30\)\)"):
        GWR().fit(torch.empty(0, 30))
    with pytest.raises(ValueError, match=r"shape \(1, 30\)"):
        GWR().fit(torch.zeros(1, 30))
    with pytest.raises(ValueError, match=r"shape \[N, D\], got shape \(30,\)"):
        GWR().fit(torch.zeros(30))
    with pytest.raises(RuntimeError, match="not fitted"):
        GWR()(torch.zeros(3))
    with pytest.raises(ValueError, match=r"a_T must lie in \(0, 1\), got 1.5"):
        GWR(a_T=1.5)
    with pytest.raises(ValueError, match="eps_n"):
        GWR(eps_b=0.01, eps_n=0.1)
    with pytest.raises(ValueError, match="not below h_T"):
        GWR(S=0.5)
