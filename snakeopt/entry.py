"""The ``snakeopt`` command's entry point.

SIGINT is recorded from the first line (see :mod:`snakeopt.interrupt`), before the command-line
modules load, so a Ctrl-C while starting up ends like any other: exit 130 and one line.
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    """Run the command line (``snakeopt ...``); returns the exit status."""
    from . import interrupt

    interrupt.install()
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        print("snakeopt: interrupted", file=sys.stderr)
        return 130
    return cli_main(argv)
