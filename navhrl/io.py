"""File I/O: atomic writes, and files verified before use.

Nothing a user already has is lost half-written (temporary sibling, then rename), and nothing
damaged is read as data:

* a folder of plain files carries a ``manifest.json`` with each file's size and BLAKE2b digest,
  written last (:func:`write_manifest`, :func:`verify_manifest`);
* a safetensors file carries the digest of its tensors and metadata in its own header
  (:func:`save_tensors`, :func:`load_tensors`);
* a folder of raw memory-mapped tensors (TensorDict's ``meta.json`` + ``<key>.memmap`` layout) is
  opened copy-on-write after every file's size was checked against its shape and dtype
  (:func:`read_memmap_tensordict`): a short file is never grown back with zeros.

A damaged file raises :class:`DamagedFileError`, whose message names the file and what to do.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from filelock import FileLock
from tensordict import TensorDict

__all__ = [
    "DamagedFileError",
    "atomic_write_text",
    "write_json",
    "read_json",
    "cache_lock",
    "set_aside",
    "file_digest",
    "write_manifest",
    "verify_manifest",
    "save_tensors",
    "load_tensors",
    "read_memmap_tensordict",
    "MANIFEST",
]

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
_DIGEST_KEY = "navhrl_blake2b"
_CHUNK = 1 << 22


class DamagedFileError(ValueError):
    """A file that is missing, truncated, altered or unreadable: the message names it and says
    what to do."""

    def __init__(self, path: str | Path, problem: str, advice: str) -> None:
        self.path, self.problem, self.advice = Path(path), problem, advice
        super().__init__(f"{self.path} {problem}; {advice}" if advice else f"{self.path} {problem}")

    def __reduce__(self):  # picklable, so that a sweep's launcher can report it
        return type(self), (self.path, self.problem, self.advice)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary sibling, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_json(path: str | Path, data: Any) -> Path:
    """Atomically write ``data`` as indented JSON."""
    return atomic_write_text(path, json.dumps(data, indent=2, default=str) + "\n")


def read_json(path: str | Path, advice: str) -> Any:
    """The JSON value in ``path``; a missing or unparsable file raises :class:`DamagedFileError`
    with ``advice``."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DamagedFileError(path, "is missing", advice) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DamagedFileError(path, f"is corrupt, not valid JSON ({err})", advice) from err


def cache_lock(entry: str | Path) -> FileLock:
    """An inter-process lock for one cache entry (``<entry>.lock`` beside the folder): the job
    that holds it produces the entry, concurrent jobs of a sweep wait and then load it."""
    entry = Path(entry)
    entry.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(entry.with_name(entry.name + ".lock")))


def set_aside(entry: str | Path) -> Path:
    """Rename a damaged cache file or folder to ``<name>.damaged`` (``<name>.damaged-2``, ... if
    that exists) beside it, so that it is built again without losing the damaged copy."""
    entry = Path(entry)
    target = entry.with_name(f"{entry.name}.damaged")
    n = 1
    while target.exists() or target.is_symlink():
        n += 1
        target = entry.with_name(f"{entry.name}.damaged-{n}")
    os.replace(entry, target)
    return target


# ------------------------------------------------------------------ manifests of folders
def file_digest(path: str | Path) -> str:
    """BLAKE2b (32-byte) hex digest of a file's bytes, read in chunks."""
    h = hashlib.blake2b(digest_size=32)
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _listed_files(folder: Path) -> list[Path]:
    """Every plain file under ``folder`` except the manifest and hidden temporary files."""
    return sorted(
        p
        for p in folder.rglob("*")
        if p.is_file() and p.name != MANIFEST and not p.name.startswith(".")
    )


def write_manifest(folder: str | Path) -> Path:
    """Record the size and digest of every file under ``folder`` in ``folder/manifest.json``
    (call it when the folder is complete: the manifest marks it so)."""
    folder = Path(folder)
    files = {
        p.relative_to(folder).as_posix(): {"size": p.stat().st_size, "blake2b": file_digest(p)}
        for p in _listed_files(folder)
    }
    return write_json(folder / MANIFEST, {"files": files})


def _manifest_entries(folder: Path, advice: str) -> dict[str, dict[str, Any]]:
    manifest = read_json(folder / MANIFEST, advice)
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict):
        raise DamagedFileError(folder / MANIFEST, "is corrupt: it has no 'files' table", advice)
    return files


def _inside(folder: Path, name: str) -> Path:
    """``folder / name``, refused unless it stays inside ``folder``."""
    path = (folder / name).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise DamagedFileError(
            folder / MANIFEST, f"lists {name!r}, a path outside {folder}", "refusing to read it"
        )
    return path


def verify_manifest(folder: str | Path, advice: str) -> dict[str, dict[str, Any]]:
    """Check every file listed in ``folder/manifest.json`` against its recorded size and digest
    (sizes first, all of them, before reading any content). Returns the entries; a missing,
    short, long or altered file raises :class:`DamagedFileError` naming it, with ``advice``."""
    folder = Path(folder)
    entries = _manifest_entries(folder, advice)
    for name, entry in entries.items():
        path = _inside(folder, name)
        if not path.is_file():
            raise DamagedFileError(path, "is missing", advice)
        size = path.stat().st_size
        if size != entry.get("size"):
            raise DamagedFileError(
                path, f"has {size} bytes, {entry.get('size')} were written", advice
            )
    for name, entry in entries.items():
        path = _inside(folder, name)
        if file_digest(path) != entry.get("blake2b"):
            raise DamagedFileError(
                path, "is corrupt: its content differs from what was written", advice
            )
    return entries


