"""``GlRenderer``: the GPU state of one view (volume textures, ray buffers, VOM tables).

The three ray buffers stay on the GPU after a cast, so ``effects`` (a change of an effect's
parameter) is three dispatches and, with ``read=False``, moves nothing through the CPU. A cast
with ``normals=True`` also writes the normal buffer (an RGBA32F texture made on first use),
which ``read_buffers`` then returns as ``RayBuffers.normal``. Buffers read back with
``read_buffers`` (or uploaded with ``upload_buffers``) are remembered by identity, so
``apply_effects(frame.buffers, ..., backend="gl")`` on them uploads nothing either.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..camera import Camera, view_frame
from ..params import Color, HaloParams, LightingParams, RaycastParams, VicinityParams
from ..raycaster.buffers import RayBuffers
from ..raycaster.normals import encode_normals, frame_half, phong_table
from ..raycaster.rays import gradient_to_world, light_direction
from ..raycaster.setup import RaySetup
from ..raycaster.voxels import to_kernel_voxels
from ..transfer import LookupTable
from ..volume import Volume
from .context import gl_context, gl_info, gl_thread
from .effects import EffectsPass
from .raycast import RaycastPass, frame_uniforms, segment_buffer, volume_texture
from .volume_term import VolumeTermPass


class _Cached:
    """A GPU copy of one numpy array, refreshed when a different array comes."""

    def __init__(self):
        self.ref = None
        self.value = None

    def get(self, array, make):
        if self.ref is not None and self.ref() is array:
            return self.value
        self.release()
        self.value = make(array)
        try:
            self.ref = weakref.ref(array)
        except TypeError:
            self.ref = None
        return self.value

    def release(self):
        if self.value is not None:
            tex = self.value[0] if isinstance(self.value, tuple) else self.value
            tex.release()
        self.ref = self.value = None


class GlRenderer:
    """Ray casting and VOM effects on the OpenGL context of this process.

    Every GL call runs on the one thread that owns the EGL context (``on_gl_thread``), so
    any thread (a viewer's render thread) may call the methods.
    """

    def __init__(self):
        self.ctx = gl_context()
        self.info = gl_info()
        self._raycast = RaycastPass(self.ctx)
        self._pass = EffectsPass(self.ctx)
        self._volume_term = VolumeTermPass(self.ctx)
        self._volume = _Cached()
        self._labels = _Cached()
        self._lut = _Cached()
        self._seg = _Cached()
        self._codes = _Cached()  # Phong at the voxels: the normal codes' texture
        self._codes_key: bytes | None = None
        self._terms: tuple | None = None  # (table, its buffer): the last frame's Phong terms
        self._targets: dict = {}
        self._size: tuple[int, int] | None = None
        self._has_normal = False  # the last cast wrote the "normal" target
        self._resident: tuple | None = None  # weakrefs to the arrays the GPU buffers hold

    # -- GPU buffers -------------------------------------------------------------------
    def _ensure_targets(self, width: int, height: int):
        self._has_normal = False
        if self._size != (width, height):
            for tex in self._targets.values():
                tex.release()
            ctx = self.ctx
            self._targets = {
                "color": ctx.texture((width, height), 4, dtype="f4"),
                "depth": ctx.texture((width, height), 1, dtype="f4"),
                "ids": ctx.texture((width, height), 1, dtype="i4"),
                "image": ctx.texture((width, height), 4, dtype="f4"),
            }
            self._size = (width, height)
        self._resident = None
        t = self._targets
        return t["color"], t["depth"], t["ids"]

    def _normal_target(self, normals: bool):
        """The normal buffer's texture (made on first use at this size), or None."""
        if not normals:
            return None
        tex = self._targets.get("normal")
        if tex is None:
            tex = self._targets["normal"] = self.ctx.texture(self._size, 4, dtype="f4")
        self._has_normal = True
        return tex

    def _lut_buffer(self, lut: LookupTable):
        table = np.ascontiguousarray(lut.table, dtype=np.float32)
        return self._lut.get(lut, lambda _: self.ctx.buffer(table.tobytes()))

    def _seg_buffer(self, lut: LookupTable):
        """The pre-integration integrals' buffer (None: the table has none)."""
        if lut.segments is None:
            return None
        return self._seg.get(lut.segments,
                             lambda a: self.ctx.buffer(segment_buffer(a).tobytes()))  # fmt: skip

    # -- ray casting -------------------------------------------------------------------
    @gl_thread
    def raycast(
        self, data: np.ndarray, labels: np.ndarray | None, lut: LookupTable, rays: RaySetup,
        raycast_params: RaycastParams, lighting: LightingParams,
        occupancy: np.ndarray | None = None, block: int = 8, normals: bool = False,
    ) -> None:  # fmt: skip
        """Cast the rays of ``rays`` (uploaded per pixel); the buffers stay on the GPU.
        ``normals`` also writes the normal buffer."""
        height, width = rays.t_enter.shape
        targets = self._ensure_targets(width, height)
        normal = self._normal_target(normals)
        vol = self._volume.get(data, lambda a: volume_texture(self.ctx, a))
        lab = None
        if labels is not None:
            lab = self._labels.get(labels, lambda a: volume_texture(self.ctx, a))
        terms = self._voxel_terms(data, rays.gradient_to_world, rays.light, rays.view_dir,
                                  lighting)  # fmt: skip
        self._raycast.run(vol, lab, lut, self._lut_buffer(lut), raycast_params, lighting,
                          occupancy, block, targets, rays=rays, normal=normal,
                          seg_buffer=self._seg_buffer(lut), voxel_terms=terms)  # fmt: skip

    @gl_thread
    def raycast_camera(
        self, volume: Volume, camera: Camera, size: tuple[int, int], lut: LookupTable,
        raycast_params: RaycastParams, lighting: LightingParams,
        occupancy: np.ndarray | None = None, block: int = 8, normals: bool = False,
        crop=None,
    ) -> None:  # fmt: skip
        """Cast with the rays generated in the shader (no per-pixel set-up on the CPU).
        ``normals`` also writes the normal buffer; ``crop``: None or the box in world mm."""
        width, height = (int(v) for v in size)
        frame = frame_uniforms(volume, camera, width, height, raycast_params, lighting, crop)
        targets = self._ensure_targets(width, height)
        normal = self._normal_target(normals)
        vol = self._volume.get(volume.data, lambda a: volume_texture(self.ctx, a))
        lab = None
        if volume.labels is not None:
            lab = self._labels.get(volume.labels, lambda a: volume_texture(self.ctx, a))
        terms = None
        if lighting.at_voxels:
            view = view_frame(camera, volume.bounds_world())
            gmat = gradient_to_world(volume.affine)
            light = light_direction(view, lighting)
            terms = self._voxel_terms(volume.data, gmat, light, view.forward, lighting)
        self._raycast.run(vol, lab, lut, self._lut_buffer(lut), raycast_params, lighting,
                          occupancy, block, targets, frame=frame, normal=normal,
                          seg_buffer=self._seg_buffer(lut), voxel_terms=terms)  # fmt: skip

    def _voxel_terms(self, data, gmat, light, view_dir, lighting: LightingParams):
        """Phong at the voxels: the ``(codes texture, terms buffer)`` of ``data`` and this
        frame (the CPU's codes: ``normals.encode_normals`` of the kernel voxels), None when
        lighting at the samples or flat."""
        if not lighting.at_voxels:
            return None
        key = np.asarray(gmat, np.float64).tobytes()
        if self._codes_key != key:
            self._codes.release()
            self._codes_key = key

        def make(a):
            return volume_texture(self.ctx, encode_normals(to_kernel_voxels(a).data, gmat))

        codes = self._codes.get(data, make)[0]
        # phong_table gives the table it gave last while nothing it depends on changed
        table = phong_table(light, frame_half(light, view_dir), lighting.ambient,
                            lighting.diffuse, lighting.specular, lighting.shininess)  # fmt: skip
        if self._terms is None or self._terms[0] is not table:
            if self._terms is not None:
                self._terms[1].release()
            self._terms = (table, self.ctx.buffer(table.astype(np.float32).tobytes()))
        return codes, self._terms[1]

    @gl_thread
    def read_buffers(self) -> RayBuffers:
        """The GPU's color, depth and ids as arrays (row 0 at the top, as every backend), and
        the normal buffer when the last cast wrote one (else ``normal`` is None)."""
        if self._size is None:
            raise RuntimeError("nothing has been cast or uploaded yet")
        width, height = self._size
        t = self._targets
        color = np.frombuffer(t["color"].read(), np.float32).reshape(height, width, 4)
        depth = np.frombuffer(t["depth"].read(), np.float32).reshape(height, width)
        ids = np.frombuffer(t["ids"].read(), np.int32).reshape(height, width)
        normal = None
        if self._has_normal:
            rgba = np.frombuffer(t["normal"].read(), np.float32).reshape(height, width, 4)
            normal = np.ascontiguousarray(rgba[..., :3])
        buffers = RayBuffers(color=color.copy(), depth=depth.copy(), ids=ids.copy(),
                             normal=normal)  # fmt: skip
        self._remember(buffers)
        return buffers

    @gl_thread
    def upload_buffers(self, buffers: RayBuffers) -> None:
        """Put kept buffers (from any backend) on the GPU for ``effects``, their normal buffer
        too where they have one and the GPU does not."""
        if self.holds(buffers):
            if buffers.normal is not None and not self._has_normal:
                self._upload_normal(buffers.normal)
            return
        height, width = buffers.depth.shape
        color, depth, ids = self._ensure_targets(width, height)
        color.write(np.ascontiguousarray(buffers.color, np.float32).tobytes())
        depth.write(np.ascontiguousarray(buffers.depth, np.float32).tobytes())
        ids.write(np.ascontiguousarray(buffers.ids, np.int32).tobytes())
        if buffers.normal is not None:
            self._upload_normal(buffers.normal)
        self._remember(buffers)

    def _upload_normal(self, normal: np.ndarray) -> None:
        width, height = self._size  # type: ignore[misc]
        rgba = np.zeros((height, width, 4), np.float32)
        rgba[..., :3] = normal
        self._normal_target(True).write(rgba.tobytes())

    def _dark_target(self):
        """The R32F texture of an occlusion operator's darkening (made on first use)."""
        tex = self._targets.get("dark")
        if tex is None:
            tex = self._targets["dark"] = self.ctx.texture(self._size, 1, dtype="f4")
        return tex

    def _remember(self, buffers: RayBuffers) -> None:
        try:
            self._resident = tuple(
                weakref.ref(a) for a in (buffers.color, buffers.depth, buffers.ids)
            )
        except TypeError:
            self._resident = None

    def holds(self, buffers: RayBuffers) -> bool:
        """True when the GPU buffers are these very arrays (not modified since, by contract)."""
        if self._resident is None:
            return False
        arrays = (buffers.color, buffers.depth, buffers.ids)
        return all(ref() is a for ref, a in zip(self._resident, arrays, strict=True))

    # -- VOM ---------------------------------------------------------------------------
    @gl_thread
    def effects(
        self, vicinity: VicinityParams, halo: HaloParams, background: Color = (1.0, 1.0, 1.0),
        *, read: bool = True,
    ) -> np.ndarray | None:  # fmt: skip
        """steps 2-6 of docs/method.md on the GPU buffers: the (H, W, 3) float32 image
        (``read=False``: leave it in ``image_texture``)."""
        if self._size is None:
            raise RuntimeError("nothing has been cast or uploaded yet")
        return self._effects(vicinity, halo, background, None, read)

    def _effects(self, vicinity, halo, background, given, read: bool) -> np.ndarray | None:
        """The effects pass into the image texture (``given``: a darkening texture applied
        in place of eq. 6-7, or None); the image when ``read``."""
        t = self._targets
        self._pass.apply(t["color"], t["depth"], t["ids"], t["image"], vicinity, halo,
                        background, given=given)  # fmt: skip
        return self._read_image() if read else None

    @gl_thread
    def effects_given(
        self, vicinity: VicinityParams, halo: HaloParams, background: Color,
        dark: np.ndarray, *, read: bool = True,
    ) -> np.ndarray | None:  # fmt: skip
        """``effects`` with vicinity shading's darkening given (an occlusion operator's, (H, W),
        computed on the CPU): eq. 5 with ``dark`` in place of eq. 6-7."""
        if self._size is None:
            raise RuntimeError("nothing has been cast or uploaded yet")
        width, height = self._size
        dark = np.ascontiguousarray(dark, np.float32)
        if dark.shape != (height, width):
            raise ValueError(f"darkening is {dark.shape}, the buffers {(height, width)}")
        given = self._dark_target()
        given.write(dark.tobytes())
        return self._effects(vicinity, halo, background, given, read)

    @gl_thread
    def volume_darkening(
        self, geometry, source, radius_mm: float, structures, factor: float, power: float,
        *, read: bool = True,
    ) -> np.ndarray | None:  # fmt: skip
        """``vom-volume``'s ``factor * term ** power`` on the GPU buffers (the cast's normal
        buffer included) into the darkening texture; (H, W) float32 when ``read``."""
        if self._size is None or not self._has_normal:
            raise RuntimeError("vom-volume on the GPU needs a cast with its normal buffer")
        t = self._targets
        dark = self._dark_target()
        self._volume_term.run(t["depth"], t["ids"], t["normal"], dark, geometry, source,
                              radius_mm, structures, factor, power)  # fmt: skip
        if not read:
            return None
        width, height = self._size
        return np.frombuffer(dark.read(), np.float32).reshape(height, width).copy()

    @gl_thread
    def effects_volume(
        self, vicinity: VicinityParams, halo: HaloParams, background: Color, geometry,
        source, radius_mm: float, factor: float, *, read: bool = True,
    ) -> np.ndarray | None:  # fmt: skip
        """``effects`` with ``vom-volume``'s term, computed and applied on the GPU: the term's
        pass instead of the vicinity's tables, and nothing through the CPU but the final
        image. ``factor``: the darkening's factor as the term takes it
        (``vicinity.factor / 4``)."""
        self.volume_darkening(geometry, source, radius_mm, vicinity.structures, factor,
                              vicinity.power, read=False)  # fmt: skip
        return self._effects(vicinity, halo, background, self._targets["dark"], read)

    @gl_thread
    def read_image(self) -> np.ndarray:
        return self._read_image()

    def _read_image(self) -> np.ndarray:
        width, height = self._size  # type: ignore[misc]
        rgba = np.frombuffer(self._targets["image"].read(), np.float32)
        return np.ascontiguousarray(rgba.reshape(height, width, 4)[..., :3])

    @property
    def image_texture(self):
        """The RGBA32F texture ``shade`` writes (for display without a read-back)."""
        return self._targets.get("image")

    @gl_thread
    def finish(self) -> None:
        """Wait for the GPU (for timing)."""
        self.ctx.finish()
