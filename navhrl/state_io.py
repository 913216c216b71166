"""Save and load nested training state (no pickle): tensors in a safetensors file, the structure
and every non-tensor value (counters, optimiser hyper-parameters, lists) in its JSON header.

``save_tree(path, {"low": learner.state_dict(), "rng": torch.get_rng_state(), "episodes": 12})``
writes atomically (temporary file, then rename) with a digest of the tensors and the structure;
``load_tree(path)`` verifies it and returns the same structure with the same Python types (dicts
with non-string keys, e.g. an optimiser's ``state``, tuples and ``torch.Size`` included).
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch

from navhrl.io import DamagedFileError, load_tensors, save_tensors

__all__ = ["save_tree", "load_tree", "TensorFields"]


class TensorFields:
    """``state_dict`` / ``load_state_dict`` over the per-robot tensors named in ``_FIELDS``
    (copied in place, so devices and shapes stay). A field missing from an older state goes to
    :meth:`_missing`, which raises unless a subclass knows its starting value."""

    _FIELDS: tuple[str, ...] = ()

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k).clone() for k in self._FIELDS}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for k in self._FIELDS:
            if k in state:
                getattr(self, k).copy_(state[k])
            else:
                self._missing(k)

    def _missing(self, key: str) -> None:
        raise KeyError(f"{type(self).__name__} state has no {key!r}")


_KEY = "navhrl_tree"


def _encode(value: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(value, torch.Tensor):
        key = str(len(tensors))
        tensors[key] = value.detach().cpu().contiguous().clone()
        return {"__t": key}
    if isinstance(value, torch.Size):
        return {"__size": list(value)}
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value):
            return {"__d": {k: _encode(v, tensors) for k, v in value.items()}}
        return {"__kd": [[_encode(k, tensors), _encode(v, tensors)] for k, v in value.items()]}
    if isinstance(value, tuple):
        return {"__tu": [_encode(v, tensors) for v in value]}
    if isinstance(value, list):
        return {"__l": [_encode(v, tensors) for v in value]}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in a training checkpoint")


def _decode(value: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if not isinstance(value, dict):
        return value
    ((tag, body),) = value.items()
    if tag == "__t":
        return tensors[body]
    if tag == "__size":
        return torch.Size(body)
    if tag == "__d":
        return OrderedDict((k, _decode(v, tensors)) for k, v in body.items())
    if tag == "__kd":
        return OrderedDict((_decode(k, tensors), _decode(v, tensors)) for k, v in body)
    if tag == "__tu":
        return tuple(_decode(v, tensors) for v in body)
    if tag == "__l":
        return [_decode(v, tensors) for v in body]
    raise ValueError(f"unknown tag {tag!r} in a training checkpoint")


def save_tree(path: str | Path, tree: Any) -> Path:
    """Write ``tree`` (nested dicts, lists, tuples of tensors and JSON values) to ``path``, with
    the digest of its tensors and structure in the header."""
    tensors: dict[str, torch.Tensor] = {}
    skeleton = _encode(tree, tensors)
    return save_tensors(path, tensors, {_KEY: json.dumps(skeleton)})


def load_tree(path: str | Path, advice: str | None = None) -> Any:
    """The structure :func:`save_tree` wrote, verified against its digest. A missing file raises
    ``FileNotFoundError``; a damaged one :class:`~navhrl.io.DamagedFileError` naming it (with
    ``advice``, default: delete it)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no training checkpoint at {path}")
    advice = advice or f"delete {path} (or restore it from a copy)"
    tensors, header = load_tensors(path, advice)
    if _KEY not in header:
        raise DamagedFileError(
            path, "is not a navhrl training checkpoint (no structure in its header)", advice
        )
    try:
        return _decode(json.loads(header[_KEY]), tensors)
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise DamagedFileError(
            path, f"is corrupt: its structure is malformed ({err!r})", advice
        ) from err
