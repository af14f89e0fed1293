"""The timeline's ARKit row: the shown result's ARKit-52 weights over time.

When a result is shown its weights are solved in a worker thread (superqt ``create_worker`` over
:func:`vsynth.animation.arkit_files.solve_result_job`, the function every ARKit export uses); the
prepared curves are swapped into the row on the UI thread, in a deferred step of their own
(:mod:`app.views._defer`).  The row draws the :data:`N_CURVES` weights that move most (largest
range over the utterance) as curves on a weight axis (0 to the largest weight shown), each named
by a label in its colour at its peak, or just after it where names would collide, and never past the
row's right edge (a legend would not fit a timeline row); every weight stays
available in :attr:`ArkitTrack.weights`.  Showing the same result again reuses its
weights; a newer result cancels the solve of the previous one.
"""

from __future__ import annotations

import weakref

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QGraphicsItem
from superqt.utils import create_worker

from ._defer import post

__all__ = ["N_CURVES", "ArkitTrack", "solve_weights"]

N_CURVES = 4
_PENS = ("#e8a33d", "#5fc7a5", "#c987e0", "#6fa8ff")


def solve_weights(result, model=None):
    """The prepared row of ``result`` (a job, run in the worker): ``(names, weights [L, K], shown indices)``."""
    from vsynth.animation.arkit_files import solve_result_job

    rig, weights = yield from solve_result_job(result, model=model)
    weights = np.asarray(weights, np.float64)
    spread = np.ptp(weights, axis=0) if len(weights) else np.zeros(weights.shape[1])
    top = np.argsort(-spread, kind="stable")[:N_CURVES]
    return tuple(rig.names), weights, top


