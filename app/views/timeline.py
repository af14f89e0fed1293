"""Timeline (pyqtgraph): waveform, MFCC image, lip tracks, ARKit weights, phones, units, states, one playhead.

Everything is drawn once per utterance (the MFCC image with ``ImageItem.setImage`` + ``setRect``
in seconds, phones and units as one ``BarGraphItem`` each, the state track as a one-row image);
per frame only the ``InfiniteLine`` playheads move.  All rows share the x axis (seconds): wheel
zooms, drag pans, a click seeks (and on the phone/unit/state rows also selects).  The ARKit row is
:class:`app.views.timeline_arkit.ArkitTrack` (its weights solved in a worker).
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt
from PySide6.QtWidgets import QGraphicsItem, QVBoxLayout, QWidget

from app.view_data import runs
from vsynth.phones import phone_class

from ._defer import post
from ._resize import paint_after_resize
from .timeline_arkit import ArkitTrack
from .timeline_labels import LabelsMixin

__all__ = ["TimelineView", "phone_brush", "state_colours"]

ROWS = ("wave", "MFCC", "aperture", "error", "ARKit", "phones", "units", "states")
# each row's height follows what it shows: the measured rows share what is left (stretch) above a
# minimum that keeps their numbers readable; the label rows are one line of text high (fixed)
_STRETCH = {"wave": 3, "MFCC": 4, "aperture": 3, "error": 2, "ARKit": 3}
_MIN_PX = {"wave": 18, "MFCC": 28, "aperture": 26, "error": 18, "ARKit": 22}
_FIXED_PX = {"phones": 17, "units": 28, "states": 17 + 22}  # states: plus the time axis (named in the gutter)
_LEFT_LABELS = {"wave": "wave", "MFCC": "feat. #", "aperture": "lips mm", "error": "err mm", "ARKit": "ARKit 0-1"}
# the aperture row's key, in the gutter under its name (a legend inside a row this low covers the curves)
APERTURE_KEY = ("<span style='color:#d9a38c' title='recording'>━rec</span> "
                "<span style='color:#8fb8de' title='synthesis'>━syn</span>")
GUTTER_PX = 58  # the row names' column: horizontal text, one name per row, never overlapping
_AXIS_PX = 30  # the measured rows' numbers
REAL_PEN = pg.mkPen("#d9a38c", width=2)
SYNTH_PEN = pg.mkPen("#8fb8de", width=2)
ERROR_PEN = pg.mkPen("#ff7070", width=2)
PLAYHEAD_PEN = pg.mkPen("#ffcc33", width=2)
_KIND_COLOURS = {"vowel": (214, 120, 90), "consonant": (90, 140, 200), "silence": (90, 90, 90)}


def state_colours(n: int) -> np.ndarray:
    """A categorical palette of ``n`` RGBA colours (uint8), neighbours well apart."""
    golden = 0.618033988749895
    h = (np.arange(n) * golden) % 1.0
    s = 0.55 + 0.35 * ((np.arange(n) * 7) % 3) / 2
    v = 0.80 + 0.15 * ((np.arange(n) * 5) % 2)
    i = np.floor(h * 6).astype(int)
    f = h * 6 - i
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = np.choose(i[:, None] % 6, [np.stack(x, 1) for x in ((v, t, p), (q, v, p), (p, v, t), (p, q, v),
                                                                (t, p, v), (v, p, q))])
    out = np.empty((n, 4), np.uint8)
    out[:, :3] = np.round(rgb * 255)
    out[:, 3] = 255
    return out


def phone_brush(label: str):
    try:
        kind = phone_class(label).kind
    except Exception:
        kind = "silence"
    return pg.mkBrush(*_KIND_COLOURS.get(kind, (120, 120, 120)))


def _scale(plot, lo: float, hi: float, fmt: str = "{:.2g}") -> None:
    """A low row's scale: its lowest and highest value only (auto ticks pile up in 20-30 px)."""
    plot.getAxis("left").setTicks([[(float(lo), fmt.format(lo)), (float(hi), fmt.format(hi))]])


