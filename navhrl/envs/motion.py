"""How the robot moves: RatLab's exploring rat, phase-separated exploration, compass actions.

* :class:`RatWalk` — RatLab's default movement (Schönfeld & Wiskott 2013): a momentum random walk.
* :class:`PhaseSeparatedWalk` — Section 4.1: forward runs (position changes, heading nearly
  constant) alternating with turning phases (rotation on the spot).
* :func:`compass_step` — the navigation actions of Figure 3a.

All of them are batched over robots; positions are ``[B, 2]``, headings ``[B]`` in radians
(counter-clockwise from east).
"""

from __future__ import annotations

import math

import torch

from navhrl.envs.world import World

__all__ = ["COMPASS_NAMES", "PHASES", "RatWalk", "PhaseSeparatedWalk", "compass_step"]

#: Action k moves towards ``k * 45`` degrees: 0 east, 1 north-east, 2 north, ... 7 south-east.
COMPASS_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
#: Phase labels of exploration frames.
PHASES = {"turning": 0, "forward": 1, "random_walk": 2}


def compass_step(
    world: World, pos: torch.Tensor, action: torch.Tensor, step_size: float, body_radius: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Turn to the action's absolute direction and move ``step_size`` (Section 5.4.1).

    A move that would bring the robot closer than ``body_radius`` to a wall or obstacle is a
    collision: the robot stays where it was. Returns ``(position, heading, collided)``.
    """
    n = len(COMPASS_NAMES)
    if action.dtype.is_floating_point or bool(((action < 0) | (action >= n)).any()):
        bad = action[(action < 0) | (action >= n)] if not action.dtype.is_floating_point else action
        raise ValueError(
            f"navigation action must be an integer in [0, {n - 1}] ({', '.join(COMPASS_NAMES)}), "
            f"got {bad.flatten()[:8].tolist()}"
        )
    heading = action.to(pos.dtype) * (2 * math.pi / n)
    target = pos + step_size * torch.stack([torch.cos(heading), torch.sin(heading)], -1)
    collided = world.clearance(target) < body_radius
    new_pos = torch.where(collided[:, None], pos, target)
    return new_pos, heading, collided


def _unit(angle: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.cos(angle), torch.sin(angle)], -1)


class RatWalk:
    """RatLab's exploring rat.

    Each step ``v = normalize(momentum * v_prev + (1 - momentum) * n) * speed`` with ``n`` a unit
    vector at a uniformly random angle within ``+-arc/2`` of the heading. A step that would come
    closer than ``wall_offset`` to a wall or obstacle halves ``v_prev`` and resamples ``n``; the
    heading follows the motion. A step shorter than ``2 * wall_offset`` between two points that
    far from every wall cannot cross one (each half lies within ``wall_offset`` of a free end).
    """

    def __init__(
        self,
        world: World,
        pos: torch.Tensor,
        heading: torch.Tensor,
        generator: torch.Generator,
        speed: float = 0.4,
        momentum: float = 0.55,
        arc_deg: float = 320.0,
        wall_offset: float = 5.0,
        max_tries: int = 20,
    ) -> None:
        if not 0 < speed < 2 * wall_offset:
            raise ValueError(
                f"speed must be in (0, 2 * wall_offset = {2 * wall_offset}), got {speed}"
            )
        self.world, self.gen = world, generator
        self.pos, self.heading = pos.clone(), heading.clone()
        self.v_prev = _unit(heading) * speed
        self.speed, self.momentum = float(speed), float(momentum)
        self.arc = math.radians(arc_deg)
        self.wall_offset, self.max_tries = float(wall_offset), int(max_tries)

    def step(self) -> tuple[torch.Tensor, torch.Tensor]:
        todo = torch.ones(len(self.pos), dtype=torch.bool, device=self.pos.device)
        new_pos = self.pos.clone()
        for attempt in range(self.max_tries + 1):
            idx = todo.nonzero()[:, 0]
            if idx.numel() == 0:
                break
            arc = self.arc if attempt < self.max_tries else 2 * math.pi  # last resort: any way
            offset = (torch.rand(len(idx), generator=self.gen) - 0.5) * arc
            noise = _unit(self.heading[idx] + offset.to(self.pos.device))
            v = self.momentum * self.v_prev[idx] + (1 - self.momentum) * noise
            v = v / v.norm(dim=-1, keepdim=True).clamp(min=1e-9) * self.speed
            cand = self.pos[idx] + v
            ok = self.world.clearance(cand) >= self.wall_offset
            good = idx[ok]
            new_pos[good] = cand[ok]
            self.v_prev[good] = v[ok]
            self.heading[good] = torch.atan2(v[ok, 1], v[ok, 0])
            self.v_prev[idx[~ok]] *= 0.5
            todo[good] = False
        self.pos = new_pos
        return self.pos.clone(), self.heading.clone()


class PhaseSeparatedWalk:
    """Forward runs alternating with turns on the spot (Section 4.1).

    Forward phase: move ``speed`` along the heading, which drifts by at most ``heading_jitter_deg``
    per step, for a random run of ``run_steps`` steps or until the next step would come closer
    than ``wall_offset`` to a wall. Turning phase: rotate on the spot by a random total angle in
    ``turn_deg`` (either direction) at ``turn_rate_deg`` per step. Each step reports the phase it
    was: position fixed and heading changing (turning) or position changing (forward).
    """

    def __init__(
        self,
        world: World,
        pos: torch.Tensor,
        heading: torch.Tensor,
        generator: torch.Generator,
        speed: float = 0.4,
        wall_offset: float = 5.0,
        run_steps: tuple[int, int] = (10, 60),
        turn_deg: tuple[float, float] = (180.0, 360.0),
        turn_rate_deg: float = 8.0,
        heading_jitter_deg: float = 1.0,
    ) -> None:
        if not 0 < speed < 2 * wall_offset:
            raise ValueError(
                f"speed must be in (0, 2 * wall_offset = {2 * wall_offset}), got {speed}"
            )
        if not (1 <= run_steps[0] <= run_steps[1]):
            raise ValueError(f"run_steps must be [min, max] with 1 <= min <= max, got {run_steps}")
        if not (0 < turn_deg[0] <= turn_deg[1]) or turn_rate_deg <= 0:
            raise ValueError(
                f"turn_deg must be 0 < min <= max and turn_rate_deg > 0, got "
                f"{turn_deg}, {turn_rate_deg}"
            )
        self.world, self.gen = world, generator
        self.pos, self.heading = pos.clone(), heading.clone()
        self.speed, self.wall_offset = float(speed), float(wall_offset)
        self.run_steps = run_steps
        self.turn_range = (math.radians(turn_deg[0]), math.radians(turn_deg[1]))
        self.turn_rate = math.radians(turn_rate_deg)
        self.jitter = math.radians(heading_jitter_deg)
        n, dev = len(pos), pos.device
        self.turn_left = torch.zeros(n, device=dev)  # remaining signed rotation (radians)
        self.run_left = self._sample_runs(n)

    def _rand(self, n: int) -> torch.Tensor:
        return torch.rand(n, generator=self.gen).to(self.pos.device)

    def _sample_runs(self, n: int) -> torch.Tensor:
        lo, hi = self.run_steps
        return torch.randint(lo, hi + 1, (n,), generator=self.gen).to(self.pos.device)

    def _start_turns(self, mask: torch.Tensor) -> None:
        n = int(mask.sum())
        if n:
            lo, hi = self.turn_range
            amount = lo + (hi - lo) * self._rand(n)
            sign = torch.where(self._rand(n) < 0.5, -1.0, 1.0)
            self.turn_left[mask] = amount * sign

    def step(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Advance every robot one frame: ``(position, heading, phase)`` after the step."""
        n = len(self.pos)
        forward = self.turn_left.abs() < 1e-6
        # forward runs that are over, or whose next step is blocked, become turns
        jitter = (self._rand(n) * 2 - 1) * self.jitter
        new_heading = self.heading + torch.where(forward, jitter, torch.zeros_like(jitter))
        cand = self.pos + self.speed * _unit(new_heading)
        blocked = self.world.clearance(cand) < self.wall_offset
        stop = forward & (blocked | (self.run_left <= 0))
        self._start_turns(stop)
        move = forward & ~stop
        self.pos = torch.where(move[:, None], cand, self.pos)
        self.heading = torch.where(move, new_heading, self.heading)
        self.run_left = self.run_left - move.long()
        # turning: rotate on the spot
        turning = ~move
        delta = self.turn_left.clamp(-self.turn_rate, self.turn_rate)
        self.heading = torch.where(turning, self.heading + delta, self.heading)
        self.turn_left = torch.where(turning, self.turn_left - delta, self.turn_left)
        finished = turning & (self.turn_left.abs() < 1e-6)
        if finished.any():
            self.turn_left[finished] = 0.0
            self.run_left[finished] = self._sample_runs(int(finished.sum()))
        self.heading = torch.remainder(self.heading + math.pi, 2 * math.pi) - math.pi
        phase = torch.where(turning, PHASES["turning"], PHASES["forward"])
        return self.pos.clone(), self.heading.clone(), phase
