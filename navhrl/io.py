"""Small file helpers: atomic writes, so nothing a user already has is lost half-written."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from filelock import FileLock

__all__ = ["atomic_write_text", "write_json", "cache_lock"]

log = logging.getLogger(__name__)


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


def cache_lock(entry: str | Path) -> FileLock:
    """An inter-process lock for one cache entry (``<entry>.lock`` beside the folder): the job
    that holds it produces the entry, concurrent jobs of a sweep wait and then load it."""
    entry = Path(entry)
    entry.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(entry.with_name(entry.name + ".lock")))
