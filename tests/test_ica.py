"""Known-answer tests for the FastICA sparse-coding layer (paper Section 4.1)."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.modules import ICA, amari_index

F64 = torch.float64


def _sources(t_len: int = 8000, seed: int = 0) -> torch.Tensor:
    """Independent non-Gaussian sources: uniform and binary (sub-), Laplace and cubed
    Gaussian (super-Gaussian)."""
    gen = torch.Generator().manual_seed(seed)
    uniform = torch.rand(t_len, generator=gen, dtype=F64) * 2 - 1
    binary = torch.randint(0, 2, (t_len,), generator=gen).to(F64) * 2 - 1
    u = torch.rand(t_len, generator=gen, dtype=F64) - 0.5
    laplace = -torch.sign(u) * torch.log1p(-2 * u.abs())
    cubed = torch.randn(t_len, generator=gen, dtype=F64) ** 3
    return torch.stack([uniform, binary + 0.3 * uniform.roll(7), laplace, cubed], 1)


def _mixture(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    s = _sources(seed=seed)
    gen = torch.Generator().manual_seed(100 + seed)
    mixing = torch.randn(4, 4, generator=gen, dtype=F64)
    return s, mixing, s @ mixing.T + 5.0


@pytest.mark.parametrize("nonlinearity", ["logcosh", "cube"])
def test_unmixes_random_mixture(nonlinearity: str) -> None:
    s, mixing, x = _mixture()
    ica = ICA(n_components=4, nonlinearity=nonlinearity, seed=1).fit(x)
    assert ica.converged
    # y = (x - mean) @ unmixing = s @ (mixing.T @ unmixing): a scaled permutation if solved.
    assert amari_index(mixing.T @ ica.unmixing) < 0.05
    y = ica(x)
    torch.testing.assert_close(y.T @ y / y.shape[0], torch.eye(4, dtype=F64), atol=1e-8, rtol=0)
    corr = torch.corrcoef(torch.cat([y, s], 1).T)[:4, 4:].abs()
    assert torch.all(corr.max(1).values > 0.98)
    assert torch.all((y**3).mean(0) >= 0)  # sign convention: non-negative skewness


def test_amari_index_known_values() -> None:
    perm = torch.tensor([[0.0, 2.0, 0.0], [0.0, 0.0, -1.0], [3.0, 0.0, 0.0]])
    assert amari_index(perm) == 0.0
    assert amari_index(torch.ones(3, 3)) == pytest.approx(1.0)


def test_seeded_reproducibility() -> None:
    _, _, x = _mixture(seed=2)
    a = ICA(seed=3).fit(x)
    b = ICA(seed=3).fit(x)
    assert torch.equal(a.unmixing, b.unmixing)
    fresh = ICA()
    fresh.load_state_dict(a.state_dict())
    assert torch.equal(fresh(x.float()), a(x.float()))


def test_reduces_dimension_and_warns_when_not_converged() -> None:
    s, mixing, x = _mixture(seed=4)
    ica = ICA(n_components=2).fit(torch.cat([x, x[:, :1] * 2], 1))
    assert ica.unmixing.shape == (5, 2) and ica(x[:, :1].repeat(1, 5)).shape == (8000, 2)
    with pytest.warns(UserWarning, match=r"did not converge in max_iter=1"):
        ICA(max_iter=1).fit(x)


def test_errors() -> None:
    with pytest.raises(RuntimeError, match=r"ICA is not trained: call fit\(\)"):
        ICA()(torch.zeros(2, 3))
    with pytest.raises(ValueError, match=r"expected shape \[T, D\], got \(10,\)"):
        ICA().fit(torch.zeros(10))
    with pytest.raises(ValueError, match=r"need >= 2 samples"):
        ICA().fit(torch.zeros(1, 3))
    bad = torch.randn(50, 3)
    bad[3, 2] = math.nan
    with pytest.raises(ValueError, match=r"1 NaN/inf"):
        ICA().fit(bad)
    with pytest.raises(ValueError, match=r"n_components=3 but the input .* has only 2"):
        ICA(3).fit(torch.randn(100, 2) @ torch.randn(2, 3))
    with pytest.raises(ValueError, match=r"nonlinearity must be one of"):
        ICA(nonlinearity="tanh")
    ica = ICA().fit(torch.rand(200, 3))
    with pytest.raises(ValueError, match=r"expected input of shape \[\.\.\., 3\].*\(4, 2\)"):
        ica(torch.zeros(4, 2))


def test_damping_breaks_fastica_two_cycles(monkeypatch: pytest.MonkeyPatch) -> None:
    """Smooth, near-Gaussian signals (like SFA outputs): plain FastICA oscillates."""
    gen = torch.Generator().manual_seed(0)
    t = torch.linspace(0, 1, 3000, dtype=F64)
    phases = torch.rand(4, generator=gen, dtype=F64) * 6
    k = torch.arange(4, dtype=F64)
    s = torch.cos(2 * math.pi * (k + 1) * t[:, None] + phases)
    s = s + 0.7 * torch.cos(2 * math.pi * (k + 3.3) * t[:, None])
    x = s @ torch.randn(4, 4, generator=gen, dtype=F64).T
    ica = ICA(4, max_iter=300).fit(x)
    assert ica.converged and ica.step_size < 1.0
    monkeypatch.setattr("navhrl.modules.ica._PATIENCE", 10**9)  # no damping
    with pytest.warns(UserWarning, match="did not converge"):
        assert not ICA(4, max_iter=300).fit(x).converged
