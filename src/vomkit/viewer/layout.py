"""The viewer page's widget tree (trame, Vuetify 3): the controls and where they sit.

The behaviour behind them is :class:`~vomkit.viewer.app.ViewerApp` (the controller); this
module only lays the widgets out (:mod:`~vomkit.viewer.widgets`) and binds them to the app's
state keys and methods. The picture fills the page beside the drawer; the orientation
letters sit at its edges, the six axis-view buttons above it.
"""

from __future__ import annotations

from .cropping import CROP_KEYS, CROP_LABELS
from .exports import (
    DOWNLOAD_PNG,
    DOWNLOAD_SCENE,
    DOWNLOAD_SNAPSHOT,
    MAX_SNAPSHOT_EDGE,
    MIN_SNAPSHOT_EDGE,
)
from .orientation import AXIS_VIEWS
from .state import FIT, SLIDER_UNITS
from .widgets import (
    color_button,
    curve_editor,
    download_click,
    enable,
    file_row,
    range_slider,
    select,
    slider,
    switch,
)

AREA_NAME = "vomkit_view"
EVENT_THROTTLE_MS = 10
#: Deprecated name of :func:`vomkit.viewer.widgets.download_click`.
_download_click = download_click

_EDGE = "position: absolute; pointer-events: none; font-weight: 600; color: #e53935; "
_LETTERS = {
    "left": _EDGE + "left: 6px; top: 50%; transform: translateY(-50%)",
    "right": _EDGE + "right: 6px; top: 50%; transform: translateY(-50%)",
    "top": _EDGE + "top: 4px; left: 50%; transform: translateX(-50%)",
    "bottom": _EDGE + "bottom: 4px; left: 50%; transform: translateX(-50%)",
}


def build_layout(app) -> None:
    """The page's widget tree for ``app`` (a :class:`~vomkit.viewer.app.ViewerApp`): its
    controls bind to the app's state and call its methods."""
    from trame.ui.vuetify3 import SinglePageWithDrawerLayout
    from trame.widgets import html, rca
    from trame.widgets import vuetify3 as v3

    enable(app.server)
    units = {**SLIDER_UNITS, "shift": app.shift_unit}

    def number_slider(key: str, label: str, **kw):
        slider(key, label, app.ranges[key], units.get(key, ""), **kw)

    with SinglePageWithDrawerLayout(app.server, full_height=True) as layout:
        layout.title.set_text("vomkit view")
        with layout.toolbar:
            v3.VSpacer()
            html.Div("{{ source }}", classes="text-caption mx-4")
            html.Div("{{ backend_name }}", classes="text-caption mx-4 vk-backend")
            v3.VBtn(
                "reset camera",
                click=app.reset_camera,
                prepend_icon="mdi-camera-retake",
                variant="text",
                classes="vk-reset",
            )
        with layout.drawer as drawer:
            drawer.width = 360
            with v3.VExpansionPanels(
                multiple=True,
                variant="accordion",
                v_model=("panels", ["p0", "p1", "p2", "p3", "p4", "p5"]),
            ):
                with v3.VExpansionPanel(value="p0", title="Transfer function and ray casting"):
                    with v3.VExpansionPanelText():
                        select("preset", "tf_items", "preset")
                        _curve_panel(app, html, v3)
                        number_slider("shift", "shift")
                        number_slider("opacity_threshold", "opacity threshold")
                        switch("lighting", "lighting")
                        color_button("background", "background")
                with v3.VExpansionPanel(value="p1", title="Vicinity shading"):
                    with v3.VExpansionPanelText():
                        switch("vicinity_on", "vicinity shading")
                        select(
                            "vicinity_operator",
                            "operator_items",
                            "occlusion operator",
                            classes="my-2",
                        )
                        number_slider(
                            "vicinity_size", "size (px)", disabled=("vicinity_size_mm > 0",)
                        )
                        number_slider("vicinity_size_mm", "size (mm, 0: use px)")
                        number_slider("vicinity_factor", "factor")
                        number_slider("vicinity_power", "power")
                        color_button("vicinity_color", "color")
                with v3.VExpansionPanel(value="p2", title="Halos"):
                    with v3.VExpansionPanelText():
                        switch("halo_on", "halos")
                        number_slider("halo_size", "size")
                        number_slider("halo_weight", "weight")
                        with html.Div(classes="d-flex align-center ga-2 mt-1"):
                            color_button("halo_color", "color")
                            with v3.VBtnToggle(
                                v_model=("halo_mode",),
                                mandatory=True,
                                density="compact",
                                variant="outlined",
                                divided=True,
                                classes="vk-halo-mode",
                            ):
                                v3.VBtn("blend", value="blend", size="small")
                                v3.VBtn("additive", value="additive", size="small")
                with v3.VExpansionPanel(value="p3", title="Structures"):
                    with v3.VExpansionPanelText():
                        _structures_panel(app, html, v3, color_button)
                with v3.VExpansionPanel(value="p5", title="Crop box (world mm)"):
                    with v3.VExpansionPanelText():
                        _crop_panel(app, v3)
                with v3.VExpansionPanel(value="p4", title="View and saving"):
                    with v3.VExpansionPanelText():
                        _view_panel(app, html, v3)
        with layout.content:
            _picture(app, html, v3, rca)


