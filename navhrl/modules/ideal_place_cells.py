"""Ideal place cells: Gaussian tuning curves of the true position, an upper bound on perception.

Not a model of what the robot can perceive: these cells read the robot's true position (the
``pose`` the env reports), not its camera. They answer how well the navigation agent does when
its place cells are as good as place cells can be, so that the gap between the learned cells
and this bound says how much of the agent's failures come from perception. They are never a
default (``encoder.place_model=ideal`` asks for them; results are labelled so).

Cell ``i`` fires ``exp(-|p - c_i|^2 / (2 sigma^2))`` at position ``p``, independent of the
heading, as RatInABox's Gaussian place cells (George et al. 2024). The ``n`` centres ``c_i`` are
spread evenly over the free space by farthest-point sampling of seeded random free positions,
and ``sigma`` is half the mean distance from a centre to its nearest other centre, so that
neighbouring fields overlap (a neighbour at that distance fires ``exp(-2) = 0.14``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn

if TYPE_CHECKING:
    from navhrl.envs.world import World

__all__ = ["IdealPlaceCells"]


class IdealPlaceCells(nn.Module):
    """Gaussian place fields over the free space of a world, read from poses ``[..., >= 2]``
    (``x, y`` first; a heading after them is ignored).

    Args:
        output_dim: number of cells (the learned place cells they stand in for: 30).

    Call :meth:`place` (or load a state) before use.
    """

    #: the observation the cells are computed from (the learned networks read ``"pixels"``)
    input_key = "pose"

    def __init__(self, output_dim: int = 30) -> None:
        super().__init__()
        if int(output_dim) < 2:
            raise ValueError(f"IdealPlaceCells: output_dim must be >= 2, got {output_dim}")
        self.output_dim = int(output_dim)
        self.register_buffer("centres", torch.zeros(self.output_dim, 2))
        self.register_buffer("width", torch.zeros(()))

    @property
    def is_trained(self) -> bool:
        return bool(self.width > 0)

    @torch.no_grad()
    def place(
        self, world: World, seed: int = 0, margin: float = 0.5, candidates: int = 4096
    ) -> IdealPlaceCells:
        """Spread the centres over ``world``'s free space (clearance >= ``margin``): farthest-
        point sampling of ``candidates`` seeded random free positions, starting from the one
        nearest their mean; then set the width."""
        if candidates < self.output_dim:
            raise ValueError(
                f"IdealPlaceCells: need candidates >= output_dim ({self.output_dim}), "
                f"got {candidates}"
            )
        gen = torch.Generator().manual_seed(int(seed))
        points = world.sample_free(int(candidates), float(margin), gen).cpu().double()
        first = int((points - points.mean(0)).norm(dim=-1).argmin())
        chosen = [first]
        nearest = (points - points[first]).norm(dim=-1)
        for _ in range(self.output_dim - 1):
            nxt = int(nearest.argmax())
            chosen.append(nxt)
            nearest = torch.minimum(nearest, (points - points[nxt]).norm(dim=-1))
        centres = points[chosen]
        self.centres.copy_(centres.to(self.centres))
        self.width.fill_(0.5 * float(_nearest_distance(centres).mean()))
        return self

    def forward(self, pose: Tensor) -> Tensor:
        if not self.is_trained:
            raise RuntimeError("IdealPlaceCells: call place(world) (or load a state) first")
        if pose.ndim < 1 or pose.shape[-1] < 2:
            raise ValueError(
                f"IdealPlaceCells: expected poses [..., >= 2], got {tuple(pose.shape)}"
            )
        xy = pose[..., :2].to(self.centres.dtype)
        d2 = (xy[..., None, :] - self.centres).square().sum(-1)
        return torch.exp(-d2 / (2 * self.width.square()))


def _nearest_distance(points: Tensor) -> Tensor:
    """Each point's distance to its nearest other point."""
    d = torch.cdist(points, points)
    d.fill_diagonal_(float("inf"))
    return d.amin(-1)
