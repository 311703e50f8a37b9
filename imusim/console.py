"""The ``imusim`` console script: the command line, with Ctrl-C answered from its first instant.

The commands install their own signal handling (:mod:`imusim.core.interrupt`) once click has parsed
the command line.  Before that, while Python imports click and the commands, a Ctrl-C would be
Python's KeyboardInterrupt with a traceback; here it is the same one line and status 130 as
later on.  Nothing has been written by then.
"""

from __future__ import annotations

import sys


def run() -> None:
    """Entry point of the ``imusim`` script and of ``python -m imusim``."""
    try:
        from .cli import main
    except KeyboardInterrupt:
        print("error: interrupted by SIGINT; stopped before it started", file=sys.stderr)
        raise SystemExit(130) from None
    main()