def _curve_panel(app, html, v3) -> None:
    """The opacity curve over the histogram, and a button that undoes the edits."""
    html.Div(
        "opacity curve: drag a point, double-click to add or remove one",
        classes="text-caption text-medium-emphasis",
    )
    curve_editor(
        points=("opacity_points",),
        offset=("tf_shift + shift",),
        histogram=("curve_histogram",),
        update_points="opacity_points = $event",
        start="dragging = true",
        end="dragging = false",
        classes="vk-curve-editor",
    )
    with html.Div(classes="d-flex align-center ga-2 mb-1"):
        v3.VBtn(
            "reset curve",
            click=app.reset_curve,
            size="x-small",
            variant="outlined",
            disabled=("!curve_edited",),
            classes="vk-reset-curve",
        )
        html.Span(
            "edited",
            v_show=("curve_edited",),
            classes="text-caption text-warning vk-curve-edited",
        )


def _crop_panel(app, v3) -> None:
    """A range slider per world axis (RAS mm): outside the box, space is empty."""
    for key in CROP_KEYS:
        range_slider(key, CROP_LABELS[key], f"crop_ranges.{key}", "mm")
    v3.VBtn(
        "reset crop",
        click=app.reset_crop,
        size="x-small",
        variant="outlined",
        classes="vk-reset-crop mt-1",
    )


def _view_panel(app, html, v3) -> None:
    select("viewport", "viewport_items", "frame size (fit: fill the window)")
    select(
        "pixel_ratio_cap",
        "pixel_ratio_items",
        "pixel ratio cap (HiDPI screens; fit only)",
        disabled=(f"viewport !== '{FIT}'",),
    )
    switch("level_of_detail", "level of detail (reduced frames while moving)")
    select("display", "display_items", "display")
    file_row(
        app, "png", "PNG file name", "PNG", "mdi-image",
        app.save_png, app.download_png, DOWNLOAD_PNG, "image/png",
    )  # fmt: skip
    file_row(
        app, "scene", "scene file name (vomkit render --scene)", "scene",
        "mdi-content-save", app.save_scene, app.download_scene,
        DOWNLOAD_SCENE, "application/json",
    )  # fmt: skip
    with html.Div(classes="d-flex align-center ga-2 mt-2"):
        html.Span("snapshot, longest side", classes="text-body-2")
        _snapshot_edge()
    file_row(
        app, "snapshot", "snapshot file name (the view at that size)", "snapshot",
        "mdi-camera", app.save_snapshot, app.download_snapshot,
        DOWNLOAD_SNAPSHOT, "image/png",
    )  # fmt: skip


def _snapshot_edge():
    from .widgets import number

    number("snapshot_edge", (MIN_SNAPSHOT_EDGE, MAX_SNAPSHOT_EDGE, 1), "px")


