"""The Viterbi debugger's view following the path: the stretch of time around the playhead and the
rows the path takes there, or the whole matrix.

:func:`follow_window` chooses what is in view: a stretch of time whose path rows fit at one labelled
row each (:data:`ROW_PX`), narrowed down to :data:`SHORTEST_S` when the path moves a lot; if its rows
still do not fit, the rows get smaller (down to :data:`LEAST_ROW_PX`, the row axis then labels every
other row or fewer) and then the stretch narrows again, to a few frames.  Whatever the path does, every
frame of it in the stretch is on a row in view (the magenta path never leaves the view); the view
stays while the playhead is well inside it and pages on.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LEAST_ROW_PX", "ROW_PX", "SHORTEST_S", "FollowMixin", "follow_window"]

ROW_PX = 13  # a row's height while the view follows the path (one 8 pt label per row)
LEAST_ROW_PX = 6  # the least row height before the stretch of time narrows below SHORTEST_S
SHORTEST_S = 0.25  # the stretch of time narrows to this before the rows get smaller
_FEWEST_FRAMES = 4  # ... and, when even then the path's rows do not fit, to this many frames


def _path_span(path_rows, fps: float, t: float, w: float, dur: float):
    a = float(np.clip(t - 0.4 * w, 0.0, max(dur - w, 0.0)))
    b = a + w
    f0, f1 = int(a * fps), int(np.ceil(b * fps))
    r = path_rows[max(f0, 0):max(f1, f0 + 1)]
    lo, hi = (float(r.min()), float(r.max())) if len(r) else (0.0, 0.0)
    return a, b, lo, hi


def follow_window(path_rows: np.ndarray, fps: float, t: float, n_rows: int, fit: float, most: float):
    """``((a, b), (y0, y1))``: the time range and the row range in view around time ``t``, for the path's
    row per frame ``path_rows``, ``n_rows`` rows in all, ``fit`` rows in view at :data:`ROW_PX` and
    ``most`` at :data:`LEAST_ROW_PX` (see the module doc)."""
    path_rows = np.asarray(path_rows)
    dur = len(path_rows) / fps
    n_path = max(len(np.unique(path_rows)), 1)
    w = float(np.clip(dur * fit / n_path * 0.8, min(0.4, dur), dur))
    short = min(SHORTEST_S, dur)
    fewest = min(_FEWEST_FRAMES / fps, short)
    while True:
        a, b, lo, hi = _path_span(path_rows, fps, t, w, dur)
        k = hi - lo + 1
        if k <= fit or (w <= short and k <= most) or w <= fewest:
            break
        w = max(0.7 * w, short if w > short else fewest)
    if k <= fit:  # one labelled row each: a window of `fit` rows around the path's rows
        half = fit / 2
        c = (lo + hi) / 2
        y0 = float(np.clip(c - half, -0.5, max(n_rows - 0.5 - 2 * half, -0.5)))
        return (a, b), (y0, min(y0 + 2 * half, n_rows - 0.5))
    return (a, b), (lo - 0.5, hi + 0.5)  # exactly the path's rows, smaller (the axis thins its labels)


class FollowMixin:
    """Following of :class:`app.views.viterbi.ViterbiHeatmaps` (needs ``heat``, ``rows``, ``_trace``,
    ``_fps``, ``_path_rows``, ``_time``, ``_window``, ``_setting_range``, ``follow_box``, ``following``,
    ``visible_rows``)."""

    def _duration(self) -> float:
        return len(self._trace.state_path) / self._fps if self._trace is not None else 1.0

    def follow(self, t: float, *, force: bool = False) -> None:
        """Show the stretch around ``t`` and the rows of the path there (see the module doc)."""
        if self._trace is None or not len(self.rows):
            return
        if not force and self._window is not None:
            a, b = self._window
            f = int(np.clip(t * self._fps, 0, len(self._path_rows) - 1))
            y0, y1 = self.visible_rows()
            if a + 0.15 * (b - a) <= t <= b - 0.15 * (b - a) and y0 <= self._path_rows[f] <= y1:
                return  # the playhead and its state are well inside: the view stays (it pages)
        height = self.heat["d"]["plot"].vb.height()
        x, y = follow_window(self._path_rows, self._fps, t, len(self.rows), max(height / ROW_PX, 4.0),
                             max(height / LEAST_ROW_PX, 4.0))
        self._window = x
        self._set_range(x, y)

    def show_all(self, *, keep_following: bool = False) -> None:
        """The whole matrix: every row and frame."""
        if not keep_following:
            self.follow_box.blockSignals(True)
            self.follow_box.setChecked(False)
            self.follow_box.blockSignals(False)
        self._window = None
        self._set_range((0.0, self._duration()), (-0.5, max(len(self.rows), 1) - 0.5))

    def _set_range(self, x, y) -> None:
        self._setting_range = True
        try:
            self.heat["d"]["plot"].setRange(xRange=x, yRange=y, padding=0)
        finally:
            self._setting_range = False

    def _follow_toggled(self, on: bool) -> None:
        if on:
            self.follow(self._time, force=True)
        else:
            self._window = None

    def _manual_range(self, *_a) -> None:
        """The user zoomed or panned: the view stays where they put it."""
        if not self._setting_range and self.following:
            self.follow_box.blockSignals(True)
            self.follow_box.setChecked(False)
            self.follow_box.blockSignals(False)
            self._window = None

    def _resized(self, *_a) -> None:
        """The heatmaps were laid out at a new size: the rows that fit changed."""
        if getattr(self, "_trace", None) is not None and self.following:  # (also laid out while being made)
            self.follow(self._time, force=True)
