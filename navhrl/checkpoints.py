"""Safe checkpoints, without pickle, written atomically and verified before use.

Trained modules (:func:`save_module`, :func:`load_module`): tensors of the ``state_dict`` go
into a safetensors file; non-tensor entries (a module's ``extra_state``) and a metadata dict
(what network this is, on what data it was trained) go into its JSON header, with a digest of
both. Loading checks the digest, that every floating-point tensor is finite, and the metadata
against what the caller expects, so a place-cell checkpoint cannot silently be loaded as a
50-cell head-direction network, nor a damaged one as a working network.

Training checkpoints of the navigation agent (:func:`write_checkpoint`,
:func:`latest_checkpoint`, :func:`verify_checkpoint`): one folder ``ep-<episodes>`` per
checkpoint under a checkpoint folder, written to a temporary folder with a ``manifest.json``
(each file's size and digest) and renamed when complete; ``latest.json`` names the newest. The
pointer is read as a plain folder name inside the checkpoint folder; when it is broken or its
checkpoint is damaged, the newest intact earlier checkpoint is used instead, and the log says so.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from navhrl.io import (
    MANIFEST,
    DamagedFileError,
    load_tensors,
    read_json,
    read_memmap_tensordict,
    save_tensors,
    verify_manifest,
    write_json,
    write_manifest,
)

__all__ = [
    "save_module",
    "load_module",
    "read_metadata",
    "check_finite",
    "write_checkpoint",
    "latest_checkpoint",
    "verify_checkpoint",
    "NoIntactCheckpointError",
    "CheckpointConflictError",
    "POINTER",
    "STATE",
]

log = logging.getLogger(__name__)

_META = "navhrl"
_EXTRA = "navhrl_extra"
POINTER = "latest.json"
STATE = "state.safetensors"
_NAME = re.compile(r"^ep-\d{1,12}$")


# ------------------------------------------------------------------ trained modules
def save_module(module: nn.Module, path: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``module``'s state and ``meta`` to ``path`` (temporary file, then rename)."""
    tensors, extra = {}, {}
    for key, value in module.state_dict().items():
        if isinstance(value, torch.Tensor):
            tensors[key] = value
        else:
            extra[key] = value
    header = {_META: json.dumps(meta, default=str), _EXTRA: json.dumps(extra, default=_jsonable)}
    return save_tensors(path, tensors, header)


