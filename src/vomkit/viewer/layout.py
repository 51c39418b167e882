"""The viewer page's widget tree (trame, Vuetify 3): the controls and where they sit.

The behaviour behind them is :class:`~vomkit.viewer.app.ViewerApp` (the controller); this
module only lays the widgets out and binds them to the app's state keys and methods.
"""

from __future__ import annotations

from .state import SLIDERS

AREA_NAME = "vomkit_view"
EVENT_THROTTLE_MS = 10
#: The names the browser saves downloads under.
DOWNLOAD_PNG = "vomkit-view.png"
DOWNLOAD_SCENE = "vomkit-view.json"


def _file_row(app, key, label, what, icon, save, download, filename, mime):
    """A file-name field with "save <what>" (that name in the server's output folder) and
    "download <what>" (to the browser) buttons; ``key`` names the state variable and the
    CSS classes."""
    from trame.widgets import html
    from trame.widgets import vuetify3 as v3

    v3.VTextField(
        v_model=(f"{key}_path",),
        label=label,
        hint=("'saved in ' + output_dir",),
        persistent_hint=True,
        density="compact",
        classes=f"vk-{key}-path mb-1",
    )
    with html.Div(classes="d-flex ga-2 mb-2"):
        v3.VBtn(
            f"save {what}",
            click=save,
            size="small",
            prepend_icon=icon,
            classes=f"vk-save-{key}",
        )
        v3.VBtn(
            f"download {what}",
            click=_download_click(app, download, filename, mime),
            size="small",
            prepend_icon="mdi-download",
            classes=f"vk-download-{key}",
        )


def _download_click(app, trigger, name: str, mime: str) -> str:
    """A click handler that fetches ``trigger``'s content and has the browser save it."""
    t = app.ctrl.trigger_name(trigger)
    return f"trigger('{t}').then((data) => data && utils.download('{name}', data, '{mime}'))"


