"""Unit-selection inspector: per target phone, the ranked candidate units and their DTW alignment.

Top: the target phones of the result the session shows (phone, the phone class searched, frames,
units used, best cost, forced).  Middle: the selected target's candidates, best first (ranking cost,
source sentence, frames; the used ones marked).  Bottom: the DTW alignment path between the target's
MFCCs and the chosen candidate's, over their local distance matrix, and the candidate's ranking cost
split into its parts (:func:`vsynth.synthesis.compare.cost_breakdown`; computed in a worker): the
table and the caption show one cost.  "Use this unit" re-synthesises in the background with that
unit forced; the report above the buttons then says what changed (or why nothing did), and "Compare
A / B" shows the two results side by side.  Nothing here outlives its result: a new result, or none,
refills or clears every part.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont
from PySide6.QtWidgets import (
    QAbstractItemView,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QSizePolicy,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)
from superqt.utils import create_worker

from ._defer import post
from ._resize import paint_after_resize

__all__ = ["UnitsView", "alignment"]


COST_TIP = ("ranking cost: the DTW cost (normalised by the two lengths) divided by its median over this "
            "phone's candidates, plus the phonetic-context cost (context weight x neighbour mismatch); "
            "without the context cost, the DTW cost itself")
NO_RESULT = "No synthesis shown: Synthesis ▸ Synthesise this sentence (Ctrl+T), or Ctrl+1 shows the last result."


def alignment(target_mfcc: np.ndarray, unit_mfcc: np.ndarray):
    """DTW cost, path and local distance matrix between two MFCC sequences (runs in a worker)."""
    from vsynth.stages.ranking import dtw_path

    cost, path = dtw_path(target_mfcc, unit_mfcc)
    d = np.linalg.norm(np.asarray(target_mfcc, np.float64)[:, None, :] - np.asarray(unit_mfcc, np.float64)[None],
                       axis=2)
    return cost, path, d


def explain(model, result, segment: int, unit: int):
    """What the DTW view shows for ``unit`` as a candidate of ``segment`` (runs in a worker): the
    alignment and the ranking cost's parts."""
    from vsynth.synthesis.compare import cost_breakdown

    sel = result.trace.selections[segment]
    x = np.asarray(result.trace.mfcc[sel.start:sel.stop])
    y = np.asarray(model.mfcc[int(model.units.start[unit]):int(model.units.stop[unit])])
    return (*alignment(x, y), cost_breakdown(model, result, segment))


def cost_text(b, unit: int) -> str:
    """``cost 1.296 (rank 3 of 57) = DTW 1.640 / median 1.266 + context 0.000`` for ``unit``."""
    r = b.rank_of(unit)
    if r < 0:
        return f"unit {unit} is not a candidate"
    head = f"cost {b.total[r]:.3f} (rank {r + 1} of {len(b.candidates)})"
    if b.dtw is None:
        return head + ": the length difference in frames (selection by duration)"
    if b.median is None:
        return head + f" = DTW {b.dtw[r]:.3f}"
    return head + f" = DTW {b.dtw[r]:.3f} / median {b.median:.3f} + context {b.context[r]:.3f}"


def _item(text, *, align_right: bool = False, data=None) -> QTableWidgetItem:
    it = QTableWidgetItem(str(text))
    it.setFlags(it.flags() & ~Qt.ItemIsEditable)
    if align_right:
        it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
    if data is not None:
        it.setData(Qt.UserRole, data)
    return it


def _table(headers) -> QTableWidget:
    t = QTableWidget(0, len(headers))
    t.setHorizontalHeaderLabels(headers)
    t.setSelectionBehavior(QAbstractItemView.SelectRows)
    t.setSelectionMode(QAbstractItemView.SingleSelection)
    t.verticalHeader().setVisible(False)
    t.verticalHeader().setDefaultSectionSize(20)
    t.horizontalHeader().setStretchLastSection(True)
    t.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
    t.setAlternatingRowColors(True)
    return t


