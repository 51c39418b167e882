"""Small helpers shared by the test modules: images, the viewer's render results, and raw
sockets to a running viewer."""

from __future__ import annotations

import base64
import os
import socket
import threading
from urllib.parse import urlsplit

import numpy as np


class Collector:
    """A render worker's ``on_result``: keeps the results in order; ``wait(n)`` blocks until
    there are ``n`` of them (failing after ``timeout`` seconds) and returns them all."""

    def __init__(self):
        self.results, self.cond = [], threading.Condition()

    def __call__(self, result):
        with self.cond:
            self.results.append(result)
            self.cond.notify_all()

    def wait(self, n: int, timeout: float = 60.0) -> list:
        with self.cond:
            done = self.cond.wait_for(lambda: len(self.results) >= n, timeout)
            assert done, f"{len(self.results)} of {n} results"
        return self.results


def as_read(volume):
    """``volume`` with the values the ray-cast kernels read (``raycast.voxels``: floats in
    16-bit levels), for the numpy reference: the kernel's oracle on its own input."""
    from vomkit.raycast.voxels import kernel_voxels
    from vomkit.volume import Volume

    vox = kernel_voxels(volume)[0]
    values = vox.values(vox.data.astype(np.float64))
    return Volume(data=values, affine=volume.affine, labels=volume.labels)


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels where two (H, W, 3) images differ."""
    return np.any(a != b, axis=-1)


def within(mask: np.ndarray, s: int) -> np.ndarray:
    """(H, W) bool: pixels whose (2s+1)^2 window holds a pixel of ``mask`` (Chebyshev <= s)."""
    h, w = mask.shape
    pad = np.pad(mask, s)
    out = np.zeros_like(mask)
    for dy in range(2 * s + 1):
        for dx in range(2 * s + 1):
            out |= pad[dy : dy + h, dx : dx + w]
    return out


def record_console_errors(pg) -> None:
    """Collect the page's console errors and uncaught exceptions in ``pg.console_errors``."""
    pg.console_errors = []

    def on_console(m) -> None:
        if m.type == "error":
            pg.console_errors.append(f"{m.text} at {m.location.get('url', '')}")

    pg.on("console", on_console)
    pg.on("pageerror", lambda e: pg.console_errors.append(f"page error: {e}"))


def screenshot_rgb(locator) -> np.ndarray:
    """The element's pixels as an (H, W, 3) int16 array (for differences)."""
    from io import BytesIO

    from PIL import Image

    png = locator.screenshot()
    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(np.int16)


def ws_frame(payload: bytes, opcode: int = 2) -> bytes:
    """A masked WebSocket frame from a client (``opcode`` 2: binary, 1: text)."""
    n = len(payload)
    head = bytes([0x80 | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 65536:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    mask = os.urandom(4)
    data = np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)
    return head + mask + data.tobytes()


def wslink_chunks(method: str, *args, rpcid: str | None = None) -> list[bytes]:
    """A wslink call as the chunks (WebSocket payloads) a client sends."""
    import msgpack
    from wslink.chunking import generate_chunks

    system = method == "wslink.hello"
    rpc = {"wslink": "1.0", "id": rpcid or ("system:c0:0" if system else "rpc:c0:1"),
           "method": method, "args": list(args), "kwargs": {}}  # fmt: skip
    return list(generate_chunks(msgpack.packb(rpc), 4 * 1024 * 1024))


def raw_websocket(url: str, *, rcvbuf: int | None = None, source: str | None = None,
                  hello: bool = True, timeout: float = 10.0) -> socket.socket:  # fmt: skip
    """A WebSocket to the viewer at ``url`` on a plain socket, upgraded and (``hello``)
    past wslink's hello, whose replies are never read: a client that stops reading.
    ``rcvbuf``: its receive buffer (bytes); ``source``: the address it connects from."""
    parts = urlsplit(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    if source:
        sock.bind((source, 0))
    sock.settimeout(timeout)
    sock.connect((parts.hostname, parts.port))
    key = base64.b64encode(os.urandom(16)).decode()
    query = f"?{parts.query}" if parts.query else ""
    sock.sendall(
        f"GET /ws{query} HTTP/1.1\r\nHost: {parts.netloc}\r\nOrigin: http://{parts.netloc}\r\n"
        f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        part = sock.recv(1)
        if not part:
            raise ConnectionError(f"no upgrade: {head!r}")
        head += part
    if b" 101 " not in head.split(b"\r\n", 1)[0]:
        raise ConnectionError(f"no upgrade: {head!r}")
    if hello:
        for chunk in wslink_chunks("wslink.hello", {"secret": "wslink-secret"}):
            sock.sendall(ws_frame(chunk))
    return sock


def dropped(sock: socket.socket, within_s: float = 5.0) -> bool:
    """Whether the server has closed or reset ``sock``: reads what it sent (for up to
    ``within_s`` seconds) until the end of the stream or a reset."""
    import time

    end = time.monotonic() + within_s
    sock.settimeout(0.5)
    while time.monotonic() < end:
        try:
            if not sock.recv(1 << 20):
                return True
        except TimeoutError:
            continue
        except (ConnectionResetError, BrokenPipeError):
            return True
    return False