class ArkitTrack:
    """The ARKit weight curves in ``plot`` (a row of the timeline owned by ``owner``) over ``session``."""

    def __init__(self, plot: pg.PlotItem, session, owner):
        self.plot, self.session, self.owner = plot, session, owner
        plot.setYRange(0.0, 1.0, padding=0.05)
        self.curves, self.labels = [], []
        for colour in _PENS:
            c = pg.PlotDataItem(pen=pg.mkPen(colour, width=2))
            c.curve.setCacheMode(QGraphicsItem.DeviceCoordinateCache)  # the playhead must not redraw them
            plot.addItem(c)
            self.curves.append(c)
            lab = pg.TextItem("", color=colour, anchor=(0.5, 0.5), fill=pg.mkBrush(30, 33, 39, 200))
            lab.setFont(QFont("", 7))
            lab.setZValue(60)
            plot.addItem(lab, ignoreBounds=True)
            self.labels.append(lab)
        self.hint = pg.TextItem("", color="#9aa0a6", anchor=(0, 0.5))
        plot.addItem(self.hint, ignoreBounds=True)
        self.names: tuple = ()
        self.weights: np.ndarray | None = None  # [L, K] of the shown result
        self.shown: np.ndarray = np.zeros(0, int)  # the indices drawn as curves
        self.solves = 0  # weights solved (not reused), for tests
        self._worker = None
        self._for = None  # weak reference to the result the row shows (or is solving)
        self._cache: tuple | None = None  # (weak reference to a result, its prepared row)
        plot.vb.sigXRangeChanged.connect(self._place)
        plot.vb.sigResized.connect(self._place)
        session.events.utterance.connect(self._on_utterance)
        self._on_utterance(session.utterance)

    @property
    def busy(self) -> bool:
        """Whether weights are still being solved in a worker."""
        return self._worker is not None

    def close(self) -> None:
        if self._worker is not None:
            self._worker.quit()

    def _on_utterance(self, u) -> None:
        result = getattr(u, "result", None) if u is not None and u.kind == "result" else None
        if self._for is not None and self._for() is result and result is not None:
            return
        if self._worker is not None:
            self._worker.quit()
            self._worker = None
        if result is None:
            self._for = None
            self._show(None, "ARKit weights: shown for a synthesis result")
            return
        self._for = weakref.ref(result)
        if self._cache is not None and self._cache[0]() is result:
            data = self._cache[1]
            post(("timeline", id(self.owner), "arkit"), lambda: self._show(data), self.owner)
            return
        self._show(None, "ARKit weights: solving…")
        w = create_worker(solve_weights, result, self.session.model, _start_thread=False)

        def done(data, w=w, ref=self._for):
            if self._worker is w:
                self._worker = None
            r = ref()
            if r is None:
                return
            self.solves += 1
            self._cache = (ref, data)
            if self._for is ref:
                post(("timeline", id(self.owner), "arkit"), lambda: self._show(data), self.owner)

        def failed(e, w=w, ref=self._for):
            if self._worker is w:
                self._worker = None
            if self._for is ref:
                from app.workers import error_message

                self._show(None, f"ARKit weights: {error_message(e)}")

        w.returned.connect(done)
        w.errored.connect(failed)
        self._worker = w
        w.start()

    def _show(self, data, hint: str = "") -> None:
        """Swap the prepared ``data`` (or nothing, with a ``hint``) into the row (UI thread)."""
        for lab in self.labels:
            lab.setText("")
            lab._left_out = False
            lab.hide()
        if data is None:
            self.names, self.weights, self.shown = (), None, np.zeros(0, int)
            for c in self.curves:
                c.setData([], [])
            self.plot.getAxis("left").setTicks([[(0.0, "0"), (1.0, "1")]])
            self.hint.setText(hint)
            self.hint.setPos(0.0, 0.5)
            self.hint.show()
            return
        u = self.session.utterance
        names, weights, top = data
        self.names, self.weights, self.shown = names, weights, np.asarray(top)
        fps = u.fps if u is not None and u.result is self._for() else 60.0
        t = (np.arange(len(weights)) + 0.5) / fps
        hi = max(float(weights[:, top].max()) if weights.size and len(top) else 0.0, 0.05)
        for i, c in enumerate(self.curves):
            if i < len(top):
                y = weights[:, top[i]]
                c.setData(t, y)
                f = int(np.argmax(y))
                self.labels[i].setText(names[top[i]])
                self.labels[i]._peak_x = float(t[f])
                self.labels[i].setPos(float(t[f]), min(float(y[f]), 0.8 * hi))
                self.labels[i].show()
            else:
                c.setData([], [])
        self.hint.hide()
        self.plot.setYRange(0.0, hi, padding=0.05)
        self._place()
        self.plot.getAxis("left").setTicks([[(0.0, "0"), (hi, f"{hi:.2f}")]])

    def _place(self, *_a, char_px: float = 5.5) -> None:
        """Each name at its curve's peak; one that would cover the name before it (peaks close in time)
        moves right, past it (a timeline row is too low to stack names), and the names near the end move
        back left so that none is cut at the row's right edge; a name that still does not fit inside the
        row (more names in view than the row is wide) is left out until it fits -- at the current zoom and
        width (again when either changes)."""
        vb = self.plot.vb
        s_per_px = vb.viewPixelSize()[0] or 0.0
        lo, hi = vb.viewRange()[0]
        names = [lab for lab in self.labels if lab.isVisible() or getattr(lab, "_left_out", False)]
        for lab in names:
            lab._left_out = False
            lab.show()
            lab.setPos(lab._peak_x, lab.pos().y())
        # the names whose peaks are in view (the others stay at their peaks, out of sight)
        shown = sorted((lab for lab in names if lo <= lab._peak_x <= hi), key=lambda lab: lab._peak_x)
        if not shown or s_per_px <= 0:
            return
        half = [(lab.textItem.boundingRect().width() or len(lab.toPlainText()) * char_px) / 2 * s_per_px
                for lab in shown]  # the text's half width, in seconds
        xs = [lab._peak_x for lab in shown]
        for i in range(1, len(xs)):  # past the one before
            xs[i] = max(xs[i], xs[i - 1] + half[i - 1] + half[i])
        right = hi
        for i in range(len(xs) - 1, -1, -1):  # inside the right edge, and before the one after
            xs[i] = min(xs[i], right - half[i])
            right = xs[i] - half[i]
        for lab, x, h in zip(shown, xs, half):
            lab.setPos(x, lab.pos().y())
            if x - h < lo:  # no room left of it: cut at the left edge otherwise
                lab._left_out = True
                lab.hide()
