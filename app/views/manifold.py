"""The speech manifold (pyvistaqt): every corpus frame as a point in 3 chosen manifold dimensions.

Colour by opening vs closing (the sign of the lip velocity, the default, as in the paper: the two
halves of every cycle lie on either side of a plane of symmetry, drawn translucent with its
separation accuracy), by the velocity itself, by density (the paper's Fig. 2b), by phone or by state
(see :mod:`app.views.manifold_colours`).  Continuous colourings get exactly one scalar bar,
categorical ones exactly one legend.  The axes name the shown dims.  State centroids, transition
edges, the current utterance's trajectory and its state path can be drawn over the cloud; "this
sentence only" shows one sentence's cycles alone, coloured by phone.  A click (press and release
without a drag, through the real interactor) on a point seeks to that corpus frame; on a centroid it
selects the state.
"""

from __future__ import annotations

import time

import numpy as np
import pyvista as pv
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QCheckBox, QComboBox, QHBoxLayout, QLabel, QSpinBox, QVBoxLayout, QWidget

from vsynth.views_data import path_runs_to_centroids, transition_edges

from ._vtk import make_interactor
from .manifold_colours import COLOUR_MODES, colouring, prepared, sentence_colouring
from .manifold_pick import PickingMixin
from .timeline import state_colours

__all__ = ["COLOUR_MODES", "ManifoldView"]

_TEXT = "#c8ccd4"
_MARKER_PERIOD_PLAYING = 1 / 6  # s: during playback the marker re-renders at most 6 times a second


def _polyline(points: np.ndarray) -> pv.PolyData:
    pts = np.asarray(points, np.float32)
    n = len(pts)
    if n < 2:
        return pv.PolyData(pts)
    return pv.PolyData(pts, lines=np.concatenate([[n], np.arange(n)]))


