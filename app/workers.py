"""Run :mod:`vsynth.jobs` generators in worker threads, with progress and cancel.

A job is a generator yielding :class:`vsynth.jobs.Progress` and returning its result.  It runs in
a superqt ``GeneratorWorker`` (a ``QThreadPool`` thread); ``worker.quit()`` asks it to stop, which
takes effect at the job's next yield or at the next :func:`vsynth.jobs.checkpoint` inside one of
its long steps (between two chunks of work, well within 0.5 s): the job generator is then closed
in its own thread, so its cleanup (``finally`` blocks removing partial files) runs before
``finished`` is emitted.  Results, progress and errors arrive in the GUI thread through the
worker's Qt signals.

:class:`JobRunner` adds the user-facing part: a progress dialog (or a compact progress bar in the
status bar for background jobs) with a Cancel button, and a one-line error dialog for failures
(``str`` of the :class:`vsynth.errors.VSynthError`; never a traceback).  A cancel says
"cancelling …" at once and "… cancelled" when the job has stopped.
"""

from __future__ import annotations

import logging
import os
import threading
import traceback
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, Qt, QThreadPool, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QProgressDialog, QToolButton, QWidget
from superqt.utils import GeneratorWorker

from vsynth.errors import Cancelled, VSynthError
from vsynth.jobs import Progress, cancel_check

__all__ = ["StatusProgress", "JobError", "JobRunner", "JobWorker", "as_job", "error_message"]

log = logging.getLogger("vsynth.app")


class JobError(Exception):
    """An unexpected (non-VSynthError) failure inside a job, wrapped so the worker reports it."""


def error_message(exc: BaseException) -> str:
    """The one line shown to the user for ``exc``."""
    # unwrap wrappers (ours, psygnal's EmitLoopError around a view callback) to the real failure
    for _ in range(4):
        inner = exc.__cause__ or exc.__context__
        if inner is None or isinstance(exc, VSynthError) or not (
                isinstance(exc, JobError) or type(exc).__name__ == "EmitLoopError"):
            break
        exc = inner
    if isinstance(exc, VSynthError):
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if isinstance(exc, MemoryError):
        return "out of memory"
    if isinstance(exc, OSError):
        return f"{exc.strerror or exc}" + (f": {exc.filename}" if getattr(exc, "filename", None) else "")
    first = (str(exc).strip().splitlines() or [""])[0]
    return f"unexpected error ({type(exc).__name__}: {first})"


def _drive(job):
    """Wrap a job so a RuntimeError inside it is reported as an error (superqt treats RuntimeError
    from a generator as 'worker deleted' and would swallow it)."""
    try:
        return (yield from job)
    except GeneratorExit:
        raise
    except RuntimeError as exc:
        raise JobError(str(exc)) from exc


def as_job(fn: Callable, *args, message: str = "", **kwargs):
    """A plain function as a one-step job (so it can run in a worker like any other)."""
    yield Progress("start", 0.0, message)
    return fn(*args, **kwargs)


