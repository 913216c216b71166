"""A topological map over cell activities: input normalisation followed by a GWR (Section 4.2)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor, nn

from navhrl.modules.gwr import GWR

__all__ = [
    "TopologicalMap",
    "NORMALISATIONS",
    "consecutive_changes",
    "standardised_unit",
    "turn_vs_run_directions",
]

#: ``none``: raw activities; ``zscore``: per-cell standardisation; ``unit``: standardised, then
#: scaled to unit length (a population vector's direction), which keeps the heavy tails of the
#: sparse ICA outputs from dominating the GWR's Euclidean distances.
NORMALISATIONS = ("none", "zscore", "unit")


def standardised_unit(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """``z / ||z||`` with ``z = (x - mean) / std``: the ``unit`` normalisation's input space."""
    z = (x - mean) / std
    return z / z.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def consecutive_changes(x: Tensor, segment: Tensor, keep: Tensor, lag: int = 1) -> Tensor:
    """``x[t + lag] - x[t]`` for the frame pairs of one segment (rows of ``segment`` equal)
    that ``keep`` selects at both ends."""
    if len(x) != len(segment) or len(x) != len(keep):
        raise ValueError(
            f"need one segment id and keep flag per frame: {len(x)} frames, "
            f"{len(segment)} ids, {len(keep)} flags"
        )
    segment = segment.reshape(len(segment), -1)
    same = (segment[lag:] == segment[:-lag]).all(-1) & keep[lag:] & keep[:-lag]
    return (x[lag:] - x[:-lag])[same]


def turn_vs_run_directions(turn_changes: Tensor, run_changes: Tensor) -> tuple[Tensor, Tensor]:
    """Directions ``W`` (columns, ``[D, D]``) that change most within a turn on the spot
    relative to within a straight run, and their ratios, largest first: the generalised
    eigenvectors of ``A w = ratio B w`` with ``A``, ``B`` the second moments of the frame
    changes within turns (the heading changes, the position does not) and within runs (the
    position changes, the heading does not). No pose is used."""
    if len(turn_changes) < 2 or len(run_changes) < 2:
        raise ValueError(
            f"need frame changes within turns and within runs, got {len(turn_changes)} and "
            f"{len(run_changes)}"
        )
    a = turn_changes.T.double() @ turn_changes.double() / len(turn_changes)
    b = run_changes.T.double() @ run_changes.double() / len(run_changes)
    b = b + 1e-6 * b.trace() / len(b) * torch.eye(len(b), dtype=b.dtype, device=b.device)
    inv_l = torch.linalg.inv(torch.linalg.cholesky(b))
    ratios, vecs = torch.linalg.eigh(inv_l @ a @ inv_l.T)
    return (inv_l.T @ vecs).flip(-1).to(turn_changes.dtype), ratios.flip(0)


class TopologicalMap(nn.Module):
    """``normalise(cells) [-> project -> normalise] -> GWR``: best-matching node of a
    cell-activity vector.

    The normalisation statistics (and an optional linear projection fitted on the normalised
    training activities, e.g. :func:`turn_vs_run_directions`, followed by the same kind of
    normalisation of its outputs) come from the map's training data and are stored with it, so
    the map applies exactly the same transform at lookup time.
    """

    def __init__(self, normalise: str = "unit", dim: int = 0, **gwr_kwargs: Any) -> None:
        super().__init__()
        if normalise not in NORMALISATIONS:
            raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {normalise!r}")
        self.normalise = normalise
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        # [D, k] projection of the normalised activities and its outputs' statistics (empty: none)
        self.register_buffer("projection", torch.zeros(0, 0))
        self.register_buffer("proj_mean", torch.zeros(0))
        self.register_buffer("proj_std", torch.zeros(0))
        self.gwr = GWR(**gwr_kwargs)

    def get_extra_state(self) -> dict[str, Any]:
        return {"normalise": self.normalise}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.normalise = state["normalise"]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        if prefix + "mean" in state_dict and prefix + "projection" not in state_dict:
            # maps saved before projections existed: none
            state_dict[prefix + "projection"] = torch.zeros(0, 0)
            state_dict[prefix + "proj_mean"] = torch.zeros(0)
            state_dict[prefix + "proj_std"] = torch.zeros(0)
        for name in ("mean", "std", "projection", "proj_mean", "proj_std"):
            if prefix + name in state_dict:  # a fresh map has empty statistics: take the shape
                self._buffers[name] = torch.empty_like(state_dict[prefix + name])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _normalised(self, x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
        if self.normalise == "none":
            return x
        if self.normalise == "unit":
            return standardised_unit(x, mean, std)
        return (x - mean) / std

    def transform(self, cells: Tensor) -> Tensor:
        """The normalised (and projected) activities the GWR sees."""
        if self.mean.numel() and cells.shape[-1] != self.mean.shape[-1]:
            raise ValueError(
                f"TopologicalMap: expected cell activities [..., {self.mean.shape[-1]}], "
                f"got {tuple(cells.shape)}"
            )
        z = self._normalised(cells, self.mean, self.std)
        if not self.projection.numel():
            return z
        return self._normalised(z @ self.projection.to(z.dtype), self.proj_mean, self.proj_std)

    @classmethod
    def fit_to_size(
        cls,
        cells: Tensor,
        n_nodes: int,
        normalise: str = "unit",
        projection_of: Callable[[Tensor], Tensor] | None = None,
        **kwargs: Any,
    ) -> TopologicalMap:
        """Normalisation statistics from ``cells`` (and the projection ``projection_of`` returns
        for the normalised ``cells``, ``[D, k]``), then a GWR with exactly ``n_nodes`` nodes."""
        if cells.ndim != 2 or len(cells) < 2:
            raise ValueError(f"need cell activities [N >= 2, D], got {tuple(cells.shape)}")
        gwr_kwargs = {k: v for k, v in kwargs.items() if k != "max_fits"}
        out = cls(normalise, cells.shape[-1], **gwr_kwargs)
        out.mean = cells.mean(0)
        out.std = cells.std(0).clamp(min=1e-12)
        z = out.transform(cells)
        if projection_of is not None:
            w = projection_of(z)
            if w.ndim != 2 or w.shape[0] != cells.shape[-1] or w.shape[1] < 1:
                raise ValueError(
                    f"projection must be [{cells.shape[-1]}, k >= 1], got {tuple(w.shape)}"
                )
            out.projection = w.to(cells.dtype)
            p = z @ out.projection
            out.proj_mean, out.proj_std = p.mean(0), p.std(0).clamp(min=1e-12)
            z = out._normalised(p, out.proj_mean, out.proj_std)  # = out.transform(cells)
        out.gwr = GWR.fit_to_size(z, n_nodes, **kwargs)
        return out

    @property
    def is_fitted(self) -> bool:
        return self.gwr.is_fitted

    @property
    def n_nodes(self) -> int:
        return self.gwr.n_nodes

    @property
    def edges(self) -> Tensor:
        return self.gwr.edges

    @property
    def weights(self) -> Tensor:
        return self.gwr.weights

    def config(self) -> dict[str, Any]:
        return {**self.gwr.config(), "normalise": self.normalise}

    @property
    def search(self) -> list:
        return self.gwr.search

    def forward(
        self, cells: Tensor, return_activities: bool = False
    ) -> Tensor | tuple[Tensor, Tensor]:
        return self.gwr(self.transform(cells), return_activities=return_activities)
