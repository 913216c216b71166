"""Cached datasets are verified before use: a truncated or altered memmap is rejected with the
file named, and never grown back with zeros (issue 21)."""

from __future__ import annotations

import os

import pytest
import torch
from tensordict import TensorDict

from navhrl.collectors.exploration import load_dataset, save_dataset
from navhrl.io import MANIFEST, DamagedFileError, read_memmap_tensordict

FRAMES = 12


def _splits() -> dict[str, TensorDict]:
    g = torch.Generator().manual_seed(0)
    split = TensorDict(
        pixels=torch.randint(0, 256, (FRAMES, 4, 8, 3), dtype=torch.uint8, generator=g),
        pose=torch.rand(FRAMES, 3, generator=g),
        segment=torch.arange(FRAMES) // 4,
        batch_size=[FRAMES],
    )
    return {"turning": split, "forward": split.clone()}


@pytest.fixture
def dataset(tmp_path):
    splits = _splits()
    return save_dataset(splits, tmp_path / "two_boxes-abc", {}), splits


def test_intact_dataset_loads_the_same_frames_and_is_never_written(dataset) -> None:
    root, splits = dataset
    pixels = root / "turning" / "pixels.memmap"
    before = pixels.read_bytes()
    loaded, info = load_dataset(root)
    assert info["counts"] == {"turning": FRAMES, "forward": FRAMES}
    assert torch.equal(loaded["turning"]["pixels"], splits["turning"]["pixels"])
    assert torch.equal(loaded["forward"]["segment"], splits["forward"]["segment"])
    loaded["turning"]["pixels"][:] = 0  # copy-on-write: the cache keeps its frames
    assert pixels.read_bytes() == before


