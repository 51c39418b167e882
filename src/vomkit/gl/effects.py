"""The VOM on the GPU (steps 2-6 of docs/method.md): exact integer summed-area tables, then the
effects.

Precision: nearness ``d = 1 - z`` is quantized to 2^24 levels (``round(d * 2^24)``, error
<= 3e-8, below float32's own resolution of z near 1) and the tables accumulate unsigned
64-bit integers (two 32-bit words with carry), so every window sum is exact in integers,
whatever the image or window size; the one rounding is the final conversion of a window
sum to float32 (relative 6e-8). The mask table is exact. Per-structure halo colors use
three more tables of ``round(d * color * 2^24)``. A float32 table of a 512x512 map would
hold sums up to ~2.6e5 with a resolution of ~0.03, i.e. lose two of the three digits a
window average needs; this is the paper's long-integer approach.

Building the tables is two passes of a parallel prefix sum (rows, then columns; one
workgroup per line) and the effects one pass per pixel, so a change of any VOM parameter
re-runs three dispatches on buffers that never leave the GPU.
"""

from __future__ import annotations

import numpy as np

from ..params import Color, HaloParams, VicinityParams
from .context import shader_source
from .raycast import set_uniform, vec3

SCAN_GROUP = 256  # sat_scan.comp.glsl WG
EFFECTS_LOCAL = 16


def selection_table(structures: tuple[int, ...] | None) -> np.ndarray:
    """uint32 table by label id (1 = selected); empty means every foreground pixel."""
    if structures is None:
        return np.zeros(0, dtype=np.uint32)
    table = np.zeros(max(structures) + 1, dtype=np.uint32)
    table[list(structures)] = 1
    return table


def color_table(halo: HaloParams) -> np.ndarray:
    """(n, 4) float32 halo color by id; ids past the table take ``halo.color``."""
    top = max(halo.structure_colors, default=0)
    table = np.zeros((top + 1, 4), dtype=np.float32)
    table[:, :3] = halo.color
    for sid, c in halo.structure_colors.items():
        table[sid, :3] = c
    return table


def small_buffer(ctx, kept: dict, role: str, data: np.ndarray):
    """A small SSBO (a selection, color or axis table) kept in ``kept`` by role and rewritten
    in place while its size stays; never empty (GL needs one element)."""
    raw = np.ascontiguousarray(data).tobytes() or bytes(16)
    buf = kept.get(role)
    if buf is None or buf.size != len(raw):
        if buf is not None:
            buf.release()
        buf = kept[role] = ctx.buffer(raw)
    else:
        buf.write(raw)
    return buf


