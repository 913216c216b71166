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
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import torch

from navhrl.envs.textures import MATERIALS, TextureAtlas, make_textures
from navhrl.envs.world import World

__all__ = ["PanoramaRenderer"]


def _check_camera(
    world: World,
    camera_height: float,
    width: int,
    height: int,
    fov_h: float,
    fov_v: float,
    chunk: int,
    pixel_chunk: int | None,
) -> None:
    if not 0 < camera_height < world.wall_height:
        raise ValueError(
            f"camera_height must be in (0, wall_height={world.wall_height}), got {camera_height}"
        )
    if width < 1 or height < 2:
        raise ValueError(f"panorama size must be at least 1 x 2, got {width} x {height}")
    if not (0 < fov_h <= 360 and 0 < fov_v < 180):
        raise ValueError(f"fields of view must be in (0, 360] and (0, 180), got {fov_h}, {fov_v}")
    if chunk < 1 or (pixel_chunk is not None and pixel_chunk < 1):
        raise ValueError(f"chunk sizes must be >= 1, got {chunk}, {pixel_chunk}")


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
        wall_landmarks: strength of the colour patches along the walls (0: none; see
            :func:`navhrl.envs.textures.make_textures`).
        chunk: robots ray-cast per pass (bounds the ``[segments, chunk, W]`` temporaries).
        pixel_chunk: robots textured per pass; small enough for the per-pixel buffers to stay in
            the CPU's L2 cache between the ~30 passes over them. Default: 16 per torch thread
            (each core works on its share of every pass).

    :meth:`render` reuses per-renderer buffers: one renderer must not render from two threads
    at once.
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
        wall_landmarks: float = 0.0,
        chunk: int = 64,
        pixel_chunk: int | None = None,
    ) -> None:
        _check_camera(world, camera_height, width, height, fov_h, fov_v, chunk, pixel_chunk)
        self.world = world
        self.device = dev = world.device
        self.camera_height = float(camera_height)
        self.width, self.height = int(width), int(height)
        self.fov_h, self.fov_v = float(fov_h), float(fov_v)
        self.texels_per_unit = float(texels_per_unit)
        self.floor_texels_per_unit = float(floor_texels_per_unit)
        self.chunk, self.pixel_chunk = int(chunk), pixel_chunk
        x0, y0, x1, y1 = world.bounds
        floor_shape = (
            math.ceil((y1 - y0) * floor_texels_per_unit),
            math.ceil((x1 - x0) * floor_texels_per_unit),
        )
        self.atlas: TextureAtlas = make_textures(
            texture_seed, floor_shape=floor_shape, wall_landmarks=wall_landmarks
        ).to(dev)
        self._packed: tuple[torch.Tensor, int, torch.Tensor] | None = None
        self._camera_tables()
        self._segment_tables()
        self._workspace: _Workspace | None = None

    def _camera_tables(self) -> None:
        """Per column its azimuth, per row its elevation's tangent; the sky rows' backdrop
        rows, and the tables that map a hit distance to wall and floor texture rows."""
        dev, world = self.device, self.world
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
        tex_h, tex_w = self._wall_shape = self.atlas.shapes[MATERIALS[0]]
        for m in MATERIALS:
            if self.atlas.shapes[m] != self._wall_shape:
                raise ValueError("all wall and obstacle textures must share one shape")
        # backdrop index of each sky row without the azimuth column, [1, n_top, 1]
        self._sky_base = sky_base.float().to(dev)[None, :, None]
        floor_dist = (self.camera_height / (-bottom)).float().to(dev)
        # wall texture row of a hit at distance d: (wall_height - z) * tex_h / wall_height with
        # z = camera_height + d * tan_r, i.e. row_at_zero + d * row_slope
        hw = world.wall_height
        slope = (-tan_rows * tex_h / hw).float().to(dev)
        self._row_at_zero = float(torch.tensor((hw - self.camera_height) * tex_h / hw))
        # [rows, 2] tables of 1 and the per-row factor: wall row and floor texel coordinates are
        # table @ [offset; per-column value] (see _affine_rows)
        self._wall_rows = torch.stack([torch.ones_like(slope), slope], 1)  # [H, 2]
        self._floor_rows = torch.stack([torch.ones_like(floor_dist), floor_dist], 1)  # [Hb, 2]

    def _segment_tables(self) -> None:
        """The world's wall segments as the ray caster reads them."""
        dev, world = self.device, self.world
        offsets = [self.atlas.offsets[m] for m in MATERIALS]
        material_offset = torch.tensor(offsets, dtype=torch.float32, device=dev)
        v, q = world.seg_vec, world.seg_start
        # per segment [7, S]: ex, ey, sx, sy, length, texture u offset, atlas offset of material
        self._seg_table = torch.stack(
            [v[:, 0], v[:, 1], q[:, 0], q[:, 1], world.seg_length, world.seg_u_offset,
             material_offset[world.seg_material]]
        )  # fmt: skip
        self._seg_cols = [c[:, None] for c in (v[:, 0], v[:, 1], q[:, 0], q[:, 1])]  # [S, 1]
        # argmax by bit pattern: the low bits of a float32 score carry the segment index
        self._id_bits = max(1, (world.n_segments - 1).bit_length())
        self._seg_ids = torch.arange(world.n_segments, dtype=torch.int32, device=dev)[:, None, None]
        self._floor_origin = torch.tensor(world.bounds[:2], dtype=torch.float32, device=dev)

    def cast(self, pos: torch.Tensor, heading: torch.Tensor) -> dict[str, torch.Tensor]:
        """Intersect every column's ray with every segment.

        Returns ``distance`` (along the ray, ``inf`` where nothing is hit), ``segment`` index,
        ``u`` (position along the segment in world units) and ``angle`` (absolute ray angle),
        each ``[B, W]``; column 0 is the far left.
        """
        angle, _, dist, seg, u, _ = self._cast(pos, heading)
        return {"distance": dist, "segment": seg.long(), "u": u, "angle": angle}

    def _cast(self, pos: torch.Tensor, heading: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Per column ``[B, W]``: angle, direction ``(dx, dy)``, distance, segment (int32), u,
        and the hit segments' columns of the segment table, ``[7, B, W]``."""
        angle = heading[:, None] + self.column_angles  # [B, W]
        dx, dy = torch.cos(angle), torch.sin(angle)
        best = self._nearest_segment(pos, dx, dy)
        seg = best.bitwise_and((1 << self._id_bits) - 1)
        hit_seg = self._seg_table.index_select(1, seg.view(-1)).view(-1, *seg.shape)
        ex, ey, sx, sy, length = hit_seg[:5]
        # p + t d = q0 + s e  =>  t = cross(q, e) / cross(d, e),  s = cross(q, d) / cross(d, e)
        qx, qy = sx - pos[:, :1], sy - pos[:, 1:]
        inv = 1.0 / (dx * ey - dy * ex)
        dist = (qx * ey - qy * ex) * inv
        s = (qx * dy - qy * dx) * inv
        hit = best > (1 << self._id_bits)  # a score above the smallest float32 values
        if not bool(hit.all()):
            dist, s = dist.masked_fill(~hit, float("inf")), s.masked_fill(~hit, 0.0)
        return angle, (dx, dy), dist, seg, s.clamp_(0, 1) * length, hit_seg

    def _nearest_segment(
        self, pos: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor
    ) -> torch.Tensor:
        """Per column ``[B, W]``: int32 bits of the best score, low bits = segment index.

        The score is the inverse distance ``1 / t = cross(d, e) / cross(q, e)`` (no per-ray
        division; negative behind the robot) minus a large penalty where the ray passes beside
        the segment (both end points on one side: ``cross(q0, d) * cross(q1, d) > 0``). A
        positive float32 orders like its int32 bits, so ``amax`` of the bits with the index in
        the low bits is an argmax (~35x faster than ``max(0)`` with indices on the CPU).
        """
        ex, ey, sx, sy = self._seg_cols  # [S, 1]
        qx, qy = sx - pos[:, 0], sy - pos[:, 1]  # [S, B]: segment start relative to the robot
        t_num = qx * ey - qy * ex
        inv_t = t_num / (t_num * t_num + 1e-12)  # 0 for robots on a segment's line (edge-on)
        den, side, other = self._buffers().segment_buffers(len(pos))  # [S, B, W] each
        torch.mul(dx, ey[:, :, None], out=den).addcmul_(dy, ex[:, :, None], value=-1)
        torch.mul(dy, qx[:, :, None], out=side).addcmul_(dx, qy[:, :, None], value=-1)
        miss = side.mul_(torch.sub(side, den, out=other)).clamp_(min=0)
        score = den.mul_(inv_t[:, :, None]).add_(miss, alpha=-1e12)
        bits = score.view(torch.int32).bitwise_and_(-(1 << self._id_bits))
        return bits.bitwise_or_(self._seg_ids).amax(0)

    def _columns(self, pos: torch.Tensor, heading: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Per-column texturing inputs of a chunk of robots.

        Returns ``cols [B, 3, W]``: wall texel column (flat atlas index of its texture row 0),
        wall column minus backdrop column, floor texture offset minus the wall column of the
        bottom texture row; ``wall [B, 2, W]``: row at zero distance, wall distance; ``floor
        [B, 2, 2W]``: the robot's floor texel coordinates x | y and the ray direction in floor
        texels x | y (the right-hand sides of :meth:`_affine_rows`).
        """
        angle, (dx, dy), dist, _, u, hit_seg = self._cast(pos, heading)
        tex_h, tex_w = self._wall_shape
        u_tex = (u + hit_seg[5]) * self.texels_per_unit
        wall_col = hit_seg[6] + _modulo(u_tex.floor_(), tex_w)
        sky_w = self.atlas.shapes["backdrop"][1]
        az = _modulo((angle * (sky_w / (2 * math.pi))).floor_(), sky_w)
        wall_last = wall_col + (tex_h - 1) * tex_w
        scale = self.floor_texels_per_unit
        cols = torch.stack([wall_col, wall_col - az, self.atlas.offsets["floor"] - wall_last], 1)
        wall = torch.stack([torch.full_like(dist, self._row_at_zero), dist], 1)
        origin = ((pos - self._floor_origin) * scale)[:, :, None].expand(-1, -1, self.width)
        floor = torch.stack([origin.flatten(1), torch.cat([dx, dy], 1) * scale], 1)
        return cols, wall, floor

    def _index_chunks(
        self, pos: torch.Tensor, heading: torch.Tensor
    ) -> Iterator[tuple[int, torch.Tensor]]:
        """Yield ``(start, idx)``: the int32 texel index ``[n, H, W]`` of robots
        ``start:start + n``, in a reused buffer that the next step overwrites."""
        ws = self._buffers()
        for start in range(0, len(pos), self.chunk):
            cols = self._columns(
                pos[start : start + self.chunk], heading[start : start + self.chunk]
            )
            for sub in range(0, len(cols[0]), ws.pixel_chunk):
                part = slice(sub, sub + ws.pixel_chunk)
                idx = ws.index(len(cols[0][part]))
                self._fill_rows(idx, *(c[part] for c in cols), ws=ws)
                yield start + sub, idx

    def texel_index(self, pos: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        """Flat atlas index of every pixel, ``[B, H, W]`` int32 (column 0 = far left, row 0 =
        top).

        A pixel at row r of a column whose ray hits a wall at distance d sees height
        ``z = camera_height + d * tan(elevation_r)``: the wall where ``0 <= z <= wall_height``,
        the backdrop above, the floor below (at distance ``camera_height / -tan(elevation_r)``).
        """
        out = torch.empty((len(pos), self.height, self.width), dtype=torch.int32, device=pos.device)
        for start, idx in self._index_chunks(pos, heading):
            out[start : start + len(idx)] = idx
        return out

    def _fill_rows(
        self,
        idx: torch.Tensor,
        cols: torch.Tensor,
        wall: torch.Tensor,
        floor: torch.Tensor,
        ws: _Workspace,
    ) -> None:
        """Write the texel index ``[n, H, W]`` of ``n`` robots from their :meth:`_columns`.

        Per pixel only float arithmetic on per-row tables and per-column values, in place in the
        workspace: no masks, no fresh temporaries.
        """
        n, nt, w = len(idx), self.n_top, self.width
        k, f, a, b = ws.rows(n)  # [n, H, W], [n, H - nt, 2W], 2 x [n, max(nt, H - nt), W]
        # wall texture row (float, unclamped): < 0 above the wall, >= tex_h below it
        _affine_rows(self._wall_rows, wall, k).floor_()
        # floor texel coordinates x | y of the point at distance fd(row) along the ray
        _affine_rows(self._floor_rows, floor, f).trunc_()
        wall_col, wall_minus_az, floor_minus_wall = cols[:, :, None].unbind(1)  # [n, 1, W] each
        self._fill_top(idx[:, :nt], k[:, :nt], wall_col, wall_minus_az, a[:, :nt], b[:, :nt])
        self._fill_bottom(
            idx[:, nt:],
            k[:, nt:],
            wall_col,
            floor_minus_wall,
            f[..., :w],
            f[..., w:],
            a[:, : self.height - nt],
        )

    def _fill_top(
        self,
        idx: torch.Tensor,
        k: torch.Tensor,
        wall_col: torch.Tensor,
        wall_minus_az: torch.Tensor,
        sky: torch.Tensor,
        out: torch.Tensor,
    ) -> None:
        """Rows above the horizon: the wall, or the backdrop where the wall row ``k`` is < 0."""
        torch.clamp(k, -1, 0, out=sky)  # -1 on the backdrop, 0 on the wall
        k.clamp_(min=0)  # wall texture row (0 on the backdrop)
        # wall_col + k * tex_w, plus (backdrop index - wall_col) on the backdrop
        torch.sub(wall_minus_az, self._sky_base, out=out).mul_(sky)
        idx.copy_(out.add_(k, alpha=self._wall_shape[1]).add_(wall_col))

    def _fill_bottom(
        self,
        idx: torch.Tensor,
        k: torch.Tensor,
        wall_col: torch.Tensor,
        floor_minus_wall: torch.Tensor,
        fx: torch.Tensor,
        fy: torch.Tensor,
        floor: torch.Tensor,
    ) -> None:
        """Rows below the horizon: the wall, or the floor where the wall row ``k`` is >= tex_h.

        ``fx``, ``fy``: the floor texel coordinates; wall pixels hold finite garbage there,
        multiplied by 0.
        """
        tex_h, tex_w = self._wall_shape
        last = tex_h - 1
        torch.clamp(k, last, tex_h, out=floor).sub_(last)  # 1 on the floor, 0 on the wall
        k.clamp_(max=last)  # wall texture row (the last one on the floor)
        fx.add_(fy, alpha=self.atlas.shapes["floor"][1]).add_(floor_minus_wall).mul_(floor)
        idx.copy_(fx.add_(k, alpha=tex_w).add_(wall_col))

    def _buffers(self) -> _Workspace:
        """The renderer's reusable buffers (so :meth:`render` is not re-entrant)."""
        ws = self._workspace
        pixel_chunk = self.pixel_chunk or 16 * torch.get_num_threads()
        if ws is None or (ws.chunk, ws.pixel_chunk) != (self.chunk, pixel_chunk):
            self._workspace = ws = _Workspace(self, pixel_chunk)
        return ws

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
        free = self.world.clearance(pos) > 0
        if not bool(free.all()):
            bad = pos[~free][:4].tolist()
            raise ValueError(
                f"cannot render from outside the arena, inside an obstacle or on a wall: {bad}"
            )
        out = torch.empty(
            (len(pos), self.height, self.width, 3), dtype=torch.uint8, device=pos.device
        )
        packed, ws = self._packed_table(), self._buffers()
        for start, idx in self._index_chunks(pos, heading):
            frames, flat = out[start : start + len(idx)], idx.view(-1)
            if packed is None:
                torch.index_select(self.atlas.table, 0, flat, out=frames.view(-1, 3))
                continue
            picked = torch.index_select(packed, 0, flat, out=ws.words(flat.numel()))
            rows = len(frames) * self.height
            cv2.cvtColor(
                picked.numpy().view("uint8").reshape(rows, self.width, 4),
                cv2.COLOR_RGBA2RGB,
                dst=frames.numpy().reshape(rows, self.width, 3),
            )
        return out


def _affine_rows(table: torch.Tensor, rhs: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``out[b, r, j] = rhs[b, 0, j] + table[r, 1] * rhs[b, 1, j]`` with ``table[:, 0] = 1``.

    A matrix product ``table [R, 2] @ rhs [B, 2, J]`` accumulates with fused multiply-adds in
    this order: the one rounding of ``torch.addcmul(offset, value, factor)`` that the renderer
    used before, bit for bit, and 3x faster than that broadcasting addcmul (a scalar loop). With
    reduced-precision float32 matrix products enabled (TF32, bf16) it falls back to addcmul.
    """
    exact = torch.get_float32_matmul_precision() == "highest" and not (
        out.is_cuda and torch.backends.cuda.matmul.allow_tf32
    )
    if exact:
        return torch.matmul(table, rhs, out=out)
    return torch.addcmul(rhs[:, :1], rhs[:, 1:], table[None, :, 1:], out=out)


def _modulo(x: torch.Tensor, n: int) -> torch.Tensor:
    """``x mod n`` in ``[0, n)`` for integer-valued floats (2x faster than torch.remainder)."""
    return torch.sub(x, torch.div(x, n, rounding_mode="floor"), alpha=n)


class _Workspace:
    """Flat buffers of a renderer, reused by every chunk of every call (views of their heads).

    Fresh temporaries per operation cost more than the arithmetic on them (allocation, page
    faults, cache misses); reused ones stay in the L2 cache between the passes of a chunk.
    """

    def __init__(self, renderer: PanoramaRenderer, pixel_chunk: int) -> None:
        self.chunk, self.pixel_chunk = renderer.chunk, pixel_chunk
        self.height, self.width = renderer.height, renderer.width
        self.n_segments = renderer.world.n_segments
        pixels = self.pixel_chunk * self.height * self.width
        self.n_top = renderer.n_top
        f32 = {"dtype": torch.float32, "device": renderer.device}
        self._rows = [torch.empty(pixels, **f32) for _ in range(4)]
        self._segments = [
            torch.empty(self.n_segments * self.chunk * self.width, **f32) for _ in range(3)
        ]
        self._index = torch.empty(pixels, dtype=torch.int32, device=renderer.device)
        self._words = torch.empty(pixels, dtype=torch.int32, device=renderer.device)
        self._views: dict[tuple, Any] = {}

    def rows(self, batch: int) -> list[torch.Tensor]:
        """Float32 buffers ``[batch, H, W]``, ``[batch, H - n_top, 2 W]`` and two ``[batch,
        max(n_top, H - n_top), W]``."""
        h, w, nb = self.height, self.width, self.height - self.n_top
        half = max(self.n_top, nb)
        shapes = [(batch, h, w), (batch, nb, 2 * w), (batch, half, w), (batch, half, w)]
        return self._cached(("rows", batch), lambda: [
            b[: math.prod(shape)].view(shape) for b, shape in zip(self._rows, shapes, strict=True)
        ])  # fmt: skip

    def segment_buffers(self, batch: int) -> list[torch.Tensor]:
        """Three float32 buffers ``[S, batch, W]`` (fresh ones for more than ``chunk`` robots,
        from a direct :meth:`PanoramaRenderer.cast` call)."""
        shape = (self.n_segments, batch, self.width)
        if batch > self.chunk:
            return [torch.empty(shape, dtype=b.dtype, device=b.device) for b in self._segments]
        return self._cached(
            ("segments", batch), lambda: [b[: math.prod(shape)].view(shape) for b in self._segments]
        )

    def index(self, batch: int) -> torch.Tensor:
        """The int32 texel-index buffer ``[batch, H, W]``."""
        shape = (batch, self.height, self.width)
        return self._cached(("index", batch), lambda: self._index[: math.prod(shape)].view(shape))

    def words(self, n: int) -> torch.Tensor:
        """The int32 gather buffer, first ``n`` elements."""
        return self._cached(("words", n), lambda: self._words[:n])

    def _cached(self, key: tuple, make: Callable[[], Any]) -> Any:
        """Views by shape, made once: slicing and viewing cost ~1 us per tensor and call."""
        if key not in self._views:
            self._views[key] = make()
        return self._views[key]
