"""Long tasks as plain generators.

A job is a generator that yields :class:`Progress` and returns its result
(``StopIteration.value``).  It never knows who runs it: the CLI prints a bar, the app runs it in
a worker thread (superqt ``create_worker``) and cancels it by closing the generator between two
yields, and tests just call :func:`run`.

A long step inside a job (a distance matrix, a PCA pass) calls :func:`checkpoint` between its
chunks: it raises :class:`~vsynth.errors.Cancelled` as soon as whoever runs the job in this
thread asked it to stop (:func:`cancel_check`; :func:`run` installs its ``cancelled``), so a
cancel takes effect within one chunk, not at the step's end.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Generator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from typing import TypeVar

from vsynth.errors import Cancelled

__all__ = ["Progress", "Job", "cancel_check", "checkpoint", "checkpoints_passed", "run", "stage", "uninterrupted",
           "defer_interrupt", "final_output", "committed"]

T = TypeVar("T")


@dataclass(frozen=True)
class Progress:
    """One progress report.

    Attributes
    ----------
    step : str
        Short machine-readable stage name (``"pca"``, ``"manifold"``, ...).
    fraction : float
        Overall completion in [0, 1].
    message : str
        What is happening, for people.
    """

    step: str
    fraction: float
    message: str = ""


Job = Generator[Progress, None, T]

_local = threading.local()


def checkpoint() -> None:
    """Raise :class:`~vsynth.errors.Cancelled` if the job running in this thread was asked to stop.

    Long steps call it between chunks of work; outside :func:`cancel_check` it only counts.
    """
    _local.passed = getattr(_local, "passed", 0) + 1
    check = getattr(_local, "check", None)
    if check is not None and check():
        raise Cancelled("cancelled")


def checkpoints_passed() -> int:
    """How many times :func:`checkpoint` was called in this thread (a measure of work done)."""
    return getattr(_local, "passed", 0)


@contextmanager
def cancel_check(check: Callable[[], bool] | None):
    """Within the block, :func:`checkpoint` in this thread raises when ``check()`` is true."""
    prev = getattr(_local, "check", None)
    _local.check = check
    try:
        yield
    finally:
        _local.check = prev


def run(job: Job[T], callback: Callable[[Progress], object] | None = None,
        cancelled: Callable[[], bool] | None = None) -> T:
    """Drive ``job`` to completion and return its result.

    Parameters
    ----------
    job : generator
    callback : callable, optional
        Called with every :class:`Progress`.
    cancelled : callable, optional
        Polled after every yield and at every :func:`checkpoint` inside the job's long steps; when
        it returns True the job is closed (its ``finally`` blocks run, so partial files are
        removed) and :class:`~vsynth.errors.Cancelled` is raised.
    """
    try:
        while True:
            with cancel_check(cancelled) if cancelled is not None else nullcontext():
                p = next(job)
            if callback is not None:
                callback(p)
            if cancelled is not None and cancelled():
                job.close()
                raise Cancelled("cancelled")
    except StopIteration as stop:
        return stop.value


def stage(job: Job[T], lo: float, hi: float, step: str | None = None) -> Job[T]:
    """Re-map a sub-job's progress into ``[lo, hi]`` of its parent's; ``yield from stage(...)``."""
    try:
        while True:
            p = next(job)
            yield Progress(step or p.step, lo + (hi - lo) * p.fraction, p.message)
    except StopIteration as stop:
        return stop.value


class _Deferral:
    depth = 0  # nesting of uninterrupted() blocks in the main thread
    pending: BaseException | None = None
    final: str | None = None  # the output whose commit is the command's outcome (:func:`final_output`)
    on_outcome: Callable[[], None] | None = None


def final_output(path, *, on_outcome: Callable[[], None] | None = None) -> None:
    """Name the output whose commit is the job's outcome (the command line's ``-o``), or none.

    Once an atomic writer has put ``path`` in place (:func:`committed`), a signal deferred during that
    commit is dropped and ``on_outcome`` runs: the output is complete, so the command succeeded, whatever
    arrives after it.
    """
    import os

    _Deferral.final = None if path is None else os.path.abspath(path)
    _Deferral.on_outcome = on_outcome


def committed(path) -> None:
    """An atomic writer has moved ``path`` into place (called inside its :func:`uninterrupted` block)."""
    import os

    if _Deferral.final is None or os.path.abspath(path) != _Deferral.final:
        return
    if threading.current_thread() is threading.main_thread():
        _Deferral.pending = None
    hook, _Deferral.final, _Deferral.on_outcome = _Deferral.on_outcome, None, None
    if hook is not None:
        hook()


def defer_interrupt(exc: BaseException) -> bool:
    """Called by a signal handler: inside an :func:`uninterrupted` block keep ``exc`` to raise at its
    end and return True; elsewhere return False (the handler raises it now)."""
    if _Deferral.depth and threading.current_thread() is threading.main_thread():
        if _Deferral.pending is None:
            _Deferral.pending = exc
        return True
    return False


@contextmanager
def uninterrupted():
    """A block a signal must not cut short: the cleanup of temporary files, a rename sequence.

    A SIGTERM/SIGHUP/Ctrl-C that the CLI's handler receives inside it is raised when the outermost
    such block ends (after the cleanup), instead of in the middle of it.
    """
    main = threading.current_thread() is threading.main_thread()
    if main:
        _Deferral.depth += 1
    try:
        yield
    finally:
        if main:
            _Deferral.depth -= 1
            if _Deferral.depth == 0 and _Deferral.pending is not None:
                exc, _Deferral.pending = _Deferral.pending, None
                raise exc
