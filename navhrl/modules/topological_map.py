"""A topological map over cell activities: input normalisation followed by a GWR (Section 4.2)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from navhrl.modules.gwr import GWR

__all__ = ["TopologicalMap", "NORMALISATIONS"]

#: ``none``: raw activities; ``zscore``: per-cell standardisation; ``unit``: standardised, then
#: scaled to unit length (a population vector's direction), which keeps the heavy tails of the
#: sparse ICA outputs from dominating the GWR's Euclidean distances.
NORMALISATIONS = ("none", "zscore", "unit")


class TopologicalMap(nn.Module):
    """``normalise(cells) -> GWR``: best-matching node of a cell-activity vector.

    The normalisation statistics come from the map's training data and are stored with it, so
    the map applies exactly the same transform at lookup time.
    """

    def __init__(self, normalise: str = "unit", dim: int = 0, **gwr_kwargs: Any) -> None:
        super().__init__()
        if normalise not in NORMALISATIONS:
            raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {normalise!r}")
        self.normalise = normalise
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.gwr = GWR(**gwr_kwargs)

    def get_extra_state(self) -> dict[str, Any]:
        return {"normalise": self.normalise}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.normalise = state["normalise"]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        for name in ("mean", "std"):  # a fresh map has 0-dim statistics: take the stored shape
            if prefix + name in state_dict:
                self._buffers[name] = torch.empty_like(state_dict[prefix + name])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def transform(self, cells: Tensor) -> Tensor:
        """The normalised activities the GWR sees."""
        if self.normalise == "none":
            return cells
        if cells.shape[-1] != self.mean.shape[-1]:
            raise ValueError(
                f"TopologicalMap: expected cell activities [..., {self.mean.shape[-1]}], "
                f"got {tuple(cells.shape)}"
            )
        z = (cells - self.mean) / self.std
        return z / z.norm(dim=-1, keepdim=True).clamp(min=1e-12) if self.normalise == "unit" else z

    @classmethod
    def fit_to_size(
        cls, cells: Tensor, n_nodes: int, normalise: str = "unit", **kwargs: Any
    ) -> TopologicalMap:
        """Normalisation statistics from ``cells``, then a GWR with exactly ``n_nodes`` nodes."""
        if cells.ndim != 2 or len(cells) < 2:
            raise ValueError(f"need cell activities [N >= 2, D], got {tuple(cells.shape)}")
        gwr_kwargs = {k: v for k, v in kwargs.items() if k != "max_fits"}
        out = cls(normalise, cells.shape[-1], **gwr_kwargs)
        out.mean = cells.mean(0)
        out.std = cells.std(0).clamp(min=1e-12)
        out.gwr = GWR.fit_to_size(out.transform(cells), n_nodes, **kwargs)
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
