"""What a GWR accepts as data (:mod:`navhrl.modules.gwr` and its size search): the checks
behind its error messages."""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["as_data", "check", "check_finite"]


def check(ok: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``ok``."""
    if not ok:
        raise ValueError(message)


def check_finite(x: Tensor, name: str) -> None:
    """Raise a ``ValueError`` naming the first non-finite entry of ``x``."""
    # Fast path: one reduction. A NaN/inf anywhere makes the sum non-finite; a finite input
    # whose sum overflows falls through to the exact element test and passes it.
    if math.isfinite(float(x.sum())) or bool(torch.isfinite(x).all()):
        return
    where = tuple((~torch.isfinite(x)).nonzero()[0].tolist())
    raise ValueError(
        f"{name}{list(where)} = {x[where].item()} is not finite: GWR expects finite "
        "real-valued inputs"
    )


def as_data(data: Tensor) -> Tensor:
    """``data`` as a floating-point ``[N, D]`` tensor of finite samples (``N >= 2``,
    ``D >= 1``), or a ``ValueError`` that says what is wrong with it."""
    x = torch.as_tensor(data)
    if not x.is_floating_point():
        x = x.to(torch.get_default_dtype())
    if x.ndim != 2:
        raise ValueError(f"data must have shape [N, D], got shape {tuple(x.shape)}")
    if x.shape[0] == 0:
        raise ValueError(
            f"data set is empty (shape {tuple(x.shape)}): GWR needs at least 2 samples [N, D]"
        )
    if x.shape[0] < 2 or x.shape[1] == 0:
        raise ValueError(
            f"data has shape {tuple(x.shape)}: GWR needs N >= 2 samples of dimension D >= 1"
        )
    check_finite(x, "data")
    return x
