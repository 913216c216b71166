"""RatLab's hierarchical SFA network for place/head-direction cells (Zhou et al. 2019, Sec. 4.1).

Three layers of SFA nodes on a regular grid of overlapping receptive fields (63 x 9, 8 x 2 and
1 node over a 320 x 40 RGB image), then one ICA node (Figure 1). Every node is
``SFA(-> 32) -> QuadraticExpansion -> additive Gaussian noise (training only) -> SFA(-> 32)``;
the nodes of a layer share their weights (RatLab's cloned layers).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from navhrl.modules.ica import ICA
from navhrl.modules.quadratic import QuadraticExpansion
from navhrl.modules.sfa import SFA, as_features, check_finite

__all__ = ["HierarchicalSFA", "LayerSpec", "RATLAB_LAYERS"]

EXPAND_SLICE = 2048  # positions per slice of the forward's expansion (fits the CPU's L2 cache)
FEATURE_MAJOR_MIN_POSITIONS = 1024  # from this many positions on, the forward is feature-major

# RatLab's default network, all pairs as (width, height).
RATLAB_LAYERS: tuple[dict[str, Any], ...] = (
    {"grid": (63, 9), "field": (10, 8), "stride": (5, 4)},
    {"grid": (8, 2), "field": (14, 6), "stride": (7, 3)},
    {"grid": (1, 1), "field": (8, 2)},
)


def _pair(value: Any, name: str) -> tuple[int, int]:
    if isinstance(value, int):
        value = (value, value)
    pair = tuple(int(v) for v in value)
    if len(pair) != 2 or min(pair) < 1:
        raise ValueError(f"LayerSpec.{name}: expected 2 positive ints (width, height), got {value}")
    return pair  # type: ignore[return-value]


@dataclass(frozen=True)
class LayerSpec:
    """Geometry and sizes of one SFA layer; all pairs are ``(width, height)``.

    ``field`` and ``stride`` are in units of the layer's input grid (pixels for layer 1, nodes
    of the layer below otherwise); ``(grid - 1) * stride + field`` must equal the input grid.
    """

    grid: tuple[int, int]  # nodes along (width, height)
    field: tuple[int, int]  # receptive field (width, height)
    stride: tuple[int, int] | None = None  # defaults to field (non-overlapping)
    sfa_dim: int = 32  # outputs of the first SFA of a node (before the quadratic expansion)
    output_dim: int = 32  # node outputs; the last layer uses HierarchicalSFA.output_dim
    noise_var: float | None = None  # None: HierarchicalSFA.noise_var

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", _pair(self.grid, "grid"))
        object.__setattr__(self, "field", _pair(self.field, "field"))
        stride = self.field if self.stride is None else self.stride
        object.__setattr__(self, "stride", _pair(stride, "stride"))
        if self.sfa_dim < 1 or self.output_dim < 1:
            raise ValueError(f"LayerSpec: sfa_dim and output_dim must be positive, got {self}")

    @classmethod
    def from_any(cls, spec: LayerSpec | Mapping[str, Any]) -> LayerSpec:
        """Build from a LayerSpec or a mapping (e.g. a Hydra/OmegaConf dict)."""
        if isinstance(spec, LayerSpec):
            return spec
        known = {f.name for f in fields(cls)}
        unknown = set(spec) - known
        if unknown:
            raise ValueError(f"LayerSpec: unknown keys {sorted(unknown)}; expected {sorted(known)}")
        return cls(**{str(k): v for k, v in spec.items()})


@dataclass
class _Geometry:
    in_grid: tuple[int, int]  # (width, height) of the input grid
    in_channels: int
    spec: LayerSpec
    output_dim: int
    noise_var: float
    patch_dim: int = field(init=False)

    def __post_init__(self) -> None:
        self.patch_dim = self.spec.field[0] * self.spec.field[1] * self.in_channels


def _check_geometry(layer: int, geo: _Geometry) -> None:
    spec = geo.spec
    for axis, name in ((0, "width"), (1, "height")):
        n, f, s, size = spec.grid[axis], spec.field[axis], spec.stride[axis], geo.in_grid[axis]
        if (n - 1) * s + f != size:
            raise ValueError(
                f"HierarchicalSFA layer {layer + 1}: receptive fields do not tile the input "
                f"{name}: (grid - 1) * stride + field = ({n} - 1) * {s} + {f} = "
                f"{(n - 1) * s + f}, expected the input {name} {size}"
            )


class _SFALayer(nn.Module):
    """One layer: a single node (weights shared by all positions) applied to every patch."""

    def __init__(self, geo: _Geometry, rank_tol: float, pairs: str = "consecutive") -> None:
        super().__init__()
        self.geo = geo
        spec = geo.spec
        self.sfa1 = SFA(spec.sfa_dim, rank_tol=rank_tol, pairs=pairs)
        self.expand = QuadraticExpansion(spec.sfa_dim)
        self.sfa2 = SFA(geo.output_dim, rank_tol=rank_tol, pairs=pairs)

    def patches(self, grid: Tensor) -> Tensor:
        """``[B, H, W, C]`` -> ``[B, grid_h, grid_w, field_h * field_w * C]`` via ``unfold``.

        Features are in the patch's own ``(row, column, channel)`` order, so the copy reads
        contiguous runs of ``field_w * C`` values (several times faster than ``(C, row, col)``).
        """
        (fw, fh), (sw, sh) = self.geo.spec.field, self.geo.spec.stride
        p = grid.unfold(1, fh, sh).unfold(2, fw, sw)  # [B, gh, gw, C, fh, fw] (a view)
        return p.permute(0, 1, 2, 4, 5, 3).reshape(*p.shape[:3], -1)

    def expanded(self, p: Tensor, noise: tuple[float, torch.Generator] | None = None) -> Tensor:
        """Quadratic expansion of the first SFA's outputs, plus the training noise if given.

        With noise the result is the (contiguous, row-major) noise buffer, updated in place
        slice by slice from the feature-major expansion: the same values as
        ``q + std * randn(q.shape)`` without the temporaries or a full-size transposed read.
        """
        if noise is None or noise[0] <= 0:
            return self.expand(self.sfa1(p))
        z = self.sfa1(p)
        shape = (*z.shape[:-1], self.expand.output_dim)
        noisy = torch.randn(shape, generator=noise[1], device=z.device, dtype=z.dtype)
        noisy.mul_(math.sqrt(noise[0]))
        rows, zt = noisy.view(-1, shape[-1]), z.reshape(-1, z.shape[-1]).T.contiguous()
        buf = zt.new_empty(shape[-1], min(EXPAND_SLICE, zt.shape[1]))
        for lo in range(0, zt.shape[1], EXPAND_SLICE):
            hi = min(lo + EXPAND_SLICE, zt.shape[1])
            rows[lo:hi].add_(self.expand.feature_major(zt[:, lo:hi], buf[:, : hi - lo]).T)
        return noisy

    def forward(self, grid: Tensor) -> Tensor:
        """``[B, H, W, C]`` -> ``[B, grid_h, grid_w, out]``: ``sfa2(expand(sfa1(patch)))`` at
        every position (the noise-free node), computed feature-major.

        From ``FEATURE_MAJOR_MIN_POSITIONS`` positions on (a batch of frames in layer 1), the
        first SFA is a strided convolution (no patch copies), the expansion and the second SFA
        run on slices of ``EXPAND_SLICE`` positions so the expansion stays in cache, and
        ``W2^T @ Q^T`` has the wide output a BLAS is fast at; the result is a transposed view.
        Fewer positions (a single image, the upper layers) take the plain patch path, which
        has less per-call overhead.
        """
        (gw, gh), batch = self.geo.spec.grid, grid.shape[0]
        if batch * gw * gh < FEATURE_MAJOR_MIN_POSITIONS:
            return self.sfa2(self.expanded(self.patches(grid)))
        zt = self.sfa1_feature_major(grid)  # [sfa_dim, B * gh * gw]
        weight, bias = self.sfa2._affine(zt.dtype)
        yt = zt.new_empty(weight.shape[1], zt.shape[1])
        buf = zt.new_empty(self.expand.output_dim, min(EXPAND_SLICE, zt.shape[1]))
        for lo in range(0, zt.shape[1], EXPAND_SLICE):
            hi = min(lo + EXPAND_SLICE, zt.shape[1])
            q = self.expand.feature_major(zt[:, lo:hi], buf[:, : hi - lo])
            torch.addmm(bias[:, None], weight.T, q, out=yt[:, lo:hi])
        return yt.T.reshape(batch, gh, gw, yt.shape[0])

    def sfa1_feature_major(self, grid: Tensor) -> Tensor:
        """The first SFA at every position, ``[sfa_dim, B * gh * gw]``.

        A strided conv2d of the grid with the node's weights (patch features in (row, column,
        channel) order): no patch copies.
        """
        grid = as_features(grid, self.geo.in_channels, "HierarchicalSFA layer")
        weight, bias = self.sfa1._affine(grid.dtype)
        (fw, fh), (sw, sh) = self.geo.spec.field, self.geo.spec.stride
        kernel = weight.T.reshape(-1, fh, fw, grid.shape[-1]).permute(0, 3, 1, 2)
        z = F.conv2d(grid.permute(0, 3, 1, 2), kernel.contiguous(), bias, stride=(sh, sw))
        # [out, B, gh, gw] -> [out, N], contiguous (the conv may return channels-last)
        return z.transpose(0, 1).reshape(z.shape[1], -1).contiguous()


class HierarchicalSFA(nn.Module):
    """RatLab's hierarchical SFA network with an ICA top layer (Section 4.1, Figure 1).

    Input images ``[..., H, W, C]`` (default ``40 x 320 x 3``), ``uint8`` (scaled by 1/255) or
    float (assumed in ``[0, 1]``, used as is). Output ``[..., output_dim]`` cell activities
    (30 place cells or 50 head-direction cells in the paper).

    Training (:meth:`fit`) is greedy, bottom-up: for each layer, first the node's first SFA,
    then its second SFA on the noisy quadratic expansion. The node of a layer is trained on the
    patches of all positions pooled, each position being its own time series (time differences
    along time at a fixed position), so all positions share one parameter set. Frames are
    streamed in chunks of ``chunk_size`` through the layers below (deterministic, no noise);
    each SFA accumulates its float64 statistics chunk by chunk. The Gaussian noise (variance
    ``noise_var``) is added only to the training input of the second SFA of the node being
    trained, drawn from a ``torch.Generator`` seeded with ``seed``; the forward pass is
    deterministic. Finally the ICA is fitted on the top-layer outputs of all frames.

    With ``cache_outputs`` (the default) each trained layer's outputs for all frames are kept
    (float32, on the module's device; 71 KiB per frame after RatLab's layer 1, about twice the
    uint8 frames) and the next layer trains on them, so every layer's forward runs once per
    frame instead of once per later pass. Without it memory does not grow with the number of
    frames beyond the frames themselves, and the layers below are rerun for every pass. The
    two give identical results.

    Args:
        output_dim: number of cells (outputs of the top SFA node and of the ICA).
        image_shape: ``(H, W, C)`` of the input images.
        layers: layer specs (dicts with the fields of :class:`LayerSpec`), bottom first.
        noise_var: default variance of the training noise (``0`` disables it).
        use_ica: put the ICA sparse-coding layer on top.
        ica: keyword arguments for :class:`ICA` (``nonlinearity``, ``max_iter``, ``tol``).
        rank_tol: relative eigenvalue threshold of all SFA nodes.
        chunk_size: frames per chunk when streaming training data.
        forward_chunk: frames per chunk in the forward pass (bounds memory, keeps caches warm).
        seed: seed for the training noise and the ICA initialisation.
        cache_outputs: keep each trained layer's outputs for the next layer's training.
        pairs: which frame pairs of a sequence every SFA node's slowness compares,
            ``"consecutive"`` (Eq. 1) or ``"all"`` (see :class:`SFA`).
    """

    def __init__(
        self,
        output_dim: int,
        image_shape: Sequence[int] = (40, 320, 3),
        layers: Sequence[LayerSpec | Mapping[str, Any]] | None = None,
        noise_var: float = 0.05,
        use_ica: bool = True,
        ica: Mapping[str, Any] | None = None,
        rank_tol: float = 1e-8,
        chunk_size: int = 64,
        forward_chunk: int = 32,
        seed: int = 0,
        cache_outputs: bool = True,
        pairs: str = "consecutive",
    ) -> None:
        super().__init__()
        if len(image_shape) != 3 or min(image_shape) < 1:
            raise ValueError(f"HierarchicalSFA: image_shape must be (H, W, C), got {image_shape}")
        if chunk_size < 1 or forward_chunk < 1:
            raise ValueError(
                f"HierarchicalSFA: chunk sizes must be positive, got {chunk_size}, {forward_chunk}"
            )
        self.output_dim = int(output_dim)
        self.image_shape = tuple(int(s) for s in image_shape)
        self.chunk_size = int(chunk_size)
        self.forward_chunk = int(forward_chunk)
        self.cache_outputs = bool(cache_outputs)
        self.seed = int(seed)
        specs = [LayerSpec.from_any(s) for s in (RATLAB_LAYERS if layers is None else layers)]
        if not specs:
            raise ValueError("HierarchicalSFA: need at least one layer")
        self.geometry = self._build_geometry(specs, noise_var)
        self.layers = nn.ModuleList(_SFALayer(g, rank_tol, pairs) for g in self.geometry)
        top_grid = self.geometry[-1].spec.grid
        self.top_dim = top_grid[0] * top_grid[1] * self.output_dim
        ica_kwargs = {"seed": seed, **dict(ica or {})}
        self.ica = ICA(self.output_dim, **ica_kwargs) if use_ica else None

    def _build_geometry(self, specs: list[LayerSpec], noise_var: float) -> list[_Geometry]:
        h, w, c = self.image_shape
        in_grid, in_channels, geos = (w, h), c, []
        for i, spec in enumerate(specs):
            out = self.output_dim if i == len(specs) - 1 else spec.output_dim
            var = noise_var if spec.noise_var is None else spec.noise_var
            geo = _Geometry(in_grid, in_channels, spec, out, float(var))
            _check_geometry(i, geo)
            geos.append(geo)
            in_grid, in_channels = spec.grid, out
        return geos

    # ------------------------------------------------------------------ state
    @property
    def is_trained(self) -> bool:
        sfas_ok = all(layer.sfa1.is_trained and layer.sfa2.is_trained for layer in self.layers)
        return sfas_ok and (self.ica is None or self.ica.is_trained)

    def layer_shapes(self) -> list[tuple[int, int, int]]:
        """Output shape ``(grid_h, grid_w, channels)`` of each SFA layer."""
        return [(g.spec.grid[1], g.spec.grid[0], g.output_dim) for g in self.geometry]

    # ---------------------------------------------------------------- input checks
    def _check_images(self, x: Tensor, name: str) -> Tensor:
        if not isinstance(x, Tensor):
            raise TypeError(f"{name}: expected a tensor, got {type(x).__name__}")
        if x.ndim < 3 or tuple(x.shape[-3:]) != self.image_shape:
            h, w, c = self.image_shape
            raise ValueError(
                f"{name}: expected images of shape [..., H, W, C] = [..., {h}, {w}, {c}], "
                f"got {tuple(x.shape)}"
            )
        return x

    @staticmethod
    def _to_float(x: Tensor) -> Tensor:
        if x.dtype == torch.uint8:
            return x.to(torch.float32).mul_(1.0 / 255.0)
        return x if x.is_floating_point() else x.to(torch.float32)

    @property
    def device(self) -> torch.device:
        return self.layers[0].sfa1.weight.device

    def _run(self, grid: Tensor, start: int, stop: int) -> Tensor:
        for layer in self.layers[start:stop]:
            grid = layer(grid)
        return grid

    # --------------------------------------------------------------- training
    def _chunks(self, seqs: list[Tensor], level: int, stop: int) -> Iterator[tuple[Tensor, bool]]:
        """Yield (input grid of layer ``stop``, starts-a-new-sequence) per chunk of ``seqs``.

        ``seqs`` are inputs of layer ``level`` (the frames for ``level = 0``); the chunks are
        run through layers ``level .. stop - 1``.
        """
        for seq in seqs:
            for start in range(0, seq.shape[0], self.chunk_size):
                grid = seq[start : start + self.chunk_size].to(self.device)
                if level == 0:
                    grid = self._to_float(grid)
                yield self._run(grid, level, stop), start == 0

    def _outputs(self, seqs: list[Tensor], level: int, stop: int) -> list[Tensor]:
        """Inputs of layer ``stop`` for all frames, ``[T, grid_h, grid_w, C]`` per sequence."""
        geo = self.geometry[stop - 1]
        shape = (geo.spec.grid[1], geo.spec.grid[0], geo.output_dim)
        outs = []
        for seq in seqs:
            out = torch.empty(seq.shape[0], *shape, device=self.device)
            row = 0
            for grid, _ in self._chunks([seq], level, stop):
                out[row : row + grid.shape[0]] = grid
                row += grid.shape[0]
            outs.append(out)
        return outs

    def _fit_layer(self, i: int, seqs: list[Tensor], level: int, gen: torch.Generator) -> None:
        """Train layer ``i``'s node (first SFA, then second SFA on the noisy expansion)."""
        layer = self.layers[i]
        noise = (layer.geo.noise_var, gen)
        for grid, new in self._chunks(seqs, level, i):
            p = layer.patches(grid)  # [Tc, gh, gw, d]: each position its own sequence
            layer.sfa1.partial_fit(p.reshape(p.shape[0], -1, p.shape[-1]), new_sequence=new)
        layer.sfa1.finalize()
        for grid, new in self._chunks(seqs, level, i):
            q = layer.expanded(layer.patches(grid), noise)
            layer.sfa2.partial_fit(q.reshape(q.shape[0], -1, q.shape[-1]), new_sequence=new)
        layer.sfa2.finalize()

    def _as_sequences(self, frames: Tensor | Sequence[Tensor]) -> list[Tensor]:
        seqs = list(frames) if isinstance(frames, (list, tuple)) else [frames]
        if not seqs:
            raise ValueError("HierarchicalSFA.fit: got an empty list of sequences")
        for j, seq in enumerate(seqs):
            self._check_images(seq, f"HierarchicalSFA.fit: sequence {j}")
            if seq.ndim != 4 or seq.shape[0] < 2:
                raise ValueError(
                    f"HierarchicalSFA.fit: sequence {j} must be [T >= 2, H, W, C], "
                    f"got {tuple(seq.shape)}"
                )
            check_finite(seq, f"HierarchicalSFA.fit: sequence {j}")
        return seqs

    @torch.no_grad()
    def fit(self, frames: Tensor | Sequence[Tensor]) -> HierarchicalSFA:
        """Train greedily, layer by layer, on ``[T, H, W, C]`` frames or a list of sequences.

        Frames may stay on the CPU (e.g. ``uint8``); chunks are moved to the module's device.
        """
        seqs, level = self._as_sequences(frames), 0
        gen = torch.Generator(device=self.device).manual_seed(self.seed)
        for i in range(len(self.layers)):
            self._fit_layer(i, seqs, level, gen)
            if self.cache_outputs:
                seqs, level = self._outputs(seqs, level, i + 1), i + 1
        if self.ica is not None:
            tops = self._chunks(seqs, level, len(self.layers))
            self.ica.fit(torch.cat([grid.reshape(grid.shape[0], -1) for grid, _ in tops]))
        return self

    # ---------------------------------------------------------------- forward
    def _prepare(self, x: Tensor) -> tuple[Tensor, torch.Size]:
        if not self.is_trained:
            raise RuntimeError("HierarchicalSFA is not trained: call fit() first")
        x = self._check_images(x, "HierarchicalSFA")
        lead = x.shape[:-3]
        if x.numel() == 0:
            raise ValueError(f"HierarchicalSFA: empty batch of shape {tuple(x.shape)}")
        return x.reshape(-1, *self.image_shape), lead

    @torch.no_grad()
    def layer_outputs(self, x: Tensor) -> list[Tensor]:
        """Outputs ``[..., grid_h, grid_w, channels]`` of every SFA layer (for inspection)."""
        flat, lead = self._prepare(x)
        outs, grid = [], self._to_float(flat)
        for layer in self.layers:
            grid = layer(grid)
            outs.append(grid.reshape(*lead, *grid.shape[1:]))
        return outs

    def forward(self, x: Tensor) -> Tensor:
        """Map images ``[..., H, W, C]`` to cell activities ``[..., output_dim]``."""
        flat, lead = self._prepare(x)
        outs = []
        for chunk in flat.split(self.forward_chunk):
            y = self._run(self._to_float(chunk), 0, len(self.layers))
            y = y.reshape(chunk.shape[0], self.top_dim)
            outs.append(self.ica(y) if self.ica is not None else y)
        y = torch.cat(outs) if len(outs) != 1 else outs[0]
        return y.reshape(*lead, y.shape[-1])
