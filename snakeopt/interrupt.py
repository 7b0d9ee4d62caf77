"""Ctrl-C that is never swallowed.

CasADi runs IPOPT in C++ and polls Python for signals: a KeyboardInterrupt raised inside that poll
is either swallowed (IPOPT stops with "User_Requested_Stop" and the run goes on) or surfaces as a
``SystemError``. While :func:`deferred` is active (the CLI wraps every command in it), SIGINT only
records that it arrived; :func:`check`, called after every CasADi solve, at every planned or
fitted frame and before output files are committed, then raises ``KeyboardInterrupt`` from plain
Python. The work stops within one NLP solve and no output folder is touched. A SIGINT that
arrives after the last check is raised when :func:`deferred` ends, so it is never swallowed; the
CLI's entry point (:mod:`snakeopt.entry`) calls :func:`install` before its modules load, so a
Ctrl-C while starting up is recorded too. A parent that ignores SIGINT (``nohup``, a background
job of a non-interactive shell) is obeyed: the signal stays ignored.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["deferred", "check", "pending", "take", "install", "note_committed", "committed"]

_pending = False
_committed = None


def _handler(signum, frame):
    global _pending
    _pending = True


def pending() -> bool:
    """Whether a SIGINT arrived since :func:`deferred` began."""
    return _pending


def install() -> bool:
    """Record SIGINT from now on, for a process that is the CLI (unless SIGINT is ignored).

    Returns whether the handler was installed.
    """
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        return False
    signal.signal(signal.SIGINT, _handler)
    return True


def note_committed(path):
    """Say that the output folder ``path`` is complete: a later Ctrl-C reports it."""
    global _committed
    _committed = path


def committed():
    """The output folder committed in this run, or None."""
    return _committed


def take() -> bool:
    """Whether a SIGINT arrived; the flag is cleared (the caller delivers it)."""
    global _pending
    arrived, _pending = _pending, False
    return arrived


def check():
    """Raise KeyboardInterrupt if a SIGINT arrived (a no-op otherwise); the SIGINT is then delivered."""
    if take():
        raise KeyboardInterrupt


@contextmanager
def deferred():
    """Record SIGINT instead of raising it inside native code (main thread only; elsewhere a no-op)."""
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.getsignal(signal.SIGINT)
    if old is signal.SIG_IGN:  # the parent asked for Ctrl-C to be ignored: keep it so
        yield
        return
    if old is not _handler:  # not installed by the entry point: nothing has arrived yet
        _pending = False
    signal.signal(signal.SIGINT, _handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        arrived = take()
    if arrived:  # after the last check (or while starting up): raised here, never swallowed
        raise KeyboardInterrupt
