"""``python -m vomkit.cli``: the same as ``vomkit``."""

import sys

from . import main

sys.exit(main())
