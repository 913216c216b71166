"""Tests for RatLab's hierarchical SFA network (paper Section 4.1, Figure 1)."""

from __future__ import annotations

import math

import pytest
import torch

import navhrl.modules.hierarchical_sfa as hsfa
from navhrl.modules import HierarchicalSFA, LayerSpec, QuadraticExpansion

F64 = torch.float64

# A small geometry with the same structure as RatLab's (3 SFA layers + ICA) for speed:
# 24 x 8 images, 5 x 3 nodes (field 8 x 4, stride 4 x 2), 2 x 1 nodes (field 3 x 3, stride
# 2 x 1), one top node (field 2 x 1).
SMALL = {
    "output_dim": 4,
    "image_shape": (8, 24, 3),
    "layers": [
        {"grid": (5, 3), "field": (8, 4), "stride": (4, 2), "sfa_dim": 6, "output_dim": 6},
        {"grid": (2, 1), "field": (3, 3), "stride": (2, 1), "sfa_dim": 6, "output_dim": 6},
        {"grid": (1, 1), "field": (2, 1), "sfa_dim": 6},
    ],
    "chunk_size": 64,
    "seed": 0,
}


def _frames(t_len: int = 300, seed: int = 0, height: int = 8, width: int = 24) -> torch.Tensor:
    """uint8 views ``[T, H, W, 3]`` of a smooth panoramic texture: the view direction does a
    slow random walk (as a rotating robot) and the brightness drifts slowly."""
    gen = torch.Generator().manual_seed(seed)
    pano = 2 * width
    noise = torch.randn(height, pano, 3, generator=gen, dtype=F64)
    spectrum = torch.fft.rfft(noise, dim=1)
    spectrum[:, 6:] = 0  # keep the low spatial frequencies: a smooth, periodic texture
    texture = torch.fft.irfft(spectrum, n=pano, dim=1)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    steps = torch.randint(-1, 2, (t_len,), generator=gen)
    offsets = torch.cumsum(steps, 0) % pano
    t = torch.arange(t_len, dtype=F64)
    gain = 0.8 + 0.15 * torch.sin(2 * math.pi * t / t_len)
    cols = (offsets[:, None] + torch.arange(width)[None]) % pano  # [T, W]
    views = texture[:, cols].permute(1, 0, 2, 3) * gain[:, None, None, None]  # [T, H, W, 3]
    views = views + 0.01 * torch.randn(views.shape, generator=gen, dtype=F64)
    return (views.clamp(0, 1) * 255).round().to(torch.uint8)


@pytest.fixture(scope="module")
def frames() -> torch.Tensor:
    return _frames()


@pytest.fixture(scope="module")
def trained(frames: torch.Tensor) -> HierarchicalSFA:
    return HierarchicalSFA(**SMALL).fit(frames)


def _randomize(model: HierarchicalSFA, seed: int = 0) -> HierarchicalSFA:
    """Load random (untrained) weights of the right shapes: checks shapes without training."""
    gen = torch.Generator().manual_seed(seed)
    state = {}
    for i, geo in enumerate(model.geometry):
        quad = QuadraticExpansion.output_dim_for(geo.spec.sfa_dim)
        dims = {"sfa1": (geo.patch_dim, geo.spec.sfa_dim), "sfa2": (quad, geo.output_dim)}
        for name, (d_in, d_out) in dims.items():
            p = f"layers.{i}.{name}."
            state[p + "weight"] = torch.randn(d_in, d_out, generator=gen, dtype=F64) / d_in
            state[p + "bias"] = torch.randn(d_out, generator=gen, dtype=F64)
            state[p + "mean"] = torch.randn(d_in, generator=gen, dtype=F64)
            state[p + "delta"] = torch.rand(d_out, generator=gen, dtype=F64).sort().values
    state["ica.unmixing"] = torch.randn(model.top_dim, model.output_dim, generator=gen, dtype=F64)
    state["ica.mean"] = torch.randn(model.top_dim, generator=gen, dtype=F64)
    model.load_state_dict(state)
    return model