class _NativeThreads:
    """While any job runs, BLAS/OpenMP pools use one core less than the machine has.

    numpy/scikit-learn release the GIL, so the GUI thread is never blocked by them, but with every
    core busy in OpenBLAS/OpenMP threads the GUI thread waits for the CPU (on 2 cores: gaps of
    100-300 ms in the event loop during a build).  Leaving one core free keeps it responsive.
    Reference-counted across concurrent jobs; a no-op without threadpoolctl or on one core.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._users = 0
        self._limiter = None

    def __enter__(self):
        with self._lock:
            self._users += 1
            if self._users == 1:
                n = max(1, (os.cpu_count() or 1) - 1)
                try:
                    from threadpoolctl import threadpool_limits

                    self._limiter = threadpool_limits(limits=n)
                except Exception:  # threadpoolctl missing or a pool it cannot drive
                    self._limiter = None
        return self

    def __exit__(self, *exc):
        with self._lock:
            self._users -= 1
            if self._users == 0 and self._limiter is not None:
                try:
                    self._limiter.restore_original_limits()
                except Exception:
                    pass
                self._limiter = None
        return False


native_threads = _NativeThreads()


class JobWorker(GeneratorWorker):
    """A GeneratorWorker that closes its job when it is asked to quit (cleanup runs in the worker)."""

    def __init__(self, job, name: str = "job"):
        super().__init__(_drive, job)
        self.name = name
        self.cancelled = False
        self.error: BaseException | None = None
        self.result: Any = None
        self.done = False
        self.last_progress: Progress | None = None

    def work(self):
        try:
            with native_threads, cancel_check(lambda: self.abort_requested):
                return super().work()
        except Cancelled:
            if not self.abort_requested:
                raise
            return None  # stopped at a checkpoint inside a long step: a cancel, not an error
        finally:
            if self.abort_requested:
                self.cancelled = True
                try:
                    self._gen.close()
                except Exception:  # cleanup failures must not hide the cancel
                    log.exception("error while closing a cancelled job")


class StatusProgress(QWidget):
    """Compact progress bar + cancel button for the status bar."""

    def __init__(self, text: str, parent=None):
        super().__init__(parent)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.label = QLabel(text)
        self.bar = QProgressBar()
        self.bar.setRange(0, 1000)
        self.bar.setMaximumWidth(160)
        self.bar.setMaximumHeight(16)
        self.cancel = QToolButton()
        self.cancel.setText("✕")
        self.cancel.setToolTip("Cancel")
        lay.addWidget(self.label)
        lay.addWidget(self.bar)
        lay.addWidget(self.cancel)


class JobRunner(QObject):
    """Starts jobs in workers and shows their progress; keeps the workers alive while they run.

    Parameters
    ----------
    parent : QWidget
        Owner of the progress dialogs.
    error_handler : callable(title, message)
        Shows a failure to the user.
    status_bar : QStatusBar, optional
        Where background jobs show their progress.
    notify : callable(str), optional
        Status messages ("cancelling …", "… cancelled").
    """

    job_finished = Signal(str)  # name

    def __init__(self, parent: QWidget, error_handler: Callable[[str, str], None], status_bar=None,
                 notify: Callable[[str], None] | None = None):
        super().__init__(parent)
        self._parent = parent
        self._error = error_handler
        self._status = status_bar
        self._notify = notify or (lambda _m: None)
        self.active: list[JobWorker] = []
        self.history: list[JobWorker] = []
        self.closed = False  # after close(): late results/progress of stragglers are dropped
        # status-bar progress widgets are made once and reused: showing a new one relayouts and
        # repaints the status bar (~40 ms the first time), a visible stall while a build starts
        self._idle_bars: list[StatusProgress] = []
        if status_bar is not None:
            bar = StatusProgress("")
            status_bar.addPermanentWidget(bar)
            bar.hide()
            self._idle_bars.append(bar)
        pool = QThreadPool.globalInstance()
        pool.setMaxThreadCount(max(pool.maxThreadCount(), 6))

    def run(self, job, *, name: str, title: str, on_result: Callable[[Any], None] | None = None,
            on_error: Callable[[BaseException], None] | None = None, on_cancel: Callable[[], None] | None = None,
            dialog: bool = True, on_progress: Callable[[Progress], None] | None = None,
            ui: bool = True) -> JobWorker:
        """Run ``job`` (a generator) in a worker thread.

        ``on_result`` gets the job's return value in the GUI thread.  With ``dialog`` a modeless
        progress dialog with Cancel appears (after 300 ms); otherwise a bar in the status bar.
        Errors go to ``on_error`` or the error dialog; a cancel calls ``on_cancel``.  ``ui=False``:
        no progress display at all (housekeeping such as :func:`app.warm_up.warm_up`).
        """
        worker = JobWorker(job, name)
        worker.title = title
        ui = self._make_ui(worker, title, dialog) if ui else None

        def progress(p):
            if self.closed or not isinstance(p, Progress):
                return
            worker.last_progress = p
            if ui is not None:
                _set_progress(ui, p)
            if on_progress is not None:
                on_progress(p)

        def returned(value):
            worker.result = value
            if on_result is not None and not self.closed:
                try:
                    on_result(value)
                except VSynthError as exc:
                    self._error(title, str(exc))
                except Exception as exc:  # a view failing on a result must not kill the app
                    log.error("handling the result of %s failed:\n%s", name, traceback.format_exc())
                    self._error(title, error_message(exc))

        def errored(exc):
            worker.error = exc
            if not isinstance(exc, VSynthError):
                log.error("job %s failed:\n%s", name, "".join(traceback.format_exception(exc)))
            if self.closed:
                return
            if on_error is not None:
                on_error(exc)
            else:
                self._error(title, error_message(exc))

        def finished():
            worker.done = True
            if worker in self.active:
                self.active.remove(worker)
            if self.closed:
                return
            if isinstance(ui, StatusProgress):
                ui.hide()
                try:
                    ui.cancel.clicked.disconnect()
                except (RuntimeError, TypeError):
                    pass
                self._idle_bars.append(ui)
            else:
                _close_ui(ui, self._status)
            if worker.cancelled:
                if on_cancel is not None:
                    on_cancel()
                else:
                    self._notify(f"{_lower_first(title)}: cancelled")
            self.job_finished.emit(name)

        worker.yielded.connect(progress)
        worker.returned.connect(returned)
        worker.errored.connect(errored)
        worker.finished.connect(finished)
        self.active.append(worker)
        self.history = (self.history + [worker])[-50:]
        worker.start()
        return worker

    def _make_ui(self, worker: JobWorker, title: str, dialog: bool):
        if dialog:
            dlg = QProgressDialog(title, "Cancel", 0, 1000, self._parent)
            dlg.setWindowTitle(title)
            dlg.setWindowModality(Qt.NonModal)
            dlg.setMinimumDuration(300)
            dlg.setAutoClose(False)
            dlg.setAutoReset(False)
            dlg.setMinimumWidth(420)
            dlg.setValue(0)
            dlg.canceled.connect(lambda: self.request_cancel(worker))
            worker.ui = dlg
            return dlg
        if self._status is None:
            return None
        if self._idle_bars:
            w = self._idle_bars.pop()
            w.label.setText(title)
            w.bar.setValue(0)
        else:
            w = StatusProgress(title)
            self._status.addPermanentWidget(w)
        w.cancel.setEnabled(True)
        w.cancel.clicked.connect(lambda: self.request_cancel(worker))
        w.show()
        worker.ui = w
        return w

    def close(self, timeout_ms: int = 20000) -> bool:
        """Cancel every job, wait for them (up to ``timeout_ms``), then ignore any straggler's signals."""
        self.cancel()
        ok = self.wait_all(timeout_ms)
        self.closed = True
        return ok

    def request_cancel(self, worker: JobWorker, *, quiet: bool = False) -> None:
        """Ask ``worker`` to stop (it does at its next yield or checkpoint) and say so at once."""
        if worker.done or worker.abort_requested:
            return
        worker.quit()
        ui = getattr(worker, "ui", None)
        if isinstance(ui, StatusProgress):
            ui.label.setText(f"cancelling {_lower_first(worker.title)}…")
            ui.cancel.setEnabled(False)
        if not quiet and not self.closed:
            self._notify(f"cancelling {_lower_first(worker.title)}…")

    def cancel(self, name: str | None = None, *, quiet: bool = True) -> None:
        """Cancel every job called ``name`` (all: None); ``quiet``: no "cancelling" message (the
        app replacing a job it no longer needs, rather than the user asking)."""
        for w in list(self.active):
            if name is None or w.name == name:
                self.request_cancel(w, quiet=quiet)

    def is_running(self, name: str) -> bool:
        return any(w.name == name for w in self.active)

    def worker(self, name: str) -> JobWorker | None:
        for w in reversed(self.active):
            if w.name == name:
                return w
        return None

    def wait_all(self, timeout_ms: int = 30000) -> bool:
        """Cancel nothing; wait (processing events) until every worker finished."""
        from PySide6.QtCore import QCoreApplication, QElapsedTimer

        t = QElapsedTimer()
        t.start()
        while self.active and t.elapsed() < timeout_ms:
            QCoreApplication.processEvents()
            QThreadPool.globalInstance().waitForDone(10)
        QCoreApplication.processEvents()
        return not self.active


def _set_progress(ui, p: Progress) -> None:
    value = int(round(1000 * min(max(p.fraction, 0.0), 1.0)))
    if isinstance(ui, QProgressDialog):
        if not ui.wasCanceled():
            ui.setLabelText(_elide(p.message or p.step))
            ui.setValue(value)
    else:
        ui.bar.setValue(value)
        ui.bar.setToolTip(p.message)


def _close_ui(ui, status) -> None:
    if ui is None:
        return
    if isinstance(ui, QProgressDialog):
        ui.reset()
        ui.hide()
        ui.deleteLater()
    else:
        if status is not None:
            status.removeWidget(ui)
        ui.deleteLater()


def _lower_first(text: str) -> str:
    """'Building the model' -> 'building the model' (keeps 'MP4' and the like)."""
    return text[:1].lower() + text[1:] if text[:2] != text[:2].upper() else text


def _elide(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"
