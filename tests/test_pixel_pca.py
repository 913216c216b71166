"""Known-answer tests for the pixel-PCA place-cell baseline (navhrl.modules.PixelPCA)."""

from __future__ import annotations

import pytest
import torch

from navhrl.modules import PixelPCA

SHAPE = (4, 6, 3)  # 72 pixels


def _frames(n: int = 400, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float images in [0, 1]: a mean image plus 5 known orthonormal directions with
    well-separated variances, plus small isotropic noise."""
    g = torch.Generator().manual_seed(seed)
    dim = 72
    basis = torch.linalg.qr(torch.randn(dim, 5, generator=g, dtype=torch.float64)).Q
    scales = torch.tensor([0.2, 0.12, 0.08, 0.05, 0.03], dtype=torch.float64)
    codes = torch.randn(n, 5, generator=g, dtype=torch.float64) * scales
    noise = 0.002 * torch.randn(n, dim, generator=g, dtype=torch.float64)
    x = 0.5 + codes @ basis.T + noise
    return x.reshape(n, *SHAPE).float(), basis, scales


def test_finds_the_principal_directions_and_variances_of_known_data() -> None:
    x, basis, scales = _frames()
    pca = PixelPCA(3, SHAPE, oversample=5, iterations=4).fit(x)
    flat = x.reshape(len(x), -1).double()
    centred = flat - flat.mean(0)
    _, s, vh = torch.linalg.svd(centred, full_matrices=False)  # the exact answer
    exact_var = s[:3] ** 2 / (len(x) - 1)
    torch.testing.assert_close(pca.variance.double(), exact_var, rtol=1e-4, atol=0)
    directions = pca.projection.double() * pca.variance.double().sqrt()
    cosines = (directions * vh[:3].T).sum(0).abs()
    torch.testing.assert_close(cosines, torch.ones(3, dtype=torch.float64), rtol=0, atol=1e-5)
    # and these are the planted directions, in order of their variance
    planted = (directions.T @ basis[:, :3]).abs().diagonal()
    assert (planted > 0.99).all()
    torch.testing.assert_close(exact_var.sqrt(), scales[:3], rtol=0.15, atol=0)


def test_outputs_are_whitened_on_the_training_frames() -> None:
    x, _, _ = _frames()
    y = PixelPCA(4, SHAPE, oversample=4, iterations=4).fit(x)(x).double()
    torch.testing.assert_close(y.mean(0), torch.zeros(4, dtype=torch.float64), atol=1e-5, rtol=0)
    cov = torch.cov(y.T)
    torch.testing.assert_close(cov, torch.eye(4, dtype=torch.float64), atol=1e-4, rtol=0)


def test_uint8_frames_in_sequences_chunks_and_seeds_give_the_same_components() -> None:
    x, _, _ = _frames(n=300)
    images = (x.clamp(0, 1) * 255).round().to(torch.uint8)
    whole = PixelPCA(3, SHAPE, chunk_size=512, seed=0).fit(images)
    split = PixelPCA(3, SHAPE, chunk_size=7, seed=5).fit([images[:100], images[100:]])
    torch.testing.assert_close(split.projection, whole.projection, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(whole(images[:10]), whole(images[:10].float() / 255))
    assert whole(images[:6].reshape(2, 3, *SHAPE)).shape == (2, 3, 3)
    peak = whole.projection.abs().argmax(0)
    assert (whole.projection[peak, torch.arange(3)] > 0).all()  # the sign convention


def test_round_trips_through_its_state_dict() -> None:
    x, _, _ = _frames(n=100)
    pca = PixelPCA(2, SHAPE).fit(x)
    other = PixelPCA(2, SHAPE)
    other.load_state_dict(pca.state_dict())
    assert torch.equal(other(x), pca(x))


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="output_dim must be >= 1, got 0"):
        PixelPCA(0, SHAPE)
    pca = PixelPCA(3, SHAPE)
    with pytest.raises(RuntimeError, match="not trained"):
        pca(torch.zeros(1, *SHAPE))
    with pytest.raises(ValueError, match=r"expected images of shape \[\.\.\., H, W, C\]"):
        pca.fit(torch.zeros(10, 4, 5, 3))
    with pytest.raises(ValueError, match="3 frames cannot give 3 components"):
        pca.fit(torch.rand(3, *SHAPE))
    with pytest.raises(ValueError, match="vary in fewer than 3 directions"):
        pca.fit(torch.ones(20, *SHAPE))
