"""Writing a turntable: MP4 / WebM through PyAV, animated GIF / WebP through Pillow, or a
folder of PNGs, chosen by the output's suffix (a trailing slash or no suffix: a folder).

PyAV rather than imageio-ffmpeg: it links FFmpeg's libraries in-process (its wheels carry
libx264 and libvpx), so frames go to the encoder without a subprocess and a pipe, errors are
exceptions, and the same library decodes the file to check it.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..outputs import write_atomic

# suffix -> (kind, container format, codec, codec options)
VIDEO = {
    ".mp4": ("mp4", "libx264", {"crf": "18", "preset": "medium"}),
    ".webm": ("webm", "libvpx-vp9", {"crf": "30", "b": "0", "row-mt": "1", "deadline": "good"}),
}
ANIMATION = {".gif": "GIF", ".webp": "WEBP"}


def movie_kind(out: str) -> str:
    """``folder``, ``video`` (MP4/WebM) or ``animation`` (GIF/WebP) for an output path."""
    p = Path(out)
    if out.endswith(("/", "\\")) or p.is_dir() or not p.suffix:
        return "folder"
    suffix = p.suffix.lower()
    if suffix in VIDEO:
        return "video"
    if suffix in ANIMATION:
        return "animation"
    raise ParameterError(
        f"output {out!r}: expected .mp4, .webm, .gif, .webp or a folder (ending in /)"
    )


def check_movie_size(out: str, size: tuple[int, int]) -> None:
    """MP4 and WebM hold 4:2:0 frames: their width and height must be even."""
    if movie_kind(out) == "video" and (size[0] % 2 or size[1] % 2):
        raise ParameterError(
            f"output {out!r}: MP4 and WebM need an even width and height, got {size[0]}x{size[1]}"
        )


def _uint8(image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_video(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Encode (H, W, 3) frames (uint8 or float in [0, 1]) as MP4 (H.264) or WebM (VP9),
    atomically; returns the number of frames written."""
    from fractions import Fraction

    import av

    fmt, codec, options = VIDEO[path.suffix.lower()]
    count = 0

    def encode(tmp: Path) -> None:
        nonlocal count
        with av.open(str(tmp), mode="w", format=fmt) as container:
            stream = None
            for image in frames:
                arr = _uint8(image)
                if stream is None:
                    stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                    stream.height, stream.width = arr.shape[:2]
                    stream.pix_fmt = "yuv420p"
                    stream.options = dict(options)
                for packet in stream.encode(av.VideoFrame.from_ndarray(arr, format="rgb24")):
                    container.mux(packet)
                count += 1
            if stream is None:
                raise ParameterError(f"{path}: no frame to write")
            for packet in stream.encode():
                container.mux(packet)

    write_atomic(path, encode)
    return count


def write_animation(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write an animated GIF or WebP (looping) through Pillow, atomically."""
    from PIL import Image

    images = [Image.fromarray(_uint8(f)) for f in frames]
    if not images:
        raise ParameterError(f"{path}: no frame to write")
    fmt = ANIMATION[path.suffix.lower()]
    extra = {"lossless": False, "quality": 90} if fmt == "WEBP" else {"optimize": False}
    duration = max(1, round(1000.0 / fps))

    def save(tmp: Path) -> None:
        images[0].save(
            tmp, format=fmt, save_all=True, append_images=images[1:], duration=duration,
            loop=0, **extra,
        )  # fmt: skip

    write_atomic(path, save)
    return len(images)


def read_video(path: str | Path) -> tuple[int, tuple[int, int]]:
    """(frame count, (width, height)) of a video, decoded with PyAV (to check a file)."""
    import av

    with av.open(str(path)) as container:
        n, size = 0, (0, 0)
        for frame in container.decode(video=0):
            n += 1
            size = (frame.width, frame.height)
    return n, size