class ManifoldView(PickingMixin, QWidget):
    """The manifold panel over ``session``."""

    def __init__(self, session, parent=None):
        super().__init__(parent)
        self.session = session
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        bar = QHBoxLayout()
        bar.setContentsMargins(4, 2, 4, 2)
        self.colour_box = QComboBox()
        for k, label in COLOUR_MODES.items():
            self.colour_box.addItem(label, k)
        self.colour_box.setToolTip("Colour the corpus frames by…")
        self.colour_box.currentIndexChanged.connect(lambda _i: self._rebuild_points())
        bar.addWidget(QLabel("colour"))
        bar.addWidget(self.colour_box)
        bar.addWidget(QLabel(" dims"))
        self.dim_boxes = []
        for d in range(3):
            sb = QSpinBox()
            sb.setRange(1, 10)
            sb.setValue(d + 1)
            sb.setToolTip(f"Manifold dimension on axis {'xyz'[d]} (1-based)")
            sb.valueChanged.connect(lambda _v: self.rebuild(reset_camera=True))
            bar.addWidget(sb)
            self.dim_boxes.append(sb)
        self.centroid_box = QCheckBox("centroids")
        self.edge_box = QCheckBox("transitions")
        self.path_box = QCheckBox("trajectory")
        self.path_box.setChecked(True)
        self.state_path_box = QCheckBox("state path")
        self.plane_box = QCheckBox("plane")
        self.plane_box.setChecked(True)
        self.plane_box.setToolTip("The plane of symmetry separating opening from closing frames")
        bar.addStretch(1)
        lay.addLayout(bar)
        bar = QHBoxLayout()  # a second row: the panel stays narrow (the window must fit the screen)
        bar.setContentsMargins(4, 0, 4, 2)
        for b in (self.centroid_box, self.edge_box, self.path_box, self.state_path_box, self.plane_box):
            b.toggled.connect(lambda _on: self._update_visibility())
            bar.addWidget(b)
        self.sentence_box = QCheckBox("this sentence only")
        self.sentence_box.setToolTip("Show the current sentence's cycles alone, coloured by phone")
        self.sentence_box.toggled.connect(lambda _on: self._rebuild_points())
        bar.addWidget(self.sentence_box)
        bar.addStretch(1)
        lay.addLayout(bar)
        self.plotter = make_interactor(self)
        lay.addWidget(self.plotter, 1)
        # an overlay layer with the same camera: trajectory, state path, marker, highlights and
        # centroids are drawn over the (dense) cloud instead of disappearing inside it
        import vtk

        rw = self.plotter.ren_win
        rw.SetNumberOfLayers(2)
        self.overlay = vtk.vtkRenderer()
        self.overlay.SetLayer(1)
        self.overlay.InteractiveOff()
        self.overlay.SetActiveCamera(self.plotter.renderer.GetActiveCamera())
        rw.AddRenderer(self.overlay)
        self.actors: dict[str, object] = {}
        self.meshes: dict[str, pv.PolyData] = {}
        self._velocity = None
        self._last_marker = 0.0
        self._pending_marker = QTimer(self)
        self._pending_marker.setSingleShot(True)
        self._pending_marker.timeout.connect(self._move_marker)
        self._render_timer = QTimer(self)
        self._render_timer.setSingleShot(True)
        self._render_timer.timeout.connect(self._render_now)
        self.renders = 0
        self._press = None
        self._plane = None
        self.separation: float | None = None  # accuracy of the plane of symmetry in the shown dims
        # the press observer sits on the interactor; pyvista puts the release observer on the interactor
        # style (the interactor swallows it), so both read the position from the interactor itself
        iren = self.plotter.iren
        iren.add_observer("LeftButtonPressEvent", self._on_press)
        iren.add_observer("LeftButtonReleaseEvent", self._on_release)
        session.events.model.connect(lambda _m: self.rebuild(reset_camera=True))
        session.events.utterance.connect(lambda _u: self._on_utterance())
        session.events.time.connect(self._on_time)
        session.events.selected_state.connect(lambda _s: self._rebuild_highlight())
        session.events.selected_phone.connect(lambda _s: self._rebuild_highlight())
        self.rebuild(reset_camera=True)

    # ---- public --------------------------------------------------------------------
    @property
    def colour_mode(self) -> str:
        return self.colour_box.currentData()

    def set_colour_mode(self, mode: str) -> None:
        i = self.colour_box.findData(mode)
        if i >= 0:
            self.colour_box.setCurrentIndex(i)

    @property
    def dims(self) -> tuple[int, int, int]:
        return tuple(sb.value() - 1 for sb in self.dim_boxes)

    def set_dims(self, dims) -> None:
        for sb, d in zip(self.dim_boxes, dims):
            sb.blockSignals(True)
            sb.setValue(int(d) + 1)
            sb.blockSignals(False)
        self.rebuild()

    def close_plotters(self) -> None:
        self._pending_marker.stop()
        self._render_timer.stop()
        self.plotter.close()

    def render(self) -> None:
        """Render on the next turn of the event loop (coalesced): the mesh pair, which renders at once,
        and this view never add up to one long stall."""
        self._render_timer.start(0)

    def _render_now(self) -> None:
        self.renders += 1
        self.plotter.render()

    # ---- building ------------------------------------------------------------------
    def _Y3(self, Y: np.ndarray) -> np.ndarray:
        d = [min(x, Y.shape[1] - 1) for x in self.dims]
        return np.ascontiguousarray(np.asarray(Y)[:, d], np.float32)

    def _remove(self, name: str) -> None:
        a = self.actors.pop(name, None)
        self.meshes.pop(name, None)
        if a is not None:
            self.plotter.remove_actor(a, render=False)
            self.overlay.RemoveActor(a)

    def _add(self, name: str, mesh, *, overlay: bool = False, **kw):
        """Add ``mesh`` as actor ``name`` (to the overlay layer when asked)."""
        self._remove(name)
        actor = self.plotter.add_mesh(mesh, name=name, render=False, **kw)
        if overlay:
            self.plotter.renderer.RemoveActor(actor)
            self.overlay.AddActor(actor)
        self.meshes[name] = mesh
        self.actors[name] = actor
        return actor

    def rebuild(self, reset_camera: bool = False) -> None:
        m = self.session.model
        n_dims = m.manifold.Y_.shape[1] if m is not None else 10
        for sb in self.dim_boxes:
            sb.setMaximum(n_dims)
        if m is None:
            for name in list(self.actors):
                self._remove(name)
            self._clear_keys()
            self.plotter.add_text("no model yet: the manifold appears when the model is built", position="upper_left",
                                  font_size=9, color=_TEXT, name="hint", render=False)
            self.render()
            return
        self.plotter.remove_actor("hint", render=False)
        facts = prepared(m, self.dims)
        self._velocity = (m, facts["velocity"])
        Y3 = facts["Y3"]
        self._plane = facts["plane"]
        self.separation = None if self._plane is None else self._plane.accuracy
        self._rebuild_points(render=False)
        Y3c = self._Y3(m.states.centroids_)
        self._add("centroids", pv.PolyData(Y3c), overlay=True, color="#c8c8c8", point_size=6,
                  render_points_as_spheres=True, pickable=True)
        self._remove("edges")
        e = transition_edges(m.states.transitions_)
        if len(e):
            lines = np.hstack([np.full((len(e), 1), 2), e]).ravel()
            em = pv.PolyData(Y3c, lines=lines)
            self.meshes["edges"] = em
            self.actors["edges"] = self.plotter.add_mesh(em, color="#b0b0b0", opacity=1.0, line_width=1,
                                                         name="edges", render=False, pickable=False)
        span = float(np.ptp(Y3, axis=0).max()) or 1.0
        self._remove("plane")
        self.plotter.remove_actor("separation", render=False)
        if self._plane is not None:
            pl = pv.Plane(center=self._plane.centre, direction=self._plane.normal, i_size=1.1 * span,
                          j_size=1.1 * span)
            self._add("plane", pl, color="#e0e0e0", opacity=0.18, pickable=False, show_edges=False)
            self.plotter.add_text(f"opening / closing plane: {100 * self._plane.accuracy:.0f}% of frames separated",
                                  position="upper_left", font_size=8, color=_TEXT, name="separation", render=False)
        self._marker_radius = 0.018 * span
        self._add("marker", pv.Sphere(radius=self._marker_radius, theta_resolution=16, phi_resolution=12),
                  overlay=True, color="#ffcc33", pickable=False)
        self._rebuild_overlays(render=False)
        self._rebuild_highlight(render=False)
        self._update_visibility(render=False)
        labels = [f"dim {d + 1}" for d in self.dims]
        self.plotter.add_axes(xlabel=labels[0], ylabel=labels[1], zlabel=labels[2], color=_TEXT, line_width=2,
                              viewport=(0.0, 0.06, 0.2, 0.3))
        if reset_camera:
            self.plotter.reset_camera()
            self.plotter.camera.azimuth = 30
            self.plotter.camera.elevation = 20
            self.plotter.reset_camera()
            self.plotter.camera.zoom(1.35)
        self._move_marker(render=False)
        self.render()

    def separation_text(self) -> str:
        """The separation note shown over the view ('' without a plane)."""
        a = self.plotter.actors.get("separation")
        return a.GetText(2) if a is not None and self._plane is not None else ""

    def axis_labels(self) -> tuple[str, str, str]:
        """The orientation axes' labels (``dim 1`` ...)."""
        ax = self.plotter.renderer.axes_actor
        return ax.GetXAxisLabelText(), ax.GetYAxisLabelText(), ax.GetZAxisLabelText()

    # ---- colour keys: exactly one scalar bar or one legend --------------------------------
    def _clear_keys(self) -> None:
        for title in list(self.plotter.scalar_bars.keys()):
            self.plotter.remove_scalar_bar(title, render=False)
        if self.plotter.legend is not None:
            self.plotter.remove_legend(render=False)

    def scalar_bar_titles(self) -> list[str]:
        return list(self.plotter.scalar_bars.keys())

    def legend_labels(self) -> list[str]:
        lg = self.plotter.legend
        if lg is None:
            return []
        return [lg.GetEntryString(i) for i in range(lg.GetNumberOfEntries())]

    def _rebuild_points(self, render: bool = True) -> None:
        m = self.session.model
        if m is None:
            return
        self._remove("points")
        self._remove("cycles")
        self._clear_keys()
        u = self.session.utterance
        only = self.sentence_box.isChecked() and u is not None and u.manifold is not None and len(u.manifold) > 1 \
            and u.segments is not None and len(u.segments)
        if only:
            codes, pal, legend = sentence_colouring(u, state_colours)
            cyc = _polyline(self._Y3(u.manifold))
            cyc.point_data["c"] = codes
            self._add("cycles", cyc, scalars="c", cmap=pal, clim=(-0.5, len(pal) - 0.5), n_colors=len(pal),
                      show_scalar_bar=False, line_width=3, point_size=6, render_points_as_spheres=True,
                      pickable=False)
            title = "phones of this sentence"
        else:
            facts = prepared(m, self.dims)
            col = colouring(self.colour_mode, model=m, Y3=facts["Y3"], velocity=facts["velocity"],
                            state_palette=state_colours, density=facts["density"])
            pts = pv.PolyData(self._Y3(m.manifold.Y_))
            pts.point_data["c"] = col.scalars
            kw = dict(cmap=col.cmap, clim=col.clim, show_scalar_bar=col.scalar_bar)
            if col.n_colors:
                kw["n_colors"] = col.n_colors
            if col.scalar_bar:
                kw["scalar_bar_args"] = dict(title=col.title, vertical=True, position_x=0.86, position_y=0.12,
                                             height=0.6, width=0.07, title_font_size=11, label_font_size=10,
                                             n_labels=3, fmt="%.2g", color=_TEXT)
            self.meshes["points"] = pts
            self.actors["points"] = self.plotter.add_mesh(pts, scalars="c", name="points", render=False,
                                                          point_size=3 if pts.n_points < 12_000 else 2,
                                                          pickable=True, **kw)
            legend, title = col.legend, col.title
        if legend:
            h = min(0.045 * len(legend) + 0.03, 0.85)
            lg = self.plotter.add_legend(labels=[[lab, c] for lab, c in legend], bcolor="#262a31", face="rectangle",
                                         loc="upper right", size=(0.3, h), background_opacity=0.85)
            lg.GetPositionCoordinate().SetValue(0.68, 0.93 - h)  # inside the view, under the separation note
            lg.GetPosition2Coordinate().SetValue(0.3, h)
            self.legend_title = title
        else:
            self.legend_title = None
        self._update_visibility(render=False)
        if render:
            self.render()

    def _rebuild_overlays(self, render: bool = True) -> None:
        """The utterance's trajectory and its state path."""
        m = self.session.model
        u = self.session.utterance
        for name in ("trajectory", "state_path"):
            self._remove(name)
        if m is not None and u is not None and u.manifold is not None and len(u.manifold) > 1:
            self._add("trajectory", _polyline(self._Y3(u.manifold)), overlay=True, color="#ffee88", line_width=2,
                      pickable=False)
            if u.states is not None and len(u.states):
                pts = path_runs_to_centroids(u.states, self._Y3(m.states.centroids_))
                if len(pts) > 1:
                    self._add("state_path", _polyline(pts), overlay=True, color="#ff44cc", line_width=2,
                              pickable=False)
        self._update_visibility(render=False)
        self._rebuild_highlight(render=False)
        self._move_marker(render=False)
        if render:
            self.render()

    def _rebuild_highlight(self, render: bool = True) -> None:
        """Members of the selected state (white) and the selected phone's stretch of the trajectory."""
        m, s = self.session.model, self.session
        for name in ("state_members", "phone_span"):
            self._remove(name)
        if m is not None and 0 <= s.selected_state < m.states.n_states:
            idx = np.flatnonzero(m.states.labels_ == s.selected_state)
            if len(idx):
                self._add("state_members", pv.PolyData(self._Y3(m.manifold.Y_[idx])), overlay=True, color="white",
                          point_size=5, pickable=False, render_points_as_spheres=True)
        u = s.utterance
        if m is not None and u is not None and u.manifold is not None and u.segments is not None \
                and 0 <= s.selected_phone < len(u.segments):
            a = int(u.segments.starts[s.selected_phone] * u.fps)
            b = int(np.ceil(u.segments.ends[s.selected_phone] * u.fps)) + 1
            seg = u.manifold[max(a, 0):min(b, len(u.manifold))]
            if len(seg) > 1:
                self._add("phone_span", _polyline(self._Y3(seg)), overlay=True, color="#00e5ff", line_width=6,
                          pickable=False)
        if render:
            self.render()

    def _update_visibility(self, render: bool = True) -> None:
        only = "cycles" in self.actors
        vis = {"centroids": self.centroid_box.isChecked() and not only, "edges": self.edge_box.isChecked() and not only,
               "trajectory": self.path_box.isChecked() and not only, "state_path": self.state_path_box.isChecked(),
               "plane": self.plane_box.isChecked() and not only}
        for name, on in vis.items():
            a = self.actors.get(name)
            if a is not None:
                a.SetVisibility(on)
        sep = self.plotter.actors.get("separation")
        if sep is not None:
            sep.SetVisibility(vis["plane"])
        if render:
            self.render()

    # ---- playhead ------------------------------------------------------------------
    def marker_position(self):
        u = self.session.utterance
        m = self.session.model
        if u is None or m is None or u.manifold is None or not len(u.manifold):
            return None
        return self._Y3(u.manifold[u.frame_at(self.session.time)][None])[0]

    def _move_marker(self, render: bool = True) -> None:
        self._pending_marker.stop()
        a = self.actors.get("marker")
        if a is None:
            return
        pos = self.marker_position()
        a.SetVisibility(pos is not None)
        if pos is not None:
            a.SetPosition(*pos.tolist())
        self._last_marker = time.perf_counter()
        if render:
            self.render()

    def _on_time(self, _t: float) -> None:
        if not self.isVisible() or "marker" not in self.actors:
            return
        if self.session.playing:
            # during playback the mesh pair has priority: the marker follows a few times a second
            if self._pending_marker.isActive():
                return
            wait = _MARKER_PERIOD_PLAYING - (time.perf_counter() - self._last_marker)
            if wait > 0:
                self._pending_marker.start(int(wait * 1000) + 1)
                return
        self._move_marker()

    def _on_utterance(self) -> None:
        if self.sentence_box.isChecked():
            self._rebuild_points(render=False)
        self._rebuild_overlays()
