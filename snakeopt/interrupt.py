"""Ctrl-C that is never swallowed.

CasADi runs IPOPT in C++ and polls Python for signals: a KeyboardInterrupt raised inside that poll
is either swallowed (IPOPT stops with "User_Requested_Stop" and the run goes on) or surfaces as a
``SystemError``. While :func:`deferred` is active (the CLI wraps every command in it), SIGINT only
records that it arrived; :func:`check`, called after every CasADi solve, at every planned or
fitted frame and before output files are committed, then raises ``KeyboardInterrupt`` from plain
Python. The work stops within one NLP solve and no output folder is touched.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["deferred", "check", "pending"]

_pending = False


def _handler(signum, frame):
    global _pending
    _pending = True


def pending() -> bool:
    """Whether a SIGINT arrived since :func:`deferred` began."""
    return _pending


def check():
    """Raise KeyboardInterrupt if a SIGINT arrived (a no-op otherwise)."""
    if _pending:
        raise KeyboardInterrupt


@contextmanager
def deferred():
    """Record SIGINT instead of raising it inside native code (main thread only; elsewhere a no-op)."""
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _pending = False
    old = signal.signal(signal.SIGINT, _handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        _pending = False