class EffectsPass:
    """Programs and buffers of the GPU VOM; tables are kept per role ("v", "h")."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._programs: dict = {}
        self._buffers: dict = {}  # role -> (buffer, nbytes)
        self._small: dict = {}

    def _program(self, name: str, **defines):
        key = (name, tuple(sorted(defines.items())))
        prog = self._programs.get(key)
        if prog is None:
            prog = self._programs[key] = self.ctx.compute_shader(shader_source(name, defines))
        return prog

    def _table_buffer(self, role: str, nbytes: int):
        buf, size = self._buffers.get(role, (None, 0))
        if buf is None or size != nbytes:
            if buf is not None:
                buf.release()
            buf = self.ctx.buffer(reserve=nbytes)
            buf.clear()  # row 0 and column 0 stay zero: the scans never write them
            self._buffers[role] = (buf, nbytes)
        return buf

    def _small_buffer(self, role: str, data: np.ndarray):
        return small_buffer(self.ctx, self._small, role, data)

    def build_tables(self, role: str, depth, ids, structures, halo: HaloParams | None = None):
        """Padded (H+1) x (W+1) x C uint64 tables of the selection (C = 2, or 5 with the
        nearness-weighted halo colors when ``halo`` carries structure colors)."""
        width, height = depth.size
        colors = halo is not None and bool(halo.structure_colors)
        channels = 5 if colors else 2
        buf = self._table_buffer(role, (height + 1) * (width + 1) * channels * 8)
        sel = selection_table(structures)
        self._small_buffer(f"{role}-sel", sel).bind_to_storage_buffer(5)
        ctable = color_table(halo) if colors else np.zeros((0, 4), np.float32)
        self._small_buffer(f"{role}-colors", ctable).bind_to_storage_buffer(6)
        depth.bind_to_image(1, read=True, write=False)
        ids.bind_to_image(2, read=True, write=False)
        buf.bind_to_storage_buffer(3)
        extra = {"HALO_COLORS": 1} if colors else {}
        rows = self._program("sat_scan.comp.glsl", C=channels, SCAN_ROWS=1, **extra)
        values = {
            "u_size": (width, height),
            "u_nsel": int(sel.shape[0]),
            "u_ncolors": int(ctable.shape[0]),
            "u_base_color": vec3(halo.color if halo else (0, 0, 0)),
        }
        for name, value in values.items():
            set_uniform(rows, name, value)
        rows.run(height, 1, 1)
        self.ctx.memory_barrier()
        cols = self._program("sat_scan.comp.glsl", C=channels)
        set_uniform(cols, "u_size", (width, height))
        cols.run(width, 1, 1)
        self.ctx.memory_barrier()
        return buf, channels, sel

    def read_tables(self, role: str, size: tuple[int, int], channels: int) -> np.ndarray:
        """(H+1, W+1, C) uint64 of a built table (for tests)."""
        width, height = size
        buf = self._buffers[role][0]
        raw = np.frombuffer(buf.read(), dtype=np.uint32).reshape(height + 1, width + 1, channels, 2)
        return raw[..., 0].astype(np.uint64) | (raw[..., 1].astype(np.uint64) << np.uint64(32))

    def apply(
        self, color, depth, ids, out, vicinity: VicinityParams, halo: HaloParams,
        background: Color, given=None,
    ) -> None:  # fmt: skip
        """Write the final image (RGBA32F, alpha 1) into ``out``. ``given``: None, or an R32F
        texture of an occlusion operator's darkening, which vicinity shading then applies
        in place of eq. 6-7 (no vicinity tables are built)."""
        width, height = depth.size
        v_tables = vicinity.enabled and given is None
        v = self.build_tables("v", depth, ids, vicinity.structures) if v_tables else None
        hv = None
        if halo.enabled:
            if (
                v is not None
                and not halo.structure_colors
                and halo.structures == vicinity.structures
            ):
                hv = v  # same selection: one VOM serves both effects
            else:
                hv = self.build_tables("h", depth, ids, halo.structures, halo)
        # Unused tables still need a binding: any buffer will do.
        dummy = self._small_buffer("dummy", np.zeros(4, np.uint32))
        (v[0] if v else dummy).bind_to_storage_buffer(3)
        (hv[0] if hv else dummy).bind_to_storage_buffer(4)
        self._small_buffer(
            "v-sel-fx", v[2] if v else np.zeros(0, np.uint32)
        ).bind_to_storage_buffer(5)
        self._small_buffer(
            "h-sel-fx", hv[2] if hv else np.zeros(0, np.uint32)
        ).bind_to_storage_buffer(6)
        extra = {"GIVEN_DARK": 1} if given is not None else {}
        prog = self._program("effects.comp.glsl", V_C=v[1] if v else 2, H_C=hv[1] if hv else 2,
                             **extra)  # fmt: skip
        if given is not None:
            given.bind_to_image(4, read=True, write=False)
        color.bind_to_image(0, read=True, write=False)
        depth.bind_to_image(1, read=True, write=False)
        ids.bind_to_image(2, read=True, write=False)
        out.bind_to_image(3, read=False, write=True)
        values = {
            "u_size": (width, height),
            "u_background": vec3(background),
            "v_on": v is not None,
            "v_nsel": int(v[2].shape[0]) if v else 0,
            "v_size": int(vicinity.size_px),
            "v_factor": float(vicinity.factor),
            "v_power": float(vicinity.power),
            "v_color": vec3(vicinity.color),
            "h_on": hv is not None,
            "h_nsel": int(hv[2].shape[0]) if hv else 0,
            "h_size": int(halo.size_px),
            "h_weight": float(halo.weight),
            "h_color": vec3(halo.color),
            "h_blend": halo.mode == "blend",
        }
        for name, value in values.items():
            set_uniform(prog, name, value)
        prog.run(-(-width // EFFECTS_LOCAL), -(-height // EFFECTS_LOCAL), 1)
        self.ctx.memory_barrier()
