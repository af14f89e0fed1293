"""The speech manifold (pyvistaqt): every corpus frame as a point in 3 chosen manifold dimensions.

Colour by density (as in the paper's Fig. 2b: blue least dense -> red most dense), by opening /
closing velocity, by phone, or by state (the same palette as the timeline's state track).  State
centroids and transition edges can be shown; the playhead is a marker; the current utterance's
trajectory (a synthesis's, or a corpus sentence's own) and its state path are drawn over the
cloud.  A click on a point seeks to that corpus frame; a click on a centroid selects the state.
"""

from __future__ import annotations

import time

import numpy as np
import pyvista as pv
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QCheckBox, QComboBox, QHBoxLayout, QLabel, QSpinBox, QVBoxLayout, QWidget

from vsynth.phones import PHONES
from vsynth.views_data import (
    categorical_index,
    opening_velocity,
    path_runs_to_centroids,
    point_density,
    transition_edges,
)

from ._vtk import make_interactor
from .timeline import state_colours

__all__ = ["COLOUR_MODES", "ManifoldView"]

COLOUR_MODES = {"density": "density", "velocity": "opening / closing velocity", "phone": "phone", "state": "state"}
_MARKER_PERIOD_PLAYING = 1 / 6  # s: during playback the marker re-renders at most 6 times a second


def _hex(rgba) -> str:
    return "#%02x%02x%02x" % tuple(int(x) for x in rgba[:3])


def _polyline(points: np.ndarray) -> pv.PolyData:
    pts = np.asarray(points, np.float32)
    n = len(pts)
    if n < 2:
        return pv.PolyData(pts)
    return pv.PolyData(pts, lines=np.concatenate([[n], np.arange(n)]))


