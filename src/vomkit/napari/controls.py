"""The widget's Qt controls, each bound to one key of the viewer's UI state.

The "Depth cues" widget keeps the UI state of ``vomkit view`` (:mod:`vomkit.viewer.state`: a
flat dict, one key per control, turned into a Scene by ``scene_from_ui``), so that each
control means here what it means in the browser viewer. A :class:`Controls` makes a Qt widget
per key, shows the state's value and writes the value back when the user changes it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from qtpy.QtGui import QColor
from qtpy.QtWidgets import (
    QCheckBox,
    QColorDialog,
    QComboBox,
    QDoubleSpinBox,
    QPushButton,
    QSpinBox,
    QWidget,
)

from ..viewer.state import hex_color, rgb_color


def _swatch(button: QPushButton, text: str) -> None:
    """Show the color ``text`` (``#rrggbb``) on ``button``."""
    color = QColor(text)
    ink = "#000000" if color.lightnessF() > 0.5 else "#ffffff"
    button.setText(text)
    button.setStyleSheet(f"background-color: {text}; color: {ink}")


class Controls:
    """Qt controls bound to ``state`` (the UI dict); ``changed(key)`` runs after each edit."""

    def __init__(self, state: dict[str, Any], changed: Callable[[str], None]):
        self.state = state
        self.changed = changed
        self.widgets: dict[str, QWidget] = {}
        self._setters: dict[str, Callable[[Any], None]] = {}

    def _bind(self, key: str, widget: QWidget, setter: Callable[[Any], None]) -> QWidget:
        widget.setObjectName(f"vomkit-{key}")
        self.widgets[key] = widget
        self._setters[key] = setter
        return widget

    def _set(self, key: str, value: Any) -> None:
        self.state[key] = value
        self.changed(key)

    def show(self, key: str) -> None:
        """Make the control of ``key`` show the state's value (without a change event)."""
        widget = self.widgets[key]
        widget.blockSignals(True)
        try:
            self._setters[key](self.state.get(key))
        finally:
            widget.blockSignals(False)

    def show_all(self) -> None:
        for key in self.widgets:
            self.show(key)

    def set(self, key: str, value: Any) -> None:
        """Change ``key`` as the user would: the state, the control, then ``changed``."""
        self.state[key] = value
        self.show(key)
        self.changed(key)

    def check(self, key: str, text: str) -> QCheckBox:
        box = QCheckBox(text)
        box.toggled.connect(lambda on: self._set(key, bool(on)))
        self._bind(key, box, lambda v: box.setChecked(bool(v)))
        self.show(key)
        return box

    def number(self, key: str, lo: float, hi: float, step: float, *, whole: bool = False):
        box = QSpinBox() if whole else QDoubleSpinBox()
        if not whole:
            decimals = 0 if step >= 1 else 1 if step >= 0.1 else 2
            box.setDecimals(decimals)
        box.setRange(int(lo) if whole else lo, int(hi) if whole else hi)
        box.setSingleStep(int(step) if whole else step)
        box.setKeyboardTracking(False)
        convert = int if whole else float
        box.valueChanged.connect(lambda v: self._set(key, convert(v)))
        self._bind(key, box, lambda v: box.setValue(convert(v if v is not None else lo)))
        self.show(key)
        return box

    def choice(self, key: str, items: dict[Any, str]) -> QComboBox:
        """A select of ``items`` (value -> title)."""
        box = QComboBox()
        box.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        box.setMinimumContentsLength(14)
        values = list(items)
        for value in values:
            box.addItem(items[value], value)
        box.currentIndexChanged.connect(lambda n: self._set(key, values[n]) if n >= 0 else None)

        def show(value: Any) -> None:
            if value in values:
                box.setCurrentIndex(values.index(value))

        self._bind(key, box, show)
        self.show(key)
        return box

    def color(self, key: str, title: str, *, fallback: Callable[[], str] | None = None):
        """A button showing a color (``#rrggbb``) that opens a color dialog. An empty value
        (a structure's halo color left to the halo color) shows ``fallback()``."""
        button = QPushButton()
        button.setToolTip(f"{title}: click to choose")

        def shown() -> str:
            value = self.state.get(key) or ""
            return value if value else (fallback() if fallback else "#000000")

        def pick() -> None:
            chosen = QColorDialog.getColor(QColor(shown()), button, title)
            if chosen.isValid():
                value = hex_color(rgb_color(chosen.name(), title))
                self._set(key, value)
                _swatch(button, value)

        button.clicked.connect(pick)
        self._bind(key, button, lambda v: _swatch(button, shown()))
        self.show(key)
        return button
