"""A window resize lays the plots out and paints them one per turn of the event loop (issue 24,
bench_ui's resizes): the resize's own turn leaves the timeline's layout and paint to a deferred step,
and once the views are settled the timeline is laid out at its new width, painted there, and shows
only labels that fit."""

from __future__ import annotations

from _apphelpers import settle
from PySide6.QtCore import QEvent, QObject


class _Count(QObject):
    def __init__(self, widget, kind):
        super().__init__(widget)
        self.kind, self.n = kind, 0
        widget.installEventFilter(self)

    def eventFilter(self, _obj, ev):  # noqa: N802 - Qt's name
        if ev.type() == self.kind:
            self.n += 1
        return False


def _visible_label_boxes(timeline, row):
    return sorted((it.sceneBoundingRect().left(), it.sceneBoundingRect().right())
                  for it in timeline.labels[row] if it.isVisible())


def test_the_timeline_is_laid_out_and_painted_after_the_resize_turn(loaded, qtbot):
    from app.views._defer import settled, ui_queue

    w, tl = loaded, loaded.timeline
    w.resize(1500, 950)
    settle(qtbot, w)
    vb = tl.plots["wave"].vb
    wide, glw_wide = vb.width(), tl.glw.width()
    paints = _Count(tl.glw.viewport(), QEvent.Paint)
    queue = ui_queue()
    # the resize and its turn of the event loop: no deferred step runs yet (the queue's timer is
    # held off), so what the turn did is all that happened
    queue._timer.blockSignals(True)
    try:
        w.resize(900, 700)
        qtbot.waitUntil(lambda: tl.glw.width() < glw_wide - 300)  # the window system resized the window
        qtbot.wait(20)
        assert not settled()  # the timeline's layout and paint wait for their own step
        assert vb.width() == wide and paints.n == 0  # not laid out, not painted in the resize's turn
    finally:
        queue._timer.blockSignals(False)
        queue._timer.start()
    settle(qtbot, w)
    assert vb.width() < wide - 300  # laid out at the new width ...
    assert paints.n >= 1  # ... and painted there
    # the labels shown are those that fit at the new width: no two overlap
    boxes = _visible_label_boxes(tl, "phones")
    assert boxes
    assert all(b[0] >= a[1] - 0.5 for a, b in zip(boxes, boxes[1:]))


def test_growing_the_window_shows_more_labels_once_settled(loaded, qtbot):
    w, tl = loaded, loaded.timeline
    w.resize(820, 620)
    settle(qtbot, w)
    few = len(_visible_label_boxes(tl, "phones"))
    w.resize(1600, 950)
    settle(qtbot, w)
    assert len(_visible_label_boxes(tl, "phones")) > few
