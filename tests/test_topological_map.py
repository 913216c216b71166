"""TopologicalMap: normalisation known answers, exact size, checkpoint round-trip, errors."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.checkpoints import load_module, save_module
from navhrl.modules import TopologicalMap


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
