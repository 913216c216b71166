"""TopologicalMap: normalisation known answers, exact size, checkpoint round-trip, errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from navhrl.checkpoints import load_module, save_module
from navhrl.envs.layouts import Layout
from navhrl.envs.world import World
from navhrl.modules import TopologicalMap
from navhrl.stages.maps_analysis import (
    edge_geometry,
    node_degrees,
    orientation_error,
    preferred_headings,
    region_contact,
)


def _ring_cells(n: int = 1500, dim: int = 20, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Heavy-tailed 'HD cells': sharply tuned von Mises responses to a heading on a circle."""
    gen = torch.Generator().manual_seed(seed)
    heading = torch.rand(n, generator=gen) * 2 * math.pi
    centres = torch.arange(dim) * 2 * math.pi / dim
    cells = torch.exp(4.0 * (torch.cos(heading[:, None] - centres) - 1)) * (1 + torch.arange(dim))
    return cells, heading


def test_unit_normalisation_known_answer() -> None:
    cells, _ = _ring_cells()
    m = TopologicalMap.fit_to_size(cells, 12, "unit", max_epochs=3)
    assert torch.allclose(m.mean, cells.mean(0)) and torch.allclose(m.std, cells.std(0))
    z = m.transform(cells)
    assert torch.allclose(z.norm(dim=-1), torch.ones(len(cells)), atol=1e-5)
    expected = (cells - cells.mean(0)) / cells.std(0)
    assert torch.allclose(z, expected / expected.norm(dim=-1, keepdim=True), atol=1e-6)
    assert m.n_nodes == 12


def test_zscore_and_none() -> None:
    cells, _ = _ring_cells()
    z = TopologicalMap.fit_to_size(cells, 8, "zscore", max_epochs=2).transform(cells)
    assert torch.allclose(z.mean(0), torch.zeros(z.shape[1]), atol=1e-4)
    assert torch.allclose(z.std(0), torch.ones(z.shape[1]), atol=1e-4)
    raw = TopologicalMap.fit_to_size(cells, 8, "none", max_epochs=2)
    assert torch.equal(raw.transform(cells), cells)


def test_checkpoint_roundtrip(tmp_path) -> None:
    cells, _ = _ring_cells()
    m = TopologicalMap.fit_to_size(cells, 10, "unit", max_epochs=2)
    path = save_module(m, tmp_path / "map.safetensors", {"kind": "hd_gwr"})
    fresh = load_module(TopologicalMap(), path, expect={"kind": "hd_gwr"})
    assert torch.equal(fresh(cells), m(cells)) and fresh.normalise == "unit"


def test_errors() -> None:
    cells, _ = _ring_cells()
    with pytest.raises(ValueError, match="normalise must be one of"):
        TopologicalMap("l2")
    m = TopologicalMap.fit_to_size(cells, 6, max_epochs=2)
    with pytest.raises(ValueError, match=r"expected cell activities \[\.\.\., 20\]"):
        m(torch.zeros(3, 7))
    with pytest.raises(ValueError, match=r"need cell activities \[N >= 2, D\]"):
        TopologicalMap.fit_to_size(torch.zeros(1, 4), 6)


def test_hd_ring_orientation_known_answer() -> None:
    """36-node HD-GWR on a known ring (Section 5.3): preferred headings ~10 deg apart, and the
    best node's preferred heading gives fresh headings to within the 10 deg grid (median <= 5)."""
    cells, heading = _ring_cells(4000, dim=20, seed=0)
    m = TopologicalMap.fit_to_size(cells, 36, "unit", max_epochs=5, max_fits=80)
    pref = preferred_headings(m(cells), heading, m.n_nodes)
    # a few nodes inserted early between far-apart nodes may stay inside the ring, winning nothing
    live = pref[torch.isfinite(pref)]
    assert m.n_nodes == 36 and len(live) >= 30
    ring = torch.remainder(live, 2 * math.pi).sort().values
    gaps = torch.rad2deg(torch.diff(ring, append=ring[:1] + 2 * math.pi))
    assert float(gaps.max()) < 25.0 and float(gaps.median()) > 5.0
    fresh, true = _ring_cells(2000, dim=20, seed=1)
    err = torch.rad2deg(orientation_error(m(fresh), true, pref))
    assert float(err.median()) <= 5.0


def test_preferred_heading_is_the_circular_mean_across_zero() -> None:
    nodes = torch.tensor([0, 0, 1, 1, 1])
    headings = torch.deg2rad(torch.tensor([350.0, 10.0, 80.0, 90.0, 100.0]))
    pref = torch.rad2deg(preferred_headings(nodes, headings, 3))
    assert abs(float(pref[0])) < 1e-4 and abs(float(pref[1]) - 90.0) < 1e-4
    assert bool(pref[2].isnan())
    err = torch.rad2deg(
        orientation_error(
            torch.tensor([0]), torch.deg2rad(torch.tensor([355.0])), torch.deg2rad(pref)
        )
    )
    assert abs(float(err[0]) - 5.0) < 1e-4


