"""A topological map over a fixed code of the cells: ``cells -> code -> TopologicalMap``."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from navhrl.modules.topological_map import TopologicalMap

__all__ = ["CodedMap"]


class CodedMap(nn.Module):
    """A :class:`TopologicalMap` fitted on ``code(cells)`` (for example a
    :class:`~navhrl.modules.diffused_code.DiffusedCode`): it takes the cells as they are and
    answers as a :class:`TopologicalMap` does (best-matching node, ``n_nodes``, ``edges``,
    ``weights`` in the code's normalised space). The code is fixed (fitted beforehand) and saved
    with the map."""

    def __init__(self, code: nn.Module, topological_map: TopologicalMap) -> None:
        super().__init__()
        self.code = code
        self.map = topological_map

    @classmethod
    @torch.no_grad()
    def fit_to_size(
        cls, code: nn.Module, cells: Tensor, n_nodes: int, normalise: str = "unit", **kwargs: Any
    ) -> CodedMap:
        """:meth:`TopologicalMap.fit_to_size` on ``code(cells)``."""
        inner = TopologicalMap.fit_to_size(code(cells), n_nodes, normalise, **kwargs)
        return cls(code, inner)

    @property
    def is_fitted(self) -> bool:
        return self.map.is_fitted

    @property
    def n_nodes(self) -> int:
        return self.map.n_nodes

    @property
    def edges(self) -> Tensor:
        return self.map.edges

    @property
    def weights(self) -> Tensor:
        return self.map.weights

    @property
    def search(self) -> list[tuple[int, float, int]]:
        return self.map.search

    def config(self) -> dict[str, Any]:
        return self.map.config()

    def transform(self, cells: Tensor) -> Tensor:
        """The normalised code the GWR sees."""
        return self.map.transform(self.code(cells))

    def forward(
        self, cells: Tensor, return_activities: bool = False
    ) -> Tensor | tuple[Tensor, Tensor]:
        return self.map(self.code(cells), return_activities=return_activities)