# ------------------------------------------------------------------ safetensors with a digest
def _tensor_digest(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> str:
    """Digest of the tensors (names, dtypes, shapes, bytes) and of the other header entries."""
    h = hashlib.blake2b(digest_size=32)
    for key in sorted(tensors):
        t = tensors[key].detach().cpu().contiguous()
        h.update(json.dumps([key, str(t.dtype), list(t.shape)]).encode())
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    meta = {k: v for k, v in metadata.items() if k != _DIGEST_KEY}
    h.update(json.dumps(meta, sort_keys=True).encode())
    return h.hexdigest()


def save_tensors(
    path: str | Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None
) -> Path:
    """Write ``tensors`` and string ``metadata`` as safetensors, with their digest in the header
    (temporary file, then rename)."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    header = dict(metadata or {})
    header[_DIGEST_KEY] = _tensor_digest(tensors, header)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file(tensors, str(tmp), metadata=header)
    os.replace(tmp, path)
    return path


def load_tensors(
    path: str | Path, advice: str, require_digest: bool = False
) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """The tensors and metadata of a safetensors file, checked against the digest in its header.

    A missing, truncated or altered file raises :class:`DamagedFileError` with ``advice``. A file
    written without a digest (before navhrl recorded one) is accepted after safetensors' own
    size checks unless ``require_digest``."""
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise DamagedFileError(path, "is missing", advice)
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = dict(f.metadata() or {})
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        problem = f"is corrupt, not a readable safetensors file ({err})"
        raise DamagedFileError(path, problem, advice) from err
    recorded = metadata.get(_DIGEST_KEY)
    if recorded is None:
        if require_digest:
            raise DamagedFileError(
                path, "carries no digest (it was not written by this navhrl)", advice
            )
        log.debug("%s carries no digest (written by an older navhrl): size checked only", path)
    elif _tensor_digest(tensors, metadata) != recorded:
        raise DamagedFileError(
            path, "is corrupt: its content differs from what was written", advice
        )
    metadata.pop(_DIGEST_KEY, None)
    return tensors, metadata


# ------------------------------------------------------------------ raw memmap folders
def _dtype(name: str, path: Path, advice: str) -> torch.dtype:
    dtype = getattr(torch, name.removeprefix("torch."), None)
    if not isinstance(dtype, torch.dtype):
        raise DamagedFileError(path, f"is corrupt: unknown dtype {name!r}", advice)
    return dtype


_Leaf = tuple[tuple[str, ...], Path, torch.dtype, list[int]]


def _memmap_leaves(folder: Path, advice: str) -> tuple[list[_Leaf], list[int]]:
    """``(key, file, dtype, shape)`` of every tensor under a TensorDict memmap folder (nested
    TensorDicts are sub-folders), each file's size checked; and the folder's batch size."""
    meta_path = folder / "meta.json"
    meta = read_json(meta_path, advice)
    if not isinstance(meta, dict) or not isinstance(meta.get("shape"), list):
        raise DamagedFileError(meta_path, "is corrupt: not a TensorDict memmap description", advice)
    leaves = []
    for key, entry in meta.items():
        if key in ("shape", "device", "_type") or not isinstance(entry, dict):
            continue
        if entry.get("type") == "TensorDict":
            sub, _ = _memmap_leaves(folder / key, advice)
            leaves += [((key, *k), p, d, s) for k, p, d, s in sub]
            continue
        if entry.get("is_nested") or not isinstance(entry.get("shape"), list):
            raise DamagedFileError(
                meta_path, f"is corrupt: entry {key!r} is not a plain tensor", advice
            )
        file = folder / f"{key}.memmap"
        dtype = _dtype(str(entry.get("dtype")), meta_path, advice)
        shape = [int(n) for n in entry["shape"]]
        want = math.prod(shape) * torch.empty((), dtype=dtype).element_size()
        have = file.stat().st_size if file.is_file() else None
        if have != want:
            problem = "is missing" if have is None else f"has {have} bytes, expected {want}"
            raise DamagedFileError(file, f"{problem} ({dtype}, shape {shape})", advice)
        leaves.append(((key,), file, dtype, shape))
    return leaves, meta["shape"]


def _open_copy_on_write(file: Path, dtype: torch.dtype, shape: list[int]) -> torch.Tensor:
    """A tensor over ``file`` mapped copy-on-write: pages load on demand, writes to the tensor
    never reach the file."""
    if math.prod(shape) == 0:
        return torch.empty(shape, dtype=dtype)
    raw = np.memmap(file, dtype=np.uint8, mode="c")
    return torch.from_numpy(raw).view(dtype).reshape(shape)


def read_memmap_tensordict(folder: str | Path, advice: str) -> TensorDict:
    """A TensorDict memmap folder (``TensorDict.memmap(prefix=folder)``) opened without ever
    writing to it: every file's size is checked against its shape and dtype first, so a short
    file raises :class:`DamagedFileError` instead of being grown back with zeros."""
    folder = Path(folder)
    leaves, batch = _memmap_leaves(folder, advice)
    out = TensorDict({}, batch_size=batch)
    for key, file, dtype, shape in leaves:
        out[key] = _open_copy_on_write(file, dtype, shape)
    return out