def _sentence_colour(i: int):
    c = state_colours(max(i + 1, 1))[i]
    return pg.mkBrush(int(c[0]), int(c[1]), int(c[2]), 200)


class TimelineView(LabelsMixin, QWidget):
    """The timeline panel over ``session``."""

    def __init__(self, session, parent=None):
        super().__init__(parent)
        self.session = session
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.glw = pg.GraphicsLayoutWidget()
        self.glw.setBackground("#1e2127")
        lay.addWidget(self.glw)
        paint_after_resize(self.glw)
        self.plots: dict[str, pg.PlotItem] = {}
        self.playheads: dict[str, pg.InfiniteLine] = {}
        self.names: dict[str, pg.LabelItem] = {}
        grid = self.glw.ci.layout
        grid.setHorizontalSpacing(2)
        grid.setVerticalSpacing(1)
        for r, name in enumerate(ROWS):
            text = _LEFT_LABELS.get(name, name)
            if name == "aperture":
                text = f"{text}<br><span style='font-size:7pt'>{APERTURE_KEY}</span>"
            elif name == "states":  # the time axis's name, beside its numbers under the row
                text = f"{text}<br><span style='font-size:7pt; color:#9aa0a6'>time (s)</span>"
            label = pg.LabelItem(text, size="8pt", color="#c8ccd4", justify="right")
            label.setFixedWidth(GUTTER_PX)
            self.glw.addItem(label, row=r, col=0)
            self.names[name] = label
            p = self.glw.addPlot(row=r, col=1)
            p.setMenuEnabled(False)
            p.hideButtons()
            p.setMouseEnabled(x=True, y=False)
            for side in ("left", "bottom", "top", "right"):
                # no SI prefixes (none applies to seconds or these rows); with it, every resize re-set
                # each axis label's HTML (a text layout per axis: ~15 ms for the timeline's 28 axes)
                p.getAxis(side).enableAutoSIPrefix(False)
            ax = p.getAxis("left")
            ax.setWidth(_AXIS_PX)
            if name not in _LEFT_LABELS:
                ax.setTicks([[]])  # categorical rows: the labels are in the bars
            else:
                ax.setStyle(tickFont=pg.QtGui.QFont("", 7), maxTickLevel=0, tickTextOffset=2)
            if name != "states":
                p.getAxis("bottom").setStyle(showValues=False)
                p.getAxis("bottom").setHeight(2)
            else:
                p.getAxis("bottom").setHeight(22)
            p.vb.setDefaultPadding(0.0)
            line = pg.InfiniteLine(0.0, angle=90, pen=PLAYHEAD_PEN, movable=False)
            line.setZValue(100)
            p.addItem(line, ignoreBounds=True)
            self.plots[name], self.playheads[name] = p, line
            if name in _FIXED_PX:
                grid.setRowFixedHeight(r, _FIXED_PX[name])
                grid.setRowStretchFactor(r, 0)
            else:
                grid.setRowMinimumHeight(r, _MIN_PX[name])
                grid.setRowStretchFactor(r, _STRETCH[name])
            if r:
                p.setXLink(self.plots[ROWS[0]])
        # the MFCC row's colour key, in a column of its own so every row keeps one time axis
        self.mfcc_bar = pg.ColorBarItem(values=(-2.5, 2.5), colorMap=pg.colormap.get("viridis"), interactive=False,
                                        width=8, colorMapMenu=False)
        self.mfcc_bar.getAxis("right").setStyle(tickFont=pg.QtGui.QFont("", 7), tickTextOffset=2)
        self.mfcc_bar.getAxis("right").setWidth(22)
        self.glw.addItem(self.mfcc_bar, row=ROWS.index("MFCC"), col=2)
        fixed = sum(_FIXED_PX.values()) + sum(_MIN_PX.values()) + len(ROWS) * 1 + 8
        self.glw.setMinimumHeight(max(210, fixed))  # every row at least its readable height
        for name in ("phones", "units", "states"):
            self.plots[name].setYRange(0, 1, padding=0.02)
        self.wave = pg.PlotDataItem(pen=pg.mkPen("#7fb7e0", width=1))
        self.wave.setDownsampling(auto=True, method="peak")
        self.wave.setClipToView(True)
        # the playhead repaints a thin strip per frame; without a cache Qt would redraw the whole
        # waveform path for it (~20 ms for 30 s of audio in software), with it a pixmap is blitted
        self.wave.curve.setCacheMode(QGraphicsItem.DeviceCoordinateCache)
        self.plots["wave"].addItem(self.wave)
        self.aperture_real = pg.PlotDataItem(pen=REAL_PEN, name="recording")
        self.aperture_synth = pg.PlotDataItem(pen=SYNTH_PEN, name="synthesis")
        self.plots["aperture"].addItem(self.aperture_real)
        self.plots["aperture"].addItem(self.aperture_synth)
        self.error_curve = pg.PlotDataItem(pen=ERROR_PEN, fillLevel=0.0, brush=pg.mkBrush(255, 112, 112, 60))
        self.plots["error"].addItem(self.error_curve)
        for c in (self.aperture_real, self.aperture_synth, self.error_curve):
            c.curve.setCacheMode(QGraphicsItem.DeviceCoordinateCache)  # the playhead must not redraw them
        self.arkit = ArkitTrack(self.plots["ARKit"], session, self)
        self.mfcc = pg.ImageItem()
        self.mfcc.setColorMap(pg.colormap.get("viridis"))
        self.plots["MFCC"].addItem(self.mfcc)
        self.mfcc_bar.setImageItem(self.mfcc)
        self.phone_bars = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[], pen=pg.mkPen("#1e2127"))
        self.plots["phones"].addItem(self.phone_bars)
        self.unit_bars = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[], pen=pg.mkPen("#1e2127"))
        self.plots["units"].addItem(self.unit_bars)
        self.state_image = pg.ImageItem()
        self.plots["states"].addItem(self.state_image)
        self.state_sel = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[], pen=pg.mkPen("w", width=2), brush=None)
        self.state_sel.setZValue(50)
        self.plots["states"].addItem(self.state_sel)
        self.regions = {}
        for name in ("wave", "phones", "units"):
            reg = pg.LinearRegionItem((0, 0), movable=False, brush=pg.mkBrush(255, 255, 255, 45),
                                      pen=pg.mkPen(255, 255, 255, 120))
            reg.setZValue(40)
            reg.hide()
            self.plots[name].addItem(reg, ignoreBounds=True)
            self.regions[name] = reg
        self.labels: dict[str, list] = {"phones": [], "units": [], "states": []}  # the shown labels per row
        self._pool: dict[str, list] = {k: [] for k in self.labels}
        self._label_plan, self._label_done = None, 0  # the labels still to show (see _build_labels)
        self._label_spans: dict[str, np.ndarray] = {k: np.zeros((0, 2)) for k in self.labels}
        self._duration = 0.0
        self._playhead_frame = -1
        self.plots["wave"].vb.sigXRangeChanged.connect(self._update_label_visibility)
        self.plots["wave"].vb.sigResized.connect(self._update_label_visibility)  # (after a held-back resize)
        self.glw.scene().sigMouseClicked.connect(self._clicked)
        session.events.utterance.connect(self._on_utterance)
        session.events.time.connect(self._on_time)
        session.events.selected_phone.connect(self._on_selected_phone)
        session.events.selected_state.connect(self._on_selected_state)
        self._on_utterance(session.utterance)

    # ---- building (once per utterance, in several turns of the event loop) -----------------
    def _on_utterance(self, u) -> None:
        """Cheap now (playhead, ranges); the data and the labels follow in their own event-loop turns."""
        for name in self.labels:
            self._clear_labels(name)
        for reg in self.regions.values():
            reg.hide()
        self._duration = u.duration if u is not None else 0.0
        self._label_plan, self._label_done = None, 0
        post(("timeline", id(self), "data"), self._build_data, self)
        post(("timeline", id(self), "labels"), self._build_labels, self)

    def _build_data(self) -> None:
        """The rows' data in two turns of the event loop (the audio rows, then the rest), so each
        repaint that follows covers only part of the timeline."""
        u = self.session.utterance
        if u is None:
            self.wave.setData([], [])
            for c in (self.aperture_real, self.aperture_synth, self.error_curve):
                c.setData([], [])
            self.mfcc.clear()
            self.state_image.clear()
            self.phone_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            self.unit_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            self.state_sel.setOpts(x0=[], x1=[], y0=[], y1=[])
            for name in ("wave", "MFCC", "aperture", "error"):
                self.plots[name].getAxis("left").setTicks([[]])  # no data, no scale
            return
        dur = u.duration
        for p in self.plots.values():
            p.vb.setLimits(xMin=0.0, xMax=max(dur, 1e-3), minXRange=min(0.05, dur))
        self.plots["wave"].setXRange(0.0, max(dur, 1e-3), padding=0)
        y = np.asarray(u.audio, np.float32)
        t = np.arange(len(y), dtype=np.float64) / u.sr
        self.wave.setData(t, y)
        peak = float(np.abs(y).max()) if len(y) else 1.0
        self.plots["wave"].setYRange(-peak, peak, padding=0.05)
        # one number in the middle of the lowest row: its amplitude, "±peak" (two would collide in 20 px)
        self.plots["wave"].getAxis("left").setTicks([[(0.0, f"±{peak:.2g}")]])
        if u.mfcc is not None and len(u.mfcc):
            m = np.asarray(u.mfcc, np.float32)
            self.mfcc.setImage(m, autoLevels=False, levels=(-2.5, 2.5))
            self.mfcc.setRect(QRectF(0.0, 0.0, len(m) / u.fps, m.shape[1]))
            self.plots["MFCC"].setYRange(0, m.shape[1], padding=0)
            _scale(self.plots["MFCC"], 0, m.shape[1], "{:.0f}")
        else:
            self.mfcc.clear()
        self._on_time(self.session.time)
        post(("timeline", id(self), "data2"), self._build_rows, self)

    def _build_rows(self) -> None:
        u = self.session.utterance
        if u is None:
            return
        self._set_tracks(u)
        seg = u.segments
        if seg is not None and len(seg):
            self.phone_bars.setOpts(x0=seg.starts, x1=seg.ends, y0=np.zeros(len(seg)), y1=np.ones(len(seg)),
                                    brushes=[phone_brush(lab) for lab in seg.labels], pen=pg.mkPen("#1e2127"))
        else:
            self.phone_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
        if u.units:
            x0, x1, y0, y1 = self._unit_boxes(u)
            pens = [pg.mkPen("#ff5555", width=2) if s.forced else pg.mkPen("#1e2127") for s in u.units]
            self.unit_bars.setOpts(x0=x0, x1=x1, y0=y0, y1=y1, brushes=[_sentence_colour(s.sentence) for s in u.units],
                                   pens=pens)
        else:
            self.unit_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
        if u.states is not None and len(u.states):
            st = np.asarray(u.states, np.int64)
            n = int(self.session.model.states.n_states) if self.session.model is not None else int(st.max()) + 1
            lut = state_colours(max(n, int(st.max()) + 1))
            self.state_image.setImage(lut[st][:, None, :], autoLevels=False)
            self.state_image.setRect(QRectF(0.0, 0.0, len(st) / u.fps, 1.0))
        else:
            self.state_image.clear()
        self._on_selected_phone(self.session.selected_phone)
        self._on_selected_state(self.session.selected_state)
        self._on_time(self.session.time)

    @staticmethod
    def _unit_boxes(u):
        x0 = np.array([s.start / u.fps for s in u.units])
        x1 = np.array([s.stop / u.fps for s in u.units])
        lane = np.arange(len(u.units)) % 2
        return x0, x1, np.where(lane, 0.0, 0.5), np.where(lane, 0.5, 1.0)

    def _set_tracks(self, u) -> None:
        """Lip aperture of the recording and the synthesis; the per-frame error against the truth."""
        t = (np.arange(u.n_frames) + 0.5) / u.fps
        ys = []
        for curve, y in ((self.aperture_real, u.aperture_real), (self.aperture_synth, u.aperture_synth)):
            if y is not None and len(y) == len(t):
                curve.setData(t, np.asarray(y, float))
                ys.append(np.asarray(y, float))
            else:
                curve.setData([], [])
        if not ys:
            self.plots["aperture"].getAxis("left").setTicks([[]])
        if ys:
            lo, hi = min(float(y.min()) for y in ys), max(float(y.max()) for y in ys)
            self.plots["aperture"].setYRange(lo, hi if hi > lo else lo + 1.0, padding=0.08)
            _scale(self.plots["aperture"], lo, hi if hi > lo else lo + 1.0, "{:.2g}")
        err = u.error_mm
        if err is not None and len(err) == len(t):
            self.error_curve.setData(t, np.asarray(err, float))
            self.plots["error"].setYRange(0.0, max(float(np.max(err)), 0.1), padding=0.05)
            _scale(self.plots["error"], 0.0, max(float(np.max(err)), 0.1), "{:.1f}")
        else:
            self.error_curve.setData([], [])
            self.plots["error"].getAxis("left").setTicks([[]])  # no truth: no scale for an empty row

    # ---- per frame ---------------------------------------------------------------------
    def _on_time(self, t: float) -> None:
        u = self.session.utterance
        if self.session.playing and u is not None:
            # during playback move only when the frame changes (the picture's rate, not the timer's)
            f = u.frame_at(t)
            if f == self._playhead_frame:
                return
            self._playhead_frame = f
        else:
            self._playhead_frame = -1
        for line in self.playheads.values():
            line.setValue(t)
        if self.session.playing:
            lo, hi = self.plots["wave"].vb.viewRange()[0]
            if t > hi or t < lo:  # page the view along with the playhead
                w = hi - lo
                a = min(max(t - 0.1 * w, 0.0), max(self._duration - w, 0.0))
                self.plots["wave"].setXRange(a, a + w, padding=0)

    # ---- selection ---------------------------------------------------------------------
    def _on_selected_phone(self, k: int) -> None:
        u = self.session.utterance
        ok = u is not None and u.segments is not None and 0 <= k < len(u.segments)
        for name, reg in self.regions.items():
            if not ok:
                reg.hide()
                continue
            a, b = float(u.segments.starts[k]), float(u.segments.ends[k])
            if name == "units":
                span = next((s for s in u.units if s.segment == k), None)
                if span is not None:
                    a, b = span.start / u.fps, span.stop / u.fps
            reg.setRegion((a, b))
            reg.show()

    def _on_selected_state(self, s: int) -> None:
        u = self.session.utterance
        if u is None or u.states is None or s < 0:
            self.state_sel.setOpts(x0=[], x1=[], y0=[], y1=[])
            return
        a, b, v = runs(np.asarray(u.states))
        keep = v == s
        self.state_sel.setOpts(x0=a[keep] / u.fps, x1=b[keep] / u.fps, y0=np.zeros(keep.sum()),
                               y1=np.ones(keep.sum()), brush=None, pen=pg.mkPen("w", width=2))

    # ---- clicks ------------------------------------------------------------------------
    def row_at(self, scene_pos) -> str | None:
        for name, p in self.plots.items():
            if p.vb.sceneBoundingRect().contains(scene_pos):
                return name
        return None

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.LeftButton:
            return
        pos = ev.scenePos()
        name = self.row_at(pos)
        if name is None:
            return
        pt = self.plots[name].vb.mapSceneToView(pos)
        self.click(name, pt.x(), pt.y())
        ev.accept()

    def click(self, row: str, t: float, y: float = 0.5) -> None:
        """What a click at time ``t`` on ``row`` does (also used by tests)."""
        s = self.session
        u = s.utterance
        if u is None:
            return
        t = float(min(max(t, 0.0), u.duration))
        if row == "phones":
            s.select_phone(u.segment_at(t), seek=False)
        elif row == "units" and u.units:
            f = u.frame_at(t)
            lane_top = y >= 0.5
            hits = [sp for i, sp in enumerate(u.units) if sp.start <= f < sp.stop and (i % 2 == 0) == lane_top]
            hits = hits or [sp for sp in u.units if sp.start <= f < sp.stop]
            if hits:
                s.select_phone(hits[0].segment, seek=False)
        elif row == "states" and u.states is not None:
            s.select_state(int(u.states[u.frame_at(t)]))
        s.seek(t)
