"""The place cells' diffused code (navhrl/modules/diffused_code.py) and the map over it
(navhrl/modules/coded_map.py): known answers of the walk and the diffusion, errors, saving, and
the maps stage's PC-GWR over the code."""

from __future__ import annotations

import pytest
import torch

from navhrl.checkpoints import load_module, save_module
from navhrl.modules import CodedMap, DiffusedCode, TopologicalMap
from navhrl.modules.diffused_code import sequence_walk


def test_walk_on_a_chain_steps_half_the_time_to_a_neighbour() -> None:
    # one sequence visiting states 0 -> 1 -> 2 -> 3: a chain
    walk = sequence_walk(torch.arange(4), torch.zeros(4), 4)
    expected = torch.tensor(
        [
            [0.5, 0.5, 0.0, 0.0],
            [0.25, 0.5, 0.25, 0.0],
            [0.0, 0.25, 0.5, 0.25],
            [0.0, 0.0, 0.5, 0.5],
        ],
        dtype=torch.float64,
    )
    torch.testing.assert_close(walk, expected)


def test_walk_counts_transitions_both_ways_and_drops_self_transitions() -> None:
    # 0 -> 0 -> 1 -> 0 -> 2 in one sequence: 0-1 twice, 0-2 once, the 0 -> 0 step ignored
    walk = sequence_walk(torch.tensor([0, 0, 1, 0, 2]), torch.zeros(5), 3)
    expected = torch.tensor(
        [[0.5, 1 / 3, 1 / 6], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5]], dtype=torch.float64
    )
    torch.testing.assert_close(walk, expected)


def test_walk_links_only_frames_of_one_sequence() -> None:
    # [N, k] ids: rows 1 and 2 differ in their second id, so states 1 and 2 are not linked;
    # state 3 is never linked to another and stays where it is
    labels = torch.tensor([0, 1, 2, 2, 3])
    ids = torch.tensor([[7, 0], [7, 0], [7, 1], [7, 1], [8, 1]])
    walk = sequence_walk(labels, ids, 4)
    assert walk[1, 2] == 0 and walk[2, 1] == 0
    torch.testing.assert_close(walk[3], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))
    torch.testing.assert_close(walk[0], torch.tensor([0.5, 0.5, 0, 0], dtype=torch.float64))
    torch.testing.assert_close(walk.sum(1), torch.ones(4, dtype=torch.float64))


def test_walk_rejects_mismatched_inputs() -> None:
    with pytest.raises(ValueError, match="one label and one sequence id per frame"):
        sequence_walk(torch.arange(4), torch.zeros(3), 4)
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 3\)"):
        sequence_walk(torch.arange(4), torch.zeros(4), 3)


