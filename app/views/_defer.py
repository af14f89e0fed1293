"""One GUI step per event-loop turn: the queue every view defers its expensive work to.

A session change (a new utterance, a colour mode, a seek) used to run every view's rebuild and
every render inside the one callback that changed the session: 100-300 ms without the event loop
turning.  Views now *post* their expensive steps here instead -- a render, a timeline stage, a batch
of labels -- and :class:`UiQueue` runs them one per turn of the event loop, so input, paints and
timers get their turn between any two steps.  Posting a key that is already queued replaces its
step in place (coalescing): a view asking for three renders in one turn renders once.

Which turn of the event loop is which is counted, not timed: the main thread's event dispatcher
emits ``awake`` once per pass, so "a step ran in this turn" holds however late a busy machine
schedules the pass (a time window of a few milliseconds did not, with both cores loaded).

Tests (and anything else that needs the views settled) wait with :func:`settled`.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable

import shiboken6
from PySide6.QtCore import QAbstractEventDispatcher, QCoreApplication, QObject, QTimer

__all__ = ["UiQueue", "cancel", "post", "settled", "ui_queue"]

log = logging.getLogger("vsynth.app")

# without an event dispatcher to count turns by, two pieces of heavy GUI work that end and start
# within this time count as one turn of the event loop
SAME_TURN_S = 0.003


class UiQueue(QObject):
    """FIFO of keyed GUI steps, one run per event-loop turn (see module doc)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self._steps: OrderedDict[Hashable, tuple] = OrderedDict()  # key -> (step, owner)
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(0)
        self._timer.timeout.connect(self._run_one)
        self.ran = 0
        self.last_step_end = 0.0  # perf_counter() when the last step finished
        self._frame_end = 0.0  # when the playback clock last drew a frame itself (frame_drawn)
        self.turn = 0  # passes of the event loop so far (the dispatcher's ``awake``)
        self._step_turn = self._frame_turn = -1  # the turns of the last step and the last clock frame
        dispatcher = QAbstractEventDispatcher.instance(self.thread())
        self._counted = dispatcher is not None
        if self._counted:
            dispatcher.awake.connect(self._next_turn)

    def _next_turn(self) -> None:
        self.turn += 1

    def post(self, key: Hashable, step: Callable[[], None], owner: QObject | None = None) -> None:
        """Run ``step`` on a later turn; a pending step with the same ``key`` is replaced (keeps its place).
        A step of an ``owner`` that is deleted or closed (``owner.closed_`` true) by then is dropped."""
        self._steps[key] = (step, owner)
        if not self._timer.isActive():
            self._timer.start()

    def cancel(self, key: Hashable) -> None:
        self._steps.pop(key, None)

    def pending(self, key: Hashable | None = None) -> bool:
        return bool(self._steps) if key is None else key in self._steps

    def frame_drawn(self) -> None:
        """The playback clock drew a frame in its own tick: the next step waits for the next turn."""
        self._frame_end = time.perf_counter()
        self._frame_turn = self.turn

    def just_ran(self) -> bool:
        """Whether a step ran in this turn of the event loop."""
        if self._counted:
            return self._step_turn == self.turn
        return time.perf_counter() - self.last_step_end < SAME_TURN_S

    def _frame_this_turn(self) -> bool:
        if self._counted:
            return self._frame_turn == self.turn
        return time.perf_counter() - self._frame_end < SAME_TURN_S

    def _run_one(self) -> None:
        if not self._steps:
            return
        if self._frame_this_turn():
            # the clock's frame and this step were due in the same turn: let the loop turn first
            self._timer.start(2)
            return
        _key, (step, owner) = self._steps.popitem(last=False)
        try:
            if owner is None or (shiboken6.isValid(owner) and not getattr(owner, "closed_", False)):
                step()
        except Exception:  # a failing view step must not stop the others
            log.exception("deferred GUI step %r failed", _key)
        finally:
            self.ran += 1
            self.last_step_end = time.perf_counter()
            self._step_turn = self.turn
            if self._steps:
                self._timer.start()

    def run_all(self, limit: int = 10_000) -> None:
        """Run every pending step now (shutdown; never from a view)."""
        while self._steps and limit > 0:
            self._run_one()
            limit -= 1


_QUEUE: list[UiQueue] = []


def ui_queue() -> UiQueue:
    """The application's queue (made on first use, owned by the QApplication)."""
    app = QCoreApplication.instance()
    if not _QUEUE or _QUEUE[0].parent() is not app:
        _QUEUE[:] = [UiQueue(app)]
    return _QUEUE[0]


def post(key: Hashable, step: Callable[[], None], owner: QObject | None = None) -> None:
    ui_queue().post(key, step, owner)


def cancel(key: Hashable) -> None:
    ui_queue().cancel(key)


def settled() -> bool:
    """Whether no deferred view step is waiting (the views show the session's state)."""
    return not ui_queue().pending()
