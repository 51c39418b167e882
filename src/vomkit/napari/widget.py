"""The "Depth cues" dock widget: vomkit's picture of napari's 3-D view, in napari's window.

It takes the selected Image layer as the scan and every 3-D Labels layer as structures
(:mod:`~vomkit.napari.layers`; napari's label colors are the halo colors), maps napari's camera
to a :class:`vomkit.Camera` (:mod:`~vomkit.napari.camera`: angles, zoom, centre, perspective
and the canvas size) and renders on ``vomkit view``'s render thread
(:class:`~vomkit.viewer.worker.RenderWorker`): reduced frames while the camera moves, the
full-quality frame when it stops, effect changes re-applied on the kept buffers without
casting a ray. Its controls are ``vomkit view``'s (the UI state of
:mod:`vomkit.viewer.state`): the transfer function (the layer's contrast limits and colormap,
or a preset), vicinity shading with its occlusion operator, halos, and a halo and a vicinity
checkbox and a halo color per structure.

From Python (``viewer.window.add_plugin_dock_widget("vomkit", "Depth cues")`` returns it):
:attr:`DepthCuesWidget.scene` is the scene shown, napari's camera included (setting it moves
napari's camera and every control), :attr:`DepthCuesWidget.frame` the last full-quality
:class:`vomkit.Frame`; :meth:`~DepthCuesWidget.save_snapshot`,
:meth:`~DepthCuesWidget.save_scene` and :meth:`~DepthCuesWidget.save_turntable` write what
the buttons write.

A layer vomkit cannot render (not 3-D, RGB, labels that do not meet the image) gives one line
in napari's notification area and in the widget, never a traceback; no layer's data is
written.
"""

from __future__ import annotations

import tempfile
import threading
import weakref
from dataclasses import replace
from pathlib import Path