def _chain_frames(repeats: int = 5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Four distinct cell vectors visited in a chain 0-1-2-3-2-1-0 (each frame repeated), one
    sequence; returns the frames, their sequence ids and the four vectors."""
    points = torch.tensor(
        [[4.0, 0.0, 0.0], [3.0, 3.0, 0.0], [0.0, 4.0, 1.0], [-2.0, 1.0, 4.0]], dtype=torch.float64
    )
    order = torch.tensor([0, 1, 2, 3, 2, 1, 0]).repeat_interleave(repeats)
    return points[order].float(), torch.zeros(len(order), dtype=torch.long), points


@pytest.mark.parametrize("steps", [0, 1, 3])
def test_fit_diffuses_the_prototypes_mean_cells_as_the_walk_matrix_power(steps: int) -> None:
    cells, seq, points = _chain_frames()
    code = DiffusedCode.fit(cells, seq, n_prototypes=4, steps=steps, width=0.05, seed=0)
    # k-means finds the four distinct vectors; which prototype is which is arbitrary
    proto_of = torch.cdist(code.prototypes.unit(points.float()), code.prototypes.centres).argmin(1)
    assert sorted(proto_of.tolist()) == [0, 1, 2, 3]
    x = cells.double()
    z_points = (points - x.mean(0)) / x.std(0)
    # the chain's walk in the points' order, applied `steps` times to their standardised cells
    chain = sequence_walk(torch.arange(4), torch.zeros(4), 4)
    expected = torch.linalg.matrix_power(chain, steps) @ z_points
    torch.testing.assert_close(code.values[proto_of].double(), expected, atol=1e-5, rtol=0)
    # a narrow kernel answers a frame with its own prototype's diffused cells, standardised
    # over the frames
    raw = code.raw(points.float()).double()
    torch.testing.assert_close(raw, expected, atol=1e-4, rtol=0)
    frames_raw = expected[torch.tensor([0, 1, 2, 3, 2, 1, 0]).repeat_interleave(5)]
    standardised = (expected - frames_raw.mean(0)) / frames_raw.std(0)
    torch.testing.assert_close(code(points.float()).double(), standardised, atol=1e-3, rtol=0)


def test_code_is_the_kernel_weighted_mean_of_the_prototypes_values() -> None:
    cells, seq, points = _chain_frames()
    code = DiffusedCode.fit(cells, seq, n_prototypes=4, steps=2, width=1.0, seed=0)
    x = torch.tensor([[1.0, 2.0, 0.5], [3.0, -1.0, 2.0]])
    # by hand: unit vectors of the standardised input, squared distances to the centres,
    # Gaussian weights exp(-d^2 / (2 sigma^2)) normalised over the prototypes
    p = code.prototypes
    z = (x.double() - p.mean.double()) / p.std.double()
    u = z / z.norm(dim=-1, keepdim=True)
    d2 = torch.cdist(u, p.centres.double()).square()
    w = torch.exp(-d2 / (2 * p.sigma.double() ** 2))
    w = w / w.sum(-1, keepdim=True)
    torch.testing.assert_close(code.weights(x).double(), w, atol=1e-6, rtol=0)
    assert not torch.allclose(w, w.round())  # a wide kernel: a blend of several prototypes
    expected = (w @ code.values.double() - code.out_mean.double()) / code.out_std.double()
    torch.testing.assert_close(code(x).double(), expected, atol=1e-5, rtol=0)


def test_many_steps_pull_linked_places_together_and_leave_unlinked_ones_apart() -> None:
    cells, _, points = _chain_frames()
    # two sequences: 0-1 and 2-3 are never consecutive in one sequence
    order = torch.tensor([0, 1, 0, 1, 2, 3, 2, 3]).repeat_interleave(5)
    seq = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1]).repeat_interleave(5)
    cells = points[order].float()
    code = DiffusedCode.fit(cells, seq, n_prototypes=4, steps=200, width=0.05, seed=0)
    out = code.raw(points.float())
    torch.testing.assert_close(out[0], out[1], atol=1e-4, rtol=0)
    torch.testing.assert_close(out[2], out[3], atol=1e-4, rtol=0)
    assert (out[0] - out[2]).norm() > 1.0


def test_fit_is_seeded() -> None:
    g = torch.Generator().manual_seed(0)
    cells = torch.randn(300, 5, generator=g)
    seq = torch.arange(300) // 10
    a = DiffusedCode.fit(cells, seq, 16, steps=4, seed=3)
    b = DiffusedCode.fit(cells, seq, 16, steps=4, seed=3)
    assert torch.equal(a(cells), b(cells))


def test_fit_rejects_bad_settings() -> None:
    cells, seq, _ = _chain_frames()
    with pytest.raises(ValueError, match="steps must be >= 0, got -1"):
        DiffusedCode.fit(cells, seq, 4, steps=-1)
    with pytest.raises(ValueError, match="34 sequence ids for 35 frames"):
        DiffusedCode.fit(cells, seq[:-1], 4)
    with pytest.raises(ValueError, match=r"n_centres must be in \[2, 35\]"):
        DiffusedCode.fit(cells, seq, 64)


def test_coded_map_answers_as_its_map_on_the_code_and_survives_saving(tmp_path) -> None:
    g = torch.Generator().manual_seed(1)
    cells = torch.randn(400, 6, generator=g)
    seq = torch.arange(400) // 20
    code = DiffusedCode.fit(cells, seq, 24, steps=5, seed=0)
    coded = CodedMap.fit_to_size(code, cells, 5, "unit", seed=0, max_fits=60)
    inner = TopologicalMap.fit_to_size(code(cells), 5, "unit", seed=0, max_fits=60)
    assert coded.n_nodes == 5 and coded.is_fitted
    assert torch.equal(coded(cells), inner(code(cells)))
    assert torch.equal(coded.edges, inner.edges) and torch.equal(coded.weights, inner.weights)
    torch.testing.assert_close(coded.transform(cells), inner.transform(code(cells)))
    path = save_module(coded, tmp_path / "pc_gwr.safetensors", {"kind": "pc_gwr"})
    empty = CodedMap(DiffusedCode(6, 24), TopologicalMap("unit"))
    loaded = load_module(empty, path, expect={"kind": "pc_gwr"})
    assert torch.equal(loaded(cells), coded(cells))
    assert torch.equal(loaded.edges, coded.edges)
    with pytest.raises(ValueError, match="does not fit CodedMap"):
        load_module(CodedMap(DiffusedCode(6, 12), TopologicalMap("unit")), path)
