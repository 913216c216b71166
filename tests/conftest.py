"""Shared fixtures: small worlds and renderers with known appearance."""

from __future__ import annotations

import pytest
import torch

from navhrl.envs import PanoramaRenderer, World
from navhrl.envs.textures import MATERIALS

#: one flat colour per material, so that a pixel's colour says what it shows
FLAT = {
    "wall_south": (255, 0, 0),
    "wall_east": (0, 255, 0),
    "wall_north": (0, 0, 255),
    "wall_west": (255, 255, 0),
    "obstacle": (255, 0, 255),
    "floor": (10, 10, 10),
    "backdrop": (250, 250, 250),
}


def flatten_textures(renderer: PanoramaRenderer) -> PanoramaRenderer:
    """Paint every texture of ``renderer``'s atlas with its flat colour from :data:`FLAT`."""
    atlas = renderer.atlas
    for name, color in FLAT.items():
        h, w = atlas.shapes[name]
        start = atlas.offsets[name]
        atlas.table[start : start + h * w] = torch.tensor(color, dtype=torch.uint8)
    assert set(FLAT) == set(MATERIALS) | {"floor", "backdrop"}
    return renderer


@pytest.fixture
def flat_room() -> PanoramaRenderer:
    """The obstacle-free 60 x 40 room with flat colours."""
    return flatten_textures(PanoramaRenderer(World("rectangle")))


@pytest.fixture
def flat_boxes() -> PanoramaRenderer:
    return flatten_textures(PanoramaRenderer(World("two_boxes")))


@pytest.fixture
def one_torch_thread():
    """One torch thread per process, for tests that fork: the trainer and its forked processes
    share the cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
