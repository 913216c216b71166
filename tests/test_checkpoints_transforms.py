"""Checkpoints round-trip and fail loudly; encoders run as TorchRL transforms."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from navhrl.checkpoints import load_module, read_metadata, save_module
from navhrl.envs import RatLabEnv
from navhrl.modules import GWR, HierarchicalSFA
from navhrl.transforms import EncoderTransform

SMALL = [
    {"grid": (63, 9), "field": (10, 8), "stride": (5, 4), "sfa_dim": 6, "output_dim": 6},
    {"grid": (8, 2), "field": (14, 6), "stride": (7, 3), "sfa_dim": 6, "output_dim": 6},
    {"grid": (1, 1), "field": (8, 2), "sfa_dim": 6},
]


@pytest.fixture(scope="module")
def frames() -> torch.Tensor:
    env = RatLabEnv(batch_size=4, seed=0)
    td = env.rollout(40, break_when_any_done=False)
    return td["next", "pixels"]  # [4, 40, H, W, 3]: 4 sequences


def _net(dim: int) -> HierarchicalSFA:
    return HierarchicalSFA(dim, layers=SMALL)


@pytest.fixture(scope="module")
def trained(frames) -> dict[str, HierarchicalSFA]:
    return {"place": _net(5).fit(list(frames)), "hd": _net(4).fit(list(frames))}


def test_checkpoint_roundtrip(tmp_path, trained, frames) -> None:
    path = save_module(
        trained["place"], tmp_path / "pc.safetensors", {"kind": "place", "output_dim": 5}
    )
    assert read_metadata(path)["kind"] == "place"
    fresh = load_module(_net(5), path, expect={"kind": "place", "output_dim": 5})
    x = frames[0, :6]
    assert torch.equal(fresh(x), trained["place"](x))


def test_checkpoint_mismatches_are_clear_errors(tmp_path, trained) -> None:
    path = save_module(
        trained["place"], tmp_path / "pc.safetensors", {"kind": "place", "output_dim": 5}
    )
    with pytest.raises(ValueError, match="has kind='place', expected kind='hd'"):
        load_module(_net(5), path, expect={"kind": "hd"})
    with pytest.raises(ValueError, match="does not fit HierarchicalSFA"):
        load_module(_net(7), path)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="corrupt"):
        load_module(_net(5), bad)
    with pytest.raises(FileNotFoundError):
        load_module(_net(5), tmp_path / "missing.safetensors")


def test_gwr_checkpoint_with_extra_state(tmp_path) -> None:
    gen = torch.Generator().manual_seed(0)
    data = torch.rand(400, 3, generator=gen)
    gwr = GWR(max_epochs=2).fit(data)
    path = save_module(gwr, tmp_path / "gwr.safetensors", {"kind": "pc_gwr"})
    fresh = load_module(GWR(), path)
    assert torch.equal(fresh(data), gwr(data))


def test_encoders_as_transforms_pass_check_env_specs(trained) -> None:
    env = TransformedEnv(RatLabEnv(batch_size=3))
    env.append_transform(EncoderTransform(trained["place"], "pixels", "place_cells"))
    env.append_transform(EncoderTransform(trained["hd"], "pixels", "hd_cells"))
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "place_cells"].shape == (3, 5, 5)
    assert td["next", "hd_cells"].shape == (3, 5, 4)
    # the transform computes what the network computes on the frames (up to float32 rounding:
    # the env encodes 3 frames per step, the direct call all 15 at once; cells are O(1-10))
    direct = trained["place"](td["next", "pixels"])
    assert torch.allclose(td["next", "place_cells"], direct, rtol=1e-4, atol=1e-4)


def test_untrained_encoder_in_env_is_a_clear_error() -> None:
    env = TransformedEnv(
        RatLabEnv(batch_size=1), EncoderTransform(_net(5), "pixels", "place_cells")
    )
    with pytest.raises(RuntimeError, match="not trained"):
        env.reset()


def test_map_transform_adds_node_and_passes_check_env_specs(trained, frames) -> None:
    from navhrl.transforms import MapTransform

    cells = trained["place"](frames.reshape(-1, *frames.shape[2:]))
    gwr = GWR.fit_to_size(cells, 5, max_epochs=3)
    env = TransformedEnv(RatLabEnv(batch_size=2))
    env.append_transform(EncoderTransform(trained["place"], "pixels", "place_cells"))
    env.append_transform(MapTransform(gwr, "place_cells", "pc_node"))
    check_env_specs(env)
    td = env.rollout(4)
    assert td["next", "pc_node"].dtype == torch.int64
    assert torch.equal(td["next", "pc_node"], gwr(td["next", "place_cells"]))
    assert env.observation_spec["pc_node"].space.n == 5
