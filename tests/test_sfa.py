"""Known-answer tests for linear SFA (paper Section 3.2, Eq. 1) and the quadratic expansion."""

from __future__ import annotations

import math
import warnings

import pytest
import torch

import navhrl.modules.sfa as sfa_module
from navhrl.modules import SFA, QuadraticExpansion

F64 = torch.float64


def _sines(freqs: list[int], t_len: int = 2000) -> torch.Tensor:
    """Sines with integer cycle counts over the window: exactly orthogonal when sampled."""
    t = torch.arange(t_len, dtype=F64) / t_len
    return torch.stack([torch.sin(2 * math.pi * f * t + 0.3 * f) for f in freqs], 1)


def _mix(s: torch.Tensor, dim: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return s @ torch.randn(s.shape[1], dim, generator=gen, dtype=F64) + 3.0


def _abs_corr(a: torch.Tensor, b: torch.Tensor) -> float:
    return abs(float(torch.corrcoef(torch.stack([a, b]))[0, 1]))


def _random_walk(t_len: int, dim: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    steps = torch.randn(t_len, dim, generator=gen, dtype=F64)
    smooth = torch.cumsum(steps, 0) * 0.05 + torch.randn(t_len, dim, generator=gen, dtype=F64)
    return smooth @ torch.randn(dim, dim, generator=gen, dtype=F64)


# ----------------------------------------------------------------- known answers
def test_unmixes_sines_slowest_first() -> None:
    freqs = [7, 1, 4, 2, 11]  # deliberately unsorted sources
    s = _sines(freqs)
    sfa = SFA(output_dim=4).fit(_mix(s, dim=5))
    y = sfa(_mix(s, dim=5))
    for j, src in enumerate(sorted(range(len(freqs)), key=lambda i: freqs[i])[:4]):
        assert _abs_corr(y[:, j], s[:, src]) > 0.999, (j, freqs[src])


def test_unit_covariance_and_derivative_covariance_is_diag_delta() -> None:
    x = _random_walk(3000, 6, seed=1)
    sfa = SFA(output_dim=4).fit(x)
    y = sfa(x)
    n = y.shape[0]
    torch.testing.assert_close(y.mean(0), torch.zeros(4, dtype=F64), atol=1e-10, rtol=0)
    torch.testing.assert_close(y.T @ y / n, torch.eye(4, dtype=F64), atol=1e-9, rtol=0)
    dy = y[1:] - y[:-1]
    torch.testing.assert_close(dy.T @ dy / (n - 1), torch.diag(sfa.delta), atol=1e-9, rtol=0)
    assert torch.all(sfa.delta[1:] >= sfa.delta[:-1])
    assert sfa.delta.shape == (4,) and sfa.weight.shape == (6, 4)


def test_derivative_covariance_is_not_centred() -> None:
    """x = a*t: y = (t - mean) / std, every step is 1/std, so delta = 12 / (T^2 - 1).

    A centred derivative covariance would give delta = 0 (and a singular problem).
    """
    t_len = 500
    x = 0.37 * torch.arange(t_len, dtype=F64)[:, None] - 4.0
    sfa = SFA(output_dim=1).fit(x)
    expected = 12.0 / (t_len**2 - 1)
    assert float(sfa.delta[0]) == pytest.approx(expected, rel=1e-9)


def test_float32_rank_deficient_input_warns_and_works() -> None:
    s = _sines([1, 3], t_len=1000)
    x = torch.cat([s, s[:, :1], -0.5 * s[:, 1:], torch.full_like(s[:, :1], 2.0)], 1).float()
    with pytest.warns(UserWarning, match=r"dropped 3 of 5 input directions"):
        sfa = SFA(output_dim=2).fit(x)
    y = sfa(x)
    assert y.dtype == torch.float32 and torch.isfinite(y).all()
    assert sfa.n_dropped == 3
    assert _abs_corr(y[:, 0].double(), s[:, 0]) > 0.999
    assert _abs_corr(y[:, 1].double(), s[:, 1]) > 0.999
    with pytest.warns(UserWarning), pytest.raises(ValueError, match=r"output_dim=3 but only 2"):
        SFA(output_dim=3).fit(x)


# --------------------------------------------------------------------- streaming
def test_chunked_partial_fit_equals_fit() -> None:
    x = _random_walk(1000, 5, seed=2)
    full = SFA(3).fit(x)
    chunked = SFA(3)
    for chunk in x.split(77):
        chunked.partial_fit(chunk)
    chunked.finalize()
    torch.testing.assert_close(chunked.weight, full.weight, atol=1e-8, rtol=1e-8)
    torch.testing.assert_close(chunked.delta, full.delta, atol=1e-12, rtol=1e-8)
    torch.testing.assert_close(chunked.mean, full.mean, atol=1e-10, rtol=0)


def test_blocked_gram_and_time_slices_match_the_plain_statistics(monkeypatch) -> None:
    """The upper-triangle block products and the cache-sized time slices (both speed-ups)
    give the statistics of one plain ``x.T @ x`` over the whole sequence."""
    gen = torch.Generator().manual_seed(7)
    x = torch.randn(300, 37, generator=gen, dtype=F64)
    acc = torch.zeros(37, 37, dtype=F64)
    sfa_module.add_gram(acc, x, block=8)  # 5 column blocks
    torch.testing.assert_close(sfa_module.symmetric_from_upper(acc), x.T @ x, rtol=1e-12, atol=0)
    walk = _random_walk(240, 6, seed=8).reshape(80, 3, 6)  # [T, S=3, D]
    plain = SFA(3).fit(walk)
    monkeypatch.setattr(sfa_module, "GRAM_BLOCK", 2)
    monkeypatch.setattr(sfa_module, "PIECE_BYTES", 8 * 3 * 6 * 7)  # slices of 7 time steps
    monkeypatch.setattr(sfa_module, "PIECE_MIN_ROWS", 1)
    sliced = SFA(3).fit(walk.float())
    torch.testing.assert_close(sliced.delta, plain.delta, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(sliced.mean, plain.mean, atol=1e-6, rtol=0)
    streamed = SFA(3)
    for chunk in walk.split(11):
        streamed.partial_fit(chunk)
    torch.testing.assert_close(streamed.finalize().delta, plain.delta, atol=1e-12, rtol=1e-9)
    torch.testing.assert_close(streamed.weight, plain.weight, atol=1e-9, rtol=1e-8)


def test_cholesky_whitening_equals_eigenvector_whitening(monkeypatch) -> None:
    """Full-rank input is solved with a Cholesky factor; the solution is the one the
    eigenvector whitening (used for rank-deficient input) gives."""
    x = _random_walk(3000, 12, seed=9)
    fast = SFA(5).fit(x)
    monkeypatch.setattr(SFA, "_solve_full_rank", lambda *args: None)
    eig = SFA(5).fit(x)
    assert fast.n_dropped == 0 and eig.n_dropped == 0
    assert fast.weight.is_contiguous()  # a transposed weight changes the forward's rounding
    torch.testing.assert_close(fast.delta, eig.delta, atol=1e-12, rtol=1e-9)
    torch.testing.assert_close(fast.weight, eig.weight, atol=1e-9, rtol=1e-7)
    torch.testing.assert_close(fast.bias, eig.bias, atol=1e-9, rtol=1e-7)


def test_parallel_sequences_equal_a_list_of_sequences() -> None:
    x = _random_walk(400, 4, seed=3).reshape(200, 2, 4)  # [T, S=2, D]
    stacked = SFA(2).fit(x)
    listed = SFA(2).fit([x[:, 0], x[:, 1]])
    torch.testing.assert_close(stacked.delta, listed.delta, atol=1e-12, rtol=1e-9)
    streamed = SFA(2)
    for chunk in x.split(33):
        streamed.partial_fit(chunk)
    torch.testing.assert_close(streamed.finalize().delta, stacked.delta, atol=1e-12, rtol=1e-9)


def test_sequence_boundaries_are_respected() -> None:
    a = _random_walk(600, 3, seed=4)
    b = _random_walk(600, 3, seed=5) + 50.0  # a big jump between the sequences
    sfa = SFA(2).fit([a, b])
    # Same as streaming them with an explicit new sequence, and independent of their order.
    streamed = SFA(2).partial_fit(a).partial_fit(b, new_sequence=True).finalize()
    swapped = SFA(2).fit([b, a])
    torch.testing.assert_close(streamed.delta, sfa.delta, atol=1e-12, rtol=1e-9)
    torch.testing.assert_close(swapped.delta, sfa.delta, atol=1e-12, rtol=1e-9)
    # The SFA conditions hold with derivatives taken within each sequence only.
    ya, yb = sfa(a), sfa(b)
    y = torch.cat([ya, yb])
    torch.testing.assert_close(y.T @ y / y.shape[0], torch.eye(2, dtype=F64), atol=1e-9, rtol=0)
    dy = torch.cat([ya[1:] - ya[:-1], yb[1:] - yb[:-1]])
    torch.testing.assert_close(dy.T @ dy / dy.shape[0], torch.diag(sfa.delta), atol=1e-9, rtol=0)
    # Concatenating instead counts the jump as one (huge) time difference.
    concatenated = SFA(2).fit(torch.cat([a, b]))
    assert float(concatenated.delta[0]) > 1.5 * float(sfa.delta[0])


def _labelled_sequences(
    seed: int = 0, label_noise: float = 0.0
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Sequences of unequal length (mixed into 3-D) of a label, constant within each sequence up
    to i.i.d. noise of std ``label_noise`` per frame, and a 2-D random walk with steps of std 0.1:
    smooth from frame to frame but wandering within every sequence (as a heading with a little
    drift and a position along a straight run)."""
    gen = torch.Generator().manual_seed(seed)
    mix = torch.randn(3, 3, generator=gen, dtype=F64)
    seqs, labels = [], []
    for length in torch.randint(5, 60, (80,), generator=gen).tolist():
        label = torch.full((length, 1), float(torch.randn(1, generator=gen, dtype=F64)))
        noisy = label + label_noise * torch.randn(length, 1, generator=gen, dtype=F64)
        walk = torch.cumsum(0.1 * torch.randn(length, 2, generator=gen, dtype=F64), 0)
        walk = walk + torch.randn(1, 2, generator=gen, dtype=F64)
        seqs.append(torch.cat([noisy, walk], 1) @ mix + 1.0)
        labels.append(label[:, 0])
    return seqs, labels


def test_all_pairs_delta_is_twice_the_pooled_within_sequence_variance() -> None:
    seqs, _ = _labelled_sequences(label_noise=0.1)
    sfa = SFA(3, pairs="all").fit(seqs)
    ys = [sfa(s) for s in seqs]
    y = torch.cat(ys)
    torch.testing.assert_close(y.T @ y / len(y), torch.eye(3, dtype=F64), atol=1e-9, rtol=0)
    scatter = sum((v - v.mean(0)).T @ (v - v.mean(0)) for v in ys)
    within = 2 * scatter / sum(len(s) - 1 for s in seqs)
    torch.testing.assert_close(within, torch.diag(sfa.delta), atol=1e-9, rtol=0)
    # the mean over all ordered frame pairs of one sequence, for sequences of equal length
    equal = [s[:5] for s in seqs]
    sfa5 = SFA(3, pairs="all").fit(equal)
    pair = [(sfa5(s)[:, None] - sfa5(s)[None]) for s in equal]
    pair_cov = sum(torch.einsum("ijk,ijl->kl", d, d) for d in pair) / (len(equal) * 5 * 4)
    torch.testing.assert_close(pair_cov, torch.diag(sfa5.delta), atol=1e-9, rtol=0)


def test_all_pairs_finds_the_latent_that_is_constant_within_each_sequence() -> None:
    exact, labels = _labelled_sequences()
    label = torch.cat(labels)
    slowest = SFA(1, pairs="all").fit(exact)
    assert float(slowest.delta[0]) < 1e-9  # constant within every sequence: costs nothing
    assert _abs_corr(slowest(torch.cat(exact))[:, 0], label) > 0.999999
    # With frame noise on the label (std 0.1: consecutive differences of variance 0.02 against
    # the walk's 0.01) consecutive differences pick the walk, all pairs still the label (within
    # variance 0.01 against the walk's ~0.05).
    noisy, _ = _labelled_sequences(label_noise=0.1)
    x = torch.cat(noisy)
    assert _abs_corr(SFA(1, pairs="all").fit(noisy)(x)[:, 0], label) > 0.99
    assert _abs_corr(SFA(1).fit(noisy)(x)[:, 0], label) < 0.5


def test_all_pairs_ignores_frame_order_and_streams_in_chunks() -> None:
    seqs, _ = _labelled_sequences(seed=1)
    sfa = SFA(2, pairs="all").fit(seqs)
    gen = torch.Generator().manual_seed(2)
    shuffled = SFA(2, pairs="all").fit([s[torch.randperm(len(s), generator=gen)] for s in seqs])
    torch.testing.assert_close(shuffled.delta, sfa.delta, atol=1e-12, rtol=1e-9)
    streamed = SFA(2, pairs="all")
    for s in seqs:
        for i, chunk in enumerate(s.split(7)):
            streamed.partial_fit(chunk, new_sequence=i == 0)
    streamed.finalize()
    torch.testing.assert_close(streamed.weight, sfa.weight, atol=1e-10, rtol=1e-8)
    parallel = torch.stack([seqs[0][:5], seqs[1][:5]], 1)  # [T, S=2, D]: two sequences
    torch.testing.assert_close(
        SFA(2, pairs="all").fit(parallel).delta,
        SFA(2, pairs="all").fit([seqs[0][:5], seqs[1][:5]]).delta,
        atol=1e-12,
        rtol=1e-9,
    )
    with pytest.raises(ValueError, match=r"pairs must be one of \(.*\), got 'al'"):
        SFA(2, pairs="al")


# ------------------------------------------------------ independent implementation
def test_delta_matches_sklearn_sfa() -> None:
    sksfa = pytest.importorskip("sksfa")
    x = _random_walk(1500, 6, seed=6) + _mix(_sines([2, 5, 9], 1500), 6)
    x[-1] = x[0]  # closed loop: the mean derivative is exactly 0, so centring does not matter
    k = 4
    ours = SFA(k).fit(x)
    ref = sksfa.SFA(n_components=k).fit(x.numpy())
    # sksfa: whitening with var / (T - 1) and derivative variance / (T_d - 1); ours: / T and
    # / T_d. Eigenvalues scale as (derivative norm.) / (covariance norm.).
    t_len, t_diff = x.shape[0], x.shape[0] - 1
    scale = (t_diff / (t_diff - 1)) / (t_len / (t_len - 1))
    expected = torch.as_tensor(ref.delta_values_[:k].copy(), dtype=F64)
    # (The scale is 1 - 4e-7 here; rtol=1e-8 checks it is accounted for, beyond the 1e-3 asked.)
    torch.testing.assert_close(ours.delta * scale, expected, rtol=1e-8, atol=0)
    y_ref = torch.as_tensor(ref.transform(x.numpy()).copy(), dtype=F64)
    y = ours(x)
    for j in range(k):
        assert _abs_corr(y[:, j], y_ref[:, j]) > 0.9999, j


# ------------------------------------------------------------------------ errors
def test_errors_name_the_offending_values() -> None:
    sfa = SFA(2)
    with pytest.raises(RuntimeError, match=r"SFA is not trained: call fit\(\)"):
        sfa(torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"got 1-d shape \(10,\)"):
        sfa.fit(torch.zeros(10))
    with pytest.raises(ValueError, match=r"got 4-d shape"):
        sfa.fit(torch.zeros(10, 2, 2, 2))
    with pytest.raises(ValueError, match=r"empty input of shape \(0, 4\)"):
        sfa.fit(torch.zeros(0, 4))
    with pytest.raises(ValueError, match=r"empty list"):
        sfa.fit([])
    with pytest.raises(ValueError, match=r"sequence 1 has length 1"):
        sfa.fit([torch.randn(10, 3), torch.randn(1, 3)])
    bad = torch.randn(20, 3)
    bad[4, 1] = float("nan")
    bad[7, 0] = float("inf")
    with pytest.raises(ValueError, match=r"2 NaN/inf"):
        sfa.fit(bad)
    with pytest.raises(ValueError, match=r"no variance"):
        sfa.fit(torch.ones(20, 3))
    with pytest.raises(ValueError, match=r"no data was accumulated"):
        SFA(2).finalize()
    with pytest.raises(ValueError, match=r"feature dimension 4 differs from earlier chunks \(3\)"):
        SFA(2).partial_fit(torch.randn(10, 3)).partial_fit(torch.randn(10, 4))
    with pytest.raises(ValueError, match=r"length 1"):
        SFA(2).partial_fit(torch.randn(1, 3)).partial_fit(torch.randn(5, 3), new_sequence=True)
    sfa.fit(torch.randn(50, 3))
    with pytest.raises(ValueError, match=r"expected input of shape \[\.\.\., 3\].*\(5, 4\)"):
        sfa(torch.zeros(5, 4))
    with pytest.raises(ValueError, match=r"output_dim must be a positive integer"):
        SFA(0)


def test_never_returns_nan_when_too_few_samples() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match=r"output_dim=4 but only 2"):
            SFA(4).fit(torch.randn(3, 10, dtype=F64))


# ------------------------------------------------------------- module behaviour
def test_forward_batched_shapes_dtype_and_state_dict_round_trip() -> None:
    x = _random_walk(500, 5, seed=7)
    sfa = SFA(3).fit(x.float())
    y = sfa(x[:12].float().reshape(3, 4, 5))
    assert y.shape == (3, 4, 3) and y.dtype == torch.float32
    fresh = SFA(3)
    fresh.load_state_dict(sfa.state_dict())
    assert torch.equal(fresh(x), sfa(x))
    assert set(sfa.state_dict()) == {"weight", "bias", "mean", "delta"}
    # float32 and float64 inputs give the same features (statistics are float64 either way)
    torch.testing.assert_close(SFA(3).fit(x).delta, sfa.delta, rtol=1e-4, atol=1e-9)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:
    x = _random_walk(800, 5, seed=8).float()
    cpu = SFA(3).fit(x)
    gpu = SFA(3).cuda().fit(x.cuda())
    assert gpu.weight.is_cuda
    torch.testing.assert_close(gpu.delta.cpu(), cpu.delta, rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(gpu(x.cuda()).cpu(), cpu(x), rtol=1e-3, atol=1e-3)


# ------------------------------------------------------------ quadratic expansion
def test_quadratic_expansion_hand_example() -> None:
    q = QuadraticExpansion(3)
    x = torch.tensor([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]])
    expected = torch.tensor(
        [
            [1.0, 2.0, 3.0, 1.0, 2.0, 3.0, 4.0, 6.0, 9.0],
            [-1.0, 0.5, 2.0, 1.0, -0.5, -2.0, 0.25, 1.0, 4.0],
        ]
    )
    assert torch.equal(q(x), expected)
    assert QuadraticExpansion.output_dim_for(3) == 9 and q.output_dim == 9
    assert QuadraticExpansion.output_dim_for(32) == 32 + 528


def test_quadratic_expansion_matches_triu_reference_on_batches() -> None:
    for shape in [(4, 5, 7), (30, 20, 7)]:  # gather path and feature-major path
        x = torch.randn(shape)
        for expand in (QuadraticExpansion(), QuadraticExpansion(7)):
            out = expand(x)
            assert out.shape == (*shape[:2], QuadraticExpansion.output_dim_for(7))
            assert torch.equal(out, QuadraticExpansion.reference(x))
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 6\], got \(30, 20, 7\)"):
        QuadraticExpansion(6)(x)


def test_state_dict_with_other_output_dim_is_rejected() -> None:
    trained = SFA(2).fit(_random_walk(100, 3, seed=9))
    with pytest.raises(RuntimeError, match=r"size mismatch for weight"):
        SFA(3).load_state_dict(trained.state_dict())


def test_refit_and_reload_invalidate_the_cast_weights() -> None:
    x, z = _random_walk(300, 4, seed=10), _random_walk(300, 4, seed=11)
    sfa = SFA(2).fit(x)
    before = sfa(x.float())
    sfa.reset().fit(z)  # new buffers: the cached float32 weights must not be reused
    torch.testing.assert_close(sfa(z.float()), SFA(2).fit(z)(z.float()))
    sfa.load_state_dict(SFA(2).fit(x).state_dict())  # in-place copy into the same buffers
    torch.testing.assert_close(sfa(x.float()), before)
