"""Checkpoints never unpickle, damaged files are named, a broken pointer falls back to the intact
earlier checkpoint (issue 21)."""

from __future__ import annotations

import json
import logging
import os
import pickle
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file
from torch import nn

from navhrl.checkpoints import (
    CheckpointConflictError,
    NoIntactCheckpointError,
    latest_checkpoint,
    load_module,
    refuse_fresh_start,
    save_module,
    verify_checkpoint,
    write_checkpoint,
)
from navhrl.envs import World
from navhrl.io import DamagedFileError
from navhrl.state_io import load_tree, save_tree
from navhrl.trainers.learner import DoubleDQN
from navhrl.trainers.navigation import NavigationTrainer
from tests.nav_worlds import CORRIDOR, coordinate_cache, env_factory, small_agent


class _Touch:
    """Unpickling it creates ``marker``: proof that a file was unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _learner(seed: int = 0) -> DoubleDQN:
    net = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, 4))
    return DoubleDQN(net, ["obs"], 4, lr=1e-3, buffer_size=16, batch_size=4, seed=seed)


def _transitions(n: int, seed: int = 0):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    nxt = TensorDict(
        obs=torch.randn(n, 3, generator=g),
        reward=torch.randn(n, 1, generator=g),
        done=torch.zeros(n, 1, dtype=torch.bool),
        terminated=torch.zeros(n, 1, dtype=torch.bool),
        batch_size=[n],
    )
    return TensorDict(
        obs=torch.randn(n, 3, generator=g),
        action=torch.randint(4, (n,), generator=g),
        next=nxt,
        batch_size=[n],
    )


def _filled(n: int = 21) -> DoubleDQN:
    learner = _learner()
    learner.extend(_transitions(n))  # 21 > 16: the memory has wrapped around
    learner.buffer.sample(learner.batch_size)
    return learner


def _same_memory(a: DoubleDQN, b: DoubleDQN) -> None:
    assert len(a.buffer) == len(b.buffer)
    assert (a.buffer[: len(a.buffer)] == b.buffer[: len(b.buffer)]).all()
    assert a.buffer.writer.state_dict() == b.buffer.writer.state_dict()
    assert (a.buffer.sample(4) == b.buffer.sample(4)).all()  # the same generator state


# ------------------------------------------------------------------ no pickle
def test_replay_memory_roundtrip_is_exact(tmp_path) -> None:
    a = _filled()
    a.save_buffer(tmp_path / "buffer.safetensors")
    b = _learner(seed=1)
    b.load_buffer(tmp_path / "buffer.safetensors")
    _same_memory(a, b)
    a.extend(_transitions(3, seed=5))
    b.extend(_transitions(3, seed=5))
    _same_memory(a, b)


def test_crafted_prefetch_pickle_is_never_executed(tmp_path) -> None:
    """An older checkpoint's TorchRL folder with a ``prefetch.pkl`` that runs code when
    unpickled: TorchRL's own ``loads`` runs it, navhrl's reader restores the memory without."""
    a = _filled()
    folder = tmp_path / "ep-0000006" / "buffer_low"
    folder.parent.mkdir()
    a.buffer.dumps(folder)
    marker = tmp_path / "pwned"
    (folder / "prefetch.pkl").write_bytes(pickle.dumps(_Touch(marker)))
    _learner().buffer.loads(folder)  # TorchRL's reader
    assert marker.exists()  # the known answer: unpickling it runs the command
    marker.unlink()
    b = _learner(seed=1)
    b.load_buffer(folder.parent / "buffer_low.safetensors")  # absent: the older folder is read
    assert not marker.exists()
    _same_memory(a, b)


def test_new_checkpoints_contain_no_pickle(tmp_path) -> None:
    trainer = _trainer()
    trainer.train(8, tmp_path)
    ckpt = latest_checkpoint(tmp_path)
    names = sorted(p.name for p in ckpt.rglob("*") if p.is_file())
    assert names == [
        "buffer_high.safetensors",
        "buffer_low.safetensors",
        "manifest.json",
        "state.safetensors",
    ]
    for p in ckpt.glob("*.safetensors"):
        assert not p.read_bytes().startswith(b"\x80")  # not a pickle stream


# ------------------------------------------------------------------ damaged files
def _state_file(path: Path) -> Path:
    return save_tree(path, {"w": torch.arange(1000.0), "episodes": 6})


def test_truncated_or_altered_state_file_is_named(tmp_path) -> None:
    path = _state_file(tmp_path / "state.safetensors")
    assert load_tree(path)["episodes"] == 6
    data = path.read_bytes()
    path.write_bytes(data[:-100])
    with pytest.raises(DamagedFileError, match=r"state\.safetensors is corrupt"):
        load_tree(path)
    altered = bytearray(data)
    altered[-8:] = b"\xff" * 8  # the header is intact, the last weights are NaN
    path.write_bytes(bytes(altered))
    with pytest.raises(DamagedFileError, match=r"state\.safetensors is corrupt: its content"):
        load_tree(path)


def test_truncated_replay_memory_is_rejected(tmp_path) -> None:
    path = tmp_path / "buffer_low.safetensors"
    _filled().save_buffer(path)
    path.write_bytes(b"")
    with pytest.raises(DamagedFileError, match=r"buffer_low\.safetensors"):
        _learner().load_buffer(path)


def test_truncated_older_replay_memory_is_rejected_not_zero_filled(tmp_path) -> None:
    folder = tmp_path / "buffer_low"
    _filled().buffer.dumps(folder)
    obs = folder / "storage" / "obs.memmap"
    os.truncate(obs, 0)
    with pytest.raises(DamagedFileError, match=r"obs\.memmap has 0 bytes, expected 192"):
        _learner().load_buffer(tmp_path / "buffer_low.safetensors")
    assert obs.stat().st_size == 0  # reading it did not grow it back


def _net() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(4, 16), nn.Linear(16, 3))


def test_nan_module_checkpoint_is_rejected_with_the_file_named(tmp_path) -> None:
    path = save_module(_net(), tmp_path / "place_cells.safetensors", {"kind": "place_cells"})
    n = path.stat().st_size
    with open(path, "r+b") as f:  # the payload overwritten with 0xff, the header intact
        f.seek(n - 64 * 4)
        f.write(b"\xff" * 64 * 4)
    with pytest.raises(ValueError, match=r"place_cells\.safetensors is corrupt"):
        load_module(_net(), path)


def test_nan_weights_without_a_digest_are_rejected(tmp_path) -> None:
    """A file of an older navhrl (no digest) still has its weights checked."""
    state = {k: torch.full_like(v, float("nan")) for k, v in _net().state_dict().items()}
    path = tmp_path / "hd_cells.safetensors"
    save_file(state, str(path), metadata={"navhrl": json.dumps({"kind": "hd_cells"})})
    with pytest.raises(
        ValueError, match=r"hd_cells\.safetensors holds 16 NaN or infinite values in '0\.bias'"
    ):
        load_module(_net(), path)
    fine = save_module(_net(), tmp_path / "fine.safetensors", {"kind": "hd_cells"})
    assert torch.equal(load_module(_net(), fine)[0].weight, _net()[0].weight)


# ------------------------------------------------------------------ pointer and fallback
def _two_checkpoints(folder: Path) -> None:
    for episodes in (6, 12):
        write_checkpoint(
            folder, episodes, lambda p, e=episodes: _state_file(p / "state.safetensors")
        )


def test_a_fresh_start_over_a_trained_run_is_refused_before_it_trains(tmp_path) -> None:
    refuse_fresh_start(tmp_path / "missing")  # nothing there: a fresh start is fine
    refuse_fresh_start(tmp_path)
    _two_checkpoints(tmp_path)
    with pytest.raises(CheckpointConflictError, match=r"ep-0000012.*agent.resume=true"):
        refuse_fresh_start(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep-0000006", "ep-0000012", "latest.json"]


def test_checkpoints_keep_the_newest_two(tmp_path) -> None:
    for episodes in (6, 12, 18):
        write_checkpoint(tmp_path, episodes, lambda p: _state_file(p / "state.safetensors"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep-0000012", "ep-0000018", "latest.json"]
    assert latest_checkpoint(tmp_path).name == "ep-0000018"


@pytest.mark.parametrize(
    "pointer",
    [
        "{not json",
        json.dumps({"dir": "ep-0000099", "episodes": 99}),
        json.dumps({"dir": "../../elsewhere", "episodes": 12}),
        json.dumps({"dir": "/tmp", "episodes": 12}),
        json.dumps(["ep-0000012"]),
    ],
)
def test_broken_pointer_falls_back_to_the_intact_checkpoint(tmp_path, caplog, pointer) -> None:
    _two_checkpoints(tmp_path)
    (tmp_path / "latest.json").write_text(pointer)
    with caplog.at_level(logging.WARNING):
        found = latest_checkpoint(tmp_path)
    assert found == tmp_path / "ep-0000012"
    assert "latest.json" in caplog.text and "ep-0000012" in caplog.text


def test_pointer_through_a_symlink_out_of_the_folder_is_refused(tmp_path) -> None:
    ckpts, outside = tmp_path / "ckpts", tmp_path / "outside"
    _two_checkpoints(ckpts)
    write_checkpoint(outside, 50, lambda p: _state_file(p / "state.safetensors"))
    (ckpts / "ep-0000050").symlink_to(outside / "ep-0000050", target_is_directory=True)
    (ckpts / "latest.json").write_text(json.dumps({"dir": "ep-0000050"}))
    assert latest_checkpoint(ckpts) == ckpts / "ep-0000012"


def test_damaged_newest_checkpoint_falls_back_to_the_earlier_one(tmp_path, caplog) -> None:
    _two_checkpoints(tmp_path)
    state = tmp_path / "ep-0000012" / "state.safetensors"
    os.truncate(state, state.stat().st_size // 2)
    with caplog.at_level(logging.WARNING):
        assert latest_checkpoint(tmp_path) == tmp_path / "ep-0000006"
    assert "state.safetensors has" in caplog.text and "ep-0000006" in caplog.text
    with pytest.raises(DamagedFileError, match=r"ep-0000012/state\.safetensors has"):
        verify_checkpoint(tmp_path / "ep-0000012")


def test_all_checkpoints_damaged_is_an_error_not_a_restart(tmp_path) -> None:
    _two_checkpoints(tmp_path)
    for p in tmp_path.glob("ep-*/state.safetensors"):
        p.write_bytes(b"garbage")
    with pytest.raises(NoIntactCheckpointError, match="holds no intact checkpoint"):
        latest_checkpoint(tmp_path)
    assert len(list(tmp_path.glob("ep-*"))) == 2  # nothing removed


def test_no_checkpoint_is_none(tmp_path) -> None:
    assert latest_checkpoint(tmp_path) is None
    (tmp_path / "latest.json").write_text(json.dumps({"dir": "ep-0000099"}))
    assert latest_checkpoint(tmp_path) is None  # nothing to lose: a fresh start


# ------------------------------------------------------------------ the trainer
def _trainer(kind: str = "hrl") -> NavigationTrainer:
    world = World(CORRIDOR)
    cache = coordinate_cache(world, 0.5, bands=4)
    make_env = env_factory(cache, 4, world, step_size=0.5, max_steps=60)
    agent = small_agent(kind, checkpoint_every=4, eval_every=4)
    return NavigationTrainer(agent, make_env, cache.n_cells, 4, cache.cells[::6, 4, 0])


def test_trainer_resumes_from_the_intact_checkpoint(tmp_path) -> None:
    trainer = _trainer()
    trainer.train(8, tmp_path)
    names = sorted(p.name for p in tmp_path.glob("ep-*"))
    assert len(names) == 2
    older, newest = (tmp_path / n for n in names)
    memory = newest / "buffer_low.safetensors"
    os.truncate(memory, 0)
    ckpt = latest_checkpoint(tmp_path)
    assert ckpt == older
    resumed = _trainer().load(ckpt)
    assert resumed.episodes == int(older.name.split("-")[1])
    with pytest.raises(DamagedFileError, match=r"buffer_low\.safetensors has 0 bytes"):
        _trainer().load(newest)


def test_a_fresh_run_never_overwrites_a_later_intact_checkpoint(tmp_path) -> None:
    _two_checkpoints(tmp_path)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(CheckpointConflictError, match=r"ep-0000012 holds a later run \(12"):
        write_checkpoint(tmp_path, 0, lambda p: _state_file(p / "state.safetensors"))
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    os.truncate(tmp_path / "ep-0000012" / "state.safetensors", 10)  # damaged: may be replaced
    write_checkpoint(tmp_path, 12, lambda p: _state_file(p / "state.safetensors"))
    assert latest_checkpoint(tmp_path) == tmp_path / "ep-0000012"


def _save_like_older_navhrl(trainer: NavigationTrainer, folder: Path) -> Path:
    """A checkpoint as navhrl wrote them before manifests: TorchRL ``dumps`` folders (with
    ``prefetch.pkl``), no manifest."""
    path = folder / f"ep-{trainer.episodes:07d}"
    path.mkdir(parents=True)
    for name, learner in (("buffer_low", trainer.low), ("buffer_high", trainer.high)):
        learner.buffer.dumps(path / name)
    save_tree(path / "state.safetensors", trainer.state_dict())
    (folder / "latest.json").write_text(json.dumps({"dir": path.name}))
    return path


def test_older_checkpoints_resume_the_same_run(tmp_path) -> None:
    trainer = _trainer()
    trainer.train(8, None)
    old = _save_like_older_navhrl(trainer, tmp_path)
    assert latest_checkpoint(tmp_path) == old
    probe = _trainer().load(old)
    for a, b in ((trainer.low, probe.low), (trainer.high, probe.high)):
        assert (a.buffer[: len(a.buffer)] == b.buffer[: len(b.buffer)]).all()
        assert a.buffer.writer.state_dict() == b.buffer.writer.state_dict()
        assert torch.equal(a.buffer.state_dict()["_rng"][0], b.buffer.state_dict()["_rng"][0])
    trainer.train(12, None)
    resumed = _trainer().load(old)  # after the reference run: loading sets the global RNG
    resumed.train(12, None)
    assert json.dumps(resumed.history) == json.dumps(trainer.history)  # NaN == NaN as text
    assert resumed.low.updates == trainer.low.updates > 0
    os.truncate(old / "buffer_low" / "storage" / "place_cells.memmap", 0)
    with pytest.raises(NoIntactCheckpointError, match=r"place_cells\.memmap has 0 bytes"):
        latest_checkpoint(tmp_path)