def build_layout(app) -> None:
    """The page's widget tree for ``app`` (a :class:`~vomkit.viewer.app.ViewerApp`): its
    controls bind to the app's state and call its methods."""
    from trame.ui.vuetify3 import SinglePageWithDrawerLayout
    from trame.widgets import html, rca
    from trame.widgets import vuetify3 as v3

    def slider(key: str, label: str, **kw):
        lo, hi, step = SLIDERS[key]
        v3.VSlider(
            v_model=(key,),
            label=label,
            min=lo,
            max=hi,
            step=step,
            thumb_label=True,
            hide_details=True,
            density="compact",
            classes=f"vk-{key.replace('_', '-')} my-1",
            **kw,
        )

    def color_button(key: str, label: str, model=None, update=None, clear=None):
        model = model or key
        with v3.VMenu(close_on_content_click=False, location="end"):
            with v3.Template(v_slot_activator="{ props }"):
                with v3.VBtn(
                    v_bind="props",
                    size="small",
                    variant="outlined",
                    classes=f"vk-{key.replace('_', '-')}-btn text-none",
                ):
                    html.Span(
                        style=(
                            f"{{ background: {model}, width: '14px', height: '14px', "
                            "border: '1px solid #8888', borderRadius: '2px', "
                            f"marginRight: '{6 if label else 0}px' }}",
                        )
                    )
                    if label:
                        html.Span(label)
            with v3.VCard():
                v3.VColorPicker(
                    model_value=(model,),
                    update_modelValue=update or f"{key} = $event",
                    modes=("['hex', 'rgb']",),
                    mode="hex",
                    show_swatches=True,
                )
                if clear:
                    v3.VBtn("use the halo color", click=clear, size="small", variant="text")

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
                v_model=("panels", ["p0", "p1", "p2", "p3", "p4"]),
            ):
                with v3.VExpansionPanel(value="p0", title="Transfer function and ray casting"):
                    with v3.VExpansionPanelText():
                        v3.VSelect(
                            v_model=("preset",),
                            items=("tf_items",),
                            label="preset",
                            density="compact",
                            hide_details=True,
                            classes="vk-preset mb-2",
                        )
                        slider("shift", "shift")
                        slider("opacity_threshold", "opacity threshold")
                        v3.VSwitch(
                            v_model=("shading",),
                            label="shading",
                            density="compact",
                            hide_details=True,
                            color="primary",
                            classes="vk-shading",
                        )
                        color_button("background", "background")
                with v3.VExpansionPanel(value="p1", title="Vicinity shading"):
                    with v3.VExpansionPanelText():
                        v3.VSwitch(
                            v_model=("vicinity_on",),
                            label="vicinity shading",
                            density="compact",
                            hide_details=True,
                            color="primary",
                            classes="vk-vicinity-on",
                        )
                        v3.VSelect(
                            v_model=("vicinity_operator",),
                            items=("operator_items",),
                            label="occlusion operator",
                            density="compact",
                            hide_details=True,
                            classes="vk-vicinity-operator my-2",
                        )
                        slider("vicinity_size", "size (px)", disabled=("vicinity_size_mm > 0",))
                        slider("vicinity_size_mm", "size (mm, 0: use px)")
                        slider("vicinity_factor", "factor")
                        slider("vicinity_power", "power")
                        color_button("vicinity_color", "color")
                with v3.VExpansionPanel(value="p2", title="Halos"):
                    with v3.VExpansionPanelText():
                        v3.VSwitch(
                            v_model=("halo_on",),
                            label="halos",
                            density="compact",
                            hide_details=True,
                            color="primary",
                            classes="vk-halo-on",
                        )
                        slider("halo_size", "size")
                        slider("halo_weight", "weight")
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
                with v3.VExpansionPanel(value="p4", title="View and saving"):
                    with v3.VExpansionPanelText():
                        v3.VSelect(
                            v_model=("viewport",),
                            items=("viewport_items",),
                            label="viewport size (px)",
                            density="compact",
                            hide_details=True,
                            classes="vk-viewport mb-2",
                        )
                        v3.VSelect(
                            v_model=("display",),
                            items=("display_items",),
                            label="display",
                            density="compact",
                            hide_details=True,
                            classes="vk-display mb-2",
                        )
                        _file_row(
                            app, "png", "PNG file name", "PNG", "mdi-image",
                            app.save_png, app.download_png, DOWNLOAD_PNG, "image/png",
                        )  # fmt: skip
                        _file_row(
                            app, "scene", "scene file name (vomkit render --scene)", "scene",
                            "mdi-content-save", app.save_scene, app.download_scene,
                            DOWNLOAD_SCENE, "application/json",
                        )  # fmt: skip
        with layout.content:
            with html.Div(classes="pa-4 d-flex flex-column align-start ga-2"):
                area = rca.RemoteControlledArea(
                    name=AREA_NAME,
                    display="image",
                    event_throttle_ms=EVENT_THROTTLE_MS,
                    send_mouse_move=False,
                    image_style=("{ width: viewport + 'px', height: viewport + 'px' }",),
                    style=(
                        "{ width: viewport + 'px', height: viewport + 'px', "
                        "outline: '1px solid #8884', cursor: 'grab' }",
                    ),
                    classes="vk-area",
                )
                area.add_view_handler(app.adapter)
                html.Div("{{ stats }}", classes="vk-stats text-body-2")
                html.Div("{{ camera_text }}", classes="vk-camera text-body-2")
                html.Div("{{ message }}", classes="vk-message text-body-2 text-success")
                html.Div("{{ error }}", classes="vk-error text-body-2 text-error")
                html.Div(  # for tests and scripts: frames pushed, and whether all is done
                    "{{ frames }} {{ settled ? 'settled' : 'busy' }}",
                    classes="vk-frames",
                    style="display: none",
                )
                html.Div("{{ queued }}", classes="vk-queued", style="display: none")
                html.Div(
                    "drag: orbit · shift-drag or right-drag: pan · wheel: zoom",
                    classes="text-caption text-medium-emphasis",
                )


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
