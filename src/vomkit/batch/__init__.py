"""Batches and movies on Dask: many scans with one scene, and turntables.

``render_batch(cases, scene, outdir, client=...)`` renders each case's views on the workers
and records them in ``results.csv`` and an ``index.html`` contact sheet;
``render_turntable(scan, scene, out, client=...)`` renders the frames of a turn and writes a
movie. Both take an existing ``distributed.Client`` (None: in this process); dask itself is
imported only where a cluster is used (``vomkit[batch]``).

On top of ``render`` beside ``cli`` and ``viewer``: nothing below imports this package, and
it imports neither of them.
"""

from .cluster import local_cluster, open_client
from .manifest import Case, glob_cases, read_cases, read_manifest
from .runner import BatchResult, render_batch
from .turntable import TurntableResult, render_turntable
from .views import View, parse_views

__all__ = [
    "BatchResult",
    "Case",
    "TurntableResult",
    "View",
    "glob_cases",
    "local_cluster",
    "open_client",
    "parse_views",
    "read_cases",
    "read_manifest",
    "render_batch",
    "render_turntable",
]
