"""``vom-volume``'s term on the GPU (``occlusion/volume_field.py``, step 4).

Steps 1-3 (the extinction fields, the distance to the outside, the box filters) run on the
CPU once per volume, transfer function and radius, as for the numba term
(``volume_field.term_inputs``); their tables become 3D textures here, uploaded once and kept
while the same arrays come back. Each re-shade is then one dispatch over the depth, id and
normal buffers the cast left on the GPU: at most ``2 TRACE_STEPS`` lookups of the distance
and ``len(NESTED)`` of the boxes a pixel, each eight texel fetches interpolated by hand as
on the CPU (the texture unit's 8-bit weights moved a trace step's exit on 1-2% of a real
scan's pixels), in float32: within about 1e-5 of the CPU's float64 term.

The result is the darkening ``factor * term ** power`` in an R32F image that the effects
pass reads in place of eq. 6-7 (``effects.comp.glsl``, ``GIVEN_DARK``).
"""

from __future__ import annotations

import weakref

import numpy as np

from ..camera import ViewGeometry
from ..occlusion.volume_field import DIST_UNIT_MM, NESTED, VolumeSource, term_inputs, unbricked
from .context import shader_source
from .effects import selection_table, small_buffer
from .raycast import set_uniform, vec3

LOCAL = 16  # volume_term.comp.glsl's workgroup side
BOXES = 3  # the shader's box textures: one per nested box


def _rows(m: np.ndarray) -> list[tuple[float, ...]]:
    return [tuple(float(v) for v in row) for row in np.asarray(m, dtype=np.float64)]


def _cells(shape: tuple[int, int, int]) -> tuple[float, float, float]:
    """(z, y, x) cells -> the shader's (x, y, z)."""
    gz, gy, gx = shape
    return (float(gx), float(gy), float(gz))


class VolumeTermPass:
    """The program and the field textures of the GPU term (kept per table array)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._program = None
        self._textures: dict[str, tuple] = {}  # role -> (weakref to the table, textures)
        self._small: dict = {}

    def _field_textures(self, role: str, table: np.ndarray, shape, dtype: str):
        """One 3D texture per grid of the bricked ``table`` (made when a different table
        comes), read with ``texelFetch``."""
        import moderngl

        kept = self._textures.get(role)
        if kept is not None and kept[0]() is table:
            return kept[1]
        if kept is not None:
            for tex in kept[1]:
                tex.release()
        plain = unbricked(table, shape)
        textures = []
        for grid in plain:
            nz, ny, nx = grid.shape
            tex = self.ctx.texture3d((nx, ny, nz), 1, np.ascontiguousarray(grid).tobytes(),
                                     dtype=dtype)  # fmt: skip
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False
            textures.append(tex)
        self._textures[role] = (weakref.ref(table), textures)
        return textures

    def _buffer(self, role: str, data: np.ndarray):
        return small_buffer(self.ctx, self._small, role, data)

    def run(
        self, depth, ids, normal, out, geometry: ViewGeometry, source: VolumeSource,
        radius_mm: float, structures: tuple[int, ...] | None, factor: float, power: float,
    ) -> None:  # fmt: skip
        """Write ``factor * term ** power`` of every selected pixel (0 elsewhere) into
        ``out`` (an R32F texture of the buffers' size)."""
        if len(NESTED) != BOXES:
            raise ValueError(f"volume_term.comp.glsl reads {BOXES} nested boxes, not {len(NESTED)}")
        t = term_inputs(geometry, source, radius_mm)
        (dist,) = self._field_textures("dist", t.dist, t.dist_shape, "f1")
        boxes = self._field_textures("boxes", t.grids, t.grid_shape, "f4")
        if self._program is None:
            self._program = self.ctx.compute_shader(shader_source("volume_term.comp.glsl"))
        prog = self._program
        width, height = depth.size
        sel = selection_table(structures)
        self._buffer("sel", sel).bind_to_storage_buffer(5)
        axes = np.concatenate([geometry.xs, geometry.ys]).astype(np.float32)
        self._buffer("axes", axes).bind_to_storage_buffer(7)
        depth.bind_to_image(1, read=True, write=False)
        ids.bind_to_image(2, read=True, write=False)
        normal.bind_to_image(3, read=True, write=False)
        out.bind_to_image(4, read=False, write=True)
        for unit, tex in enumerate((dist, *boxes)):
            tex.use(location=unit)
        to_world = np.asarray(geometry.to_world, dtype=np.float64)[:, :3]
        values = {
            "u_dist": 0, "u_box0": 1, "u_box1": 2, "u_box2": 3,
            "u_size": (width, height), "u_nsel": int(sel.shape[0]),
            "u_z_offset": float(geometry.z_offset_mm), "u_extent": float(geometry.extent_mm),
            "u_focal": float(geometry.focal_mm), "u_perspective": bool(geometry.perspective),
            "u_view_to_world": _rows(to_world),
            "u_march_view": _rows(t.march_view), "u_march_dir": _rows(t.march_dir),
            "u_dist_cells": _cells(t.dist_shape), "u_unit": float(DIST_UNIT_MM),
            "u_box_view": _rows(t.box_view), "u_box_dir": _rows(t.box_dir),
            "u_box_cells": _cells(t.grid_shape), "u_block_mm": vec3(t.block_mm),
            "u_halves": vec3(t.halves), "u_weights": vec3(t.weights),
            "u_steps": int(t.steps), "u_tolerance": float(t.tolerance),
            "u_max_push": float(t.max_push), "u_reach": float(t.reach),
            "u_radius": float(t.radius), "u_factor": float(factor), "u_power": float(power),
        }  # fmt: skip
        for name, value in values.items():
            set_uniform(prog, name, value)
        prog.run(-(-width // LOCAL), -(-height // LOCAL), 1)
        self.ctx.memory_barrier()
