"""Known-answer rendering tests (flat colours make every pixel's content checkable)."""

from __future__ import annotations

import math

import pytest
import torch

from navhrl.envs import PanoramaRenderer, World
from tests.conftest import FLAT

H, W = 40, 320
CENTER = W // 2  # column 160 looks 0.5 deg right of the heading, 159 0.5 deg left


def render_one(r: PanoramaRenderer, x: float, y: float, heading_deg: float) -> torch.Tensor:
    return r.render(torch.tensor([[x, y]]), torch.tensor([math.radians(heading_deg)]))[0]


def is_color(pixels: torch.Tensor, name: str) -> torch.Tensor:
    return (pixels == torch.tensor(FLAT[name], dtype=torch.uint8)).all(-1)


def test_shape_and_dtype(flat_room: PanoramaRenderer) -> None:
    img = flat_room.render(torch.tensor([[30.0, 20.0]] * 3), torch.zeros(3))
    assert img.shape == (3, H, W, 3) and img.dtype == torch.uint8


@pytest.mark.parametrize(
    ("heading", "wall"),
    [(0, "wall_east"), (90, "wall_north"), (180, "wall_west"), (270, "wall_south")],
)
def test_column_facing_a_wall_shows_its_colour(flat_room, heading, wall) -> None:
    img = render_one(flat_room, 30.0, 20.0, heading)
    horizon = img[H // 2 - 1 : H // 2 + 1, CENTER - 1 : CENTER + 1]
    assert is_color(horizon, wall).all()


def test_left_of_image_is_left_of_robot(flat_room) -> None:
    """Facing east, the north wall (on the robot's left) appears left of centre."""
    img = render_one(flat_room, 30.0, 20.0, 0.0)
    left = CENTER - 90  # 90 deg to the left
    right = CENTER + 90
    assert is_color(img[H // 2, left], "wall_north")
    assert is_color(img[H // 2, right], "wall_south")


@pytest.mark.parametrize("distance", [20.0, 25.0, 32.0, 41.0, 50.0])
def test_wall_top_edge_row(flat_room, distance) -> None:
    """The wall's top edge lands on the row of elevation atan((10 - 3) / distance), within 1 px."""
    img = render_one(flat_room, 60.0 - distance, 20.0, 0.0)
    column = is_color(img[:, CENTER], "wall_east")
    first_wall_row = int(column.float().argmax())
    elevation = math.atan((10.0 - 3.0) / distance)
    # perspective camera: image row y (0 = top edge) of an elevation
    y_edge = H / 2 * (1 - math.tan(elevation) / math.tan(math.radians(20.0)))
    assert abs((first_wall_row + 0.5) - y_edge) <= 1.0
    assert is_color(img[:first_wall_row, CENTER], "backdrop").all()


def test_near_wall_fills_the_upper_view(flat_room) -> None:
    """Closer than 7 / tan(20 deg) = 19.2 the wall's top is above the field of view."""
    img = render_one(flat_room, 60.0 - 15.0, 20.0, 0.0)
    assert is_color(img[: H // 2, CENTER], "wall_east").all()


def test_wall_bottom_edge_row(flat_room) -> None:
    distance = 12.0
    img = render_one(flat_room, 60.0 - distance, 20.0, 0.0)
    column = is_color(img[:, CENTER], "wall_east")
    last_wall_row = H - 1 - int(column.flip(0).float().argmax())
    y_edge = H / 2 * (1 + math.tan(math.atan(3.0 / distance)) / math.tan(math.radians(20.0)))
    assert abs((last_wall_row + 0.5) - y_edge) <= 1.0
    assert is_color(img[last_wall_row + 1 :, CENTER], "floor").all()


@pytest.mark.parametrize("k", [1, 10, 45])
def test_turning_shifts_panorama(k) -> None:
    r = PanoramaRenderer(World("two_boxes"))  # real textures
    a = render_one(r, 12.0, 30.0, 20.0)
    b = render_one(r, 12.0, 30.0, 20.0 + k)  # turn left by k deg
    overlap_a, overlap_b = a[:, : W - k], b[:, k:]
    same = (overlap_a == overlap_b).all(-1).float().mean()
    assert same > 0.99
    assert not torch.equal(a, b)


def test_walking_towards_wall_makes_it_taller(flat_room) -> None:
    heights = []
    for x in (10.0, 30.0, 50.0, 55.0):  # approaching the east wall
        img = render_one(flat_room, x, 20.0, 0.0)
        heights.append(int(is_color(img[:, CENTER], "wall_east").sum()))
    assert heights == sorted(heights) and heights[0] < heights[-1]


def test_obstacle_hides_the_wall_behind(flat_boxes) -> None:
    img = render_one(flat_boxes, 10.0, 19.0, 0.0)  # box A (x 18..26, y 14..24) straight ahead
    assert is_color(img[H // 2, CENTER], "obstacle")
    # obstacles are as tall as the walls: the backdrop above, not the east wall
    assert not is_color(img[:, CENTER], "wall_east").any()


def test_same_pose_same_frame() -> None:
    r1 = PanoramaRenderer(World("two_boxes"), texture_seed=3)
    r2 = PanoramaRenderer(World("two_boxes"), texture_seed=3)
    pos, heading = torch.tensor([[20.0, 8.0]]), torch.tensor([1.0])
    assert torch.equal(r1.render(pos, heading), r2.render(pos, heading))
    r3 = PanoramaRenderer(World("two_boxes"), texture_seed=4)
    assert not torch.equal(r1.render(pos, heading), r3.render(pos, heading))


def test_batch_equals_single(flat_boxes) -> None:
    g = torch.Generator().manual_seed(1)
    pos = flat_boxes.world.sample_free(8, 1.0, g)
    heading = torch.rand(8, generator=g) * 6.28
    batch = flat_boxes.render(pos, heading)
    for i in range(8):
        assert torch.equal(batch[i], flat_boxes.render(pos[i : i + 1], heading[i : i + 1])[0])


def test_bad_pose_shapes(flat_room) -> None:
    with pytest.raises(ValueError, match=r"pos must have shape \[B, 2\]"):
        flat_room.render(torch.zeros(3), torch.zeros(3))
    with pytest.raises(ValueError, match="heading must have shape"):
        flat_room.render(torch.zeros(3, 2), torch.zeros(2))


def test_all_layouts_render_without_escaping_rays() -> None:
    for name in ("rectangle", "two_boxes", "l_room", "t_maze"):
        r = PanoramaRenderer(World(name))
        pos = r.world.sample_free(32, 0.5, torch.Generator().manual_seed(0))
        img = r.render(pos, torch.linspace(-3, 3, 32))
        assert img.shape == (32, H, W, 3)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:
    cpu = PanoramaRenderer(World("two_boxes"))
    gpu = PanoramaRenderer(World("two_boxes", device="cuda"))
    pos = cpu.world.sample_free(16, 1.0, torch.Generator().manual_seed(0))
    heading = torch.linspace(-3, 3, 16)
    same = (cpu.render(pos, heading) == gpu.render(pos, heading).cpu()).all(-1).float().mean()
    assert same > 0.995


def test_pose_outside_the_arena_is_rejected(flat_boxes) -> None:
    with pytest.raises(
        ValueError, match=r"outside the arena, inside an obstacle or on a wall: \[\[22.0, 20.0\]\]"
    ):
        flat_boxes.render(torch.tensor([[30.0, 5.0], [22.0, 20.0]]), torch.zeros(2))


@pytest.mark.parametrize("on_wall", [[31.5, 0.0], [0.0, 20.5], [18.0, 16.0], [60.0, 40.0]])
def test_pose_on_a_wall_is_rejected(flat_boxes, on_wall) -> None:
    """A camera on a wall (the boundary, a box edge, a corner) has no image: a clear error."""
    with pytest.raises(ValueError, match="on a wall"):
        flat_boxes.render(torch.tensor([on_wall]), torch.zeros(1))


def test_packed_cpu_gather_equals_the_plain_texel_gather() -> None:
    """The CPU fast path (int32-packed atlas + OpenCV unpacking) gives exactly the texels of the
    plain per-pixel gather, for a batch spanning several chunks."""
    renderer = PanoramaRenderer(World(), chunk=3, pixel_chunk=2)
    gen = torch.Generator().manual_seed(1)
    pos = renderer.world.sample_free(7, 1.0, gen)
    heading = torch.rand(7, generator=gen) * 2 * math.pi
    idx = renderer.texel_index(pos, heading).reshape(-1)
    expected = torch.index_select(renderer.atlas.table, 0, idx).reshape(7, H, W, 3)
    assert torch.equal(renderer.render(pos, heading), expected)


@pytest.mark.parametrize("y", [14.0, 24.0])
def test_robot_on_the_line_of_a_box_face(y) -> None:
    """On the line of box A's bottom / top face (edge-on, x 18..26), the rays 0.5 deg towards the
    box hit its west face at distance 8 / cos(0.5 deg); the others pass it."""
    r = PanoramaRenderer(World("two_boxes"))
    dist = r.cast(torch.tensor([[10.0, y]]), torch.zeros(1))["distance"][0]
    towards, away = (CENTER - 1, CENTER) if y == 14.0 else (CENTER, CENTER - 1)
    assert dist[towards] == pytest.approx(8.0 / math.cos(math.radians(0.5)), abs=1e-4)
    assert dist[away] > 20.0


def test_chunk_sizes_do_not_change_frames() -> None:
    """Ray-casting and texturing chunks (and the reused buffers of uneven last chunks) give the
    same frames as one pass, and the same frames again on a second call."""
    world = World("two_boxes")
    gen = torch.Generator().manual_seed(2)
    pos = world.sample_free(13, 1.0, gen)
    heading = torch.rand(13, generator=gen) * 2 * math.pi
    whole = PanoramaRenderer(world, chunk=64, pixel_chunk=64).render(pos, heading)
    chunked = PanoramaRenderer(world, chunk=5, pixel_chunk=2)
    first = chunked.render(pos, heading)
    chunked.render(pos[:3], heading[:3])  # other chunk shapes in between
    assert torch.equal(first, whole)
    assert torch.equal(chunked.render(pos, heading), whole)


def test_texel_index_is_inside_the_atlas() -> None:
    for name in ("rectangle", "two_boxes", "l_room", "t_maze"):
        r = PanoramaRenderer(World(name))
        pos = r.world.sample_free(32, 0.5, torch.Generator().manual_seed(3))
        idx = r.texel_index(pos, torch.linspace(-3, 3, 32))
        assert idx.dtype == torch.int32
        assert int(idx.min()) >= 0 and int(idx.max()) < len(r.atlas.table)


def test_wall_landmarks_make_the_place_along_a_wall_visible() -> None:
    """The south wall's bands (and the north wall's checkerboard) mix two colours, and the
    brightness noise scales all three channels alike, so without landmarks the chromaticity of
    their columns is the same all along the wall; with them every wall's changes along it. The
    other textures stay as they were."""
    from navhrl.envs.textures import WALL_MATERIALS, make_textures

    plain, marked = make_textures(0), make_textures(0, wall_landmarks=0.5)
    assert torch.equal(make_textures(0, wall_landmarks=0.0).table, plain.table)
    for name in ("floor", "backdrop"):
        assert torch.equal(plain.images[name], marked.images[name])

    def chroma_spread(atlas, name: str) -> float:
        img = atlas.images[name].float() + 1e-3
        chroma = img / img.sum(-1, keepdim=True)  # r, g, b shares of each texel
        return float(chroma.mean(0).std(0).max())  # over columns, the most varying share

    for name in ("wall_south", "wall_north"):  # (rounding to uint8 leaves a little)
        assert chroma_spread(plain, name) < 0.01, name
    for name in WALL_MATERIALS:
        assert chroma_spread(marked, name) > 0.05, name
    with pytest.raises(ValueError, match="wall_landmarks must be >= 0, got -1"):
        make_textures(0, wall_landmarks=-1.0)
