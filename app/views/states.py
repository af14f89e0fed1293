"""State / Viterbi debugger: S^d and S^D heatmaps with the chosen path and repairs, and one state.

The heatmaps are :class:`app.views.viterbi.ViterbiHeatmaps` (rows near the path, log colour bars,
repair list, contact frames).  A click selects the state under the cursor and seeks there.
The state panel shows the selected state's mean shape on a mesh, member count, covariance summary
and its in/out transitions (click one to go to that state).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QGridLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QScrollArea,
    QSizePolicy,
    QSpinBox,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from app.view_data import covariance_summary

from ._defer import post
from ._vtk import camera_copy, make_interactor, restore_camera
from .mesh_pair import FaceSurface
from .viterbi import INF_COLOUR, ViterbiHeatmaps, heatmap_lut

__all__ = ["INF_COLOUR", "StatesView", "heatmap_lut"]


class StatesView(QWidget):
    """The state / Viterbi debugger over ``session``."""

    def __init__(self, session, parent=None):
        super().__init__(parent)
        self.session = session
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        split = QSplitter(Qt.Vertical)
        lay.addWidget(split)
        self.viterbi = ViterbiHeatmaps(self)
        self.viterbi.clicked.connect(self.click)
        self.viterbi.repair_chosen.connect(self.go_to_frame)
        self.heat = self.viterbi.heat
        split.addWidget(self.viterbi)
        # --- the state panel: compact, so the heatmaps keep their height (a splitter gives more)
        box = QWidget()
        grid = QGridLayout(box)
        grid.setContentsMargins(2, 2, 2, 2)
        grid.setVerticalSpacing(2)
        self.state_spin = QSpinBox()
        self.state_spin.setRange(-1, 0)
        self.state_spin.setSpecialValueText("none")
        self.state_spin.setPrefix("state ")
        self.state_spin.valueChanged.connect(lambda v: session.select_state(v))
        grid.addWidget(self.state_spin, 0, 0)
        self.facts = QLabel("Pick a state: click the manifold, the timeline's state track or a heatmap.")
        self.facts.setWordWrap(True)
        self.facts.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.facts.setAlignment(Qt.AlignTop | Qt.AlignLeft)
        self.facts.setSizePolicy(QSizePolicy.Preferred, QSizePolicy.MinimumExpanding)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        scroll.setWidget(self.facts)
        scroll.setMinimumHeight(34)
        grid.addWidget(scroll, 1, 0, 1, 2)
        self.incoming = QListWidget()
        self.outgoing = QListWidget()
        for row, (title, lw) in enumerate((("from", self.incoming), ("to", self.outgoing)), start=2):
            lw.setFlow(QListWidget.LeftToRight)  # one row of states, scrolled sideways
            lw.setWrapping(False)
            lw.setFixedHeight(lw.fontMetrics().height() + 12)
            lw.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
            lw.setToolTip(f"Transitions {title} the state (click one to go there)")
            lw.itemClicked.connect(lambda it: session.select_state(int(it.data(Qt.UserRole))))
            grid.addWidget(QLabel(title), row, 0)
            grid.addWidget(lw, row, 1)
        grid.setColumnStretch(1, 1)
        self.mean_plotter = make_interactor(box, lights="face")
        self.mean_plotter.setMinimumSize(130, 96)
        grid.addWidget(self.mean_plotter, 0, 2, 4, 1)
        grid.setColumnStretch(2, 1)
        self._mean_mesh = None
        split.addWidget(box)
        # the heatmaps take what the panel has beyond the state box's minimum (200 states in rows)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 0)
        split.setSizes([10_000, box.minimumSizeHint().height()])
        session.events.shown.connect(lambda _s: self._request_heatmaps())
        session.events.model.connect(lambda _m: self._on_model())
        session.events.time.connect(self._on_time)
        session.events.selected_state.connect(self._on_state)
        self._on_model()

    def close_plotters(self) -> None:
        self.closed_ = True  # drops this view's deferred steps
        self.mean_plotter.close()

    # ---- heatmaps ------------------------------------------------------------------
    def _result(self):
        shown = self.session.shown
        return shown.result if shown is not None else None

    def _request_heatmaps(self) -> None:
        """Fill the heatmaps on a later turn of the event loop (their own step, after the cheaper views)."""
        post(("states", id(self), "heatmaps"), self._fill_heatmaps, self)

    def _render_mean(self) -> None:
        post(("render", id(self.mean_plotter)), self.mean_plotter.render, self)

    def _fill_heatmaps(self) -> None:
        r = self._result()
        m = self.session.model
        pos = None
        if m is not None and r is not None and m.states.n_states == r.trace.Sd.shape[1]:
            pos = np.asarray(m.manifold_means())[:, 0]  # the states' order along the manifold
        self.viterbi.set_trace(None if r is None else r.trace, r.fps if r is not None else 60.0, pos)
        self._on_time(self.session.time)
        self._on_state(self.session.selected_state)

    def _on_time(self, t: float) -> None:
        self.viterbi.set_time(t)

    def click(self, t: float, state: float) -> None:
        """Select state ``state`` and seek to ``t`` seconds (a heatmap click)."""
        self.session.select_state(int(round(state)))
        self.session.seek(t)

    def go_to_frame(self, frame: int) -> None:
        """Seek to utterance frame ``frame`` and select the path's state there (a repair-list click)."""
        r = self._result()
        if r is None:
            return
        self.session.seek_frame(frame)
        self.session.select_state(int(r.trace.state_path[min(frame, len(r.trace.state_path) - 1)]))

    # ---- state panel -----------------------------------------------------------------
    def _on_model(self) -> None:
        m = self.session.model
        self.state_spin.blockSignals(True)
        self.state_spin.setRange(-1, (m.states.n_states - 1) if m is not None else -1)
        self.state_spin.blockSignals(False)
        self._mean_mesh = self._mean_face = None
        self.mean_plotter.clear_actors()
        if m is not None:
            mean = m.meshes(np.zeros((1, m.pca.components_.shape[0]), np.float32))[0]  # the PCA mean face
            self._mean_face = FaceSurface(self.mean_plotter, mean, m.faces, m.regions, name="mean")
            self._mean_mesh = self._mean_face.mesh
            self._frame_mean()
        self._request_heatmaps()
        self._on_state(self.session.selected_state)

    def _frame_mean(self) -> None:
        self.mean_plotter.view_xy(render=False)
        self.mean_plotter.renderer.reset_camera(render=False)  # (the plotter's always renders)
        self.mean_plotter.renderer.camera.zoom(1.3)
        self._home = camera_copy(self.mean_plotter.renderer)

    def reset_camera(self) -> None:
        """The state's mean shape from the front again (View ▸ Reset camera)."""
        if self._mean_mesh is not None:
            restore_camera(self.mean_plotter.renderer, self._home)
            self._render_mean()

    def _on_state(self, s: int) -> None:
        m = self.session.model
        self.state_spin.blockSignals(True)
        self.state_spin.setValue(s)
        self.state_spin.blockSignals(False)
        self.viterbi.set_selected(s)
        self.incoming.clear()
        self.outgoing.clear()
        if m is None or not 0 <= s < m.states.n_states:
            self.facts.setText("Pick a state: click the manifold, the timeline's state track or a heatmap.")
            self.mean_plotter.add_text("", name="title", render=False)
            self._render_mean()
            return
        st = m.states
        k = m.pca.components_.shape[0]
        cs = covariance_summary(st.covariances_[s], k)
        T = np.asarray(st.transitions_, bool)
        ins = [int(j) for j in np.flatnonzero(T[:, s]) if j != s]
        outs = [int(j) for j in np.flatnonzero(T[s]) if j != s]
        phones = m.frame_phone[st.labels_ == s]
        ph, n = np.unique(phones, return_counts=True)
        top = ", ".join(f"{p} {c}" for p, c in sorted(zip(ph, n), key=lambda x: -x[1])[:6])
        sparse = " (sparse)" if st.counts_[s] < 10 else ""
        self.facts.setText(
            f"<b>state {s}</b>: {int(st.counts_[s])} member frames{sparse}<br>"
            f"phones: {top}<br>"
            f"covariance: trace position {cs['trace_position']:.3g}, velocity {cs['trace_velocity']:.3g}; "
            f"log det {cs['logdet']:.1f}<br>"
            f"largest eigenvalues: position {', '.join(f'{v:.3g}' for v in cs['top_position'][:3])}; "
            f"velocity {', '.join(f'{v:.3g}' for v in cs['top_velocity'][:3])}<br>"
            f"{len(ins)} incoming, {len(outs)} outgoing transitions")
        for lw, items in ((self.incoming, ins), (self.outgoing, outs)):
            for j in items:
                it = QListWidgetItem(f"{j} ")
                it.setToolTip(f"state {j} ({int(st.counts_[j])} frames)")
                it.setData(Qt.UserRole, j)
                lw.addItem(it)
        if self._mean_mesh is not None:
            shape = m.meshes(np.asarray(st.means_[s, :k], np.float32)[None])[0]
            self._mean_face.set_points(shape)
            self.mean_plotter.add_text(f"mean shape of state {s}", position="upper_left", font_size=8,
                                       color="#c8ccd4", name="title", render=False)
            self._render_mean()

    def mean_shape(self) -> np.ndarray | None:
        return None if self._mean_mesh is None else np.asarray(self._mean_mesh.points)