def _picture(app, html, v3, rca) -> None:
    """The axis-view buttons, the picture with its orientation letters, the readouts."""
    fit = f"viewport === '{FIT}'"
    with html.Div(
        classes="d-flex flex-column pa-2 ga-1",
        style=(  # the main area beside the drawer (VMain's layout variables)
            "position: fixed; top: var(--v-layout-top, 64px); left: var(--v-layout-left, 0px); "
            "right: var(--v-layout-right, 0px); bottom: var(--v-layout-bottom, 0px); "
            "min-height: 240px; overflow: hidden"
        ),
    ):
        with html.Div(classes="d-flex align-center ga-1 flex-wrap vk-axis-views"):
            html.Span("view from", classes="text-caption mr-1")
            for side in AXIS_VIEWS:
                v3.VBtn(
                    side,
                    click=(app.view_from, f"['{side}']"),
                    size="x-small",
                    variant="tonal",
                    classes=f"vk-view-{side}",
                )
        with html.Div(
            style=(
                f"{fit} ? {{ flex: '1 1 auto', minHeight: 0, position: 'relative' }} : "
                "{ position: 'relative', width: frame_size[0] + 'px', "
                "height: frame_size[1] + 'px', flex: '0 0 auto' }",
            ),
            classes="vk-picture",
        ):
            with html.Div(  # its own layout box: the letters never resize the area
                style="position: absolute; inset: 0; pointer-events: none; overflow: hidden; "
                "contain: strict; z-index: 1",
                classes="vk-orient",
            ):
                for edge, style in _LETTERS.items():
                    html.Div(f"{{{{ orient.{edge} }}}}", classes=f"vk-orient-{edge}", style=style)
            area = rca.RemoteControlledArea(
                name=AREA_NAME,
                display="image",
                event_throttle_ms=EVENT_THROTTLE_MS,
                send_mouse_move=False,
                image_style=("{ width: '100%', height: '100%', display: 'block' }",),
                style="position: absolute; inset: 0; outline: 1px solid #8884; cursor: grab",
                classes="vk-area",
            )
            area.add_view_handler(app.adapter)
        # The readouts keep one height, so that a message never resizes the picture.
        line = "white-space: nowrap; overflow: hidden; text-overflow: ellipsis; height: 1.4em"
        with html.Div(style="flex: 0 0 auto; height: 7.2em; overflow: hidden"):
            html.Div("{{ stats }}", classes="vk-stats text-body-2", style=line)
            html.Div("{{ camera_text }}", classes="vk-camera text-body-2", style=line)
            html.Div("{{ message }}", classes="vk-message text-body-2 text-success", style=line)
            html.Div("{{ error }}", classes="vk-error text-body-2 text-error", style=line,
                     title=("error",))  # fmt: skip
            html.Div(
                "drag: orbit · shift-drag or right-drag: pan · wheel: zoom",
                classes="text-caption text-medium-emphasis",
                style=line,
            )
        html.Div(  # for tests and scripts: frames pushed, and whether all is done
            "{{ frames }} {{ settled ? 'settled' : 'busy' }}",
            classes="vk-frames",
            style="display: none",
        )
        html.Div("{{ queued }}", classes="vk-queued", style="display: none")
        html.Div("{{ frame_timing }}", classes="vk-timing", style="display: none")


def _structures_panel(app, html, v3, color_button) -> None:
    if not app.structures:
        html.Div(
            "No labels: give vomkit view --labels FILE to pick structures.",
            classes="text-body-2",
        )
        return
    with html.Div(classes="vk-structures"):
        with html.Div(classes="d-flex text-caption text-medium-emphasis"):
            html.Span("structure", style="flex: 1")
            html.Span("halo", style="width: 48px")
            html.Span("vicinity", style="width: 56px")
            html.Span("halo color", style="width: 96px")
        for s in app.structures:
            with html.Div(classes=f"d-flex align-center vk-structure vk-structure-{s.id}"):
                with html.Div(style="flex: 1", classes="text-body-2 text-truncate"):
                    v3.VIcon("mdi-circle", color=s.color, size="small", classes="mr-1")
                    html.Span(f"{s.name} ({s.id})")
                with html.Div(style="width: 48px"):
                    v3.VCheckboxBtn(
                        v_model=(s.halo_key,),
                        density="compact",
                        classes=f"vk-halo-{s.id}",
                    )
                with html.Div(style="width: 56px"):
                    v3.VCheckboxBtn(
                        v_model=(s.vicinity_key,),
                        density="compact",
                        classes=f"vk-vicinity-{s.id}",
                    )
                with html.Div(style="width: 96px"):
                    color_button(
                        s.color_key,
                        "",
                        model=f"({s.color_key} || halo_color)",
                        update=f"{s.color_key} = $event",
                        clear=f"{s.color_key} = ''",
                    )
