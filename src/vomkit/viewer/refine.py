"""How long a view held still waits for its full-quality frame (``vomkit view
--refine-delay``).

While the button is held and the mouse stops, the render worker (:mod:`vomkit.viewer.worker`)
renders the full-quality frame of the view once no newer request has come for
:data:`REFINE_DELAY_S` after a reduced frame. Letting go (of the picture, a slider's thumb,
a curve point) asks for it at once, without this delay.
"""

from __future__ import annotations

import math

from ..errors import ParameterError

#: Seconds without a newer request after a reduced frame before the full-quality frame of
#: the same view starts while the button is held (letting go asks for it at once). A drag
#: sends a move every 10 to 20 ms; a refinement that a newer move supersedes stops within a
#: round of tiles, about 20 ms at 512x512 on two cores (``vomkit.viewer.worker``;
#: benchmarks/bench_viewer.py --refine-delays measures it). ``vomkit view --refine-delay``.
REFINE_DELAY_S = 0.04
#: The largest ``--refine-delay``.
MAX_REFINE_DELAY_S = 600.0


def check_refine_delay(seconds) -> float:
    """``--refine-delay``: seconds in [0, :data:`MAX_REFINE_DELAY_S`]; ParameterError
    (one line) otherwise."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)):
        raise ParameterError(f"--refine-delay must be a number of seconds, got {seconds!r}")
    if not (math.isfinite(seconds) and 0.0 <= seconds <= MAX_REFINE_DELAY_S):
        raise ParameterError(
            f"--refine-delay must be in [0, {MAX_REFINE_DELAY_S:g}] s, got {seconds}"
        )
    return float(seconds)
