"""Whitened principal components of raw pixels: a place-cell baseline without slowness.

The same frames the place-cell network learns from, reduced to as many components as it has
cells, each scaled to unit variance over those frames (SFA's outputs are whitened too). This
is the "PCA" feature of Lange, Engelhardt, Konen and Wiskott (2024), who compare SFA, PCA and
CNN features for RL; here it answers how much of the agent's success the slowness earns.

The components are found by randomized subspace iteration (Halko, Martinsson and Tropp 2011,
Algorithm 4.4) with a seeded generator, the frames streamed in chunks in float64, so no
``pixels x pixels`` covariance is ever formed (38,400 x 38,400 for the paper's camera).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import torch
from torch import Tensor, nn

__all__ = ["PixelPCA"]


class PixelPCA(nn.Module):
    """Project images ``[..., H, W, C]`` onto their top ``output_dim`` principal components.

    Input ``uint8`` images are scaled by 1/255, float ones used as is. Each output has zero mean
    and unit variance over the training frames, and the outputs are uncorrelated there. A
    component's sign is chosen so that its largest pixel loading is positive.

    Args:
        output_dim: number of components (the place cells it stands in for: 30).
        image_shape: ``(H, W, C)`` of the input images.
        oversample: extra directions of the random subspace (accuracy of the last components).
        iterations: power iterations of the subspace (accuracy when the spectrum decays slowly).
        chunk_size: frames per streamed chunk (bounds memory: ``chunk_size x H x W x C`` float64).
        seed: seed of the random starting subspace.
    """

    def __init__(
        self,
        output_dim: int,
        image_shape: Sequence[int] = (40, 320, 3),
        oversample: int = 10,
        iterations: int = 6,
        chunk_size: int = 512,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if int(output_dim) < 1:
            raise ValueError(f"PixelPCA: output_dim must be >= 1, got {output_dim}")
        for name, value in (("oversample", oversample), ("iterations", iterations)):
            if int(value) < 0:
                raise ValueError(f"PixelPCA: {name} must be >= 0, got {value}")
        if int(chunk_size) < 1:
            raise ValueError(f"PixelPCA: chunk_size must be >= 1, got {chunk_size}")
        self.output_dim, self.image_shape = int(output_dim), tuple(int(s) for s in image_shape)
        self.oversample, self.iterations = int(oversample), int(iterations)
        self.chunk_size, self.seed = int(chunk_size), int(seed)
        dim = math.prod(self.image_shape)
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("projection", torch.zeros(dim, self.output_dim))
        self.register_buffer("variance", torch.zeros(self.output_dim))

    @property
    def is_trained(self) -> bool:
        return bool((self.variance > 0).all())

    def _flat(self, x: Tensor, name: str) -> Tensor:
        if not isinstance(x, Tensor):
            raise TypeError(f"{name}: expected a tensor, got {type(x).__name__}")
        if x.ndim < 3 or tuple(x.shape[-3:]) != self.image_shape:
            raise ValueError(
                f"{name}: expected images of shape [..., H, W, C] = [..., "
                f"{', '.join(map(str, self.image_shape))}], got {tuple(x.shape)}"
            )
        return x.reshape(-1, self.mean.numel())

    @staticmethod
    def _scaled(x: Tensor, dtype: torch.dtype) -> Tensor:
        return x.to(dtype) / 255.0 if x.dtype == torch.uint8 else x.to(dtype)

    def _chunks(self, frames: Tensor) -> Iterator[tuple[int, Tensor]]:
        """(first row, centred float64 chunk) over ``frames`` ``[T, D]``."""
        mean = self.mean.to(frames.device, torch.float64)
        for start in range(0, frames.shape[0], self.chunk_size):
            chunk = self._scaled(frames[start : start + self.chunk_size], torch.float64)
            yield start, chunk - mean

    def _times(self, frames: Tensor, q: Tensor) -> Tensor:
        """``X_c @ q`` for the centred frames ``X_c`` ``[T, D]``."""
        return torch.cat([chunk @ q for _, chunk in self._chunks(frames)])

    def _t_times(self, frames: Tensor, z: Tensor) -> Tensor:
        """``X_c^T @ z``."""
        out = torch.zeros(frames.shape[1], z.shape[1], dtype=torch.float64, device=z.device)
        for start, chunk in self._chunks(frames):
            out += chunk.T @ z[start : start + chunk.shape[0]]
        return out

    @torch.no_grad()
    def fit(self, frames: Tensor | Sequence[Tensor]) -> PixelPCA:
        """Fit on ``[T, H, W, C]`` frames or a list of such sequences (their order is unused)."""
        seqs = list(frames) if isinstance(frames, (list, tuple)) else [frames]
        if not seqs:
            raise ValueError("PixelPCA.fit: got an empty list of sequences")
        flat = torch.cat([self._flat(s, f"PixelPCA.fit: sequence {j}") for j, s in enumerate(seqs)])
        n, dim = flat.shape
        k = min(self.output_dim + self.oversample, dim, n)
        if n <= self.output_dim:
            raise ValueError(
                f"PixelPCA.fit: {n} frames cannot give {self.output_dim} components of "
                "non-zero variance: need more frames than components"
            )
        total = torch.zeros(dim, dtype=torch.float64, device=flat.device)
        for start in range(0, n, self.chunk_size):
            total += self._scaled(flat[start : start + self.chunk_size], torch.float64).sum(0)
        self.mean.copy_(total / n)
        gen = torch.Generator(device=flat.device).manual_seed(self.seed)
        q = torch.randn(dim, k, dtype=torch.float64, device=flat.device, generator=gen)
        q = torch.linalg.qr(q).Q
        for _ in range(self.iterations):
            z = torch.linalg.qr(self._times(flat, q)).Q
            q = torch.linalg.qr(self._t_times(flat, z)).Q
        _, s, vh = torch.linalg.svd(self._times(flat, q), full_matrices=False)
        components = (q @ vh.T)[:, : self.output_dim]  # [D, output_dim], orthonormal
        variance = s[: self.output_dim] ** 2 / (n - 1)
        if not bool((variance > 0).all()):
            raise ValueError(
                f"PixelPCA.fit: the frames vary in fewer than {self.output_dim} directions"
            )
        peak = components.abs().argmax(0)
        signs = torch.sign(components[peak, torch.arange(self.output_dim)])
        components = components * signs
        self.projection.copy_(components / variance.sqrt())
        self.variance.copy_(variance)
        return self

    def forward(self, x: Tensor) -> Tensor:
        """Map images ``[..., H, W, C]`` to whitened components ``[..., output_dim]``."""
        if not self.is_trained:
            raise RuntimeError("PixelPCA is not trained: call fit() first")
        lead = x.shape[:-3]
        flat = self._scaled(self._flat(x, "PixelPCA"), torch.float32)
        return ((flat - self.mean) @ self.projection).reshape(*lead, self.output_dim)
