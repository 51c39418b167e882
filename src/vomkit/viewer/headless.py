"""Driving ``vomkit view`` from a headless browser: shared by the end-to-end tests and the
viewer benchmark.

Debian's chromium is used through Playwright's ``executable_path`` (Playwright's own browser
download is never needed). The flags keep it from reaching for the network at start-up,
which a closed network answers with a stream of refused connections.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

CHROMIUM = os.environ.get("VOMKIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class ViewerProcess:
    """A running ``vomkit view``: its URL (with ``?token=`` when it printed one) and
    process."""

    url: str
    proc: subprocess.Popen
    folder: Path


@contextmanager
def viewer_process(
    folder: Path,
    size: int | None = 256,
    *,
    timeout_s: float = 60.0,
    args: Sequence[str] = (),
    host: str = "127.0.0.1",
    volume: str = "vomkit:phantom",
) -> Iterator[ViewerProcess]:
    """Run ``vomkit view`` on ``volume`` (the phantom) with frames of ``size`` x ``size`` px
    (``--size``; None: frames fit the page's picture area) in a subprocess bound to ``host``
    (extra command-line ``args``), working in ``folder`` (its log is
    ``folder / "server.log"``); yield it once it has printed its URL and answers, and stop
    it afterwards (SIGTERM, then SIGKILL after 10 s). RuntimeError, with the log, if it
    exits or does not answer."""
    folder = Path(folder)
    (folder / "start.json").write_text(json.dumps({"volume": volume}))
    port = free_port()
    cmd = [sys.executable, "-m", "vomkit", "view", "--no-browser", "--port", str(port)]
    cmd += ["--host", host, "--scene", "start.json", *args]
    if size is not None:
        cmd += ["--size", f"{size}x{size}"]
    with open(folder / "server.log", "wb") as log:
        proc = subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=subprocess.STDOUT)
        try:
            url = _wait(proc, folder, timeout_s)
            yield ViewerProcess(url, proc, folder)
        finally:
            stop(proc)


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGTERM ``proc``, SIGKILL it if it is still running ``timeout_s`` later; its exit
    status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def _wait(proc: subprocess.Popen, folder: Path, timeout_s: float) -> str:
    """The URL the server printed, once it answers HTTP (any status)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"vomkit view exited: {_log(folder)}")
        text = (folder / "server.log").read_text(errors="replace")
        found = re.search(r" at (http://\S+) \(Ctrl", text)
        if found:
            try:
                with urllib.request.urlopen(found.group(1), timeout=2):
                    return found.group(1)
            except urllib.error.HTTPError:
                return found.group(1)
            except (urllib.error.URLError, OSError):
                pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"vomkit view did not answer within {timeout_s} s: {_log(folder)}")
        time.sleep(0.25)


@contextmanager
def serving(
    folder: Path,
    size: int | None = 256,
    *,
    timeout_s: float = 60.0,
    args: Sequence[str] = (),
    volume: str = "vomkit:phantom",
) -> Iterator[str]:
    """Run ``vomkit view`` on ``volume`` (the phantom) with ``size`` px frames on 127.0.0.1
    (see :func:`viewer_process`); yield its URL."""
    with viewer_process(folder, size, timeout_s=timeout_s, args=args, volume=volume) as server:
        yield server.url


def _log(folder: Path) -> str:
    return (folder / "server.log").read_text(errors="replace")[-2000:]
