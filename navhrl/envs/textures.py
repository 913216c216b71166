"""Procedural, deterministic textures for the world (Section 5.1, RatLab's appearance).

RatLab textures its walls with photos and shows a photo skybox above them. navhrl generates the
equivalent in code from a seed: four distinct wall textures, an obstacle texture, a floor texture
and a distant backdrop whose skyline and landmarks give direction cues. Every texture carries a
smooth random colour variation so that different parts of a wall look different (place cells need
that) while nearby texels stay similar (SFA needs that).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = ["TextureAtlas", "make_textures"]

WALL_MATERIALS = ("wall_south", "wall_east", "wall_north", "wall_west")
MATERIALS = (*WALL_MATERIALS, "obstacle")


def _smooth_noise(
    shape: tuple[int, int], cells: tuple[int, int], gen: torch.Generator
) -> torch.Tensor:
    """Low-frequency noise in [-1, 1]: random values on a coarse grid, bicubically upsampled."""
    coarse = torch.rand((1, 1, cells[0] + 1, cells[1] + 1), generator=gen) * 2 - 1
    fine = F.interpolate(coarse, size=shape, mode="bicubic", align_corners=True)
    return fine[0, 0].clamp(-1, 1)


def _colorize(pattern: torch.Tensor, color_a: tuple, color_b: tuple) -> torch.Tensor:
    """Blend two colours by a pattern in [0, 1]: ``[H, W] -> [H, W, 3]`` float in [0, 255]."""
    a = torch.tensor(color_a, dtype=torch.float32)
    b = torch.tensor(color_b, dtype=torch.float32)
    return a + (b - a) * pattern[..., None]


def _finish(img: torch.Tensor, noise: torch.Tensor, amount: float) -> torch.Tensor:
    """Apply a brightness variation and convert to uint8."""
    return (img * (1 + amount * noise[..., None])).clamp(0, 255).to(torch.uint8)


def _wall_textures(h: int, w: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    rows = torch.arange(h, dtype=torch.float32)[:, None].expand(h, w)
    cols = torch.arange(w, dtype=torch.float32)[None, :].expand(h, w)
    out = {}
    # south: warm horizontal bands
    bands = 0.5 + 0.5 * torch.sin(2 * math.pi * rows / 16)
    out["wall_south"] = _colorize(bands, (200, 60, 40), (240, 170, 60))
    # east: blue vertical bars of varying width
    phase = 2 * math.pi * cols / 40 + 2.5 * _smooth_noise((h, w), (1, 8), gen)
    out["wall_east"] = _colorize((torch.sin(phase) > 0).float(), (30, 60, 160), (150, 190, 240))
    # north: green/yellow checkerboard
    checker = ((rows // 16 + cols // 16) % 2).float()
    out["wall_north"] = _colorize(checker, (40, 130, 50), (220, 220, 90))
    # west: purple/white diagonal stripes
    diag = (((rows + cols) // 12) % 2).float()
    out["wall_west"] = _colorize(diag, (110, 40, 130), (235, 225, 240))
    # obstacle: grey-brown bricks
    brick_row = rows // 8
    offset = (brick_row % 2) * 12
    mortar = ((rows % 8) < 1) | (((cols + offset) % 24) < 1.5)
    out["obstacle"] = _colorize(mortar.float(), (120, 85, 60), (210, 205, 195))
    for name, img in out.items():
        out[name] = _finish(img, _smooth_noise((h, w), (2, 12), gen), 0.35)
    return out


def _floor_texture(h: int, w: int, gen: torch.Generator) -> torch.Tensor:
    rows = torch.arange(h, dtype=torch.float32)[:, None].expand(h, w)
    cols = torch.arange(w, dtype=torch.float32)[None, :].expand(h, w)
    grout = ((rows % 20) < 1) | ((cols % 20) < 1)
    img = _colorize(grout.float(), (170, 150, 120), (90, 80, 70))
    return _finish(img, _smooth_noise((h, w), (6, 9), gen), 0.3)


def _backdrop_texture(h: int, w: int, gen: torch.Generator) -> torch.Tensor:
    """Sky rows (top row first, down to the horizon) x azimuth columns (0 = east, CCW).

    A mountain skyline of random height and a few coloured towers at fixed azimuths make the
    backdrop a compass: a view above the walls tells the absolute heading.
    """
    elev = torch.linspace(1.0, 0.0, h)[:, None].expand(h, w)  # 1 at the top row, 0 at the horizon
    az = torch.arange(w, dtype=torch.float32) / w * 2 * math.pi
    sky = _colorize(elev, (200, 220, 245), (60, 110, 200))
    ridge = 0.35 + 0.25 * _smooth_noise((1, w), (1, 10), gen)[0] + 0.1 * torch.sin(3 * az)
    mountain = elev < ridge[None, :]
    shade = _colorize(elev / ridge.clamp(min=1e-3), (60, 70, 60), (120, 130, 110))
    img = torch.where(mountain[..., None], shade, sky)
    towers = [
        (0.3, (230, 40, 40)),
        (1.9, (250, 220, 30)),
        (3.4, (30, 200, 200)),
        (4.9, (240, 240, 240)),
    ]
    for center, color in towers:
        dist = torch.remainder(az - center + math.pi, 2 * math.pi) - math.pi
        column = dist.abs() < 0.09
        tower = column[None, :] & (elev < 0.85)
        img = torch.where(tower[..., None], torch.tensor(color, dtype=torch.float32), img)
    return img.clamp(0, 255).to(torch.uint8)


@dataclass
class TextureAtlas:
    """All textures in one flat ``[N, 3]`` uint8 table, so that a frame is one gather.

    ``offsets[name]`` is the index of a texture's first texel, ``shapes[name]`` its (rows, cols);
    texel (r, c) of a texture sits at ``offsets[name] + r * cols + c``.
    """

    table: torch.Tensor
    offsets: dict[str, int]
    shapes: dict[str, tuple[int, int]]
    images: dict[str, torch.Tensor]

    def to(self, device: torch.device | str) -> TextureAtlas:
        return TextureAtlas(self.table.to(device), self.offsets, self.shapes, self.images)


def _landmarks(
    images: dict[str, torch.Tensor], amount: float, gen: torch.Generator
) -> dict[str, torch.Tensor]:
    """Colour each wall texture by a smooth, non-periodic modulation along its columns (patches of
    ~60 texels, ~9 units at 6.4 texels per unit): the place along a wall becomes visible. Without
    it the south wall's bands do not change along the wall at all and the north wall's
    checkerboard repeats every 5 units, so views tell ``y`` far better than ``x``."""
    out = {}
    for name, img in images.items():
        h, w = img.shape[:2]
        mod = torch.stack([_smooth_noise((1, w), (1, 9), gen)[0] for _ in range(3)], -1)  # [w, 3]
        out[name] = (img.float() * (1 + amount * mod[None])).clamp(0, 255).to(torch.uint8)
    return out


def make_textures(
    seed: int = 0,
    wall_shape: tuple[int, int] = (64, 512),
    floor_shape: tuple[int, int] = (160, 240),
    backdrop_shape: tuple[int, int] = (20, 720),
    wall_landmarks: float = 0.0,
) -> TextureAtlas:
    """Generate the world's textures deterministically from ``seed`` (with ``wall_landmarks``
    > 0: plus colour patches along the walls and obstacles, :func:`_landmarks`)."""
    if wall_landmarks < 0:
        raise ValueError(f"wall_landmarks must be >= 0, got {wall_landmarks}")
    gen = torch.Generator().manual_seed(int(seed))
    images = _wall_textures(*wall_shape, gen)
    if wall_landmarks > 0:  # its own generator: the other textures stay as they were
        images = _landmarks(images, wall_landmarks, torch.Generator().manual_seed(int(seed) + 1))
    images["floor"] = _floor_texture(*floor_shape, gen)
    images["backdrop"] = _backdrop_texture(*backdrop_shape, gen)
    offsets, shapes, parts, start = {}, {}, [], 0
    for name, img in images.items():
        offsets[name] = start
        shapes[name] = (img.shape[0], img.shape[1])
        parts.append(img.reshape(-1, 3))
        start += parts[-1].shape[0]
    return TextureAtlas(torch.cat(parts), offsets, shapes, images)
