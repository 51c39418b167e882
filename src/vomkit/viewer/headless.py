"""Driving ``vomkit view`` from a headless browser: shared by the end-to-end tests and the
viewer benchmark.

Debian's chromium is used through Playwright's ``executable_path`` (Playwright's own browser
download is never needed). The flags keep it from reaching for the network at start-up,
which a closed network answers with a stream of refused connections.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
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


@contextmanager
def serving(folder: Path, size: int = 256, *, timeout_s: float = 60.0) -> Iterator[str]:
    """Run ``vomkit view`` on the phantom at ``size`` px in a subprocess, working in
    ``folder`` (its log is ``folder / "server.log"``); yield its URL once it answers, and
    stop it afterwards. RuntimeError, with the log, if it exits or does not answer."""
    folder = Path(folder)
    (folder / "start.json").write_text(
        json.dumps({"size": [size, size], "volume": "vomkit:phantom"})
    )
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    cmd = [sys.executable, "-m", "vomkit", "view", "--no-browser", "--port", str(port)]
    with open(folder / "server.log", "wb") as log:
        proc = subprocess.Popen(
            [*cmd, "--scene", "start.json"], cwd=folder, stdout=log, stderr=subprocess.STDOUT
        )
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"vomkit view exited: {_log(folder)}")
                try:
                    with urllib.request.urlopen(url, timeout=2):
                        break
                except (urllib.error.URLError, OSError):
                    if time.monotonic() > deadline:
                        raise RuntimeError(
                            f"vomkit view did not answer within {timeout_s} s: {_log(folder)}"
                        ) from None
                    time.sleep(0.25)
            yield url
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def _log(folder: Path) -> str:
    return (folder / "server.log").read_text(errors="replace")[-2000:]
