"""The page's building blocks: a slider with its number and unit, a color button, a file
row, the opacity curve editor; and the web module that serves the page's own components
(``web/vk-viewer.js``: ``<vk-number>``, ``<vk-curve-editor>``; ``web/vk-viewer.css``).

Only widget construction: the behaviour is :class:`~vomkit.viewer.app.ViewerApp`'s.
"""

from __future__ import annotations

from pathlib import Path

#: Served at ``/vomkit_viewer/``: the page's own Vue components.
WEB = {
    "serve": {"vomkit_viewer": str(Path(__file__).with_name("web"))},
    "scripts": ["vomkit_viewer/vk-viewer.js"],
    "styles": ["vomkit_viewer/vk-viewer.css"],
    "vue_use": ["vomkit_viewer"],
}


def css_name(key: str) -> str:
    return key.replace("_", "-")


def enable(server) -> None:
    """Serve the page's own components from ``server``."""
    server.enable_module(WEB)


# What every slider of the page shares: compact, no hint line, and the ``dragging`` mark
# while a thumb moves (the app renders at a reduced level of detail until it is let go).
_SLIDER = {
    "hide_details": True,
    "density": "compact",
    "start": "dragging = true",
    "end": "dragging = false",
}


def switch(key: str, label: str, **kw):
    """A compact switch for the boolean state key ``key`` (CSS class ``vk-<key>``)."""
    from trame.widgets import vuetify3 as v3

    classes = f"vk-{css_name(key)} {kw.pop('classes', '')}".strip()
    return v3.VSwitch(v_model=(key,), label=label, density="compact", hide_details=True,
                      color="primary", classes=classes, **kw)  # fmt: skip


def select(key: str, items: str, label: str, **kw):
    """A compact select of the state key ``key`` among the state list ``items``."""
    from trame.widgets import vuetify3 as v3

    classes = f"vk-{css_name(key)} {kw.pop('classes', 'mb-2')}".strip()
    return v3.VSelect(v_model=(key,), items=(items,), label=label, density="compact",
                      hide_details=True, classes=classes, **kw)  # fmt: skip


def slider(key: str, label: str, bounds: tuple[float, float, float], unit: str = "", **kw):
    """A slider over ``bounds`` (min, max, step) for the state key ``key``, with the value as
    a number with its ``unit`` beside it, typed into (checked in the page by ``vk-number``,
    and again on the server). Moving the thumb marks the state ``dragging`` (reduced level
    of detail until it is let go)."""
    from trame.widgets import html
    from trame.widgets import vuetify3 as v3

    lo, hi, step = bounds
    name = css_name(key)
    html.Div(label, classes=f"text-caption text-medium-emphasis mt-1 vk-{name}-label")
    with v3.VSlider(
        v_model=(key,), min=lo, max=hi, step=step, classes=f"vk-{name} mb-1", **_SLIDER, **kw
    ):
        with v3.Template(v_slot_append=True):
            number(key, bounds, unit)


def number(key: str, bounds: tuple, unit: str, *, model=None, update=None, name=None):
    """``<vk-number>`` for the state key ``key``: typed numbers in ``bounds`` (min, max,
    step; each a number or a JavaScript expression) are committed, others refused in the
    page. ``model`` and ``update``: the expression shown and the assignment made (one end
    of a pair); ``name``: the CSS class ``vk-<name>-value`` (``key``'s by default)."""
    from trame_client.widgets.core import AbstractElement

    lo, hi, step = (v if isinstance(v, str) else repr(v) for v in bounds)

    class Number(AbstractElement):
        def __init__(self, **kwargs):
            super().__init__("vk-number", **kwargs)
            self._attr_names += ["min", "max", "step", "unit", ("model_value", "modelValue")]
            self._event_names += [("update_modelValue", "update:modelValue")]

    return Number(
        model_value=(model or key,),
        min=(lo,),
        max=(hi,),
        step=(step,),
        unit=unit,
        update_modelValue=update or f"{key} = $event",
        classes=f"vk-{css_name(name or key)}-value",
    )


def range_slider(key: str, label: str, ranges: str, unit: str = ""):
    """A range slider for the pair ``[low, high]`` of the state key ``key`` over
    ``ranges`` (a JavaScript expression of [min, max, step]), its thumbs kept in order,
    with both ends as typed numbers (a low end above the high end, or a high end below the
    low end, is refused in the page; the server checks the pair again). Moving a thumb
    marks the state ``dragging``, as :func:`slider` does."""
    from trame.widgets import html
    from trame.widgets import vuetify3 as v3

    name = css_name(key)
    lo, hi, step = f"{ranges}[0]", f"{ranges}[1]", f"{ranges}[2]"
    html.Div(label, classes=f"text-caption text-medium-emphasis mt-1 vk-{name}-label")
    with v3.VRangeSlider(
        v_model=(key,), min=(lo,), max=(hi,), step=(step,), classes=f"vk-{name} mb-1", **_SLIDER
    ):
        with v3.Template(v_slot_prepend=True):
            number(key, (lo, f"{key}[1]", step), "", model=f"{key}[0]",
                   update=f"{key} = [$event, {key}[1]]", name=f"{key}_low")  # fmt: skip
        with v3.Template(v_slot_append=True):
            number(key, (f"{key}[0]", hi, step), unit, model=f"{key}[1]",
                   update=f"{key} = [{key}[0], $event]", name=f"{key}_high")  # fmt: skip


def curve_editor(**kwargs):
    """``<vk-curve-editor>``: the opacity points over the histogram (``web/vk-viewer.js``)."""
    from trame_client.widgets.core import AbstractElement

    class CurveEditor(AbstractElement):
        def __init__(self, **kw):
            super().__init__("vk-curve-editor", **kw)
            self._attr_names += ["points", "offset", "histogram"]
            self._event_names += [("update_points", "update:points"), "start", "end"]

    return CurveEditor(**kwargs)


def color_button(key: str, label: str, model=None, update=None, clear=None):
    """A swatch button opening a color picker for the state key ``key``."""
    from trame.widgets import html
    from trame.widgets import vuetify3 as v3

    model = model or key
    with v3.VMenu(close_on_content_click=False, location="end"):
        with v3.Template(v_slot_activator="{ props }"):
            with v3.VBtn(
                v_bind="props",
                size="small",
                variant="outlined",
                classes=f"vk-{css_name(key)}-btn text-none",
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


def file_row(app, key, label, what, icon, save, download, filename, mime):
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
            click=download_click(app, download, filename, mime),
            size="small",
            prepend_icon="mdi-download",
            classes=f"vk-download-{key}",
        )


def download_click(app, trigger, name: str, mime: str) -> str:
    """A click handler that fetches ``trigger``'s content and has the browser save it."""
    t = app.ctrl.trigger_name(trigger)
    return f"trigger('{t}').then((data) => data && utils.download('{name}', data, '{mime}'))"
