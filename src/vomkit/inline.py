"""Pictures inline in Jupyter: the PNG, an ``<img>`` with alt text, and a one-line summary.

IPython asks an object for ``_repr_mimebundle_`` (or ``_repr_png_``); :func:`mimebundle`
answers for any (H, W, 3) image: ``image/png`` with its display width (at most
:data:`DISPLAY_WIDTH` pixels, the picture's own when smaller), ``text/html`` (the same PNG in
an ``<img>`` whose ``alt`` and caption are the key parameters) and ``text/plain``.
"""

from __future__ import annotations

import base64
import html

from .outputs import png_bytes

#: The widest an inline picture is shown, in CSS pixels (wider images are scaled down; the
#: PNG keeps every pixel).
DISPLAY_WIDTH = 640


def display_width(width: int) -> int:
    """The width an image ``width`` pixels wide is shown at inline."""
    return min(int(width), DISPLAY_WIDTH)


def mimebundle(image, alt: str) -> tuple[dict, dict]:
    """IPython's ``(data, metadata)`` for ``image`` ((H, W, 3) float in [0, 1] or uint8)
    described by ``alt`` (one line: what it shows and how it was made)."""
    data = png_bytes(image)
    width = display_width(image.shape[1])
    src = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    text = html.escape(alt, quote=True)
    figure = (
        f'<figure style="margin: 0"><img src="{src}" alt="{text}" width="{width}" '
        f'style="max-width: 100%; height: auto"/>'
        f'<figcaption style="font-size: smaller; color: #555">{text}</figcaption></figure>'
    )
    return (
        {"image/png": data, "text/html": figure, "text/plain": alt},
        {"image/png": {"width": width}},
    )
