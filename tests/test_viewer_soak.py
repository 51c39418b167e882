"""A short soak of ``vomkit view`` (``benchmarks/bench_viewer_soak.py``): clients changing a
setting while a junk client attacks the server, on 127.0.0.1, for 10 s.

The full soak (8 clients, 60 s) is the benchmark itself; this runs it with 4 clients and
checks what it checks: the server's memory stays within 50 MiB of its start, every change
gets its frame, every client's median change-to-frame stays within twice its unloaded
figure, the server is still serving and printed no traceback.
"""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_viewer_soak.py"


@pytest.mark.slow
@pytest.mark.skipif(find_spec("trame") is None, reason="trame is not installed")
def test_a_short_soak_keeps_memory_flat_and_every_client_served(tmp_path):
    out = tmp_path / "soak.json"
    cmd = [sys.executable, str(BENCH), "--clients", "4", "--seconds", "10", "--unloaded", "8",
           "--json", str(out)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert out.is_file(), done.stderr[-3000:]
    report = json.loads(out.read_text())
    summary = json.dumps({k: v for k, v in report.items() if k != "log_tail"})
    assert report["server_alive"] and report["tracebacks"] == 0, summary
    assert report["junk"]["sent"] > 100 and report["junk"]["connects"] > 1, summary
    assert report["rss_growth_mib"] <= 50.0, summary
    for row in report["per_client"]:
        assert row["changes"] >= 5 and row["lost"] == 0, summary
        assert row["ratio"] <= 2.0, summary
    assert report["passed"] and done.returncode == 0, summary
