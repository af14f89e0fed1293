"""Signals in the command line: SIGTERM, SIGHUP and SIGINT unwind like Ctrl-C, so every temporary file
and folder is removed and the exit code says which signal it was (128 + its number).

:func:`start` is the first thing :func:`vsynth.cli.main` does (this module imports nothing heavy): from
then on a signal is an exception.  Only the first signal unwinds; later ones are recorded, so the
cleanup they would interrupt runs to its end.  Inside :func:`vsynth.jobs.uninterrupted` blocks (the
removal of temporary files) the exception waits for the block to end.  Once the command has its
outcome (:func:`finish`), signals no longer interrupt it.
"""

from __future__ import annotations

import signal
import sys
import threading

from vsynth import jobs
from vsynth.jobs import defer_interrupt

__all__ = ["PENDING", "Terminated", "check_pending", "signal_exception", "start", "finish", "stop", "quiet_unraisable",
           "install_signal_handlers", "final_output"]

NAMES = ("SIGTERM", "SIGHUP", "SIGINT")


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: unwinds like Ctrl-C, so every temp file and folder is removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


PENDING: list[int] = []  # signals received during this main(); kept in case an exception was swallowed
_STATE = {"active": False}


def _signals() -> list[int]:
    return [getattr(signal, n) for n in NAMES if hasattr(signal, n)]


def _signal_exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def _on_signal(signum, frame):
    PENDING.append(signum)
    if len(PENDING) > 1 or not _STATE["active"]:
        return  # the first signal is unwinding already, or the command has its outcome
    exc = _signal_exception(signum)
    if not defer_interrupt(exc):
        raise exc


def signal_exception() -> BaseException:
    """The exception of the first signal received (call only when :data:`PENDING` is not empty)."""
    return _signal_exception(PENDING[0])


def check_pending() -> None:
    if PENDING and _STATE["active"]:
        raise _signal_exception(PENDING[0])


def quiet_unraisable(hook):
    """An exception raised by our signal handler inside a C callback (numba's compiler calls back
    into Python) cannot propagate; keep it quiet - it is pending and re-raised at the next progress."""

    def quiet(info):
        if PENDING and isinstance(info.exc_value, KeyboardInterrupt):
            return
        hook(info)

    return quiet


def install_signal_handlers() -> dict:
    """SIGTERM/SIGHUP/SIGINT -> exceptions; returns the previous handlers."""
    old = {}
    if threading.current_thread() is not threading.main_thread():
        return old
    for sig in _signals():
        old[sig] = signal.signal(sig, _on_signal)
    return old


def start() -> None:
    """Handle the signals from now on, and unblock them: a launcher may block them until vsynth can
    handle them, and one that arrived meanwhile is raised here (call this inside the ``try``)."""
    PENDING.clear()
    jobs.final_output(None)
    _STATE["active"] = True
    _STATE["saved"] = {"unraisable": sys.unraisablehook, "handlers": {}}
    _STATE["saved"]["handlers"] = install_signal_handlers()
    sys.unraisablehook = quiet_unraisable(_STATE["saved"]["unraisable"])
    if _STATE["saved"]["handlers"]:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _signals())


def final_output(path) -> None:
    """``path`` is the command's output: once it is in place the command has its outcome (:func:`finish`),
    so a signal that arrives while it is being moved into place, or after, no longer makes it a failure."""
    jobs.final_output(path, on_outcome=finish)


def finish() -> None:
    """The command has its outcome (written or refused): a later signal no longer interrupts it."""
    _STATE["active"] = False


def stop(*, in_process: bool) -> None:
    """Restore the previous handlers for in-process callers; a console script that is exiting with its
    outcome ignores further signals instead."""
    finish()
    jobs.final_output(None)
    state = _STATE.pop("saved", {})
    sys.unraisablehook = state.get("unraisable", sys.unraisablehook)
    for sig, handler in state.get("handlers", {}).items():
        signal.signal(sig, handler if in_process else signal.SIG_IGN)