class UnitsView(QWidget):
    """The unit-selection inspector over ``session``."""

    resynthesise_requested = Signal(int, int)  # target segment, unit

    def __init__(self, session, parent=None):
        super().__init__(parent)
        self.session = session
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.header = QLabel(NO_RESULT)
        self.header.setWordWrap(True)
        lay.addWidget(self.header)
        split = QSplitter(Qt.Vertical)
        lay.addWidget(split, 1)
        self.targets = _table(["#", "phone", "searched", "frames", "used", "best cost", "forced"])
        self.targets.horizontalHeaderItem(5).setToolTip(COST_TIP)
        self.targets.itemSelectionChanged.connect(self._target_chosen)
        self.candidates = _table(["rank", "unit", "cost", "sentence", "frames", "text"])
        self.candidates.horizontalHeaderItem(2).setToolTip(COST_TIP)
        self.candidates.itemSelectionChanged.connect(self._candidate_chosen)
        self.candidates.itemDoubleClicked.connect(lambda _it: self.use_selected())
        split.addWidget(self.targets)
        split.addWidget(self.candidates)
        low = QWidget()
        ll = QVBoxLayout(low)
        ll.setContentsMargins(0, 0, 0, 0)
        self.dtw_plot = pg.PlotWidget()
        paint_after_resize(self.dtw_plot)
        self.dtw_plot.setBackground("#1e2127")
        self.dtw_plot.setMenuEnabled(False)
        self.dtw_plot.setLabel("bottom", "target frame")
        self.dtw_plot.setLabel("left", "unit frame")
        for name in ("left", "bottom", "top", "right"):
            self.dtw_plot.getAxis(name).enableAutoSIPrefix(False)
        # pyqtgraph draws an axis name 5 px below its axis: a bottom margin keeps "target frame" whole
        self.dtw_plot.getPlotItem().layout.setContentsMargins(2, 2, 2, 8)
        self.dtw_plot.setMinimumHeight(140)
        self.dtw_image = pg.ImageItem()
        self.dtw_image.setColorMap(pg.colormap.get("magma"))
        self.dtw_plot.addItem(self.dtw_image)
        self.dtw_path = pg.PlotDataItem(pen=pg.mkPen("#00e5ff", width=2), symbol="o", symbolSize=4,
                                        symbolBrush="#00e5ff", symbolPen=None)
        self.dtw_plot.addItem(self.dtw_path)
        self.dtw_title = QLabel("")
        self.dtw_title.setWordWrap(True)  # a long title must never widen the dock (and the window)
        self.dtw_title.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        ll.addWidget(self.dtw_title)
        ll.addWidget(self.dtw_plot, 1)
        self.swap_report = QLabel("")
        self.swap_report.setObjectName("swap_report")
        self.swap_report.setWordWrap(True)
        self.swap_report.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.swap_report.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.swap_report.hide()
        ll.addWidget(self.swap_report)
        buttons = QHBoxLayout()
        self.use_button = QPushButton("Use this unit (re-synthesise)")
        self.use_button.setToolTip("Force the selected candidate for this phone and re-synthesise in the background "
                                   "(double-click a candidate does the same)")
        self.use_button.clicked.connect(self.use_selected)
        self.compare_button = QPushButton("Compare A / B")
        self.compare_button.setCheckable(True)
        self.compare_button.setToolTip("Show the result before the last re-synthesis (A) beside this one (B) "
                                       "(Ctrl+B)")
        self.compare_button.toggled.connect(lambda on: setattr(session, "comparing", bool(on)))
        buttons.addWidget(self.use_button)
        buttons.addWidget(self.compare_button)
        ll.addLayout(buttons)
        split.addWidget(low)
        split.setSizes([220, 200, 220])
        self._worker = None
        self._align_key = None
        self._filled_for = None  # the result the tables show
        self._report_for = None  # the result the swap report is about
        self.alignments_done = 0
        session.events.shown.connect(self._on_shown)
        session.events.previous.connect(lambda _p: self._update_buttons())
        session.events.comparing.connect(lambda _c: self._update_buttons())
        session.events.model.connect(lambda _m: self._refill())
        session.events.selected_phone.connect(self._on_selected_phone)
        self._fill_targets()

    def _on_shown(self, shown) -> None:
        if shown is None or shown.result is not self._filled_for:
            self._refill()
        else:
            self._update_buttons()

    def _refill(self) -> None:
        post(("units", id(self), "targets"), self._fill_targets, self)

    # ---- helpers -------------------------------------------------------------------
    @property
    def result(self):
        """The result the panel explains: the one the session shows (None: nothing)."""
        shown = self.session.shown
        return shown.result if shown is not None else None

    def current_target(self) -> int:
        rows = self.targets.selectionModel().selectedRows()
        return rows[0].row() if rows else -1

    def current_candidate(self) -> int:
        """Unit index of the selected candidate (-1: none)."""
        rows = self.candidates.selectionModel().selectedRows()
        if not rows:
            return -1
        return int(self.candidates.item(rows[0].row(), 1).data(Qt.UserRole))

    def _update_buttons(self) -> None:
        s = self.session
        self.compare_button.setEnabled(s.previous is not None)
        self.compare_button.blockSignals(True)
        self.compare_button.setChecked(bool(s.comparing and s.previous is not None))
        self.compare_button.blockSignals(False)
        self.use_button.setEnabled(self.current_candidate() >= 0 and s.model is not None and self.result is not None)

    def show_swap_report(self, text: str, result=None) -> None:
        """What the unit swap that made ``result`` changed (or why nothing did); '' hides it.  The
        report goes as soon as another result is shown."""
        self._report_for = result if text else None
        self.swap_report.setText(text)
        self.swap_report.setVisible(bool(text))

    def _clear_alignment(self, caption: str) -> None:
        self._align_key = None
        if self._worker is not None:
            self._worker.quit()
            self._worker = None
        self.dtw_image.clear()
        self.dtw_path.setData([], [])
        for name in ("left", "bottom"):
            self.dtw_plot.getAxis(name).setStyle(showValues=False)
        self.dtw_plot.setRange(xRange=(0, 1), yRange=(0, 1), padding=0)
        self.dtw_title.setText(caption)

    # ---- filling -------------------------------------------------------------------
    def _fill_targets(self) -> None:
        r = self.result
        if r is not self._report_for:
            self.show_swap_report("")  # the report is about another result
        self._filled_for = r
        self.targets.blockSignals(True)
        self.targets.setRowCount(0)
        self.candidates.setRowCount(0)
        self._clear_alignment("DTW alignment: no synthesis shown" if r is None else
                              "DTW alignment: choose a target phone above, then a candidate")
        if r is None:
            self.header.setText(NO_RESULT)
            self.targets.blockSignals(False)
            self._update_buttons()
            return
        sels = r.trace.selections
        n_fb = sum(s.fallback for s in sels)
        forced = r.meta.get("forced", {})
        self.header.setText(f"{len(sels)} target phones, K = {r.meta.get('config', {}).get('n_units', '?')} "
                            "units each; "
                            f"{n_fb} used a fallback phone class; {len(forced)} forced; "
                            f"{len(r.trace.repairs)} repairs of the state path.")
        self.targets.setRowCount(len(sels))
        bold = QFont()
        bold.setBold(True)
        for k, s in enumerate(sels):
            vals = [k, s.phone, s.unit_phone + (" (fallback)" if s.fallback else ""), f"{s.start}-{s.stop}",
                    len(s.used), f"{s.costs[0]:.3f}" if len(s.costs) else "–",
                    "" if s.forced is None else f"unit {s.forced}"]
            for c, v in enumerate(vals):
                it = _item(v, align_right=c in (0, 4, 5))
                if s.forced is not None:
                    it.setForeground(QBrush(QColor("#ff7070")))
                if s.fallback and c == 2:
                    it.setForeground(QBrush(QColor("#e0b050")))
                self.targets.setItem(k, c, it)
        k = self.session.selected_phone
        if 0 <= k < len(sels):
            self.targets.selectRow(k)  # (signals blocked: the candidates follow in their own turn)
        self.targets.blockSignals(False)
        if 0 <= k < len(sels):
            post(("units", id(self), "candidates"), lambda: self._fill_candidates(self.current_target()), self)
        self._update_buttons()

    def _fill_candidates(self, k: int) -> None:
        r, m = self.result, self.session.model
        self.candidates.blockSignals(True)
        self.candidates.setRowCount(0)
        if r is None or not 0 <= k < len(r.trace.selections):
            self.candidates.blockSignals(False)
            self._clear_alignment("DTW alignment: no synthesis shown" if r is None else
                                  "DTW alignment: choose a target phone above, then a candidate")
            return
        sel = r.trace.selections[k]
        used = set(int(u) for u in sel.used)
        ids = m.meta.get("corpus", {}).get("sentence_ids", []) if m is not None else []
        corpus = self.session.corpus
        n = len(sel.candidates)
        self.candidates.setRowCount(n)
        for rank, (u, c) in enumerate(zip(sel.candidates, sel.costs)):
            u = int(u)
            si = int(m.units.sentence[u]) if m is not None and u < len(m.units) else -1
            sid = ids[si] if 0 <= si < len(ids) else str(si)
            text = corpus.sentences[si].text if corpus is not None and 0 <= si < corpus.n_sentences and \
                corpus.n_frames == (m.n_frames if m is not None else -1) else ""
            frames = f"{int(m.units.start[u])}-{int(m.units.stop[u])}" if m is not None and u < len(m.units) else ""
            vals = [rank + 1, u, f"{c:.3f}", sid, frames, text]
            for col, v in enumerate(vals):
                it = _item(v, align_right=col in (0, 1, 2), data=u if col == 1 else None)
                if u in used:
                    it.setBackground(QBrush(QColor(70, 110, 70)))
                if sel.forced == u:
                    it.setForeground(QBrush(QColor("#ff7070")))
                self.candidates.setItem(rank, col, it)
        self.candidates.blockSignals(False)
        if n:
            first = sorted(used)[0] if used else int(sel.candidates[0])
            row = int(np.flatnonzero(np.asarray(sel.candidates) == first)[0]) if first in set(
                np.asarray(sel.candidates).tolist()) else 0
            self.candidates.selectRow(row)
            self._candidate_chosen()

    # ---- reactions -----------------------------------------------------------------
    def _target_chosen(self) -> None:
        k = self.current_target()
        if k < 0:
            return
        if self.session.selected_phone != k:
            self.session.select_phone(k)
        self._fill_candidates(k)

    def _on_selected_phone(self, k: int) -> None:
        r = self.result
        u = self.session.utterance
        if r is None or u is None or u.kind != "result":
            return
        if 0 <= k < len(r.trace.selections) and self.current_target() != k:
            self.targets.blockSignals(True)
            self.targets.selectRow(k)
            self.targets.blockSignals(False)
            # the candidates (and their DTW view) follow in a later turn of the event loop
            post(("units", id(self), "candidates"), lambda: self._fill_candidates(self.current_target()), self)

    def _candidate_chosen(self) -> None:
        self._update_buttons()
        k, unit = self.current_target(), self.current_candidate()
        r, m = self.result, self.session.model
        if r is None or m is None or k < 0 or unit < 0:
            return
        key = (id(r), k, unit)
        if key == self._align_key:
            return
        self._align_key = key
        if self._worker is not None:
            self._worker.quit()
        sel = r.trace.selections[k]
        self.dtw_title.setText(f"DTW alignment: target phone {k} ({sel.phone}) vs unit {unit}: computing…")
        w = create_worker(explain, m, r, k, unit, _start_thread=False)
        # shown in a step of its own (app.views._defer), never in the same turn as the table's repaint
        w.returned.connect(lambda v, key=key: post(("units", id(self), "alignment"),
                                                   lambda: self._show_alignment(key, *v), self))
        w.errored.connect(lambda e, key=key: self.dtw_title.setText(f"DTW alignment failed: {e}")
                          if key == self._align_key else None)
        self._worker = w
        w.start()

    def _show_alignment(self, key, cost, path, d, breakdown) -> None:
        r = self.result
        if key != self._align_key or r is None or id(r) != key[0]:
            return  # a newer request, or another result, superseded this one
        self.alignments_done += 1
        _, k, unit = key
        self.dtw_image.setImage(d, autoLevels=True)
        self.dtw_image.setRect(QRectF(-0.5, -0.5, d.shape[0], d.shape[1]))
        self.dtw_path.setData(path[:, 0].astype(float), path[:, 1].astype(float))
        for name in ("left", "bottom"):
            self.dtw_plot.getAxis(name).setStyle(showValues=True)
        self.dtw_plot.autoRange(padding=0.02)
        sel = r.trace.selections[k]
        self.dtw_title.setText(f"DTW alignment: target phone {k} ({sel.phone}, {d.shape[0]} frames) vs unit {unit} "
                               f"({d.shape[1]} frames): {cost_text(breakdown, unit)}")

    def use_selected(self) -> None:
        k, unit = self.current_target(), self.current_candidate()
        if k >= 0 and unit >= 0:
            self.resynthesise_requested.emit(k, unit)
