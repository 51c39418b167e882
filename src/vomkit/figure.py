"""The paper's Figure 1: ray casting | + vicinity shading | + vicinity shading and halos."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .inline import mimebundle
from .outputs import write_png
from .render import Frame, describe_frame, reapply_effects

PANEL_TITLES = ("(a) Ray casting", "(b) Vicinity shading", "(c) Vicinity shading and halos")


def figure_panels(frame: Frame) -> list[np.ndarray]:
    """The three images of Figure 1 from one frame's buffers (rays are cast once)."""
    off_v = replace(frame.vicinity, enabled=False)
    off_h = replace(frame.halo, enabled=False)
    on_v = replace(frame.vicinity, enabled=True)
    on_h = replace(frame.halo, enabled=True)
    return [
        reapply_effects(frame, vicinity=off_v, halo=off_h),
        reapply_effects(frame, vicinity=on_v, halo=off_h),
        reapply_effects(frame, vicinity=on_v, halo=on_h),
    ]


def compose_figure(
    panels: list[np.ndarray],
    titles: tuple[str, ...] = PANEL_TITLES,
    *,
    caption: str | None = None,
    gap: int = 8,
) -> np.ndarray:
    """Panels side by side on white with a title above each: (H, W, 3) uint8."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = panels[0].shape[:2]
    font_px = max(12, min(28, w // 18))
    font = ImageFont.load_default(size=font_px)
    title_h = int(font_px * 1.8)
    cap_h = int(font_px * 1.6) if caption else 0
    total_w = len(panels) * w + (len(panels) + 1) * gap
    total_h = title_h + h + gap + cap_h
    canvas = Image.new("RGB", (total_w, total_h), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    # One font size for every title: the largest (up to font_px) at which each fits its panel.
    size = font_px
    while size > 7 and max(draw.textlength(t, font=font) for t in titles) > w - 4:
        size -= 1
        font = ImageFont.load_default(size=size)
    for i, (panel, title) in enumerate(zip(panels, titles, strict=False)):
        x = gap + i * (w + gap)
        arr = (np.clip(panel, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        canvas.paste(Image.fromarray(arr), (x, title_h))
        tw = draw.textlength(title, font=font)
        draw.text((x + (w - tw) / 2, (title_h - size) / 2), title, fill=(0, 0, 0), font=font)
    if caption:
        small = ImageFont.load_default(size=max(10, int(font_px * 0.7)))
        draw.text((gap, title_h + h + gap / 2), caption, fill=(90, 90, 90), font=small)
    return np.asarray(canvas)


@dataclass(frozen=True, eq=False)
class Figure:
    """A composed picture: shown inline in Jupyter with ``alt`` as its alt text and caption,
    written with :meth:`save`.

    Attributes:
        image: (H, W, 3) uint8.
        alt: one line saying what it shows and how it was made.
    """

    image: np.ndarray
    alt: str

    def save(self, path: str | Path) -> None:
        """Write the PNG (whole or not at all)."""
        write_png(Path(path), self.image)

    def _repr_png_(self) -> bytes:
        return self._repr_mimebundle_()[0]["image/png"]

    def _repr_mimebundle_(self, include=None, exclude=None):
        return mimebundle(self.image, self.alt)


def make_figure(frame: Frame, *, caption: str | None = None) -> Figure:
    """The paper's Figure 1 from ``frame``'s buffers: ray casting, + vicinity shading,
    + vicinity shading and halos, side by side (no ray is cast again)."""
    image = compose_figure(figure_panels(frame), caption=caption)
    alt = "Figure 1 (ray casting | vicinity shading | vicinity shading and halos): "
    alt += describe_frame(frame).removeprefix("vomkit ")
    if caption:
        alt += f"; {caption}"
    return Figure(image=image, alt=alt)


def strip(images, titles, *, caption: str | None = None, alt: str | None = None) -> Figure:
    """Images of one size side by side with a title above each (e.g. turntable frames, or
    operators compared): a :class:`Figure`."""
    images = list(images)
    titles = tuple(titles)
    if not images or len(titles) != len(images):
        raise ParameterError(f"strip: {len(images)} image(s) and {len(titles)} title(s)")
    shapes = {np.asarray(im).shape[:2] for im in images}
    if len(shapes) != 1:
        raise ParameterError(f"strip: the images differ in size: {sorted(shapes)}")
    panels = [_unit(im) for im in images]
    image = compose_figure(panels, titles, caption=caption)
    return Figure(image=image, alt=alt or " | ".join(titles))


def _unit(image) -> np.ndarray:
    arr = np.asarray(image)
    return arr.astype(np.float32) / 255.0 if arr.dtype == np.uint8 else arr
