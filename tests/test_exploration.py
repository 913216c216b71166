"""Exploration datasets: counts, labels, ordering, seeding, atomic save and safe load."""

from __future__ import annotations

import json
import math

import pytest
import torch

from navhrl.collectors.exploration import (
    ExplorationSpec,
    collect_exploration,
    load_dataset,
    save_dataset,
)
from navhrl.envs import PHASES, PanoramaRenderer, World

SPEC = ExplorationSpec(turning_frames=120, forward_frames=90, random_walk_frames=50, robots=4)


@pytest.fixture(scope="module")
def renderer() -> PanoramaRenderer:
    return PanoramaRenderer(World("two_boxes"))


@pytest.fixture(scope="module")
def splits(renderer):
    return collect_exploration(renderer, SPEC, progress=False)


def test_counts_and_labels(splits) -> None:
    assert {k: v.shape[0] for k, v in splits.items()} == {
        "turning": 120, "forward": 90, "random_walk": 50,
    }  # fmt: skip
    for name, td in splits.items():
        assert (td["phase"] == PHASES[name]).all()
        assert td["pixels"].shape[1:] == (40, 320, 3) and td["pixels"].dtype == torch.uint8


def test_frames_match_their_pose(splits, renderer) -> None:
    td = splits["forward"][:5]
    again = renderer.render(td["pose"][:, :2], td["pose"][:, 2])
    assert torch.equal(again, td["pixels"])


def test_robot_major_time_order_and_segments(splits) -> None:
    for td in splits.values():
        robot, step, seg = td["robot"], td["step"], td["segment"]
        key = robot * 100000 + step
        assert (key[1:] > key[:-1]).all()  # sorted by robot, then time
        same = seg[1:] == seg[:-1]
        consecutive = (robot[1:] == robot[:-1]) & (step[1:] == step[:-1] + 1)
        assert torch.equal(same, consecutive)


def test_turning_segments_rotate_on_the_spot(splits) -> None:
    td = splits["turning"]
    same = td["segment"][1:] == td["segment"][:-1]
    pose = td["pose"]
    assert torch.equal(pose[1:, :2][same], pose[:-1, :2][same])
    dh = torch.remainder(pose[1:, 2] - pose[:-1, 2] + math.pi, 2 * math.pi) - math.pi
    assert (dh[same].abs() > 0).all()


def test_same_seed_same_dataset(renderer, splits) -> None:
    again = collect_exploration(renderer, SPEC, progress=False)
    for name in splits:
        assert torch.equal(again[name]["pixels"], splits[name]["pixels"])
    other = collect_exploration(
        renderer,
        ExplorationSpec(
            turning_frames=20, forward_frames=0, random_walk_frames=0, robots=4, seed=1
        ),
        False,
    )
    assert not torch.equal(other["turning"]["pixels"], splits["turning"]["pixels"][:20])


def test_save_load_roundtrip(tmp_path, splits) -> None:
    root = save_dataset(splits, tmp_path / "ds", {"note": "test"})
    loaded, info = load_dataset(root)
    assert info["counts"]["turning"] == 120 and info["note"] == "test"
    for name in splits:
        assert torch.equal(loaded[name]["pixels"], splits[name]["pixels"])
        assert torch.equal(loaded[name]["segment"], splits[name]["segment"])
    assert not list(tmp_path.glob(".ds.tmp-*"))  # no temporary left behind


def test_corrupt_dataset_gives_clear_error(tmp_path, splits) -> None:
    root = save_dataset({"forward": splits["forward"][:10]}, tmp_path / "ds", {})
    info = json.loads((root / "dataset.json").read_text())
    info["counts"]["forward"] = 11
    (root / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="corrupt or incomplete.*10 frames, expected 11"):
        load_dataset(root)
    with pytest.raises(FileNotFoundError, match="no exploration dataset"):
        load_dataset(tmp_path / "missing")


def test_bad_spec_values() -> None:
    with pytest.raises(ValueError, match="turning_frames must be >= 0, got -1"):
        ExplorationSpec(turning_frames=-1)
    with pytest.raises(ValueError, match="at least one frame"):
        ExplorationSpec(turning_frames=0, forward_frames=0, random_walk_frames=0)


def test_training_sequences_cut_by_segment_or_robot(splits) -> None:
    from navhrl.stages.cells import _sequences

    td = splits["turning"]
    by_segment = _sequences(td, "segment")
    by_robot = _sequences(td, "robot")
    # per robot: one sequence each, its frames in time order, the segments of it joined
    assert len(by_robot) == int(td["robot"].unique().numel())
    assert len(by_segment) > len(by_robot)
    assert torch.equal(torch.cat(by_robot), td["pixels"])
    kept = torch.cat(by_segment)  # single-frame segments are dropped
    _, counts = torch.unique_consecutive(td["segment"], return_counts=True)
    assert kept.shape[0] == int(counts[counts >= 2].sum())
    with pytest.raises(ValueError, match="'phase'"):
        _sequences(td, "phase")


def test_hd_pairs_typo_names_the_config_key() -> None:
    from omegaconf import OmegaConf

    from navhrl.stages.cells import slowness_pairs

    cfg = OmegaConf.create({"encoder": {"hd_pairs": "every"}})
    with pytest.raises(ValueError, match=r"encoder.hd_pairs must be one of .*'every'"):
        slowness_pairs(cfg, "hd_cells")
    assert slowness_pairs(cfg, "place_cells") == "consecutive"
    assert slowness_pairs(OmegaConf.create({"encoder": {"hd_pairs": "all"}}), "hd_cells") == "all"


def test_place_sequences_typo_names_the_config_key() -> None:
    from omegaconf import OmegaConf

    from navhrl.stages.cells import sequence_key

    cfg = OmegaConf.create({"encoder": {"place_sequences": "robots"}})
    with pytest.raises(ValueError, match=r"encoder.place_sequences .*'robots'"):
        sequence_key(cfg, "place_cells")
    assert sequence_key(cfg, "hd_cells") == "segment"
    assert (
        sequence_key(OmegaConf.create({"encoder": {"place_sequences": "robot"}}), "place_cells")
        == "robot"
    )
