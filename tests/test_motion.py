"""Compass actions, collisions, RatLab's walk and the phase-separated exploration."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.envs import PHASES, PhaseSeparatedWalk, RatWalk, World, compass_step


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