class ManifoldView(QWidget):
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
            sb.valueChanged.connect(lambda _v: self.rebuild())
            bar.addWidget(sb)
            self.dim_boxes.append(sb)
        self.centroid_box = QCheckBox("centroids")
        self.centroid_box.setChecked(True)
        self.edge_box = QCheckBox("transitions")
        self.path_box = QCheckBox("trajectory")
        self.path_box.setChecked(True)
        for b in (self.centroid_box, self.edge_box, self.path_box):
            b.toggled.connect(lambda _on: self._update_visibility())
            bar.addWidget(b)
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
        self._density_cache: dict = {}
        self._velocity = None
        self._last_marker = 0.0
        self._pending_marker = QTimer(self)
        self._pending_marker.setSingleShot(True)
        self._pending_marker.timeout.connect(self._move_marker)
        self.renders = 0
        self._press = None
        iren = self.plotter.iren
        iren.add_observer("LeftButtonPressEvent", self._on_press)
        iren.add_observer("LeftButtonReleaseEvent", self._on_release)
        session.events.model.connect(lambda _m: self.rebuild(reset_camera=True))
        session.events.utterance.connect(lambda _u: self._rebuild_overlays())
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
        self.plotter.close()

    def render(self) -> None:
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
            self.plotter.add_text("no model yet: the manifold appears when the model is built", position="upper_left",
                                  font_size=9, color="#c8ccd4", name="hint", render=False)
            self.render()
            return
        self.plotter.remove_actor("hint", render=False)
        if self._velocity is None or self._velocity[0] is not m:
            self._velocity = (m, opening_velocity(m))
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
        span = float(np.ptp(self._Y3(m.manifold.Y_), axis=0).max()) or 1.0
        self._marker_radius = 0.018 * span
        self._add("marker", pv.Sphere(radius=self._marker_radius, theta_resolution=16, phi_resolution=12),
                  overlay=True, color="#ffcc33", pickable=False)
        self._rebuild_overlays(render=False)
        self._rebuild_highlight(render=False)
        self._update_visibility(render=False)
        self.plotter.add_text(f"dims {', '.join(str(d + 1) for d in self.dims)}", position="lower_left", font_size=8,
                              color="#9aa0aa", name="dims", render=False)
        if reset_camera:
            self.plotter.reset_camera()
            self.plotter.camera.azimuth = 30
            self.plotter.camera.elevation = 20
            self.plotter.reset_camera()
            self.plotter.camera.zoom(1.35)
        self._move_marker(render=False)
        self.render()

    def _colours(self, m):
        mode = self.colour_mode
        if mode == "density":
            key = (id(m), self.dims)
            if key not in self._density_cache:
                self._density_cache = {key: point_density(self._Y3(m.manifold.Y_))}
            return self._density_cache[key], dict(cmap="jet", clim=(0.0, 1.0), scalar_bar_args={"title": "density"})
        if mode == "velocity":
            v = self._velocity[1]
            lim = float(np.percentile(np.abs(v), 98)) or 1.0
            return v, dict(cmap="coolwarm", clim=(-lim, lim), scalar_bar_args={"title": "opening (+) / closing (-)"})
        if mode == "phone":
            codes, _ = categorical_index(m.frame_phone, order=PHONES)
            pal = [_hex(c) for c in state_colours(len(PHONES) + 1)]
            return codes.astype(np.float32), dict(cmap=pal, clim=(-0.5, len(pal) - 0.5), n_colors=len(pal),
                                                  show_scalar_bar=False)
        n = int(m.states.n_states)
        pal = [_hex(c) for c in state_colours(n)]
        return np.asarray(m.states.labels_, np.float32), dict(cmap=pal, clim=(-0.5, n - 0.5), n_colors=n,
                                                              show_scalar_bar=False)

    def _rebuild_points(self, render: bool = True) -> None:
        m = self.session.model
        if m is None:
            return
        self._remove("points")
        pts = pv.PolyData(self._Y3(m.manifold.Y_))
        scal, kw = self._colours(m)
        pts.point_data["c"] = scal
        kw.setdefault("show_scalar_bar", True)
        if kw["show_scalar_bar"]:
            kw["scalar_bar_args"].update(vertical=False, position_x=0.55, position_y=0.02, height=0.07, width=0.42,
                                         title_font_size=10, label_font_size=9, n_labels=3, fmt="%.2g")
        self.meshes["points"] = pts
        self.actors["points"] = self.plotter.add_mesh(pts, scalars="c", point_size=3 if pts.n_points < 12_000 else 2,
                                                      name="points", render=False, pickable=True, **kw)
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
        vis = {"centroids": self.centroid_box.isChecked(), "edges": self.edge_box.isChecked(),
               "trajectory": self.path_box.isChecked(), "state_path": self.path_box.isChecked()}
        for name, on in vis.items():
            a = self.actors.get(name)
            if a is not None:
                a.SetVisibility(on)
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

    # ---- picking -------------------------------------------------------------------
    def _on_press(self, obj, _ev) -> None:
        self._press = obj.GetEventPosition()

    def _on_release(self, obj, _ev) -> None:
        if self._press is None:
            return
        x, y = obj.GetEventPosition()
        px, py = self._press
        self._press = None
        if abs(x - px) + abs(y - py) <= 3:
            self.pick_display(x, y)

    def pick_display(self, x: int, y: int) -> bool:
        """Pick at display (VTK) pixel ``(x, y)``: a centroid selects its state, a point seeks its frame."""
        import vtk

        if self.session.model is None:
            return False
        for name, renderer in (("centroids", self.overlay), ("points", self.plotter.renderer)):
            a = self.actors.get(name)
            if a is None or not a.GetVisibility():
                continue
            picker = vtk.vtkPointPicker()
            picker.SetTolerance(0.006 if name == "centroids" else 0.008)
            picker.PickFromListOn()
            picker.AddPickList(a)
            if picker.Pick(x, y, 0, renderer) and picker.GetPointId() >= 0:
                pid = int(picker.GetPointId())
                if name == "centroids":
                    self.session.select_state(pid)
                else:
                    self.pick_frame(pid)
                return True
        return False

    def pick_frame(self, frame: int) -> None:
        """What picking corpus frame ``frame`` does: seek there and select its state."""
        s = self.session
        if s.model is None:
            return
        s.select_state(int(s.model.states.labels_[frame]))
        if s.corpus is not None and s.corpus.n_frames == s.model.n_frames:
            s.seek_corpus_frame(frame)
        else:
            s.selected_frame = int(frame)

    def display_position(self, index: int, name: str = "points") -> tuple[int, int]:
        """Display pixel of point ``index`` of ``points`` (corpus frames) or ``centroids`` (states), for
        tests and scripted clicks."""
        r = self.plotter.renderer
        p = self.meshes[name].points[index]
        r.SetWorldPoint(float(p[0]), float(p[1]), float(p[2]), 1.0)
        r.WorldToDisplay()
        x, y, _ = r.GetDisplayPoint()
        return int(round(x)), int(round(y))
