"""Batched panoramic ray-casting renderer in torch (RatLab's camera, Section 5.1 / Figure 4).

The camera sees a ``height x width`` RGB panorama (default 40 x 320): one column per degree of a
320 degree horizontal field of view. Each column is a 1-pixel-wide perspective camera looking
along its own ray, with a ``fov_v`` (40 degree) vertical field of view, so rows are spaced
uniformly in ``tan(elevation)``.

Orientation: column 0 is the robot's far **left** (heading + 160 degrees, counter-clockwise),
the centre columns look straight ahead, the last column is its far right (heading - 160 degrees);
row 0 is the top. Turning left by k degrees therefore shifts the image k columns to the right.
"""

from __future__ import annotations

import math

import cv2
import torch

from navhrl.envs.textures import MATERIALS, TextureAtlas, make_textures
from navhrl.envs.world import World

__all__ = ["PanoramaRenderer"]


class PanoramaRenderer:
    """Render panoramas for a batch of poses.

    Args:
        world: the geometry to render.
        camera_height: eye height above the floor (RatLab: 3).
        width, height: panorama size in pixels (320 x 40).
        fov_h, fov_v: horizontal and vertical field of view in degrees (320, 40).
        texture_seed: seed of the procedural textures.
        texels_per_unit: wall texture resolution in texels per world unit.
        floor_texels_per_unit: floor texture resolution in texels per world unit.
        chunk: robots rendered per pass (bounds temporary memory; 64 is fastest on CPU).
    """

    def __init__(
        self,
        world: World,
        camera_height: float = 3.0,
        width: int = 320,
        height: int = 40,
        fov_h: float = 320.0,
        fov_v: float = 40.0,
        texture_seed: int = 0,
        texels_per_unit: float = 6.4,
        floor_texels_per_unit: float = 4.0,
        chunk: int = 64,
    ) -> None:
        if not 0 < camera_height < world.wall_height:
            raise ValueError(
                f"camera_height must be in (0, wall_height={world.wall_height}), "
                f"got {camera_height}"
            )
        if width < 1 or height < 2:
            raise ValueError(f"panorama size must be at least 1 x 2, got {width} x {height}")
        if not (0 < fov_h <= 360 and 0 < fov_v < 180):
            raise ValueError(
                f"fields of view must be in (0, 360] and (0, 180), got {fov_h}, {fov_v}"
            )
        self.world = world
        self.device = dev = world.device
        self.camera_height = float(camera_height)
        self.width, self.height = int(width), int(height)
        self.fov_h, self.fov_v = float(fov_h), float(fov_v)
        self.texels_per_unit = float(texels_per_unit)
        self.floor_texels_per_unit = float(floor_texels_per_unit)
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.chunk = int(chunk)
        x0, y0, x1, y1 = world.bounds
        floor_shape = (
            math.ceil((y1 - y0) * floor_texels_per_unit),
            math.ceil((x1 - x0) * floor_texels_per_unit),
        )
        self.atlas: TextureAtlas = make_textures(texture_seed, floor_shape=floor_shape).to(dev)
        self._packed: tuple[torch.Tensor, int, torch.Tensor] | None = None
        dev = self.device
        # column j looks at heading + fov_h/2 - (j + 0.5) * fov_h / width  (left to right)
        step = self.fov_h / self.width
        rel_deg = self.fov_h / 2 - (torch.arange(self.width, dtype=torch.float64) + 0.5) * step
        self.column_angles = torch.deg2rad(rel_deg).float().to(dev)  # [W]
        # row r: tan(elevation) = tan(fov_v/2) * (1 - (2r + 1) / H)
        rows = torch.arange(self.height, dtype=torch.float64)
        tan_rows = math.tan(math.radians(self.fov_v / 2)) * (1 - (2 * rows + 1) / self.height)
        self.row_tan = tan_rows.float().to(dev)  # [H]
        self.n_top = int((tan_rows >= 0).sum())  # rows at or above the horizon
        top, bottom = tan_rows[: self.n_top], tan_rows[self.n_top :]
        # sky rows: elevation mapped linearly onto the backdrop's rows (top row = highest)
        sky_h, sky_w = self.atlas.shapes["backdrop"]
        elev = torch.rad2deg(torch.atan(top)) / (self.fov_v / 2)
        sky_row = ((1 - elev) * sky_h).floor().clamp(0, sky_h - 1)
        sky_base = self.atlas.offsets["backdrop"] + sky_row * sky_w
        self._sky_base = sky_base.float().to(dev)[None, :, None]  # [1, Ht, 1]
        self._fd = (self.camera_height / (-bottom)).float().to(dev)[None, :, None]  # [1, Hb, 1]
        # wall texture row of a hit at distance d: (wall_height - z) * tex_h / wall_height with
        # z = camera_height + d * tan_r, i.e. row_at_zero + d * row_slope
        tex_h = self.atlas.shapes[MATERIALS[0]][0]
        hw = world.wall_height
        self._row_at_zero = torch.tensor((hw - self.camera_height) * tex_h / hw, device=dev)
        self._row_slope = (-tan_rows * tex_h / hw).float().to(dev)[None, :, None]  # [1, H, 1]
        offsets = torch.tensor(
            [self.atlas.offsets[m] for m in MATERIALS], dtype=torch.float32, device=dev
        )
        self._seg_offset = offsets[world.seg_material]  # [S]
        v, q = world.seg_vec, world.seg_start
        self._seg_cols = [c[:, None, None] for c in (v[:, 0], v[:, 1], q[:, 0], q[:, 1])]
        self._wall_shape = self.atlas.shapes[MATERIALS[0]]
        for m in MATERIALS:
            if self.atlas.shapes[m] != self._wall_shape:
                raise ValueError("all wall and obstacle textures must share one shape")

    def cast(self, pos: torch.Tensor, heading: torch.Tensor) -> dict[str, torch.Tensor]:
        """Intersect every column's ray with every segment.

        Returns ``distance`` (along the ray, ``inf`` where nothing is hit), ``segment`` index,
        ``u`` (position along the segment in world units) and ``angle`` (absolute ray angle),
        each ``[B, W]``.
        """
        w = self.world
        angle = heading[:, None] + self.column_angles  # [B, W]
        dx, dy = torch.cos(angle), torch.sin(angle)  # [B, W]
        # segment-major layout [S, B, W]: long contiguous rows vectorise better than a short S
        ex, ey, sx, sy = self._seg_cols  # [S, 1, 1] each
        qx = sx - pos[:, 0, None]  # [S, B, 1]
        qy = sy - pos[:, 1, None]
        # p + t d = q0 + s e  =>  t = cross(q, e) / cross(d, e),  s = cross(q, d) / cross(d, e)
        inv = 1.0 / (dx * ey - dy * ex)  # +-inf for parallel rays, which then never hit
        t = (qx * ey - qy * ex) * inv
        s = (qx * dy - qy * dx) * inv
        # a miss (t <= 0, s outside [0, 1], parallel) gets a huge penalty instead of a mask:
        # arithmetic on floats is several times faster than boolean masks on the CPU
        # relu(-s) + relu(s - 1) = relu(|s - 1/2| - 1/2), computed in place
        miss = (s - 0.5).abs_().sub_(0.5).clamp_(min=0).add_((1e-6 - t).clamp_(min=0))
        t_eff = torch.nan_to_num_(miss.mul_(1e12).add_(t), nan=float("inf"), posinf=float("inf"))
        dist, seg = t_eff.min(0)
        dist = torch.where(dist > 1e11, torch.full_like(dist, float("inf")), dist)
        s_hit = s.gather(0, seg[None])[0].clamp_(0, 1)
        u = s_hit * w.seg_length[seg]
        return {"distance": dist, "segment": seg, "u": u, "angle": angle}

    def texel_index(self, pos: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Flat atlas index of every pixel, ``[B, H, W]`` (float32 holding exact integers).

        A pixel at row r of a column whose ray hits a wall at distance d sees height
        ``z = camera_height + d * tan(elevation_r)``: the wall where ``0 <= z <= wall_height``,
        the backdrop above, the floor below (at distance ``camera_height / -tan(elevation_r)``).
        """
        hit = self.cast(pos, heading)
        dist, seg, angle = hit["distance"], hit["segment"], hit["angle"]
        tex_h, tex_w = self._wall_shape
        nt = self.n_top
        u = (hit["u"] + self.world.seg_u_offset[seg]) * self.texels_per_unit
        wall_col = (self._seg_offset[seg] + torch.remainder(u.floor(), tex_w))[:, None, :]
        # wall texture row (float, unclamped): < 0 above the wall, > tex_h below it
        row = torch.addcmul(self._row_at_zero, dist[:, None, :], self._row_slope)  # [B, H, W]
        sky_mask = (row[:, :nt] * -1e4).clamp_(0, 1)
        floor_mask = ((row[:, nt:] - tex_h) * 1e4).clamp_(0, 1)
        # in place from here on: fresh multi-MB temporaries cost more than the arithmetic
        idx = row.clamp_(0, tex_h - 1).trunc_().mul_(tex_w).add_(wall_col)
        # backdrop above the horizon
        sky_w = self.atlas.shapes["backdrop"][1]
        az = torch.remainder((angle * (sky_w / (2 * math.pi))).floor(), sky_w)[:, None, :]
        top = idx[:, :nt]
        top.addcmul_(sky_mask, (az + self._sky_base).sub_(top))
        # floor below the horizon
        fh, fw = self.atlas.shapes["floor"]
        scale = self.floor_texels_per_unit
        x0, y0 = self.world.bounds[:2]
        fx = (
            torch.addcmul(
                ((pos[:, 0] - x0) * scale)[:, None, None],
                torch.cos(angle)[:, None, :] * scale,
                self._fd,
            )
            .clamp_(0, fw - 1)
            .trunc_()
        )
        fy = (
            torch.addcmul(
                ((pos[:, 1] - y0) * scale)[:, None, None],
                torch.sin(angle)[:, None, :] * scale,
                self._fd,
            )
            .clamp_(0, fh - 1)
            .trunc_()
        )
        floor = fy.mul_(fw).add_(fx).add_(self.atlas.offsets["floor"])
        bottom = idx[:, nt:]
        bottom.addcmul_(floor_mask, floor.sub_(bottom))
        return idx

    @torch.no_grad()
    def _packed_table(self) -> torch.Tensor | None:
        """CPU: the atlas packed as one int32 per texel (R, G, B, 0), rebuilt when the table
        changes: a one-word gather per pixel, unpacked to RGB by OpenCV's SIMD converter (7x
        faster than gathering 3-byte rows). None on other devices."""
        table = self.atlas.table
        if table.device.type != "cpu":
            return None
        if (
            self._packed is None
            or self._packed[0] is not table
            or self._packed[1] != table._version
        ):
            rgbx = torch.cat([table, table.new_zeros(len(table), 1)], 1)
            self._packed = (table, table._version, rgbx.view(torch.int32).reshape(-1))
        return self._packed[2]

    def render(self, pos: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Panoramas ``[B, H, W, 3]`` uint8 for ``pos [B, 2]`` and ``heading [B]`` (radians)."""
        if pos.ndim != 2 or pos.shape[-1] != 2:
            raise ValueError(f"pos must have shape [B, 2], got {tuple(pos.shape)}")
        if heading.shape != pos.shape[:1]:
            raise ValueError(
                f"heading must have shape [B]={tuple(pos.shape[:1])}, got {tuple(heading.shape)}"
            )
        pos = pos.to(self.device, torch.float32)
        heading = heading.to(self.device, torch.float32)
        free = self.world.is_free(pos)
        if not bool(free.all()):
            bad = pos[~free][:4].tolist()
            raise ValueError(f"cannot render from outside the arena or inside an obstacle: {bad}")
        out = torch.empty(
            (len(pos), self.height, self.width, 3), dtype=torch.uint8, device=pos.device
        )
        # chunks of robots keep the per-pixel temporaries in cache (~25% faster at B = 256)
        packed, words = self._packed_table(), None
        for start in range(0, len(pos), self.chunk):
            idx = self.texel_index(
                pos[start : start + self.chunk], heading[start : start + self.chunk]
            )
            flat = idx.reshape(-1).to(torch.int32)
            frames = out[start : start + self.chunk]
            if packed is None:
                torch.index_select(self.atlas.table, 0, flat, out=frames.view(-1, 3))
                continue
            if words is None or words.numel() < flat.numel():
                words = torch.empty(flat.numel(), dtype=torch.int32)
            picked = torch.index_select(packed, 0, flat, out=words[: flat.numel()])
            rows = len(frames) * self.height
            cv2.cvtColor(
                picked.numpy().view("uint8").reshape(rows, self.width, 4),
                cv2.COLOR_RGBA2RGB,
                dst=frames.numpy().reshape(rows, self.width, 3),
            )
        return out