# ----------------------------------------------------------------- default geometry
def test_default_ratlab_geometry_shapes() -> None:
    model = HierarchicalSFA(output_dim=30)
    assert model.layer_shapes() == [(9, 63, 32), (2, 8, 32), (1, 1, 30)]
    assert [g.patch_dim for g in model.geometry] == [10 * 8 * 3, 14 * 6 * 32, 8 * 2 * 32]
    assert model.ica is not None and model.top_dim == 30
    _randomize(model)
    images = torch.randint(0, 256, (2, 40, 320, 3), dtype=torch.uint8)
    patches = model.layers[0].patches(model._to_float(images))
    assert patches.shape == (2, 9, 63, 240)
    # patch (row 1, col 2) is image[4:12, 10:20] in (row, column, channel) order
    torch.testing.assert_close(patches[0, 1, 2], images[0, 4:12, 10:20].reshape(-1) / 255.0)
    outs = model.layer_outputs(images)
    assert [tuple(o.shape) for o in outs] == [(2, 9, 63, 32), (2, 2, 8, 32), (2, 1, 1, 30)]
    assert model(images).shape == (2, 30)
    assert model(images.reshape(1, 2, 40, 320, 3)).shape == (1, 2, 30)
    assert model(images[0]).shape == (30,)
    hd = HierarchicalSFA(output_dim=50, use_ica=False)
    assert hd.layer_shapes()[-1] == (1, 1, 50) and hd.ica is None


def test_layer_forward_equals_patches_then_node(monkeypatch) -> None:
    """The fast forward (conv2d first SFA, sliced feature-major expansion) is the node
    ``sfa2(expand(sfa1(patch)))`` applied to every patch, on every layer."""
    monkeypatch.setattr(hsfa, "EXPAND_SLICE", 7)  # several slices, a ragged last one
    monkeypatch.setattr(hsfa, "FEATURE_MAJOR_MIN_POSITIONS", 1)  # the batched path throughout
    model = _randomize(HierarchicalSFA(**SMALL))
    gen = torch.Generator().manual_seed(1)
    grid = torch.rand(3, 8, 24, 3, generator=gen)
    for layer in model.layers:
        p = layer.patches(grid)
        ref = layer.sfa2(QuadraticExpansion.reference(layer.sfa1(p)))
        out = layer(grid)
        torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
        grid = out
    double = model.layers[0](torch.rand(2, 8, 24, 3, generator=gen, dtype=F64))
    assert double.dtype == F64


def test_geometry_is_validated() -> None:
    bad = [{"grid": (63, 9), "field": (10, 8), "stride": (4, 4)}, {"grid": 1, "field": (8, 2)}]
    msg = r"\(63 - 1\) \* 4 \+ 10 = 258, expected the input width 320"
    with pytest.raises(ValueError, match=msg):
        HierarchicalSFA(30, layers=bad)
    bad = [{"grid": (63, 9), "field": (10, 8), "stride": (5, 5)}]
    with pytest.raises(ValueError, match=r"layer 1.*= 48, expected the input height 40"):
        HierarchicalSFA(30, layers=bad)
    with pytest.raises(ValueError, match=r"unknown keys \['fieldsize'\]"):
        HierarchicalSFA(30, layers=[{"grid": 1, "fieldsize": 3}])
    spec = LayerSpec.from_any({"grid": [63, 9], "field": [10, 8], "stride": [5, 4]})
    assert spec.grid == (63, 9) and spec.stride == (5, 4) and spec.sfa_dim == 32