import numpy as np
from napari.layers import Image, Labels
from napari.utils.notifications import show_error, show_info
from qtpy.QtCore import Qt, QTimer, Signal
from qtpy.QtGui import QImage, QPixmap
from qtpy.QtWidgets import (
    QFileDialog,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QScrollArea,
    QSizePolicy,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from ..backends import resolve_backend
from ..errors import VomkitError
from ..options import CHOICE, COLOR, FLAG, WHOLE
from ..outputs import write_png
from ..render import Frame
from ..scene import Scene
from ..transfer import TransferFunction, preset_names
from ..viewer.exports import MAX_SNAPSHOT_EDGE, MIN_SNAPSHOT_EDGE, snapshot_scene
from ..viewer.state import (
    CUSTOM_TF,
    DISPLAY_MODES,
    FIT,
    OPERATOR_TITLES,
    OPTIONS,
    SLIDERS,
    StructureItem,
    hex_color,
    scene_from_ui,
    structure_items,
    ui_from_scene,
)
from ..viewer.worker import RenderResult, RenderWorker
from .camera import (
    CameraMatch,
    camera_model,
    canvas_size,
    is_mirrored,
    napari_camera,
    napari_view,
    unmirrored_orientation,
    vomkit_camera,
)
from .controls import Controls
from .files import SceneFiles, layer_file, save_scene_with_files, scene_files
from .layers import LayerVolume, layer_transfer_function, layers_volume

#: The transfer-function item that follows the layer's contrast limits and colormap.
LAYER_TF = "layer"
#: Frame sizes offered, as fractions of napari's canvas.
RESOLUTIONS = {1.0: "canvas", 0.5: "1/2 canvas", 0.25: "1/4 canvas"}
#: Milliseconds without a camera event after which the view counts as stopped.
SETTLE_MS = 250
#: Milliseconds a burst of layer edits (painting) waits before the volume is made again.
REBUILD_MS = 300
#: Labels of ``vomkit view``'s options (its own words, ``vomkit.viewer.layout``); another
#: option is labelled by its key.
LABELS = {
    "shift": "shift",
    "opacity_threshold": "opacity threshold",
    "lighting": "lighting",
    "background": "background",
    "vicinity_on": "vicinity shading",
    "vicinity_operator": "occlusion operator",
    "vicinity_size": "size (px)",
    "vicinity_size_mm": "size (mm, 0: use px)",
    "vicinity_factor": "factor",
    "vicinity_power": "power",
    "vicinity_color": "color",
    "halo_on": "halos",
    "halo_size": "size (px)",
    "halo_weight": "weight",
    "halo_color": "color",
    "halo_mode": "mode",
}
_CAMERA_EVENTS = ("center", "zoom", "angles", "perspective", "orientation")
_LAYER_EVENTS = ("data", "affine", "scale", "translate", "rotate", "shear")
_DISPLAY_EVENTS = ("contrast_limits", "colormap", "gamma", "opacity")
_LABEL_EVENTS = ("paint", "labels_update", "colormap", "features")


def _image_of(result_image: np.ndarray) -> QImage:
    rgb = np.ascontiguousarray(result_image[..., :3], dtype=np.uint8)
    h, w = rgb.shape[:2]
    return QImage(rgb.data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()


class _WorkerHolder:
    """The widget's render worker, reachable without the widget (closed when it goes)."""

    def __init__(self) -> None:
        self.worker: RenderWorker | None = None

    def close(self) -> None:
        worker, self.worker = self.worker, None
        if worker is not None:
            worker.close(timeout=0.0)


class DepthCuesWidget(QWidget):
    """The "Depth cues" dock widget (see the module docstring).

    ``napari_viewer``: the viewer (npe2 passes it); ``backend``: vomkit's backend (``auto``:
    ``gl`` on a hardware OpenGL device, else ``cpu``).
    """

    result_ready = Signal(object)
    task_done = Signal(str, str)

    def __init__(self, napari_viewer, *, backend: str = "auto", parent=None):
        super().__init__(parent)
        self.viewer = napari_viewer
        self.backend = resolve_backend(backend).name
        self._holder = _WorkerHolder()
        holder = self._holder
        self.destroyed.connect(lambda *_: holder.close())
        self._made: LayerVolume | None = None
        self._layer: Image | None = None
        self._items: list[StructureItem] = []
        self._frame: Frame | None = None
        self._match: CameraMatch | None = None
        self._base = Scene()
        self._own_tf: TransferFunction | None = None
        self._overrides: dict[int, str] = {}
        self._last_error = ""
        self._notes: tuple[str, ...] = ()
        self._connected: list[tuple[object, object]] = []
        self._adjusting = False
        self._watched: list[tuple[object, object]] = []
        #: Frames shown (reduced and full quality) and full-quality frames received.
        self.frames_shown = 0
        self.full_frames = 0
        self.reduced_frames = 0
        self.ui = ui_from_scene(self._base, [], fit=True)
        self.ui["preset"] = LAYER_TF
        self.options = {"follow": True, "level_of_detail": True, "resolution": 1.0}
        self.controls = Controls(self.ui, self._on_setting)
        self.option_controls = Controls(self.options, self._on_option)
        self._settle = QTimer(self, singleShot=True, interval=SETTLE_MS)
        self._settle.timeout.connect(lambda: self._submit(interactive=False))
        self._rebuild_timer = QTimer(self, singleShot=True, interval=REBUILD_MS)
        self._rebuild_timer.timeout.connect(self.rebuild)
        self.result_ready.connect(self._on_result)
        self.task_done.connect(self._on_task_done)
        self._build()
        self._connect_viewer()
        self._pick_layer()
        self.rebuild()

    # -- what a script reads -----------------------------------------------------------------

    @property
    def frame(self) -> Frame | None:
        """The last full-quality frame (buffers, image, scene), as ``vomkit.render`` makes it;
        None before the first."""
        return self._frame

    @property
    def volume(self):
        """The volume rendered (a Volume, or a LazyVolume), None without an Image layer."""
        return None if self._made is None else self._made.volume

    @property
    def layer(self) -> Image | None:
        """The Image layer rendered."""
        return self._layer

    @property
    def camera_match(self) -> CameraMatch | None:
        """The vomkit camera of napari's view, and whether it is exact (see
        :mod:`vomkit.napari.camera`)."""
        return self._match

    @property
    def scene(self) -> Scene:
        """The scene shown now: every control, and napari's camera and canvas size."""
        return self.current_scene()

    @scene.setter
    def scene(self, scene: Scene) -> None:
        """Show ``scene``: every control takes its value, napari's camera moves to its camera
        (:meth:`set_napari_camera`); the frame keeps the canvas's size."""
        if not isinstance(scene, Scene):
            raise VomkitError(f"scene must be a vomkit.Scene, got {type(scene).__name__}")
        if self._made is None:
            raise VomkitError("the Depth cues widget has no Image layer to render")
        tf = scene.transfer_function
        layers = self._layer is not None and tf == layer_transfer_function(self._layer)
        if isinstance(tf, TransferFunction) and not layers:
            self._own_tf = tf
        self._base = self._scene_base(scene)
        ui = ui_from_scene(self._base, self._items, fit=True)
        if isinstance(tf, TransferFunction):
            ui["preset"] = LAYER_TF if layers else CUSTOM_TF
        else:
            ui["preset"] = str(tf)
        self.ui.clear()
        self.ui.update(ui)
        napari_colors = {s.id: s.color for s in self._made.structures}
        self._overrides = {
            sid: hex_color(color)
            for sid, color in scene.halo.structure_colors.items()
            if sid in napari_colors and napari_colors[sid] != color
        }
        self._refresh_tf_items()
        self.controls.show_all()
        self._show_structures()
        self.set_napari_camera(scene.camera)
        self._submit(interactive=False)

    def frame_size(self) -> tuple[int, int]:
        """The frame size: napari's canvas times the chosen resolution."""
        w, h = canvas_size(self.viewer)
        s = float(self.options["resolution"])
        return max(16, round(w * s)), max(16, round(h * s))

    def set_napari_camera(self, camera) -> None:
        """Move napari's camera to show what ``camera`` (a vomkit.Camera) shows."""
        if self._made is None:
            return
        self._unmirror()
        cam = camera_model(self.viewer)
        settings = napari_camera(camera, self._made.volume.bounds_world(), canvas_size(self.viewer))
        self._adjusting = True  # one frame for the move, not one per attribute
        try:
            cam.perspective = settings["perspective"]
            cam.center = settings["center"]
            cam.zoom = settings["zoom"]
            cam.set_view_direction(settings["view_direction"], settings["up_direction"])
        finally:
            self._adjusting = False
        self._camera_moved()

    def idle(self) -> bool:
        """Nothing waiting: no render in flight or due, no timer running."""
        worker = self._holder.worker
        busy = self._settle.isActive() or self._rebuild_timer.isActive()
        return not busy and (worker is None or worker.idle())

    # -- the widget's parts ----------------------------------------------------------------

    def _build(self) -> None:
        outer = QVBoxLayout(self)
        outer.setContentsMargins(4, 4, 4, 4)
        self.picture = QLabel("vomkit's picture of the 3-D view shows here")
        self.picture.setObjectName("vomkit-picture")
        self.picture.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.picture.setMinimumSize(240, 180)
        self.picture.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.picture.setStyleSheet("background-color: #202020; color: #b0b0b0")
        outer.addWidget(self.picture, 3)
        self.status = QLabel("")
        self.status.setObjectName("vomkit-status")
        self.status.setWordWrap(True)
        outer.addWidget(self.status)
        self.message = QLabel("")
        self.message.setObjectName("vomkit-message")
        self.message.setWordWrap(True)
        outer.addWidget(self.message)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        body = QWidget()
        self._body = QVBoxLayout(body)
        scroll.setWidget(body)
        self.settings_area = scroll
        outer.addWidget(scroll, 4)
        self._view_box()
        self._tf_box()
        self._effect_box("Vicinity shading", "vicinity")
        self._effect_box("Halos", "halo")
        self._structures_box = QGroupBox("Structures (napari's Labels layers)")
        self._structures_grid = QGridLayout(self._structures_box)
        self._body.addWidget(self._structures_box)
        self._output_box()
        self._body.addStretch(1)

    def _form(self, title: str) -> QFormLayout:
        box = QGroupBox(title)
        form = QFormLayout(box)
        self._body.addWidget(box)
        return form

    def _option_row(self, form: QFormLayout, option) -> None:
        """The control of one of ``vomkit view``'s options (:data:`vomkit.viewer.state.OPTIONS`:
        its key, kind, slider range), in ``form``."""
        key, label = option.key, LABELS.get(option.key, option.key.replace("_", " "))
        c = self.controls
        if option.kind == FLAG:
            form.addRow(c.check(key, label))
        elif option.kind == CHOICE:
            titles = OPERATOR_TITLES if key == "vicinity_operator" else {}
            form.addRow(label, c.choice(key, {v: titles.get(v, v) for v in option.options()}))
        elif option.kind == COLOR:
            form.addRow(label, c.color(key, label))
        else:
            lo, hi, step = SLIDERS[key]
            form.addRow(label, c.number(key, lo, hi, step, whole=option.kind == WHOLE))

    def _view_box(self) -> None:
        form = self._form("View")
        self.layer_label = QLabel("no Image layer")
        form.addRow("image", self.layer_label)
        o = self.option_controls
        form.addRow(o.check("follow", "follow napari's camera"))
        form.addRow(o.check("level_of_detail", "reduced frames while the camera moves"))
        form.addRow("frame size", o.choice("resolution", RESOLUTIONS))
        form.addRow("display", self.controls.choice("display", DISPLAY_MODES))

    def _tf_items(self) -> dict[str, str]:
        items = {LAYER_TF: "layer (contrast limits, colormap)", "auto": "auto"}
        items.update({name: name for name in preset_names()})
        if self._own_tf is not None:
            items[CUSTOM_TF] = f"the scene's own ({self._own_tf.name})"
        return items

    def _tf_box(self) -> None:
        form = self._form("Transfer function and ray casting")
        self._tf_form = form
        form.addRow("transfer function", self.controls.choice("preset", self._tf_items()))
        for option in OPTIONS:
            if option.group not in ("vicinity", "halo"):
                self._option_row(form, option)

    def _refresh_tf_items(self) -> None:
        old = self.controls.widgets["preset"]
        new = self.controls.choice("preset", self._tf_items())
        self._tf_form.replaceWidget(old, new)
        old.deleteLater()

    def _effect_box(self, title: str, group: str) -> None:
        """Every option of ``vomkit view`` in the scene's ``group`` (vicinity or halo)."""
        form = self._form(title)
        for option in OPTIONS:
            if option.group == group:
                self._option_row(form, option)

    def _output_box(self) -> None:
        form = self._form("Output")
        self.snapshot_edge = QSpinBox()
        self.snapshot_edge.setRange(MIN_SNAPSHOT_EDGE, MAX_SNAPSHOT_EDGE)
        self.snapshot_edge.setValue(1024)
        self.snapshot_edge.setSuffix(" px")
        row = QHBoxLayout()
        row.addWidget(self.snapshot_edge)
        snap = QPushButton("snapshot…")
        snap.setObjectName("vomkit-snapshot")
        snap.clicked.connect(self._ask_snapshot)
        row.addWidget(snap)
        form.addRow("longest side", row)
        save = QPushButton("save scene…")
        save.setObjectName("vomkit-save-scene")
        save.setToolTip("the JSON that vomkit render --scene reads: the same picture")
        save.clicked.connect(self._ask_scene)
        form.addRow(save)
        self.turntable_frames = QSpinBox()
        self.turntable_frames.setRange(2, 3600)
        self.turntable_frames.setValue(36)
        turn = QPushButton("turntable…")
        turn.setObjectName("vomkit-turntable")
        turn.clicked.connect(self._ask_turntable)
        row = QHBoxLayout()
        row.addWidget(self.turntable_frames)
        row.addWidget(turn)
        form.addRow("frames", row)

    # -- structures ------------------------------------------------------------------------

    def _show_structures(self) -> None:
        grid = self._structures_grid
        while grid.count():
            item = grid.takeAt(0)
            if item.widget() is not None:
                item.widget().deleteLater()
        for key in [k for k in self.controls.widgets if k.startswith("s") and "_" in k]:
            if key.split("_")[0][1:].isdigit():
                del self.controls.widgets[key]
        if not self._items:
            grid.addWidget(QLabel("No 3-D Labels layer: add one to pick structures."), 0, 0)
            return
        for col, title in enumerate(("structure", "halo", "vicinity", "halo color")):
            grid.addWidget(QLabel(f"<i>{title}</i>"), 0, col)
        for row, s in enumerate(self._items, start=1):
            name = QLabel(f"<span style='color:{s.color}'>●</span> {s.name} ({s.id})")
            grid.addWidget(name, row, 0)
            grid.addWidget(self.controls.check(s.halo_key, ""), row, 1)
            grid.addWidget(self.controls.check(s.vicinity_key, ""), row, 2)
            color = self.controls.color(s.color_key, f"halo color of {s.name}")
            color.setMaximumWidth(90)
            grid.addWidget(color, row, 3)

    # -- napari's events -------------------------------------------------------------------

    def _connect(self, emitter, callback) -> None:
        emitter.connect(callback)
        self._connected.append((emitter, callback))

    def _connect_viewer(self) -> None:
        cam = camera_model(self.viewer)
        for name in _CAMERA_EVENTS:
            if hasattr(cam.events, name):
                self._connect(getattr(cam.events, name), self._on_camera)
        self._connect(self.viewer.dims.events.ndisplay, self._on_camera)
        layers = self.viewer.layers
        for name in ("inserted", "removed", "moved"):
            self._connect(getattr(layers.events, name), self._on_layers)
        self._connect(layers.selection.events.active, self._on_active)
        canvas = getattr(self.viewer, "canvas", None)
        size = getattr(getattr(canvas, "events", None), "size", None)
        if size is None:  # napari before the canvas model: the viewer's own record
            size = getattr(self.viewer.events, "_canvas_size", None)
        if size is not None:
            self._connect(size, self._on_camera)

    def _watch_layers(self) -> None:
        for emitter, callback in self._watched:
            emitter.disconnect(callback)
        self._watched = []
        if self._layer is not None:
            events = self._layer.events
            for name in _LAYER_EVENTS:
                self._watch(getattr(events, name, None), self._schedule_rebuild)
            for name in _DISPLAY_EVENTS:
                self._watch(getattr(events, name, None), self._on_display)
        for layer in self.viewer.layers:
            if isinstance(layer, Labels):
                for name in (*_LAYER_EVENTS, *_LABEL_EVENTS):
                    self._watch(getattr(layer.events, name, None), self._schedule_rebuild)

    def _watch(self, emitter, callback) -> None:
        if emitter is not None:
            emitter.connect(callback)
            self._watched.append((emitter, callback))

    def _disconnect_all(self) -> None:
        for emitter, callback in (*self._connected, *self._watched):
            try:
                emitter.disconnect(callback)
            except (TypeError, ValueError, RuntimeError):
                pass
        self._connected, self._watched = [], []

    def closeEvent(self, event):  # noqa: N802 - Qt's name
        self._disconnect_all()
        self._holder.close()
        super().closeEvent(event)

    def _pick_layer(self) -> None:
        active = self.viewer.layers.selection.active
        if isinstance(active, Image):
            self._layer = active
            return
        if self._layer is not None and self._layer in self.viewer.layers:
            return
        images = [layer for layer in self.viewer.layers if isinstance(layer, Image)]
        self._layer = images[-1] if images else None

    def _on_active(self, event=None) -> None:
        active = self.viewer.layers.selection.active
        if isinstance(active, Image) and active is not self._layer:
            self._layer = active
            self.rebuild()

    def _on_layers(self, event=None) -> None:
        before = self._layer
        self._pick_layer()
        if self._layer is not before:
            self.rebuild()
        else:
            self._schedule_rebuild()

    def _schedule_rebuild(self, event=None) -> None:
        self._rebuild_timer.start()

    def _on_display(self, event=None) -> None:
        if self.ui.get("preset") == LAYER_TF:
            self._update_base()
            self._submit(interactive=False)

    def _on_camera(self, event=None) -> None:
        if self.options["follow"]:
            self._camera_moved()

    def _camera_moved(self) -> None:
        if self._made is None or self._adjusting or self.viewer.dims.ndisplay != 3:
            return
        self._submit(interactive=True)
        self._settle.start()

    def _on_setting(self, key: str) -> None:
        if key == "preset":
            self._update_base()
        elif key.endswith("_halo_color"):
            sid = int(key.split("_")[0][1:])
            self._overrides[sid] = self.ui[key]
        self._submit(interactive=False)

    def _on_option(self, key: str) -> None:
        if key == "follow" and self.options["follow"]:
            self._unmirror()
        self._submit(interactive=False)

    # -- the volume ------------------------------------------------------------------------

    def _unmirror(self) -> None:
        """Show napari's 3-D view, unmirrored (a camera's picture can be nothing else)."""
        cam = camera_model(self.viewer)
        orientation = getattr(cam, "orientation", None)
        self._adjusting = True
        try:
            if orientation is not None and is_mirrored(orientation):
                cam.orientation = unmirrored_orientation(orientation)
                show_info(
                    "Depth cues: napari's depth axis now points "
                    f"{cam.orientation[0]!s}: its 3-D view showed the scan mirrored, and "
                    "vomkit's picture is a camera's"
                )
            if self.viewer.dims.ndisplay != 3:
                self.viewer.dims.ndisplay = 3
        finally:
            self._adjusting = False

    def rebuild(self) -> None:
        """Make the volume again from the layers (after a layer changed) and render it."""
        self._rebuild_timer.stop()
        self._pick_layer()
        self._watch_layers()
        layer = self._layer
        self.layer_label.setText("no Image layer" if layer is None else layer.name)
        if layer is None:
            self._set_volume(None)
            self._status("select a 3-D Image layer: vomkit renders it here")
            return
        labels = [x for x in self.viewer.layers if isinstance(x, Labels)]
        try:
            made = layers_volume(layer, labels)
        except VomkitError as e:
            self._set_volume(None)
            self._error(str(e))
            return
        self._notes = made.notes
        self._set_volume(made)
        self._unmirror()
        self._submit(interactive=False)

    def _set_volume(self, made: LayerVolume | None) -> None:
        self._holder.close()
        self._made = made
        self._frame = None
        if made is None:
            self._items = []
            self._show_structures()
            self.picture.clear()
            self.picture.setText("no picture: see the message below")
            return
        ref = weakref.ref(self)

        def on_result(result: RenderResult) -> None:
            widget = ref()
            if widget is None:
                return
            try:
                widget.result_ready.emit((worker, result))
            except RuntimeError:  # the widget's Qt object is gone (napari closed it)
                worker.close(timeout=0.0)

        worker = RenderWorker(made.volume, on_result, backend=self.backend)
        self._holder.worker = worker.start()
        old = {
            k: self.ui[k] for k in self.ui if k.startswith("s") and k.split("_")[0][1:].isdigit()
        }
        for key in old:
            del self.ui[key]
        self._items = structure_items(made.volume)
        self._update_base()
        fresh = ui_from_scene(self._base, self._items, fit=True)
        for s in self._items:
            for key in (s.halo_key, s.vicinity_key):
                self.ui[key] = old.get(key, fresh[key])
            self.ui[s.color_key] = self._overrides.get(s.id, fresh[s.color_key])
        self._show_structures()

    def _scene_base(self, scene: Scene) -> Scene:
        """``scene`` as the base of the UI state: its transfer function the chosen one, its
        structures' halo colors napari's (a color the user picked stays)."""
        colors = {s.id: s.color for s in (self._made.structures if self._made else ()) if s.color}
        colors.update(scene.halo.structure_colors)
        return scene.replace(halo=replace(scene.halo, structure_colors=colors))

    def _update_base(self) -> None:
        """The base scene: the transfer function of the chosen item, napari's label colors."""
        choice = self.ui.get("preset", LAYER_TF)
        if choice == LAYER_TF and self._layer is not None:
            tf = layer_transfer_function(self._layer)
        elif choice == CUSTOM_TF and self._own_tf is not None:
            tf = self._own_tf
        else:
            tf = choice if choice in ("auto", *preset_names()) else "auto"
        colors = {s.id: s.color for s in (self._made.structures if self._made else ()) if s.color}
        halo = replace(self._base.halo, structure_colors=colors)
        self._base = self._base.replace(transfer_function=tf, halo=halo)
        for s in self._items:
            if s.id in self._overrides:
                continue
            color = colors.get(s.id)
            self.ui[s.color_key] = hex_color(color) if color is not None else ""

    def _ui_for_scene(self) -> dict:
        ui = dict(self.ui)
        choice = ui.get("preset")
        ui["preset"] = (
            CUSTOM_TF if isinstance(self._base.transfer_function, TransferFunction) else choice
        )
        ui["viewport"] = FIT
        return ui

    def current_scene(self) -> Scene:
        """:attr:`scene`, computed now (raises VomkitError)."""
        if self._made is None:
            raise VomkitError("the Depth cues widget has no Image layer to render")
        match = vomkit_camera(napari_view(self.viewer), self._made.volume.bounds_world())
        self._match = match
        scene = scene_from_ui(
            self._ui_for_scene(), self._base, self._items, camera=match.camera,
            fitted=self.frame_size(),
        )  # fmt: skip
        return scene.replace(volume=layer_file(self._layer))

    # -- rendering -------------------------------------------------------------------------

    def _submit(self, *, interactive: bool) -> None:
        worker = self._holder.worker
        if worker is None or self.viewer.dims.ndisplay != 3:
            return
        try:
            scene = self.current_scene()
        except VomkitError as e:
            self._error(str(e))
            return
        lod = interactive and self.options["level_of_detail"]
        worker.submit(scene, self.ui.get("display", "final"), interactive=lod)

    def _on_result(self, item) -> None:
        worker, result = item
        if worker is not self._holder.worker:
            return  # a frame of a volume the widget has let go
        if result.error:
            self._error(result.error)
            return
        self.frames_shown += 1
        if result.reduced:
            self.reduced_frames += 1
        else:
            self.full_frames += 1
            if result.frame is not None:
                self._frame = result.frame
        self._show_picture(result.image)
        self._report(result)

    def _show_picture(self, image: np.ndarray) -> None:
        self._pixmap = QPixmap.fromImage(_image_of(image))
        self._fit_picture()

    def _fit_picture(self) -> None:
        pixmap = getattr(self, "_pixmap", None)
        if pixmap is not None:
            size = self.picture.size()
            self.picture.setPixmap(
                pixmap.scaled(
                    size,
                    Qt.AspectRatioMode.KeepAspectRatio,
                    Qt.TransformationMode.SmoothTransformation,
                )
            )

    def resizeEvent(self, event):  # noqa: N802 - Qt's name
        super().resizeEvent(event)
        self._fit_picture()

    def _report(self, result: RenderResult) -> None:
        h, w = result.image.shape[:2]
        what = f"reduced frame {w}x{h}" if result.reduced else f"full-quality frame {w}x{h}"
        cast = f"ray casting {result.raycast_s * 1e3:.0f} ms" if result.recast else "buffers kept"
        parts = [f"{what}: {cast}, effects {result.effects_s * 1e3:.0f} ms ({self.backend})"]
        match = self._match
        if match is not None and not match.exact:
            parts.append(match.note)
        parts.extend(self._notes)
        self._status(" · ".join(parts))
        self._last_error = ""
        self.message.setText("")

    def _status(self, text: str) -> None:
        self.status.setText(text)

    def _error(self, message: str) -> None:
        """One line in napari's notification area (once per message) and in the widget."""
        self.message.setText(f"<span style='color:#e53935'>{message}</span>")
        if message != self._last_error:
            self._last_error = message
            show_error(f"Depth cues: {message}")

    # -- output ----------------------------------------------------------------------------

    def save_snapshot(self, path, edge: int | None = None, *, scene: Scene | None = None) -> Path:
        """Render the current view (or ``scene``) at full quality with its longest side
        ``edge`` pixels (default the spin box's) and write it to ``path`` (PNG)."""
        worker = self._holder.worker
        if worker is None:
            raise VomkitError("the Depth cues widget has no Image layer to render")
        scene = snapshot_scene(scene or self.current_scene(), edge or self.snapshot_edge.value())
        result = worker.render_now(scene, "final", keep=False)
        if result.error:
            raise VomkitError(result.error)
        path = Path(path)
        write_png(path, result.image)
        return path

    def save_scene(self, path) -> SceneFiles:
        """Write the scene (``.json``) that ``vomkit render --scene`` renders as this widget
        does, with the files it reads (:func:`vomkit.napari.files.scene_files`)."""
        if self._made is None:
            raise VomkitError("the Depth cues widget has no Image layer to render")
        return save_scene_with_files(self.current_scene(), self._layer, self._made, Path(path))

    def save_turntable(
        self, path, frames: int | None = None, *, scene: Scene | None = None
    ) -> Path:
        """A turntable of the current scene (or ``scene``) through
        :func:`vomkit.batch.render_turntable` (in this process): ``frames`` views a full turn
        about the up axis, written to ``path`` (``.gif``, ``.webp``, ``.mp4``, ``.webm`` or
        a folder)."""
        from ..batch import render_turntable

        if self._made is None:
            raise VomkitError("the Depth cues widget has no Image layer to render")
        scene = scene or self.current_scene()
        count = int(frames or self.turntable_frames.value())
        with tempfile.TemporaryDirectory(prefix="vomkit-turntable-") as folder:
            files = scene_files(self._layer, self._made, Path(folder), "turntable")
            try:
                render_turntable(
                    files.volume, scene, path, frames=count, labels=files.labels,
                    backend=self.backend, progress=False,
                )  # fmt: skip
            except ImportError as e:  # PyAV, for MP4 and WebM
                raise VomkitError(
                    f"{path}: this movie needs {e.name or 'PyAV'}: pip install 'vomkit[batch]' "
                    "(a .gif or .webp needs nothing more)"
                ) from None
        return Path(path)

    def _run_task(self, what: str, job) -> None:
        """Run ``job()`` on a thread; its result or error shows when it ends."""
        self._status(f"{what}…")

        def run() -> None:
            try:
                done = job()
                self.task_done.emit(f"wrote {done}", "")
            except (VomkitError, OSError) as e:
                self.task_done.emit("", str(e))

        threading.Thread(target=run, name=f"vomkit-{what}", daemon=True).start()

    def _on_task_done(self, message: str, error: str) -> None:
        if error:
            self._error(error)
        else:
            self._status(message)
            show_info(f"Depth cues: {message}")

    def _ask(self, title: str, default: str, pattern: str) -> str:
        path, _ = QFileDialog.getSaveFileName(self, title, default, pattern)
        return path

    def _scene_or_error(self) -> Scene | None:
        try:
            return self.current_scene()
        except VomkitError as e:
            self._error(str(e))
            return None

    def _ask_snapshot(self) -> None:
        path = self._ask("Save a snapshot", "vomkit-snapshot.png", "PNG (*.png)")
        scene = self._scene_or_error() if path else None
        if scene is not None:  # the scene is read here, on napari's thread
            edge = self.snapshot_edge.value()
            self._run_task("snapshot", lambda: self.save_snapshot(path, edge, scene=scene))

    def _ask_scene(self) -> None:
        path = self._ask("Save the scene", "vomkit-scene.json", "scene (*.json)")
        if path:
            try:
                files = self.save_scene(path)
            except (VomkitError, OSError) as e:
                self._error(str(e))
                return
            names = ", ".join(str(p) for p in files.written)
            self._status(f"wrote {names}")

    def _ask_turntable(self) -> None:
        path = self._ask("Save a turntable", "vomkit-turntable.gif", "movie (*.gif *.webp *.mp4)")
        scene = self._scene_or_error() if path else None
        if scene is not None:
            frames = self.turntable_frames.value()
            self._run_task("turntable", lambda: self.save_turntable(path, frames, scene=scene))


def depth_cues_widget(napari_viewer) -> DepthCuesWidget:
    """npe2's widget command: the "Depth cues" dock widget of ``napari_viewer``."""
    return DepthCuesWidget(napari_viewer)


__all__ = ["DepthCuesWidget", "depth_cues_widget"]
