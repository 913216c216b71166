"""A learner's replay memory as a tree of tensors: copied, saved, loaded and verified.

:class:`ReplayMemory` (mixed into :class:`navhrl.trainers.learner.DoubleDQN`, whose ``buffer``
is a TorchRL ``TensorDictReplayBuffer`` on a ``LazyTensorStorage``) writes the memory, its
write cursor and its sampling generator as one safetensors file (no pickle, with a digest) and
restores it exactly; it reads the TorchRL ``dumps`` folders of older checkpoints without
unpickling them.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from navhrl.io import read_json, read_memmap_tensordict
from navhrl.state_io import load_tree, save_tree

__all__ = ["ReplayMemory"]

log = logging.getLogger(__name__)


class ReplayMemory:
    """The replay memory ``buffer`` of a learner on ``device``, as a tree and a file."""

    buffer: TensorDictReplayBuffer
    device: torch.device

    def _new_buffer(self, capacity: int, generator: torch.Generator) -> TensorDictReplayBuffer:
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(capacity, device=self.device), generator=generator
        )

    def buffer_tree(self) -> dict[str, Any] | None:
        """The replay memory, its write cursor and its sampling generator as a tree of tensors
        and JSON values (``None``: an empty memory)."""
        if not len(self.buffer):
            return None
        storage = self.buffer.storage
        state = self.buffer.state_dict()
        rng_state, rng_device = state["_rng"]
        return {
            "format": _REPLAY_FORMAT,
            "capacity": int(storage.max_size),
            "rows": len(storage),
            "data": storage.get(torch.arange(len(storage))).to_dict(),
            "writer": self.buffer.writer.state_dict(),
            "sampler": state["_sampler"],
            "rng": rng_state,
            "rng_device": str(rng_device),
        }

    def save_buffer(self, path: str | Path) -> None:
        """:meth:`buffer_tree` as one safetensors file (tensors; the rest as JSON in its header,
        with a digest; no pickle). An empty memory writes nothing."""
        tree = self.buffer_tree()
        if tree is not None:
            save_tree(path, tree)

    def load_buffer(self, path: str | Path) -> None:
        """Restore :meth:`save_buffer`'s memory from ``path``, verified first. A missing file
        means an empty memory; a folder ``path`` without its suffix is read as the TorchRL
        ``dumps`` folder of older checkpoints (its tensors and JSON only: ``prefetch.pkl`` and
        ``transform.t`` are never read)."""
        path = Path(path)
        legacy = path.with_suffix("")
        if path.is_file():
            tree = load_tree(path, _advice(path.parent))
        elif legacy.is_dir():
            tree = _read_torchrl_dump(legacy)
        else:
            return
        self.restore_buffer_tree(tree, path)

    def restore_buffer_tree(self, tree: dict[str, Any], source: str | Path = "a tree") -> None:
        """Replace the replay memory's content by :meth:`buffer_tree`'s (``source``: where it
        came from, for errors)."""
        capacity = int(self.buffer.storage.max_size)
        if tree.get("format") != _REPLAY_FORMAT or int(tree["capacity"]) != capacity:
            raise ValueError(
                f"{source} holds a replay memory of capacity {tree.get('capacity')} (format "
                f"{tree.get('format')!r}), this learner's has {capacity}: use another "
                "agent folder or agent.resume=false"
            )
        rng = torch.Generator(device=tree.get("rng_device") or self.device)
        rng.set_state(tree["rng"])
        if len(self.buffer):
            self.buffer.empty()
        data = TensorDict(tree["data"], batch_size=[int(tree["rows"])]).to(self.device)
        self.buffer.storage.set(torch.arange(data.shape[0]), data)
        self.buffer.writer.load_state_dict(dict(tree["writer"]))
        self.buffer.sampler.load_state_dict(dict(tree["sampler"]))
        self.buffer.set_rng(rng)


_REPLAY_FORMAT = "navhrl-replay-1"


def _advice(checkpoint: Path) -> str:
    return f"delete the checkpoint folder {checkpoint} to resume from an earlier one"


def _read_torchrl_dump(folder: Path) -> dict[str, Any]:
    """The replay memory of a TorchRL ``ReplayBuffer.dumps`` folder, read without unpickling:
    the storage's memory-mapped tensors (each file's size checked), the writer's and the
    storage's JSON and the generator state; ``prefetch.pkl`` and ``transform.t`` are ignored."""
    advice = _advice(folder.parent)
    length = int(read_json(folder / "storage" / "storage_metadata.json", advice)["len"])
    data = read_memmap_tensordict(folder / "storage", advice)
    writer = read_json(folder / "writer" / "metadata.json", advice)
    rng = read_memmap_tensordict(folder / "rng_state", advice)["rng_state"]
    log.warning("%s is a replay memory of an older navhrl (no digest): sizes checked", folder)
    return {
        "format": _REPLAY_FORMAT,
        "capacity": int(data.shape[0]),
        "rows": length,
        "data": data[:length].clone().to_dict(),
        "writer": {"_cursor": int(writer["cursor"]), "_write_count": int(writer["write_count"])},
        "sampler": {},
        "rng": rng.clone(),
        "rng_device": None,
    }