def test_region_contact_sees_adjacent_regions_that_centroids_miss() -> None:
    """Node 0 wins an L-shaped region wrapped around a box, node 1 the strip next to it: the
    centroid line of the edge crosses the box, but the regions touch in free space; node 2 is
    far away, so its edge to node 0 joins regions that never meet."""
    world = World(
        Layout(
            "box",
            ((0, 0), (20, 0), (20, 20), (0, 20)),
            boxes=((5, 5, 15, 15),),
            start=(2, 2),
            target=(18, 18),
        )
    )
    left = torch.stack([torch.full((11,), 2.0), torch.linspace(2, 18, 11)], 1)
    top = torch.stack([torch.linspace(2, 18, 11), torch.full((11,), 18.0)], 1)
    right = torch.stack([torch.full((11,), 17.0), torch.linspace(7, 17, 11)], 1)
    far = torch.tensor([[18.0, 2.0]])
    positions = torch.cat([left, top, right, far])
    nodes = torch.cat([torch.zeros(22), torch.ones(11), torch.full((1,), 2)]).long()
    edges = torch.tensor([[0, 1], [0, 2]])
    centroid = torch.stack([positions[nodes == k].mean(0) for k in range(3)])
    assert edge_geometry(edges[:1], centroid, world)["through_obstacle"] == 1.0
    contact = region_contact(edges, nodes, positions, world, contact=1.5)
    assert contact["touching"] == 0.5 and contact["touching_free"] == 0.5


def test_hd_gwr_constants_override_only_the_hd_map() -> None:
    from hydra import compose, initialize_config_dir

    from navhrl.config import register_configs
    from navhrl.stages.maps import gwr_constants

    register_configs()
    conf = str(Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+map.hd_gwr.max_epochs=7"])
        bad = compose(config_name="config", overrides=["+map.hd_gwr.eps_x=1"])
    pc, hd = gwr_constants(cfg)
    assert pc["max_epochs"] == cfg.map.gwr.max_epochs and hd["max_epochs"] == 7
    assert {k: v for k, v in hd.items() if k != "max_epochs"} == {
        k: v for k, v in pc.items() if k != "max_epochs"
    }
    with pytest.raises(ValueError, match="unknown GWR constants"):
        gwr_constants(bad)


def _turns_and_runs(seed: int = 0):
    """Frames of alternating turns (the heading jumps, the position stays) and runs (the
    position walks, the heading stays), with a noise latent that changes in both, mixed into
    8-D. Returns x, segment ids, the turning flags and the latents [cos, sin, p1, p2, n1, n2]."""
    gen = torch.Generator().manual_seed(seed)
    rows, segs, turning = [], [], []
    theta, pos = 0.0, torch.zeros(2)
    for seg in range(120):
        turn = seg % 2 == 0
        for _ in range(int(torch.randint(5, 15, (1,), generator=gen))):
            if turn:
                theta += float(torch.rand(1, generator=gen)) * 2.0
            else:
                pos = pos + 0.3 * torch.randn(2, generator=gen)
            noise = 0.3 * torch.randn(2, generator=gen)
            rows.append(torch.cat([torch.tensor([math.cos(theta), math.sin(theta)]), pos, noise]))
            segs.append(seg)
            turning.append(turn)
    latents = torch.stack(rows).double()
    x = latents @ torch.randn(6, 8, generator=gen, dtype=torch.float64)
    x = x + 1e-3 * torch.randn(x.shape, generator=gen, dtype=torch.float64)
    return x, torch.tensor(segs), torch.tensor(turning), latents


def test_turn_vs_run_directions_recover_the_heading_subspace() -> None:
    from navhrl.modules.topological_map import consecutive_changes, turn_vs_run_directions

    x, seg, turning, latents = _turns_and_runs()
    w, ratios = turn_vs_run_directions(
        consecutive_changes(x, seg, turning), consecutive_changes(x, seg, ~turning)
    )
    assert w.shape == (8, 8) and torch.all(ratios[:-1] >= ratios[1:])
    proj = x @ w[:, :2]
    # the top two directions are a linear function of (cos, sin) of the heading alone
    heading = torch.cat([latents[:, :2], torch.ones(len(x), 1, dtype=x.dtype)], 1)
    fit = heading @ torch.linalg.lstsq(heading, proj).solution
    r2 = 1 - (proj - fit).pow(2).sum(0) / (proj - proj.mean(0)).pow(2).sum(0)
    assert torch.all(r2 > 0.999), r2
    # consecutive frames of one segment only: no change across the segment boundaries
    assert len(consecutive_changes(x, seg, turning)) == int(turning.sum()) - 60
    with pytest.raises(ValueError, match="one segment id and keep flag per frame"):
        consecutive_changes(x, seg[:-1], turning)


def test_projected_map_round_trips_and_old_maps_load(tmp_path) -> None:
    cells, _ = _ring_cells()
    first_two = torch.eye(20)[:, :2]
    m = TopologicalMap.fit_to_size(cells, 8, "unit", projection_of=lambda z: first_two)
    z = m.transform(cells)
    assert z.shape == (len(cells), 2) and m.weights.shape == (8, 2)
    torch.testing.assert_close(z.norm(dim=-1), torch.ones(len(cells)))
    path = save_module(m, tmp_path / "map.safetensors", {"kind": "hd_gwr"})
    fresh = load_module(TopologicalMap(), path, expect={"kind": "hd_gwr"})
    assert torch.equal(fresh(cells), m(cells))
    plain = TopologicalMap.fit_to_size(cells, 6, "unit", max_epochs=2)
    state = {k: v for k, v in plain.state_dict().items() if "proj" not in k}  # saved before
    old = TopologicalMap()
    old.load_state_dict(state)
    assert old.projection.numel() == 0 and torch.equal(old(cells), plain(cells))
    with pytest.raises(ValueError, match=r"projection must be \[20, k >= 1\], got \(3, 2\)"):
        TopologicalMap.fit_to_size(cells, 6, projection_of=lambda z: torch.zeros(3, 2))


def test_node_degrees_count_each_edge_at_both_ends() -> None:
    edges = torch.tensor([[0, 1], [0, 2], [0, 3], [2, 3]])  # node 0 a hub; node 4 isolated
    assert node_degrees(edges, 5).tolist() == [3, 1, 2, 2, 0]
    assert node_degrees(torch.zeros(0, 2, dtype=torch.long), 2).tolist() == [0, 0]
