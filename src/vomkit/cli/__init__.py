"""The ``vomkit`` command line: ``render``, ``figure``, ``compare``, ``info``, ``convert``,
``view``.

Every user error ends in one line on stderr and a non-zero exit; outputs are written whole
or not at all. ``parser.py`` declares the commands and options, ``scene_args.py`` turns
options into a Scene, ``commands.py`` and ``compare.py`` run the commands.
"""

from __future__ import annotations

import sys
import warnings

from ..errors import VomkitError, VomkitWarning
from ..jit import compile_notices
from ..precompile import ahead_enabled
from .parser import build_parser
from .scene_args import scene_from_args

__all__ = ["build_parser", "main", "scene_from_args"]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"vomkit {args.command}: warning: {message}", file=sys.stderr)

    def say(line: str) -> None:
        if not getattr(args, "quiet", False):
            print(f"vomkit {args.command}: {line}", file=sys.stderr, flush=True)

    try:
        with warnings.catch_warnings(), compile_notices(say), ahead_enabled():
            warnings.simplefilter("always", VomkitWarning)
            warnings.showwarning = one_line_warning  # restored when the block ends
            return args.func(args)
    except VomkitError as e:
        print(f"vomkit {args.command}: error: {e}", file=sys.stderr)
    except MemoryError:
        print(f"vomkit {args.command}: error: out of memory", file=sys.stderr)
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"vomkit {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"vomkit {args.command}: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