@pytest.mark.parametrize("manifest", [True, False], ids=["manifest", "older-dataset"])
def test_truncated_memmap_is_rejected_with_the_file_named(dataset, manifest) -> None:
    root, _ = dataset
    if not manifest:
        (root / MANIFEST).unlink()
    pixels = root / "turning" / "pixels.memmap"
    full = pixels.stat().st_size
    assert full == FRAMES * 4 * 8 * 3
    os.truncate(pixels, full // 2)
    with pytest.raises(DamagedFileError, match=rf"turning/pixels\.memmap has {full // 2} bytes"):
        load_dataset(root)
    assert pixels.stat().st_size == full // 2  # not zero-filled back to full size
    with pytest.raises(DamagedFileError, match="delete .*two_boxes-abc to render"):
        load_dataset(root)


def test_altered_memmap_of_the_same_size_is_rejected(dataset) -> None:
    root, _ = dataset
    pose = root / "forward" / "pose.memmap"
    data = bytearray(pose.read_bytes())
    data[5] ^= 0xFF
    pose.write_bytes(bytes(data))
    with pytest.raises(DamagedFileError, match=r"forward/pose\.memmap is corrupt: its content"):
        load_dataset(root)


def test_garbage_descriptions_are_named(dataset) -> None:
    root, _ = dataset
    (root / "dataset.json").write_text("{garbage")
    with pytest.raises(DamagedFileError, match=r"dataset\.json is corrupt, not valid JSON"):
        load_dataset(root)


def test_memmap_reader_checks_sizes_of_nested_keys(tmp_path) -> None:
    td = TensorDict(
        obs=torch.zeros(5, 2),
        next=TensorDict(obs=torch.ones(5, 2), batch_size=[5]),
        batch_size=[5],
    )
    td.memmap(prefix=tmp_path / "m")
    back = read_memmap_tensordict(tmp_path / "m", "advice")
    assert torch.equal(back["next", "obs"], torch.ones(5, 2)) and back.batch_size == (5,)
    (tmp_path / "m" / "next" / "obs.memmap").write_bytes(b"")
    with pytest.raises(DamagedFileError, match=r"next/obs\.memmap has 0 bytes, expected 40"):
        read_memmap_tensordict(tmp_path / "m", "advice")


# ------------------------------------------------------------------ the stages
def _smash_payload(path) -> None:
    """Overwrite the last 4 KiB (tensor payload) with 0xff bytes, the header intact: NaN."""
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.seek(max(size - 4096, size // 2))
        f.write(b"\xff" * (size - f.tell()))


def test_damaged_cell_network_and_map_data_fail_their_own_stage(tmp_path) -> None:
    from navhrl.cli import compose_config
    from navhrl.stages.cells import cells_stage, trained_encoders
    from navhrl.stages.maps import trained_maps

    cfg = compose_config(
        ["debug=smoke", f"paths.cache_dir={tmp_path / 'cache'}", "encoder.baseline=false"]
    )
    _, _, maps_dir = trained_maps(cfg)
    _, _, enc_dir = trained_encoders(cfg)
    data = maps_dir / "map_data.safetensors"
    os.truncate(data, data.stat().st_size // 2)
    with pytest.raises(DamagedFileError, match=r"map_data\.safetensors is corrupt.*delete"):
        trained_maps(cfg)
    net = enc_dir / "place_cells.safetensors"
    _smash_payload(net)
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(DamagedFileError, match=r"place_cells\.safetensors is corrupt"):
        cells_stage(cfg, run)
    assert not (run / "summary.json").exists()


def test_rebuild_damaged_sets_damaged_entries_aside_and_builds_them_again(tmp_path) -> None:
    from navhrl.checkpoints import load_module
    from navhrl.cli import compose_config
    from navhrl.io import load_tensors
    from navhrl.stages.cells import trained_encoders
    from navhrl.stages.common import exploration_dataset
    from navhrl.stages.maps import trained_maps

    args = ["debug=smoke", f"paths.cache_dir={tmp_path / 'cache'}", "encoder.baseline=false"]
    cfg = compose_config(args)
    splits, _, root = exploration_dataset(cfg)
    frames = {name: split["pixels"].clone() for name, split in splits.items()}
    del splits  # memory-mapped: truncating the file below would fault a later read
    nets, _, enc_dir = trained_encoders(cfg)
    _, _, maps_dir = trained_maps(cfg)
    net_file, data_file = enc_dir / "place_cells.safetensors", maps_dir / "map_data.safetensors"
    weights = {k: v.clone() for k, v in nets["place_cells"].state_dict().items()}
    data = {k: v.clone() for k, v in load_tensors(data_file, "")[0].items()}
    pixels = root / "turning" / "pixels.memmap"
    os.truncate(pixels, pixels.stat().st_size // 2)
    _smash_payload(net_file)
    os.truncate(data_file, data_file.stat().st_size // 2)
    damaged = {p: p.read_bytes() for p in (pixels, net_file, data_file)}

    with pytest.raises(DamagedFileError, match=r"pixels\.memmap .*paths\.rebuild_damaged=true"):
        exploration_dataset(cfg)
    assert {p: p.read_bytes() for p in damaged} == damaged  # refused: nothing moved or rebuilt

    cfg = compose_config([*args, "paths.rebuild_damaged=true"])
    rebuilt, info, _ = exploration_dataset(cfg)
    assert not info["cache_hit"]
    for name, pixels_before in frames.items():
        assert torch.equal(rebuilt[name]["pixels"], pixels_before)
    kept = root.with_name(root.name + ".damaged") / pixels.relative_to(root)
    assert kept.read_bytes() == damaged[pixels]
    trained_maps(cfg)  # the maps stage rebuilds the network and the map data it reads
    for path in (net_file, data_file):
        assert path.with_name(path.name + ".damaged").read_bytes() == damaged[path]
    net = load_module(nets["place_cells"], net_file)
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, weights[k])
    again, _ = load_tensors(data_file, "")
    for k, v in data.items():
        torch.testing.assert_close(again[k], v)

    gwr_file = maps_dir / "pc_gwr.safetensors"  # damaged again: a second copy beside the first
    gwr_before = {k: v.clone() for k, v in load_tensors(gwr_file, "")[0].items()}
    for path in (gwr_file, net_file):
        _smash_payload(path)
    twice = {p: p.read_bytes() for p in (gwr_file, net_file)}
    with pytest.raises(DamagedFileError, match=r"place_cells\.safetensors .*rebuild_damaged"):
        trained_maps(compose_config(args))
    trained_maps(cfg)
    assert net_file.with_name("place_cells.safetensors.damaged-2").read_bytes() == twice[net_file]
    assert gwr_file.with_name("pc_gwr.safetensors.damaged").read_bytes() == twice[gwr_file]
    gwr_after, _ = load_tensors(gwr_file, "")  # the same map (its header holds fit times)
    assert gwr_after.keys() == gwr_before.keys()
    for k, v in gwr_before.items():
        torch.testing.assert_close(gwr_after[k], v)
