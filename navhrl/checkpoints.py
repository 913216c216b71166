"""Safe checkpoints of trained modules: safetensors (no pickle), written atomically.

Tensors of the ``state_dict`` go into the safetensors file; non-tensor entries (a module's
``extra_state``) and a metadata dict (what network this is, on what data it was trained) go into
its JSON header. Loading checks the metadata against what the caller expects, so a place-cell
checkpoint cannot silently be loaded as a 50-cell head-direction network.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

__all__ = ["save_module", "load_module", "read_metadata"]

_META = "navhrl"
_EXTRA = "navhrl_extra"


def save_module(module: nn.Module, path: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``module``'s state and ``meta`` to ``path`` (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors, extra = {}, {}
    for key, value in module.state_dict().items():
        if isinstance(value, torch.Tensor):
            tensors[key] = value.detach().cpu().contiguous()
        else:
            extra[key] = value
    header = {_META: json.dumps(meta, default=str), _EXTRA: json.dumps(extra, default=_jsonable)}
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file(tensors, str(tmp), metadata=header)
    os.replace(tmp, path)
    return path


def _jsonable(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot store {type(value).__name__} in a checkpoint header")


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata dict stored with a checkpoint."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
        return json.loads(header.get(_META, "{}"))
    except (SafetensorError, OSError, json.JSONDecodeError) as err:
        raise ValueError(f"checkpoint {path} is corrupt or not a navhrl checkpoint: {err}") from err


def load_module(
    module: nn.Module, path: str | Path, expect: dict[str, Any] | None = None
) -> nn.Module:
    """Load a checkpoint written by :func:`save_module` into ``module``.

    ``expect`` lists metadata values that must match (e.g. ``{"kind": "place_cells",
    "output_dim": 30}``); any mismatch, a corrupt file or a state of the wrong shape raises a
    ``ValueError`` that names the checkpoint and the difference.
    """
    path = Path(path)
    meta = read_metadata(path)
    for key, want in (expect or {}).items():
        if meta.get(key) != want:
            raise ValueError(
                f"checkpoint {path} has {key}={meta.get(key)!r}, expected {key}={want!r}"
            )
    try:
        tensors = load_file(str(path))
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as f:
            extra = json.loads((f.metadata() or {}).get(_EXTRA, "{}"))
        module.load_state_dict({**tensors, **extra})
    except (SafetensorError, OSError) as err:
        raise ValueError(f"checkpoint {path} is corrupt: {err}") from err
    except RuntimeError as err:
        raise ValueError(
            f"checkpoint {path} does not fit {type(module).__name__} ({meta}): {err}"
        ) from err
    return module
