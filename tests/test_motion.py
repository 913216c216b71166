"""Compass actions, collisions, RatLab's walk and the phase-separated exploration."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.envs import PHASES, PhaseSeparatedWalk, RatWalk, World, compass_step
from navhrl.envs.layouts import Layout


def test_compass_directions_and_step_size() -> None:
    world = World("rectangle")
    pos = torch.tensor([[30.0, 20.0]] * 8)
    new, heading, collided = compass_step(world, pos, torch.arange(8), 0.2, 0.5)
    assert not collided.any()
    assert torch.allclose((new - pos).norm(dim=-1), torch.full((8,), 0.2), atol=1e-6)
    expected = torch.tensor([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])
    direction = (new - pos) / 0.2
    assert torch.allclose(
        direction, expected / expected.float().norm(dim=-1, keepdim=True), atol=1e-5
    )
    assert torch.allclose(heading, torch.arange(8) * math.pi / 4)


def test_collision_with_wall_and_obstacle() -> None:
    world = World("two_boxes")
    pos = torch.tensor([[0.65, 20.0], [0.75, 20.0], [17.35, 19.0], [17.25, 19.0]])
    action = torch.tensor([4, 4, 0, 0])  # west, west, east, east
    new, _, collided = compass_step(world, pos, action, 0.2, 0.5)
    # 0.65 - 0.2 = 0.45 < 0.5 from the west wall; 17.35 + 0.2 = 17.55, 0.45 from box A
    assert collided.tolist() == [True, False, True, False]
    assert torch.equal(new[collided], pos[collided])  # a collision does not move the robot


@pytest.mark.parametrize("action", [8, -1])
def test_action_out_of_range(action: int) -> None:
    with pytest.raises(ValueError, match=rf"integer in \[0, 7\].*{action}"):
        compass_step(
            World("rectangle"), torch.tensor([[30.0, 20.0]]), torch.tensor([action]), 0.2, 0.5
        )


def _walkers(world: World, n: int = 16, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    pos = world.sample_free(n, 5.5, gen)
    return pos, torch.zeros(n), gen


def test_ratwalk_keeps_wall_offset() -> None:
    world = World("two_boxes")
    walk = RatWalk(world, *_walkers(world), wall_offset=5.0)
    prev = walk.pos.clone()
    for _ in range(300):
        pos, heading = walk.step()
        assert (world.clearance(pos) >= 5.0 - 1e-4).all()
        moved = (pos - prev).norm(dim=-1)
        assert (moved <= 0.4 + 1e-5).all()
        # heading follows the motion
        step = pos - prev
        ok = moved > 1e-6
        assert torch.allclose(torch.atan2(step[ok, 1], step[ok, 0]), heading[ok], atol=1e-3)
        prev = pos


def test_phase_separated_walk_phases() -> None:
    world = World("two_boxes")
    walk = PhaseSeparatedWalk(world, *_walkers(world), wall_offset=5.0, heading_jitter_deg=1.0)
    prev_pos, prev_heading = walk.pos.clone(), walk.heading.clone()
    counts = torch.zeros(2)
    for _ in range(600):
        pos, heading, phase = walk.step()
        turning = phase == PHASES["turning"]
        dh = torch.remainder(heading - prev_heading + math.pi, 2 * math.pi) - math.pi
        # turning: on the spot, rotating; forward: moving, heading nearly constant
        assert torch.equal(pos[turning], prev_pos[turning])
        assert (dh[turning].abs() > 0).all() and (dh[turning].abs() <= math.radians(8) + 1e-5).all()
        assert torch.allclose((pos - prev_pos)[~turning].norm(dim=-1), torch.tensor(0.4), atol=1e-5)
        assert (dh[~turning].abs() <= math.radians(1.0) + 1e-5).all()
        assert (world.clearance(pos) >= 5.0 - 1e-4).all()
        counts += torch.stack([turning.sum(), (~turning).sum()])
        prev_pos, prev_heading = pos, heading
    assert counts.min() > 0.2 * counts.sum()  # both phases happen often


def test_walks_are_seeded() -> None:
    world = World("two_boxes")
    runs = []
    for _ in range(2):
        walk = PhaseSeparatedWalk(world, *_walkers(world, seed=5))
        runs.append(torch.stack([walk.step()[0] for _ in range(50)]))
    assert torch.equal(runs[0], runs[1])


@pytest.mark.parametrize("walker", ["rat", "phases"])
def test_steps_up_to_twice_the_wall_offset_never_cross_a_wall(walker: str) -> None:
    """A step shorter than 2 * wall_offset between points that far from every wall cannot cross
    one: every point along every step of a long walk stays on its side of a thin wall."""
    world = World(THIN_WALL)
    gen = torch.Generator().manual_seed(1)
    pos = world.sample_free(32, 1.2, gen)
    kwargs = {"speed": 1.9, "wall_offset": 1.0}
    if walker == "rat":
        walk = RatWalk(world, pos, torch.zeros(32), gen, **kwargs)
    else:
        walk = PhaseSeparatedWalk(world, pos, torch.zeros(32), gen, **FAST_TURNS, **kwargs)
    assert not _crossings(walk, world)


def test_the_wall_crossing_check_detects_crossings() -> None:
    """The check above is not vacuous: steps of 6 units (wall offset 1) do cross the thin wall."""
    world = World(THIN_WALL)
    gen = torch.Generator().manual_seed(1)
    pos = world.sample_free(32, 1.2, gen)
    walk = PhaseSeparatedWalk(
        world, pos, torch.zeros(32), gen, speed=1.9, wall_offset=1.0, **FAST_TURNS
    )
    walk.speed = 6.0  # past the constructor's check
    assert _crossings(walk, world) > 0


FAST_TURNS = {"run_steps": (5, 15), "turn_deg": (90.0, 180.0), "turn_rate_deg": 90.0}
THIN_WALL = Layout(
    name="thin_wall",
    boundary=((0.0, 0.0), (40.0, 0.0), (40.0, 20.0), (0.0, 20.0)),
    walls=((20.0, 2.0, 20.0, 18.0),),
    start=(5.0, 10.0),
    target=(35.0, 10.0),
)


def _crossings(walk, world: World, steps: int = 300) -> int:
    """Steps whose straight segment crosses THIN_WALL's wall (x = 20, 2 <= y <= 18)."""
    prev, bad = walk.pos.clone(), 0
    for _ in range(steps):
        cur = walk.step()[0]
        sides = (prev[:, 0] - 20.0) * (cur[:, 0] - 20.0) < 0
        t = (20.0 - prev[:, 0]) / (cur[:, 0] - prev[:, 0]).where(sides, torch.ones(()))
        y = prev[:, 1] + t * (cur[:, 1] - prev[:, 1])
        bad += int((sides & (y >= 2.0) & (y <= 18.0)).sum())
        prev = cur
    return bad


def test_speed_must_stay_below_twice_the_wall_offset() -> None:
    world = World("rectangle")
    with pytest.raises(
        ValueError, match=r"speed must be in \(0, 2 \* wall_offset = 2.0\), got 2.0"
    ):
        PhaseSeparatedWalk(world, *_walkers(world), speed=2.0, wall_offset=1.0)
