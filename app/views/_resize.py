"""A plot's repaint after a resize runs in a later turn of the event loop, one plot per turn.

Resizing the window lays out every dock and repaints the whole window in one turn: the timeline's
scene alone took 25-45 ms of that turn (its rows, axes and text labels laid out again and painted),
so a resize held the event loop for 70-110 ms.  :func:`paint_after_resize` holds a resized plot's
resize event back (the plot keeps its old layout and skips that turn's repaint: its updates are off,
so Qt leaves its area as it was) and delivers it in a deferred GUI step (:mod:`app.views._defer`)
that lays the plot out at its new size and repaints it there and then.  The plots, like the 3D
views, are then drawn one per turn of the event loop, and :func:`app.views._defer.settled` is true
only once each is drawn at its new size.
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, QSize
from PySide6.QtGui import QResizeEvent
from PySide6.QtWidgets import QApplication

from ._defer import post

__all__ = ["paint_after_resize"]


class _PaintAfterResize(QObject):
    def __init__(self, view):
        super().__init__(view)
        self.view = view
        self._old: QSize | None = None  # the size the plot is laid out at while a resize is held back
        self._delivering = False
        view.installEventFilter(self)

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802 - Qt's name
        if obj is not self.view or ev.type() != QEvent.Resize or self._delivering:
            return False
        if not obj.isVisible() or ev.oldSize().isEmpty():
            return False  # the first layout (on show) is not held back
        if self._old is None:
            self._old = QSize(ev.oldSize())
            obj.setUpdatesEnabled(False)
        post(("paint after resize", id(obj)), self._deliver, obj)
        return True  # held back: delivered by _deliver

    def _deliver(self) -> None:
        v, old = self.view, self._old
        self._old = None
        if old is None:
            return
        self._delivering = True
        try:
            QApplication.sendEvent(v, QResizeEvent(v.size(), old))
        finally:
            self._delivering = False
        v.setUpdatesEnabled(True)
        v.repaint()  # now, in this step's turn: drawn at its new size when the step is done


def paint_after_resize(view) -> None:
    """Defer ``view``'s repaint after each resize to a GUI step of its own (see module doc)."""
    _PaintAfterResize(view)
