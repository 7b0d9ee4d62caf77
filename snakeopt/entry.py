"""The ``snakeopt`` command's entry point.

SIGINT is recorded from the first line (see :mod:`snakeopt.interrupt`), before the command-line
modules load, so a Ctrl-C while starting up ends like any other: exit 130 and one line.
"""

from __future__ import annotations

import signal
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
    rc = cli_main(argv)
    # a Ctrl-C after the command's last word (its summary printed) is still reported, and one
    # during the interpreter's shutdown is ignored: never a silent 130 with nothing said
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread (an embedding program): its handlers are its own
        pass
    if interrupt.take():
        done = interrupt.committed()
        print("snakeopt: interrupted" + (f" after {done} was written completely" if done else ""), file=sys.stderr)
        return 130
    return rc
