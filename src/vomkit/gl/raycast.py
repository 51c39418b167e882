"""The ray-casting pass on the GPU (docs/method.md, step 1): textures in, three buffers out (four
with the normal buffer).

The volume, the label volume and the empty-space block grid are 3D textures in their own
voxel types (int16 as R16I, uint8 as R8UI, ...; float64 is narrowed to float32), read with
``texelFetch`` and interpolated by hand exactly as the numba kernel does. The lookup table
is an SSBO of vec4 (65536 entries for 16-bit data: more than a 1D texture may hold).

Rays come either from a :class:`RaySetup` (uploaded per pixel: the CPU's rays exactly, in
float32) or, on the fast path, are generated in the shader from the view frame with the
formulas of ``camera.generate_rays`` / ``raycaster/setup.py`` (``RAYS_FROM_FRAME``), which
saves the ~100 ms that ``setup_rays`` costs in numpy at 512x512.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, view_frame
from ..crop import crop_arrays
from ..params import LightingParams, RaycastParams
from ..raycaster.normals import whole_exponent
from ..raycaster.numba_backend import (
    REFINE_COARSE,
    REFINE_MAX,
    REFINE_SPLIT,
    id_search_steps,
    refine_samples,
)
from ..raycaster.rays import RaySetup, gradient_to_world, light_direction
from ..raycaster.setup import check_samples_per_ray, pixel_jitter
from ..transfer import LookupTable
from ..volume import Volume
from .context import shader_source

# numpy voxel type -> (moderngl dtype, GLSL sampler)
_TEXTURE_TYPES = {
    np.dtype(np.uint8): ("u1", "usampler3D"),
    np.dtype(np.int8): ("i1", "isampler3D"),
    np.dtype(np.uint16): ("u2", "usampler3D"),
    np.dtype(np.int16): ("i2", "isampler3D"),
    np.dtype(np.uint32): ("u4", "usampler3D"),
    np.dtype(np.int32): ("i4", "isampler3D"),
    np.dtype(np.float32): ("f4", "sampler3D"),
}
LOCAL = 8  # workgroup side (raycast.comp.glsl)


def _texture_array(data: np.ndarray) -> np.ndarray:
    """``data`` in a voxel type a texture holds exactly (float64 and int64 are narrowed)."""
    dt = data.dtype
    if dt == np.bool_:
        return data.astype(np.uint8)
    if dt in _TEXTURE_TYPES:
        return data
    if np.issubdtype(dt, np.integer):
        lo, hi = (int(data.min()), int(data.max())) if data.size else (0, 0)
        if lo >= np.iinfo(np.int32).min and hi <= np.iinfo(np.int32).max:
            return data.astype(np.int32)
    return data.astype(np.float32)


def volume_texture(ctx, data: np.ndarray):
    """A 3D texture of (z, y, x) ``data``: texel (i, j, k) = data[k, j, i]. Returns
    ``(texture, sampler_type)``."""
    import moderngl

    arr = np.ascontiguousarray(_texture_array(np.asarray(data)))
    code, sampler = _TEXTURE_TYPES[arr.dtype]
    nz, ny, nx = arr.shape
    tex = ctx.texture3d((nx, ny, nz), 1, arr.tobytes(), dtype=code)
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = tex.repeat_z = False
    return tex, sampler


def set_uniform(prog, name: str, value) -> None:
    """Set a uniform the compiler kept (unused ones are optimised away)."""
    member = prog.get(name, None)
    if member is not None:
        member.value = value


def _mat3(m: np.ndarray) -> tuple:
    return tuple(float(v) for v in np.asarray(m, dtype=np.float64).ravel(order="F"))


def vec3(v) -> tuple:
    return tuple(float(x) for x in v)


def frame_uniforms(
    volume: Volume, camera: Camera, width: int, height: int, raycast_params: RaycastParams,
    lighting: LightingParams, crop=None,
) -> dict:  # fmt: skip
    """What the shader needs to generate the rays ``setup_rays`` would (RAYS_FROM_FRAME),
    ``crop`` (None or the box in world mm) included; the sample distance is bounded as
    there (``check_samples_per_ray``)."""
    check_samples_per_ray(volume, raycast_params)
    corners = volume.bounds_world()
    frame = view_frame(camera, corners)
    inv = np.linalg.inv(volume.affine)
    proj = corners @ frame.forward
    zmin, zmax = float(proj.min()), float(proj.max())
    crop_lo, crop_hi = crop_arrays(crop) if crop is not None else (np.zeros(3), np.zeros(3))
    return {
        "u_center": vec3(frame.center),
        "u_forward": vec3(frame.forward),
        "u_right": vec3(frame.right),
        "u_up": vec3(frame.up),
        "u_distance": float(frame.distance),
        "u_half_height": float(frame.half_height),
        "u_perspective": bool(frame.perspective),
        "u_inv3": _mat3(inv[:3, :3]),
        "u_inv_t": vec3(inv[:3, 3]),
        "u_crop_on": crop is not None,
        "u_crop_lo": vec3(crop_lo),
        "u_crop_hi": vec3(crop_hi),
        "u_zmin": zmin,
        "u_extent": max(zmax - zmin, 1e-9),
        "u_jitter_on": bool(raycast_params.jittered),
        "u_step": float(raycast_params.sample_distance * min(volume.spacing)),
        "u_gmat": _mat3(gradient_to_world(volume.affine)),
        "u_light": vec3(light_direction(frame, lighting)),
    }


def segment_buffer(segments: np.ndarray) -> np.ndarray:
    """(3 n, 4) float32: the integrals of ``LookupTable.segments`` (n, 4) as the shader reads
    them (``raycast.comp.glsl``, ``Seg``): per entry its float32 value, the remainder, and the
    difference to the next entry."""
    seg = np.asarray(segments, dtype=np.float64)
    hi = seg.astype(np.float32)
    lo = (seg - hi.astype(np.float64)).astype(np.float32)
    step = np.zeros_like(seg)
    step[:-1] = seg[1:] - seg[:-1]
    return np.ascontiguousarray(np.stack([hi, lo, step.astype(np.float32)], axis=1)).reshape(-1, 4)


def pack_rays(rays: RaySetup) -> np.ndarray:
    """(H * W * 4, 4) float32: (origin, t_enter), (direction, t_exit), (view_dir, z0),
    (dz, the ray's step, its number of samples): each ray's step and samples as the CPU's
    (``RaySetup.steps``, ``RaySetup.sample_counts``; whole segments where pre-integrated)."""
    h, w = rays.t_enter.shape
    out = np.zeros((h, w, 4, 4), dtype=np.float32)
    out[:, :, 3, 1] = rays.steps()
    out[:, :, 3, 2] = rays.sample_counts()
    out[:, :, 0, :3] = rays.origin
    out[:, :, 0, 3] = rays.t_enter
    out[:, :, 1, :3] = rays.direction
    out[:, :, 1, 3] = rays.t_exit
    out[:, :, 2, :3] = rays.view_dir
    out[:, :, 2, 3] = rays.z0
    out[:, :, 3, 0] = rays.dz
    return out


class RaycastPass:
    """Compiled ray-casting programs (one per voxel type pair and ray source)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._programs: dict = {}
        self._jitter: dict = {}
        self._dummy_labels = None
        self._dummy_blocks = None
        self._rays_buffer = None

    def program(self, vol_sampler: str, label_sampler: str, from_frame: bool):
        key = (vol_sampler, label_sampler, from_frame)
        prog = self._programs.get(key)
        if prog is None:
            defines = {"VOLUME_SAMPLER": vol_sampler, "LABEL_SAMPLER": label_sampler}
            if from_frame:
                defines["RAYS_FROM_FRAME"] = 1
            prog = self._programs[key] = self.ctx.compute_shader(
                shader_source("raycast.comp.glsl", defines)
            )
        return prog

    def jitter_texture(self, width: int, height: int):
        tex = self._jitter.get((width, height))
        if tex is None:
            import moderngl

            j = pixel_jitter(height, width).astype(np.float32)
            tex = self.ctx.texture((width, height), 1, j.tobytes(), dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            for old in self._jitter.values():  # keep one size only; GL frees nothing by itself
                old.release()
            self._jitter = {(width, height): tex}
        return tex

    def _dummies(self):
        if self._dummy_labels is None:
            self._dummy_labels = volume_texture(self.ctx, np.zeros((2, 2, 2), np.uint8))
            self._dummy_blocks = volume_texture(self.ctx, np.ones((1, 1, 1), np.uint8))[0]
        return self._dummy_labels, self._dummy_blocks

    def run(
        self, volume, labels, lut: LookupTable, lut_buffer, raycast_params: RaycastParams,
        lighting: LightingParams, occupancy: np.ndarray | None, block: int, outputs,
        rays: RaySetup | None = None, frame: dict | None = None, normal=None,
        seg_buffer=None, voxel_terms=None,
    ) -> None:  # fmt: skip
        """Cast into ``outputs`` = (color, depth, ids) textures, and the normal buffer into
        the RGBA32F texture ``normal`` (xyz) when one is given; ``volume`` and ``labels``
        are ``(texture, sampler_type)`` pairs (labels None: no label volume);
        ``seg_buffer``: the pre-integration integrals (:func:`segment_buffer`), when the
        table has them; ``voxel_terms``: Phong at the voxels, the ``(codes texture, terms
        buffer)`` pair (``raycaster.normals``), None when lighting at the samples."""
        (dummy_tex, dummy_sampler), dummy_blocks = self._dummies()
        vol_tex, vol_sampler = volume
        lab_tex, lab_sampler = labels if labels is not None else (dummy_tex, dummy_sampler)
        prog = self.program(vol_sampler, lab_sampler, rays is None)
        color, depth, ids = outputs
        width, height = depth.size
        nx, ny, nz = vol_tex.size
        vol_tex.use(location=0)
        lab_tex.use(location=1)
        blocks = dummy_blocks
        if occupancy is not None:
            blocks = volume_texture(self.ctx, np.ascontiguousarray(occupancy, np.uint8))[0]
        blocks.use(location=2)
        set_uniform(prog, "u_volume", 0)
        set_uniform(prog, "u_labels", 1)
        set_uniform(prog, "u_occupancy", 2)
        if voxel_terms is not None:
            voxel_terms[0].use(location=4)
            voxel_terms[1].bind_to_storage_buffer(3)
        else:
            dummy_blocks.use(location=4)  # unread: a sampler and a buffer must be bound
            lut_buffer.bind_to_storage_buffer(3)
        set_uniform(prog, "u_codes", 4)
        lut_buffer.bind_to_storage_buffer(0)
        preint = lut.segments is not None
        if preint:
            seg_buffer.bind_to_storage_buffer(2)
        else:
            lut_buffer.bind_to_storage_buffer(2)  # unread: a buffer must be bound
        color.bind_to_image(0, read=False, write=True)
        depth.bind_to_image(1, read=False, write=True)
        ids.bind_to_image(2, read=False, write=True)
        if normal is not None:
            normal.bind_to_image(3, read=False, write=True)
        values = {
            "u_size": (width, height),
            "u_dims": (nx, ny, nz),
            "u_nlut": int(lut.table.shape[0]),
            "u_lut_lo": float(lut.lo),
            "u_lut_inv": float(lut.inv_step),
            "u_threshold": float(raycast_params.opacity_threshold),
            "u_termination": float(raycast_params.termination),
            "u_id_steps": id_search_steps(raycast_params),
            "u_has_labels": labels is not None,
            "u_shade": bool(lighting.enabled),
            "u_at_voxels": voxel_terms is not None,
            "u_normals": normal is not None,
            "u_ka": float(lighting.ambient),
            "u_kd": float(lighting.diffuse),
            "u_ks": float(lighting.specular),
            "u_shininess": float(lighting.shininess),
            "u_shininess_int": whole_exponent(lighting.shininess),
            "u_skip": occupancy is not None,
            "u_block": int(block),
            "u_preint": preint,
            "u_seg_len": float(lut.segment_length),
            "u_refine": refine_samples(raycast_params) if not preint else 0,
            "u_refine_coarse": REFINE_COARSE,
            "u_refine_max": REFINE_MAX,
            "u_refine_split": REFINE_SPLIT,
        }
        if rays is not None:
            packed = pack_rays(rays)
            if self._rays_buffer is None or self._rays_buffer.size != packed.nbytes:
                if self._rays_buffer is not None:
                    self._rays_buffer.release()
                self._rays_buffer = self.ctx.buffer(reserve=packed.nbytes)
            self._rays_buffer.write(packed.tobytes())
            self._rays_buffer.bind_to_storage_buffer(1)
            values.update(
                u_step=float(rays.step_mm), u_gmat=_mat3(rays.gradient_to_world),
                u_light=vec3(rays.light),
            )  # fmt: skip
        else:
            values.update(frame)
            self.jitter_texture(width, height).use(location=3)
            values["u_jitter"] = 3
        for name, value in values.items():
            set_uniform(prog, name, value)
        prog.run(-(-width // LOCAL), -(-height // LOCAL), 1)
        self.ctx.memory_barrier()
        if occupancy is not None:
            blocks.release()
