"""Driving ``vomkit view`` from a headless browser: shared by the end-to-end tests and the
viewer benchmark.

Debian's chromium is used through Playwright's ``executable_path`` (Playwright's own browser
download is never needed). The flags keep it from reaching for the network at start-up,
which a closed network answers with a stream of refused connections.
"""

from __future__ import annotations

import os
import shutil
import socket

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
