"""The Viterbi debugger's heatmaps: S^d (state distances) and S^D (accumulated) or the state posteriors,
over time x state.

Readable at the panel's default size: the rows are the states *near the path* (every state the path
visits plus, at each frame, the few with the smallest distance), by default in *path order* (by the
first frame each one is on the path or near it), so the path runs down a diagonal.  The view then
follows the playhead: it shows the stretch of time and the rows around the path there, at a row
height that gives every row its label (:data:`ROW_PX`); the wheel zooms and a drag pans, "whole
matrix" shows everything, "follow the path" comes back.  Finite values are on a log10 colour scale
with a colour bar per heatmap inside the panel; ``inf`` is dark grey.  The lower heatmap can show, instead
of S^D, each frame's state posteriors (``trace.posteriors``: the states MLPG blends) on a linear 0-1 scale
with a colour bar labelled "posterior" (:mod:`app.views.viterbi_posteriors`; the choice is disabled when the
trace has none).  The chosen path is magenta,
repairs are red dashes (listed; click one to go there), and a strip above S^d marks the frames of
the contact constraint (``trace.contact``: orange bilabial, teal labiodental) and of the closure
guard (violet).  A strip under S^D (:mod:`app.views.viterbi_strip`) shows the confidence in the audio
(the weight of the acoustic evidence against the phonetic prior) and a live run's shed frames.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from app.view_data import runs
from app.views._resize import paint_after_resize
from app.views.viterbi_follow import ROW_PX, FollowMixin
from app.views.viterbi_posteriors import (
    LOWER_MODES,
    POSTERIOR_TITLE,
    lower_box,
    posterior_image,
    posterior_summary,
    posteriors_of,
    set_available,
)
from app.views.viterbi_rows import INF_COLOUR, RowAxis, heatmap_lut, log_image, near_rows, path_order
from app.views.viterbi_strip import EvidenceStrip

__all__ = ["CONTACT_COLOURS", "INF_COLOUR", "LOWER_MODES", "ROW_MODES", "ROW_PX", "RowAxis", "ViterbiHeatmaps",
           "heatmap_lut", "log_image", "near_rows", "path_order"]

CONTACT_COLOURS = {1: "#ff9f1c", 2: "#2ec4b6"}  # bilabial, labiodental
GUARD_COLOUR = "#9d7bd8"  # frames where the closure guard kept the path out of closed-lip states
ROW_MODES = {"path": "near the path, in path order", "near": "near the path, by state id",
             "manifold": "near the path, by manifold position", "all": "all states"}
_NAMES = {"d": "S^d  state distances", "D": "S^D  accumulated"}
_BG = "#1e2127"


class ViterbiHeatmaps(FollowMixin, QWidget):
    """S^d and S^D of one result, with colour bars, the row choice, the marks strip and the repair list."""

    clicked = Signal(float, int)  # time (s), state id
    repair_chosen = Signal(int)  # frame

    def __init__(self, parent=None):
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        bar = QHBoxLayout()
        self.rows_box = QComboBox()
        for key, label in ROW_MODES.items():
            self.rows_box.addItem(label, key)
        self.rows_box.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.rows_box.setMinimumContentsLength(12)
        self.rows_box.setMinimumWidth(114)  # (and may elide, beside the lower heatmap's choice)
        # no "rows" label beside it (its items say what they are, its tooltip the rest): with the lower heatmap's
        # choice the bar would otherwise widen the panel's least width past what the 800 x 600 layout leaves it
        self.rows_box.setToolTip("The heatmaps' rows: the states near the path (visited, or among the closest at "
                                 "some frame) in path order, by state id or by manifold position, or all states")
        self.rows_box.currentIndexChanged.connect(lambda _i: self.set_trace(self._trace, self._fps, self._positions))
        bar.addWidget(self.rows_box, 1)
        self.lower_box = lower_box()  # the lower heatmap: S^D or the state posteriors
        self.lower_box.currentIndexChanged.connect(lambda _i: self.set_trace(self._trace, self._fps, self._positions))
        bar.addWidget(self.lower_box)
        self.follow_box = QCheckBox("follow the path")
        self.follow_box.setChecked(True)
        self.follow_box.setToolTip("Show the stretch of time and the states around the path at the playhead, "
                                   "one labelled row each")
        self.follow_box.toggled.connect(self._follow_toggled)
        bar.addWidget(self.follow_box)
        self.all_button = QPushButton("whole matrix")
        self.all_button.setToolTip("Every row and frame at once (the wheel zooms, a drag pans)")
        self.all_button.clicked.connect(self.show_all)
        bar.addWidget(self.all_button)
        lay.addLayout(bar)
        self.glw = pg.GraphicsLayoutWidget()
        self.glw.setBackground(_BG)
        self.glw.ci.layout.setContentsMargins(2, 2, 2, 2)
        self.glw.ci.layout.setVerticalSpacing(2)
        lay.addWidget(self.glw, 1)
        paint_after_resize(self.glw)
        self.marks = self.glw.addPlot(row=0, col=0)
        self.marks.hideAxis("bottom")
        self.marks.getAxis("left").setWidth(34)
        self.marks.getAxis("left").setTicks([[]])
        self.marks.setMenuEnabled(False)
        self.marks.hideButtons()
        self.marks.setMouseEnabled(x=False, y=False)
        self.marks.setYRange(0, 1, padding=0)
        self.glw.ci.layout.setRowFixedHeight(0, 10)
        self.heat: dict[str, dict] = {}
        lut = heatmap_lut()
        cmap = pg.colormap.get("viridis")
        for r, key in enumerate(("d", "D"), start=1):
            axis = RowAxis()
            p = self.glw.addPlot(row=r, col=0, axisItems={"left": axis})
            p.setMenuEnabled(False)
            p.hideButtons()
            p.setTitle(_NAMES[key], size="8pt", color="#c8ccd4")
            p.layout.setRowFixedHeight(0, 14)  # the title one text line high: the rows get the room
            for side in ("left", "bottom", "top", "right"):  # (no label HTML re-set on every resize)
                p.getAxis(side).enableAutoSIPrefix(False)
            img = pg.ImageItem()
            img.setLookupTable(lut)
            img.setLevels((0, 255))
            p.addItem(img)
            path = pg.PlotDataItem(pen=pg.mkPen("#ff44cc", width=2))
            p.addItem(path)
            playhead = pg.InfiniteLine(0.0, angle=90, pen=pg.mkPen("#ffcc33", width=2), movable=False)
            p.addItem(playhead, ignoreBounds=True)
            sel = pg.InfiniteLine(-10.0, angle=0, pen=pg.mkPen("w", width=1, style=Qt.DashLine), movable=False)
            p.addItem(sel, ignoreBounds=True)
            cbar = pg.ColorBarItem(values=(0.0, 1.0), colorMap=cmap, interactive=False, width=10, label="log10",
                                   colorMapMenu=False)
            cbar.getAxis("right").setStyle(tickFont=pg.QtGui.QFont("", 7))
            cbar.getAxis("right").setWidth(30)
            self.glw.addItem(cbar, row=r, col=1)
            p.vb.sigRangeChangedManually.connect(self._manual_range)
            if key == "d":
                p.vb.sigResized.connect(self._resized)  # (after the deferred layout of a resize)
            self.heat[key] = {"plot": p, "image": img, "path": path, "playhead": playhead, "sel": sel,
                              "repairs": [], "bar": cbar, "axis": axis}
        d, D = self.heat["d"]["plot"], self.heat["D"]["plot"]
        D.setXLink(d)
        D.setYLink(d)
        self.marks.setXLink(d)
        d.getAxis("bottom").setStyle(showValues=False)
        d.getAxis("bottom").setHeight(4)
        D.setLabel("bottom", "time (s)")
        self.strip = EvidenceStrip(self.glw, row=3, link=d)
        self.confidence_curve, self.confidence_plot = self.strip.curve, self.strip.plot
        self.glw.ci.layout.setColumnFixedWidth(1, 52)
        self.contact_bars = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[])
        self.marks.addItem(self.contact_bars)
        self.guard_bars = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[])
        self.marks.addItem(self.guard_bars)
        self.glw.scene().sigMouseClicked.connect(self._clicked)
        self.info = QLabel("")
        self.info.setWordWrap(False)  # one line each (clipped when narrow): never over the time axis
        self.info.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        lay.addWidget(self.info)
        # one line that fits the dock's default width (a second would take a row from the heatmaps); the
        # details on hover
        self.legend = QLabel("magenta path · grey ∞ · red repairs · closure guard · confidence in the audio")
        self.legend.setToolTip("magenta: the state path; red dashes: its repairs; "
                               "∞: no relevant example (S^d) or unreachable (S^D); top strip: the frames of the "
                               "contact constraint (orange p b m, teal f v) and of the closure guard (violet: "
                               "closed-lip states kept out); bottom "
                               "strip: the weight of the acoustic evidence against the phonetic prior (0-1, cyan), "
                               "the posterior of the path's state where MLPG blends the state posteriors (0-1, "
                               "magenta), and "
                               "a live run's shed frames (yellow not rendered, orange coarse search, red no search)")
        self.legend.setWordWrap(False)
        self.legend.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        lay.addWidget(self.legend)
        self.repair_label = QLabel("repairs (click to go there)")
        lay.addWidget(self.repair_label)
        self.repair_list = QListWidget()
        self.repair_list.setMaximumHeight(56)
        self.repair_list.itemClicked.connect(lambda it: self.repair_chosen.emit(int(it.data(Qt.UserRole))))
        lay.addWidget(self.repair_list)
        self.repair_label.hide()
        self.repair_list.hide()
        # the least that keeps it legible: the strip, two heatmaps of five labelled rows, titles and time axis
        # (measured overheads: the S^d plot's title and ticks ~36 px, the S^D plot's title and time axis ~70 px)
        self.glw.setMinimumHeight(10 + 2 * 5 * ROW_PX + 36 + 70 + 8)
        self.glw.setMinimumWidth(260)
        self.rows = np.zeros(0, np.int64)
        self._trace = None
        self._fps = 60.0
        self._positions = None
        self._posteriors_shown = False
        self._time = 0.0
        self._window: tuple[float, float] | None = None  # the x range the view follows with
        self._setting_range = False

    # ---- public ----------------------------------------------------------------------------
    @property
    def row_mode(self) -> str:
        return self.rows_box.currentData()

    @property
    def lower_mode(self) -> str:
        """What the lower heatmap shows: "SD" or "posteriors"."""
        return self.lower_box.currentData()

    @property
    def following(self) -> bool:
        return self.follow_box.isChecked()

    def row_of(self, state: int) -> int | None:
        """Heatmap row of state ``state`` (None when it is not shown)."""
        hit = np.flatnonzero(self.rows == state)
        return int(hit[0]) if len(hit) else None

    def visible_rows(self) -> tuple[float, float]:
        """The y range (rows) in view."""
        return tuple(self.heat["d"]["plot"].vb.viewRange()[1])

    def row_height_px(self) -> float:
        lo, hi = self.visible_rows()
        return self.heat["d"]["plot"].vb.height() / max(hi - lo, 1e-9)

    def set_trace(self, trace, fps: float, positions=None) -> None:
        """Show ``trace`` (None: clear); ``positions`` [N] orders the rows in the manifold mode."""
        self._trace, self._fps, self._positions = trace, float(fps), positions
        self.repair_list.clear()
        for h in self.heat.values():
            for line in h["repairs"]:
                h["plot"].removeItem(line)
            h["repairs"] = []
        P = posteriors_of(trace)
        set_available(self.lower_box, P is not None)
        if P is None or self.lower_mode != "posteriors":
            P = None
        self._lower(P is not None)
        if trace is None:
            for h in self.heat.values():
                h["image"].clear()
                h["path"].setData([], [])
                h["axis"].names = []
                h["bar"].setLevels((0.0, 1.0))
            self.contact_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            self.guard_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            self._set_strip(None, fps)
            self.rows = np.zeros(0, np.int64)
            self.info.setText("No synthesis shown: the heatmaps fill in with a result.")
            self._show_repairs(False)
            self._window = None
            return
        Sd, SD, path = np.asarray(trace.Sd), np.asarray(trace.SD), np.asarray(trace.state_path, np.int64)
        L, N = Sd.shape
        mode = self.row_mode
        rows = np.arange(N) if mode == "all" else near_rows(Sd, path)
        if mode == "path":
            rows = path_order(Sd, path, rows)
        elif mode == "manifold" and positions is not None:
            rows = rows[np.argsort(np.asarray(positions)[rows], kind="stable")]
        self.rows = rows
        index = np.full(N, -1, np.int64)
        index[rows] = np.arange(len(rows))
        self._path_rows = index[path]
        n = len(rows)
        t = (np.arange(L) + 0.5) / fps
        names = [str(int(x)) for x in rows]
        inf_share = {}
        for key, S in (("d", Sd), ("D", SD)):
            h = self.heat[key]
            img, lo, hi = log_image(S[:, rows]) if key == "d" or P is None else (posterior_image(P[:, rows]), 0, 1)
            h["image"].setImage(img, autoLevels=False, levels=(0, 255))
            h["image"].setRect(QRectF(0.0, -0.5, L / fps, n))
            h["path"].setData(t, self._path_rows.astype(float))
            h["bar"].setLevels((lo, hi))
            h["axis"].names = names
            inf_share[key] = 100 * int((~np.isfinite(S[:, rows])).sum()) / max(S[:, rows].size, 1)
            for rep in trace.repairs:
                line = pg.InfiniteLine((rep.frame + 0.5) / fps, angle=90, movable=False,
                                       pen=pg.mkPen("#ff4040", width=1.5, style=Qt.DashLine))
                h["plot"].addItem(line, ignoreBounds=True)
                h["repairs"].append(line)
            h["plot"].setLimits(xMin=0, xMax=L / fps, yMin=-0.5, yMax=n - 0.5, minXRange=4 / fps, minYRange=2)
        short, more = ("", "") if P is None else posterior_summary(P, rows)
        self.info.setText(f"{n} of {N} states ({ROW_MODES[mode]}); ∞: {inf_share['d']:.0f} % of S^d" + (
            f", {inf_share['D']:.0f} % of S^D" if P is None else f"; posteriors: {short}"))
        self.info.setToolTip(self.info.text() + (f"\n{more}" if more else ""))
        for rep in trace.repairs:
            it = QListWidgetItem(f"frame {rep.frame} ({(rep.frame + 0.5) / fps:.2f} s): {rep.method}, +{rep.added} "
                                 f"unit(s), phones {', '.join(str(s) for s in rep.segments)}")
            it.setData(Qt.UserRole, int(rep.frame))
            self.repair_list.addItem(it)
        self._show_repairs(bool(trace.repairs))
        self._set_contact(getattr(trace, "contact", None), fps)
        self._set_guarded(getattr(trace, "guarded", None), fps)
        self._set_strip(trace, fps)
        self._window = None
        if self.following:
            self.follow(self._time, force=True)
        else:
            self.show_all(keep_following=True)

    def _lower(self, posteriors: bool) -> None:
        """The lower heatmap's colour bar for S^D (log10) or the posteriors (linear 0-1, "posterior")."""
        self._posteriors_shown = posteriors
        self.heat["D"]["bar"].getAxis("left").setLabel("posterior" if posteriors else "log10")

    def _show_repairs(self, on: bool) -> None:
        self.repair_label.setVisible(on)
        self.repair_list.setVisible(on)

    # ---- marks -----------------------------------------------------------------------------
    def _set_contact(self, contact, fps: float) -> None:
        if contact is None or not len(contact) or not np.any(np.asarray(contact) > 0):
            self.contact_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            return
        a, b, v = runs(np.asarray(contact, np.int64))
        keep = v > 0
        a, b, v = a[keep], b[keep], v[keep]
        self.contact_bars.setOpts(x0=a / fps, x1=b / fps, y0=np.full(len(a), 0.5), y1=np.ones(len(a)),
                                  brushes=[pg.mkBrush(CONTACT_COLOURS.get(int(x), "#ffffff")) for x in v],
                                  pen=pg.mkPen(None))

    def _set_guarded(self, guarded, fps: float) -> None:
        g = np.zeros(0, bool) if guarded is None else np.asarray(guarded, bool)
        if not g.any():
            self.guard_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
            return
        a, b, v = runs(g.astype(np.int64))
        keep = v > 0
        self.guard_bars.setOpts(x0=a[keep] / fps, x1=b[keep] / fps, y0=np.zeros(keep.sum()),
                                y1=np.full(keep.sum(), 0.45), brush=pg.mkBrush(GUARD_COLOUR), pen=pg.mkPen(None))

    def _set_strip(self, trace, fps: float) -> None:
        shed = self.strip.set(getattr(trace, "confidence", None), getattr(trace, "shed", None), fps,
                              certainty=getattr(trace, "certainty", None))
        name = POSTERIOR_TITLE if self._posteriors_shown else _NAMES["D"]
        self.heat["D"]["plot"].setTitle(name + (f" — live run, frames shed ({shed})" if shed else ""),
                                        size="8pt", color="#c8ccd4")

    def shed_runs(self) -> int:
        return self.strip.shed_runs()

    def guard_runs(self) -> int:
        return len(self.guard_bars.opts["x0"])

    def contact_runs(self) -> int:
        return len(self.contact_bars.opts["x0"])

    # ---- playhead, selection, clicks -------------------------------------------------------
    def set_time(self, t: float) -> None:
        self._time = float(t)
        for h in self.heat.values():
            h["playhead"].setValue(t)
        if self.following:
            self.follow(t)

    def set_selected(self, state: int) -> None:
        r = self.row_of(state) if state >= 0 else None
        for h in self.heat.values():
            h["sel"].setValue(r if r is not None else -10)

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.LeftButton:
            return
        for h in self.heat.values():
            vb = h["plot"].vb
            if vb.sceneBoundingRect().contains(ev.scenePos()):
                pt = vb.mapSceneToView(ev.scenePos())
                r = int(round(pt.y()))
                if 0 <= r < len(self.rows):
                    self.clicked.emit(float(pt.x()), int(self.rows[r]))
                ev.accept()
                return
