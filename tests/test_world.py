"""Layouts and free-space geometry."""

from __future__ import annotations

import pytest
import torch

from navhrl.envs import LAYOUTS, Layout, World, make_layout


def test_unknown_layout_names_the_value() -> None:
    with pytest.raises(ValueError, match="unknown world layout 'moon_base'.*two_boxes"):
        make_layout("moon_base")


def test_obstacle_outside_arena_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"obstacle \[50, 30, 70, 35\].*outside"):
        Layout(name="bad", boundary=((0, 0), (60, 0), (60, 40), (0, 40)), boxes=((50, 30, 70, 35),))


def test_malformed_box_is_rejected() -> None:
    with pytest.raises(ValueError, match="x_min < x_max"):
        Layout(name="bad", boundary=((0, 0), (60, 0), (60, 40), (0, 40)), boxes=((30, 10, 20, 20),))


def test_default_boxes_block_the_diagonal() -> None:
    """The straight line from start to target passes through an obstacle (Figure 8a)."""
    layout = LAYOUTS["two_boxes"]
    world = World(layout)
    t = torch.linspace(0, 1, 500)[:, None]
    line = torch.tensor(layout.start) * (1 - t) + torch.tensor(layout.target) * t
    assert (~world.is_free(line)).any()


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_clearance_known_values(name: str) -> None:
    world = World(name)
    x0, y0, x1, y1 = world.bounds
    start = torch.tensor([world.layout.start])
    assert world.is_free(start).all()
    assert (world.clearance(start) > 0).all()
    outside = torch.tensor([[x0 - 1.0, y0 - 1.0], [x1 + 5.0, (y0 + y1) / 2]])
    assert (world.clearance(outside) < 0).all()


def test_clearance_is_distance_to_nearest_wall() -> None:
    world = World("two_boxes")
    pos = torch.tensor([[3.0, 20.0], [30.0, 1.5], [10.0, 19.0], [22.0, 12.0], [22.0, 20.0]])
    # west wall 3 away; south wall 1.5; box A (x 18..26) 8 away; box A bottom 2 away; inside box A
    expected = torch.tensor([3.0, 1.5, 8.0, 2.0])
    got = world.clearance(pos)
    assert torch.allclose(got[:4], expected, atol=1e-5)
    assert got[4] < 0


def test_clearance_is_exactly_zero_on_a_wall() -> None:
    """Points on the boundary, on a box edge or at a corner have clearance 0 (not a rounding
    residue such as 2e-6, which once let a pose-grid point on the south wall count as free)."""
    world = World("two_boxes")
    on_wall = torch.tensor([[31.5, 0.0], [0.0, 20.5], [59.9, 40.0], [18.0, 16.0], [26.0, 24.0]])
    assert (world.clearance(on_wall) == 0).all()
    near = torch.tensor([[31.5, 1e-3], [7.25, 39.75]])
    assert torch.allclose(world.clearance(near), torch.tensor([1e-3, 0.25]), atol=1e-6)


def test_l_room_cut_out_corner_is_not_free() -> None:
    world = World("l_room")
    assert not world.is_free(torch.tensor([[10.0, 30.0]])).any()
    assert world.is_free(torch.tensor([[10.0, 10.0], [40.0, 30.0]])).all()


def test_sample_free_respects_margin() -> None:
    world = World("two_boxes")
    pos = world.sample_free(500, 5.0, torch.Generator().manual_seed(0))
    assert pos.shape == (500, 2)
    assert (world.clearance(pos) >= 5.0 - 1e-5).all()


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_layout_clearance_in_plain_python_equals_the_world_s(name) -> None:
    """The start-up checks measure clearance without torch (``Layout.clearance``): the same
    distances as ``World.clearance``, with the same sign, at random points and at known ones."""
    layout = LAYOUTS[name]
    world = World(layout)
    x0, y0, x1, y1 = layout.bounds
    g = torch.Generator().manual_seed(0)
    points = torch.rand(400, 2, generator=g) * torch.tensor([x1 - x0 + 4, y1 - y0 + 4])
    points += torch.tensor([x0 - 2, y0 - 2])
    expected = world.clearance(points)
    got = torch.tensor([layout.clearance(tuple(p)) for p in points.tolist()])
    assert torch.allclose(got, expected, atol=1e-4)
    assert layout.clearance(layout.start) == pytest.approx(float(world.clearance(
        torch.tensor([layout.start]))[0]), abs=1e-5)  # fmt: skip


def test_layout_clearance_known_values() -> None:
    layout = LAYOUTS["two_boxes"]  # 60 x 40, boxes (18, 14, 26, 24) and (36, 16, 44, 26)
    assert layout.clearance((6.0, 6.0)) == pytest.approx(6.0)
    assert layout.clearance((30.0, 20.0)) == pytest.approx(4.0)  # between the boxes
    assert layout.clearance((22.0, 19.0)) == pytest.approx(-4.0)  # inside a box: 4 to its side
    assert layout.clearance((-1.0, 20.0)) == pytest.approx(-1.0)  # outside the arena