# ---------------------------------------------------------------- trained network
def test_shapes_per_layer(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    outs = trained.layer_outputs(frames[:5])
    assert [tuple(o.shape) for o in outs] == [(5, 3, 5, 6), (5, 1, 2, 6), (5, 1, 1, 4)]
    assert trained.layer_shapes() == [(3, 5, 6), (1, 2, 6), (1, 1, 4)]
    y = trained(frames)
    assert y.shape == (300, 4) and y.dtype == torch.float32 and torch.isfinite(y).all()
    # the ICA outputs are white on the training data
    cov = torch.cov(y.T.double(), correction=0)
    torch.testing.assert_close(cov, torch.eye(4, dtype=F64), atol=1e-3, rtol=0)


def test_one_shared_parameter_set_per_layer(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    state = trained.state_dict()
    names = {"weight", "bias", "mean", "delta"}
    for i, geo in enumerate(trained.geometry):
        keys = {k for k in state if k.startswith(f"layers.{i}.")}
        assert keys == {f"layers.{i}.{sfa}.{n}" for sfa in ("sfa1", "sfa2") for n in names}
        assert state[f"layers.{i}.sfa1.weight"].shape == (geo.patch_dim, geo.spec.sfa_dim)
    others = {k for k in state if not k.startswith("layers.")}
    assert others == {"ica.unmixing", "ica.mean"}
    # Every position applies the same node: recompute layer 1 at a corner position by hand.
    layer = trained.layers[0]
    x = frames[:3].float() / 255
    patch = x[:, 2 * 2 : 2 * 2 + 4, 4 * 3 : 4 * 3 + 8].reshape(3, -1)  # row 2, col 3
    by_hand = layer.sfa2(QuadraticExpansion.reference(layer.sfa1(patch)))
    at_position = trained.layer_outputs(frames[:3])[0][:, 2, 3]
    torch.testing.assert_close(at_position, by_hand, atol=1e-4, rtol=1e-4)


def test_learns_slow_features(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    top = trained.layers[-1].sfa2
    # Unit-variance white noise has delta = 2; the view direction moves slowly.
    assert float(top.delta[0]) < 0.05
    assert torch.all(top.delta[1:] >= top.delta[:-1])
    # The top SFA was trained on noisy expansions: the noise-free outputs are near zero mean
    # and have a variance a bit below one (the noise variance is missing).
    y = trained.layer_outputs(frames)[-1].reshape(-1, 4).double()
    assert y.mean(0).abs().max() < 0.05
    var = y.var(0, correction=0)
    assert torch.all((var > 0.5) & (var < 1.0 + 1e-3)), var
    # Without noise they are exactly white (up to the float32 forward).
    quiet = HierarchicalSFA(**{**SMALL, "noise_var": 0.0, "use_ica": False}).fit(frames)
    y = quiet(frames).double()
    torch.testing.assert_close(y.mean(0), torch.zeros(4, dtype=F64), atol=1e-3, rtol=0)
    cov = torch.cov(y.T, correction=0)
    torch.testing.assert_close(cov, torch.eye(4, dtype=F64), atol=1e-2, rtol=0)


def test_state_dict_round_trip(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    fresh = HierarchicalSFA(**SMALL)
    with pytest.raises(RuntimeError, match=r"HierarchicalSFA is not trained: call fit\(\)"):
        fresh(frames[:2])
    fresh.load_state_dict(trained.state_dict())
    assert torch.equal(fresh(frames), trained(frames))


def test_seeded_and_chunking_invariant(frames: torch.Tensor) -> None:
    a = HierarchicalSFA(**SMALL).fit(frames[:200])
    b = HierarchicalSFA(**SMALL).fit(frames[:200])
    assert torch.equal(a(frames), b(frames))
    # Without noise, streaming in chunks of 7 frames equals one chunk (boundaries bridged).
    cfg = {**SMALL, "noise_var": 0.0, "use_ica": False}
    one = HierarchicalSFA(**{**cfg, "chunk_size": 1000}).fit(frames[:200])
    many = HierarchicalSFA(**{**cfg, "chunk_size": 7}).fit(frames[:200])
    torch.testing.assert_close(many(frames), one(frames), atol=2e-3, rtol=1e-3)


def test_cached_layer_outputs_equal_recomputing_them(frames: torch.Tensor) -> None:
    """Training on kept layer outputs (the default) equals rerunning the layers below."""
    seqs = [frames[:120], frames[120:200]]
    cached = HierarchicalSFA(**SMALL).fit(seqs)
    rerun = HierarchicalSFA(**{**SMALL, "cache_outputs": False}).fit(seqs)
    assert cached.cache_outputs and not rerun.cache_outputs
    assert torch.equal(cached(frames), rerun(frames))


def test_all_pairs_reach_every_node_and_ignore_the_frame_order(frames: torch.Tensor) -> None:
    """With ``pairs="all"`` every node rates a feature by its spread within each sequence, so
    shuffling the frames of a sequence gives the same network; with consecutive frames it
    does not."""
    cfg = {**SMALL, "noise_var": 0.0, "use_ica": False}
    seqs = list(frames.split(15))  # 20 short sequences, like forward runs
    gen = torch.Generator().manual_seed(0)
    shuffled = [s[torch.randperm(len(s), generator=gen)] for s in seqs]
    model = HierarchicalSFA(**cfg, pairs="all").fit(seqs)
    assert all(layer.sfa1.pairs == layer.sfa2.pairs == "all" for layer in model.layers)
    again = HierarchicalSFA(**cfg, pairs="all").fit(shuffled)
    torch.testing.assert_close(again(frames), model(frames), atol=2e-3, rtol=1e-3)
    ordered = HierarchicalSFA(**cfg).fit(seqs)
    assert all(layer.sfa1.pairs == "consecutive" for layer in ordered.layers)
    reordered = HierarchicalSFA(**cfg).fit(shuffled)
    assert (reordered(frames) - ordered(frames)).abs().max() > 0.1


def test_fit_on_list_of_sequences(frames: torch.Tensor) -> None:
    model = HierarchicalSFA(**{**SMALL, "use_ica": False}).fit([frames[:150], frames[150:]])
    assert model(frames[:4].float() / 255).shape == (4, 4)


def test_errors(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    with pytest.raises(ValueError, match=r"\[\.\.\., 8, 24, 3\], got \(2, 24, 8, 3\)"):
        trained(frames[:2].transpose(1, 2))
    with pytest.raises(ValueError, match=r"\[\.\.\., 40, 320, 3\], got \(3, 40, 320\)"):
        HierarchicalSFA(30).fit(torch.zeros(3, 40, 320, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"sequence 0 must be \[T >= 2, H, W, C\]"):
        HierarchicalSFA(**SMALL).fit(frames[:1])
    with pytest.raises(ValueError, match=r"empty list"):
        HierarchicalSFA(**SMALL).fit([])
    bad = frames[:50].float() / 255
    bad[3, 1, 1, 1] = float("nan")
    with pytest.raises(ValueError, match=r"NaN/inf"):
        HierarchicalSFA(**SMALL).fit(bad)
    with pytest.raises(RuntimeError, match=r"not trained"):
        HierarchicalSFA(30)(torch.zeros(1, 40, 320, 3))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_fit_from_cpu_frames(trained: HierarchicalSFA, frames: torch.Tensor) -> None:
    model = HierarchicalSFA(**SMALL).cuda().fit(frames)  # frames stay on the CPU
    y = model(frames.cuda())
    assert y.is_cuda and y.shape == (300, 4)
    ref = trained.layers[-1].sfa2.delta
    torch.testing.assert_close(model.layers[-1].sfa2.delta.cpu(), ref, rtol=1e-2, atol=1e-4)


def test_built_from_an_omegaconf_config(frames: torch.Tensor) -> None:
    omegaconf = pytest.importorskip("omegaconf")
    cfg = omegaconf.OmegaConf.create({**SMALL, "ica": {"nonlinearity": "cube", "max_iter": 500}})
    model = HierarchicalSFA(**cfg)
    assert model.layer_shapes() == HierarchicalSFA(**SMALL).layer_shapes()
    assert model.geometry[0].spec.stride == (4, 2) and model.ica.nonlinearity == "cube"
