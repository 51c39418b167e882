"""``render(volume, scene)`` chains the stages; ``reapply_effects`` applies new effects to a frame.

The flow, each step a pure function of arrays (``docs/method.md``):

1. ray casting (``backends.raycast``: color, depth and structure-id buffers);
2. to 6. the effects (:func:`apply_effects`): the VOM's summed-area tables, vicinity shading
   (eq. 5-7) with the chosen occlusion operator's term, halos (eq. 9-10) and the
   composition over the background.

Changing an effect's parameters never casts rays again: :func:`reapply_effects` runs steps 2-6 on a
:class:`Frame`'s kept buffers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import backends
from .camera import ViewGeometry, default_geometry, view_geometry
from .effects import selection_mask
from .effects.inputs import EffectsInput
from .errors import ParameterError
from .inline import mimebundle
from .lazy import LazyVolume, finest_fitting, level_volume
from .memory import memory_budget
from .occlusion import occlusion_term, operator_sizes, reads, term_darkening
from .occlusion.inputs import check_reads
from .occlusion.memo import memoized_term
from .occlusion.volume_field import VolumeSource
from .params import Color, HaloParams, VicinityParams, parse_color
from .raycaster import RayBuffers
from .scene import Scene
from .volume import Volume


@dataclass(eq=False)
class Frame:
    """One rendered frame: the ray-cast buffers, the final image, and how it was made.

    Attributes:
        color: (H, W, 4) float32, composited premultiplied RGB and alpha, before the effects.
        depth: (H, W) float32, the normalized depth ``z``: 0 near / 1 far side of the
            bounding box; background 1.0.
        ids: (H, W) int32 structure ids at the depth sample; 0 background or unlabeled.
        image: (H, W, 3) float32 in [0, 1], the final picture.
        vicinity, halo, background: the effect parameters that made ``image``.
        timings: seconds per stage (``raycast``, ``effects``).
        backend: the backend that made ``image`` (``reapply_effects`` re-uses it).
        geometry: the view geometry (``camera.ViewGeometry``: depth extent, pixel size in
            mm) for occlusion operators sized in mm; None if unknown.
        normal: (H, W, 3) float32 normal buffer (``RayBuffers.normal``), or None when the
            frame was cast without it.
        source: the volume and transfer function (``occlusion.volume_field.VolumeSource``)
            for the object-space operators (``vom-volume``); None if unknown.
        scene: the whole :class:`~vomkit.scene.Scene` that was rendered, or None.
    """

    color: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    image: np.ndarray
    vicinity: VicinityParams
    halo: HaloParams
    background: Color
    timings: dict[str, float] = field(default_factory=dict)
    backend: str = "cpu"
    geometry: Any = None
    normal: np.ndarray | None = None
    source: Any = None
    scene: Scene | None = None

    @property
    def buffers(self) -> RayBuffers:
        return RayBuffers(color=self.color, depth=self.depth, ids=self.ids, normal=self.normal)

    def describe(self) -> str:
        """One line of the key parameters: size, transfer function, camera and effects
        (the alt text and caption of the inline picture)."""
        return describe_frame(self)

    def _repr_png_(self) -> bytes:
        return self._repr_mimebundle_()[0]["image/png"]

    def _repr_mimebundle_(self, include=None, exclude=None):
        """Jupyter shows the frame as its image, with :meth:`describe` as alt text."""
        return mimebundle(self.image, self.describe())


def _hex(rgb: Color) -> str:
    return "#" + "".join(f"{round(min(max(float(c), 0.0), 1.0) * 255):02x}" for c in rgb)


def _selection(structures: tuple[int, ...] | None) -> str:
    return "" if structures is None else ", structures " + ",".join(map(str, structures))


def _effects_text(vicinity: VicinityParams, halo: HaloParams) -> list[str]:
    parts = []
    if vicinity.enabled:
        size = f"{vicinity.size_mm:g} mm" if vicinity.size_mm else f"{vicinity.size_px} px"
        parts.append(
            f"vicinity shading {vicinity.operator} size {size} factor {vicinity.factor:g}"
            + _selection(vicinity.structures)
        )
    else:
        parts.append("no vicinity shading")
    if halo.enabled:
        colors = "".join(f", {k}: {_hex(c)}" for k, c in sorted(halo.structure_colors.items()))
        parts.append(
            f"halos {halo.mode} size {halo.size_px} px weight {halo.weight:g} "
            f"color {_hex(halo.color)}{colors}" + _selection(halo.structures)
        )
    else:
        parts.append("no halos")
    return parts


def describe_frame(frame: Frame) -> str:
    """The key parameters of ``frame`` in one line (see :meth:`Frame.describe`)."""
    h, w = frame.image.shape[:2]
    parts = [f"vomkit frame {w}x{h} ({frame.backend})"]
    scene = frame.scene
    if scene is not None:
        tf = scene.transfer_function
        name = tf if isinstance(tf, str) else getattr(tf, "name", "custom")
        shift = f" shift {scene.shift:g}" if scene.shift else ""
        parts.append(f"transfer function {name}{shift}")
        c = scene.camera
        parts.append(f"azimuth {c.azimuth:g}, elevation {c.elevation:g}, zoom {c.zoom:g}")
    parts += _effects_text(frame.vicinity, frame.halo)
    return "; ".join(parts)


def needs_normals(vicinity: VicinityParams) -> bool:
    """Whether a frame with these vicinity parameters must cast the normal buffer (its
    occlusion operator reads it)."""
    return vicinity.enabled and "normal" in reads(vicinity.operator)


def effects_input(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    geometry: ViewGeometry,
    source: VolumeSource | None = None,
) -> EffectsInput:
    """What a backend's effects pass reads for these buffers and parameters: the vicinity's
    size in pixels and the radius in mm for this view (``occlusion.operator_sizes``), no
    darkening yet. The inputs the operator declares (``Operator.reads``) are checked here, for
    every backend: one that the frame lacks is a :class:`ParameterError`."""
    window, radius = operator_sizes(geometry, vicinity.size_px, vicinity.size_mm)
    if vicinity.enabled:
        check_reads(vicinity.operator, reads(vicinity.operator), normal=buffers.normal,
                    source=source, geometry=geometry)  # fmt: skip
    if vicinity.size_mm is not None:  # the window the SAT passes apply, converted from mm
        vicinity = replace(vicinity, size_px=min(window, 256), size_mm=None)
    return EffectsInput(
        color=buffers.color, depth=buffers.depth, ids=buffers.ids, vicinity=vicinity,
        halo=halo, background=background, geometry=geometry, radius_mm=radius,
        normal=buffers.normal, source=source,
    )  # fmt: skip


def operator_darkening(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    geometry: ViewGeometry,
    source: VolumeSource | None = None,
) -> np.ndarray:
    """Vicinity shading's darkening ``factor * term ** power`` (eq. 7) from the operator's
    term (eq. 6's place), on the CPU; the term is kept for the next call with the same inputs
    (``occlusion.memo``: a change of factor, power or color, or of the halos, reuses it)."""

    def compute() -> np.ndarray:
        mask = selection_mask(buffers.depth, buffers.ids, vicinity.structures)
        return occlusion_term(
            vicinity.operator, buffers.depth, mask, geometry,
            size_px=vicinity.size_px, size_mm=vicinity.size_mm,
            normal=buffers.normal, source=source,
        )  # fmt: skip

    mm = vicinity.size_mm
    size = ("mm", mm) if mm is not None else ("px", vicinity.size_px)
    term = memoized_term(
        compute, vicinity.operator, buffers.depth, buffers.ids, buffers.normal, geometry,
        source, size, vicinity.structures,
    )  # fmt: skip
    return term_darkening(term, vicinity.operator, vicinity.factor, vicinity.power)


def apply_effects(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color = (1.0, 1.0, 1.0),
    *,
    backend: str = "cpu",
    geometry: ViewGeometry | None = None,
    source: VolumeSource | None = None,
) -> np.ndarray:
    """Steps 2-6 of ``docs/method.md`` on kept buffers: the final image. No ray is cast.

    Parameters
    ----------
    buffers : RayBuffers
        The ray caster's color (H, W, 4), normalized depth (H, W: 0 near, 1 far, background
        1.0), structure ids (H, W), and the normal buffer where an operator reads it.
    vicinity, halo : VicinityParams, HaloParams
        Vicinity shading (eq. 5-7, with ``vicinity.operator``'s term) and halos (eq. 9-10).
    background : (r, g, b)
        The background color in [0, 1].
    backend : str
        ``cpu``, ``gl``, ``reference`` or ``auto`` (``vomkit.backends``). The backend's
        effects pass computes the terms of its own operators (``Backend.own_terms``); for the
        others the term comes from the CPU (:func:`operator_darkening`) and the pass applies
        its darkening. A ``gl`` backend does not upload the buffers its own cast left on the
        GPU.
    geometry : ViewGeometry, optional
        Pixels to mm, for operators sized in mm (a stand-in of 1 mm pixels when None).
    source : VolumeSource, optional
        The volume and transfer function, for the operators that read the volume.

    Returns
    -------
    (H, W, 3) float32 array
        The final picture in [0, 1].

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, eq. 5-7 and 9-10.
    """
    background = parse_color(background, "background")
    chosen = backends.resolve_backend(backend)
    geometry = geometry or default_geometry(buffers.shape)
    inp = effects_input(buffers, vicinity, halo, background, geometry, source)
    if vicinity.enabled and vicinity.operator not in chosen.own_terms:
        dark = operator_darkening(buffers, vicinity, geometry, source)
        inp = replace(inp, darkening=dark)
    return chosen.effects(inp)


def reapply_effects(
    frame: Frame,
    *,
    vicinity: VicinityParams | None = None,
    halo: HaloParams | None = None,
    background: Color | None = None,
    backend: str | None = None,
) -> np.ndarray:
    """Re-apply the effects to ``frame``'s buffers with new parameters (no ray is cast).

    Parameters left as None keep the frame's own (``backend``: the one that made the frame).
    Returns the (H, W, 3) float32 image.
    """
    return apply_effects(
        frame.buffers,
        vicinity if vicinity is not None else frame.vicinity,
        halo if halo is not None else frame.halo,
        frame.background if background is None else background,
        backend=frame.backend if backend is None else backend,
        geometry=frame.geometry,
        source=frame.source,
    )


#: The share of the memory budget the in-memory level of a volume read by windows may take,
#: for the operators that read the volume (``vom-volume``'s tables).
SOURCE_SHARE = 0.25


#: The most bytes of voxels :func:`tf_data` reads of a volume read by windows.
TF_SAMPLE_BYTES = 8 << 20


def tf_data(volume: Volume | LazyVolume) -> np.ndarray:
    """The voxels a transfer function named ``auto`` looks at: the volume's own, or a volume
    read by windows' coarsest level, or evenly spaced slices of it where it is larger than
    :data:`TF_SAMPLE_BYTES` (read once)."""
    if isinstance(volume, Volume):
        return volume.data
    found = volume._memo.get("tf-data")
    if found is None:
        level = volume.levels[-1]
        nz, ny, nx = level.shape
        per_slice = ny * nx * np.dtype(level.data.dtype).itemsize
        budget = memory_budget(volume.memory_limit) or (2 << 30)
        k = max(1, min(nz, min(TF_SAMPLE_BYTES, budget // 16) // per_slice))
        if k >= nz:
            found = level_volume(volume, len(volume.levels) - 1).data
        else:
            zs = np.unique(np.linspace(0, nz - 1, k).round().astype(int))
            slices = [level.data.read((slice(z, z + 1), slice(0, ny), slice(0, nx))) for z in zs]
            found = np.concatenate(slices, axis=0)
        volume._memo["tf-data"] = found
    return found


def volume_source(volume: Volume | LazyVolume, tf, crop) -> VolumeSource:
    """What the object-space operators read: the volume in memory, or for a volume read by
    windows its finest level that fits :data:`SOURCE_SHARE` of the memory budget, read when an
    operator first asks."""
    if isinstance(volume, Volume):
        return VolumeSource(volume, tf, crop=crop)
    budget = memory_budget(volume.memory_limit) or (2 << 30)

    def load() -> Volume:
        return level_volume(volume, finest_fitting(volume, int(SOURCE_SHARE * budget)))

    return VolumeSource(None, tf, crop=crop, loader=load, identity=volume)


def cast_scene(
    volume: Volume | LazyVolume,
    scene: Scene,
    *,
    backend: str = "cpu",
    normals: bool | None = None,
) -> tuple[RayBuffers, VolumeSource]:
    """Step 1 for ``scene``: the buffers, and the volume source the effects may read (both
    empty outside ``scene.crop``). ``volume``: in memory, or read by windows
    (:class:`~vomkit.lazy.LazyVolume`: the level ``scene.raycast_params.level`` says).

    ``normals`` (default: whether the scene's occlusion operator reads them) also casts the
    normal buffer.
    """
    tf = scene.resolve_tf(tf_data(volume))
    buffers = backends.raycast(
        volume, tf, scene.camera, scene.size, raycast_params=scene.raycast_params,
        lighting=scene.lighting, backend=backend,
        normals=needs_normals(scene.vicinity) if normals is None else normals, crop=scene.crop,
    )  # fmt: skip
    return buffers, volume_source(volume, tf, scene.crop)


def render(
    volume: Volume | LazyVolume, scene: Scene | None = None, *, backend: str = "cpu", **changes
):
    """Render ``volume`` as ``scene`` describes it: one :class:`Frame`.

    Parameters
    ----------
    volume : Volume
        The scan and its labels (``vomkit.load``, ``vomkit.sample``).
    scene : Scene, optional
        Every parameter of the picture (defaults when None): transfer function and shift,
        camera, size, ray casting, lighting, vicinity shading, halos, background.
    backend : str
        ``cpu`` (numba, the default), ``gl``, ``reference`` or ``auto``
        (``vomkit.backends``).
    **changes
        Scene fields to override, e.g. ``size=(256, 256)``, ``camera=Camera(azimuth=90)``,
        ``transfer_function="ct-bone"``, ``halo=HaloParams(size_px=20)``.

    Returns
    -------
    Frame
        The buffers, the image, the timings and the scene.

    Examples
    --------
    >>> import vomkit
    >>> frame = vomkit.render(vomkit.sample(), size=(64, 64))
    >>> frame.image.shape
    (64, 64, 3)
    """
    scene = scene if scene is not None else Scene()
    if not isinstance(scene, Scene):
        raise ParameterError(f"render: scene must be a vomkit.Scene, got {type(scene).__name__}")
    if changes.get("transfer_function", "") is None:
        changes["transfer_function"] = "auto"
    if changes:
        try:
            scene = scene.replace(**changes)
        except TypeError as e:
            raise TypeError(f"render(): {e}") from None
    chosen = backends.resolve_backend(backend)
    t0 = time.perf_counter()
    buffers, source = cast_scene(volume, scene, backend=chosen.name)
    t1 = time.perf_counter()
    geometry = view_geometry(volume, scene.camera, scene.size)
    image = apply_effects(
        buffers, scene.vicinity, scene.halo, scene.background, backend=chosen.name,
        geometry=geometry, source=source,
    )  # fmt: skip
    t2 = time.perf_counter()
    return Frame(
        color=buffers.color,
        depth=buffers.depth,
        ids=buffers.ids,
        image=image,
        vicinity=scene.vicinity,
        halo=scene.halo,
        background=scene.background,
        timings={"raycast": t1 - t0, "effects": t2 - t1},
        backend=chosen.name,
        geometry=geometry,
        normal=buffers.normal,
        source=source,
        scene=scene,
    )