def _jsonable(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot store {type(value).__name__} in a checkpoint header")


def _advice(path: Path) -> str:
    return f"delete {path} to train it again, or restore it from a copy"


def _read(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any], dict[str, Any]]:
    """Tensors, metadata and extra state of a module checkpoint, verified."""
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    tensors, header = load_tensors(path, _advice(path))
    try:
        return tensors, json.loads(header.get(_META, "{}")), json.loads(header.get(_EXTRA, "{}"))
    except json.JSONDecodeError as err:
        raise DamagedFileError(path, f"is corrupt: its header is not JSON ({err})", "") from err


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata dict stored with a checkpoint (the file verified first)."""
    return _read(Path(path))[1]


def check_finite(tensors: dict[str, torch.Tensor], path: str | Path, advice: str = "") -> None:
    """Raise :class:`DamagedFileError` naming ``path`` if a floating-point tensor holds NaN or
    infinity."""
    for key, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            problem = f"holds {bad} NaN or infinite values in {key!r} (of {t.numel()})"
            raise DamagedFileError(path, problem, advice or _advice(Path(path)))


def load_module(
    module: nn.Module, path: str | Path, expect: dict[str, Any] | None = None
) -> nn.Module:
    """Load a checkpoint written by :func:`save_module` into ``module``.

    ``expect`` lists metadata values that must match (e.g. ``{"kind": "place_cells",
    "output_dim": 30}``); any mismatch, a damaged file (digest, NaN or infinite weights) or a
    state of the wrong shape raises a ``ValueError`` that names the checkpoint and the
    difference."""
    path = Path(path)
    tensors, meta, extra = _read(path)
    for key, want in (expect or {}).items():
        if meta.get(key) != want:
            raise ValueError(
                f"checkpoint {path} has {key}={meta.get(key)!r}, expected {key}={want!r}"
            )
    check_finite(tensors, path)
    try:
        module.load_state_dict({**tensors, **extra})
    except RuntimeError as err:
        raise ValueError(
            f"checkpoint {path} does not fit {type(module).__name__} ({meta}): {err}"
        ) from err
    return module


# ------------------------------------------------------------------ agent checkpoint folders
class NoIntactCheckpointError(DamagedFileError):
    """Checkpoints exist under a folder, but none of them is intact."""


class CheckpointConflictError(DamagedFileError):
    """Writing a checkpoint would replace an intact later one."""


def _episodes(name: str) -> int:
    return int(name.split("-", 1)[1])


def _checkpoint_dirs(folder: Path) -> list[Path]:
    """The ``ep-<n>`` folders under ``folder``, newest first."""
    inside = folder.resolve()
    found = [
        p
        for p in folder.glob("ep-*")
        if p.is_dir() and _NAME.match(p.name) and p.resolve().parent == inside
    ]
    return sorted(found, key=lambda p: _episodes(p.name), reverse=True)


def write_checkpoint(
    folder: str | Path, episodes: int, write: Callable[[Path], None], keep: int = 2
) -> Path:
    """Write checkpoint ``folder/ep-<episodes>``: ``write(tmp)`` fills a temporary folder, its
    manifest is recorded, the folder is renamed into place and ``latest.json`` pointed at it;
    then all but the newest ``keep`` checkpoints are removed (the one just written is kept).
    An intact checkpoint of more episodes in ``folder`` raises
    :class:`CheckpointConflictError` first: a finished run is never overwritten."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _refuse_to_overwrite(folder, int(episodes))
    for stale in (*folder.glob(".ep-*.tmp-*"), *folder.glob(".ep-*.old-*")):  # interrupted
        shutil.rmtree(stale, ignore_errors=True)
    name = f"ep-{int(episodes):07d}"
    path, tmp = folder / name, folder / f".{name}.tmp-{os.getpid()}"
    tmp.mkdir()
    try:
        write(tmp)
        write_manifest(tmp)
        _replace_dir(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    write_json(folder / POINTER, {"dir": name, "episodes": int(episodes)})
    older = [p for p in _checkpoint_dirs(folder) if p.name != name]
    for p in older[max(0, keep - 1) :]:
        shutil.rmtree(p, ignore_errors=True)
    return path


def _refuse_to_overwrite(folder: Path, episodes: int) -> None:
    """A run that starts over in a folder holding an intact later checkpoint (another run's, or
    a finished one) would replace it: refused before anything is written."""
    for path in _checkpoint_dirs(folder):
        if _episodes(path.name) <= episodes:
            break
        try:
            verify_checkpoint(path)
        except DamagedFileError:
            continue
        raise CheckpointConflictError(
            path,
            f"holds a later run ({_episodes(path.name)} episodes) than this one ({episodes})",
            "resume from it (agent.resume=true) or move the folder away to train from the start",
        )


def refuse_fresh_start(folder: str | Path) -> None:
    """A run that starts over (``agent.resume=false``) where an intact checkpoint of a trained
    run exists would replace it at its first checkpoint: refused before it trains, with
    :class:`CheckpointConflictError` naming that checkpoint."""
    _refuse_to_overwrite(Path(folder), 0)


def _replace_dir(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``; an existing ``dst`` is moved aside first, removed after."""
    old = dst.with_name(f".{dst.name}.old-{os.getpid()}")
    if dst.exists():
        os.replace(dst, old)
    os.replace(src, dst)
    shutil.rmtree(old, ignore_errors=True)


def verify_checkpoint(path: str | Path) -> Path:
    """Check a checkpoint folder before it is loaded: every file against the manifest's size
    and digest. A folder written before manifests existed has its state file's structure and
    digest checked instead. Raises :class:`DamagedFileError` naming the damaged file."""
    path = Path(path)
    advice = f"delete {path} to resume from an earlier checkpoint"
    if not path.is_dir():
        raise DamagedFileError(path, "is missing", "")
    if (path / MANIFEST).is_file():
        entries = verify_manifest(path, advice)
        if STATE not in entries:
            raise DamagedFileError(path / MANIFEST, f"does not list {STATE}", advice)
        return path
    if not (path / STATE).is_file():
        raise DamagedFileError(path / STATE, "is missing (an incomplete checkpoint)", advice)
    load_tensors(path / STATE, advice)
    for memory in path.glob("buffer_*/storage"):  # TorchRL's replay-memory folders
        read_memmap_tensordict(memory, advice)
    return path


def _pointed(folder: Path) -> Path | None:
    """The checkpoint ``latest.json`` names, or None when there is no pointer; a pointer that is
    unreadable or names anything but a checkpoint folder directly inside ``folder`` raises."""
    pointer = folder / POINTER
    if not pointer.exists():
        return None
    advice = "it is ignored"
    data = read_json(pointer, advice)
    name = data.get("dir") if isinstance(data, dict) else None
    if not isinstance(name, str) or not _NAME.match(name):
        raise DamagedFileError(pointer, f"names {name!r}, not a checkpoint folder ep-<n>", advice)
    path = folder / name
    if path.resolve().parent != folder.resolve():
        raise DamagedFileError(pointer, f"names {name!r}, which lies outside {folder}", advice)
    return path


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The newest intact checkpoint under ``folder``: the one ``latest.json`` names, verified;
    when the pointer is broken or its checkpoint damaged, the newest intact other one, with a
    warning in the log. ``None`` when there is no checkpoint folder at all; checkpoint folders
    that are all damaged raise :class:`NoIntactCheckpointError` (training does not restart over
    them)."""
    folder = Path(folder)
    problems: list[str] = []
    try:
        pointed = _pointed(folder)
    except DamagedFileError as err:
        pointed, problems = None, [str(err)]
    tried = set()
    if pointed is not None:
        try:
            return verify_checkpoint(pointed)
        except DamagedFileError as err:
            problems.append(f"{POINTER} names {pointed.name}, but {err}")
            tried.add(pointed.name)
    for path in _checkpoint_dirs(folder):
        if path.name in tried:
            continue
        try:
            verify_checkpoint(path)
        except DamagedFileError as err:
            problems.append(str(err))
            continue
        if problems:
            log.warning("using the intact checkpoint %s instead: %s", path, "; ".join(problems))
        elif pointed is None:
            log.warning("%s is missing: using the newest intact checkpoint %s", POINTER, path)
        return path
    if not problems:
        return None
    if not _checkpoint_dirs(folder):
        log.warning("no checkpoint to resume from: %s", "; ".join(problems))
        return None
    raise NoIntactCheckpointError(
        folder,
        f"holds no intact checkpoint ({'; '.join(problems)})",
        "move the folder away to train from the start, or restore it from a copy",
    )
