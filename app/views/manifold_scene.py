"""The manifold view's VTK scene: actors made once per model, then updated in place.

A new model builds the scene in several steps, one per turn of the event loop (points, state
graph, plane and marker, overlays, axes and camera).  A colour-mode change writes the points'
scalars and swaps the lookup table and the colour key; a change of the shown dims writes the new
coordinates into the existing points, centroids, edges, plane and marker (the per-dims facts --
density, plane of symmetry -- are computed in a worker thread first).  Only the utterance's
trajectory, state path and highlights (small) are re-created.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv

from app.view_data import path_runs_to_centroids, transition_edges

from ._vtk import camera_copy
from .manifold_colours import colouring, sentence_colouring
from .manifold_keys import lookup_table
from .timeline import state_colours

__all__ = ["SceneMixin", "polyline"]

_TEXT = "#c8ccd4"


def polyline(points: np.ndarray) -> pv.PolyData:
    pts = np.asarray(points, np.float32)
    n = len(pts)
    if n < 2:
        return pv.PolyData(pts)
    return pv.PolyData(pts, lines=np.concatenate([[n], np.arange(n)]))


def _plane_mesh(plane, span: float) -> pv.PolyData:
    return pv.Plane(center=plane.centre, direction=plane.normal, i_size=1.1 * span, j_size=1.1 * span)


class SceneMixin:
    """Scene building and in-place updates for :class:`app.views.manifold.ManifoldView` (needs
    ``plotter``, ``overlay``, ``actors``, ``meshes``, ``keys``, ``session``, ``dims``, ``colour_mode``,
    ``render``, the option check boxes)."""

    def _Y3(self, Y: np.ndarray, dims=None) -> np.ndarray:
        d = [min(x, Y.shape[1] - 1) for x in (self.dims if dims is None else dims)]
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

    # ---- a model's scene, in steps ----------------------------------------------------
    def _build_steps(self, m, facts, reset_camera: bool):
        """Generator: build the scene of model ``m`` (one yield per event-loop turn)."""
        self.plotter.remove_actor("hint", render=False)
        self._shown_dims = self.dims
        self._facts = facts
        self._plane = facts["plane"]
        self.separation = None if self._plane is None else self._plane.accuracy
        for name in ("points", "cycles"):
            self._remove(name)
        pts = pv.PolyData(facts["Y3"])
        pts.point_data["c"] = np.zeros(pts.n_points, np.float32)
        self.meshes["points"] = pts
        self.actors["points"] = self.plotter.add_mesh(pts, scalars="c", name="points", render=False, cmap="jet",
                                                      clim=(0.0, 1.0), show_scalar_bar=False, pickable=True,
                                                      point_size=3 if pts.n_points < 12_000 else 2)
        self._recolour()
        yield
        Y3c = self._Y3(m.manifold_means())
        self._add("centroids", pv.PolyData(Y3c), overlay=True, color="#c8c8c8", point_size=6,
                  render_points_as_spheres=True, pickable=True)
        self._remove("edges")
        e = transition_edges(m.states.transitions_)
        if len(e):
            lines = np.hstack([np.full((len(e), 1), 2), e]).ravel()
            em = pv.PolyData(Y3c.copy(), lines=lines)
            self.meshes["edges"] = em
            self.actors["edges"] = self.plotter.add_mesh(em, color="#b0b0b0", opacity=1.0, line_width=1,
                                                         name="edges", render=False, pickable=False)
        yield
        span = float(np.ptp(facts["Y3"], axis=0).max()) or 1.0
        self._remove("plane")
        self.plotter.remove_actor("separation", render=False)
        if self._plane is not None:
            self._add("plane", _plane_mesh(self._plane, span), color="#e0e0e0", opacity=0.18, pickable=False,
                      show_edges=False)
            self.plotter.add_text(self._separation_note(), position="upper_left", font_size=8, color=_TEXT,
                                  name="separation", render=False)
        self._marker_radius = 0.018 * span
        self._add("marker", self._marker_mesh(), overlay=True, color="#ffcc33", pickable=False)
        yield
        self._rebuild_overlays(render=False)
        self._rebuild_highlight(render=False)
        self._update_visibility(render=False)
        yield
        self._label_axes(self.dims)
        if reset_camera:
            self._fit_camera()
        self._move_marker(render=False)
        self.render()

    def _label_axes(self, dims) -> None:
        """Name the shown dims on the orientation axes (made once, in the view's ``__init__``)."""
        ax = self.plotter.renderer.axes_actor
        if ax is not None:
            x, y, z = (f"dim {d + 1}" for d in dims)
            ax.SetXAxisLabelText(x)
            ax.SetYAxisLabelText(y)
            ax.SetZAxisLabelText(z)

    def _marker_mesh(self) -> pv.PolyData:
        return pv.Sphere(radius=self._marker_radius, theta_resolution=16, phi_resolution=12)

    def _separation_note(self) -> str:
        return f"opening / closing plane: {100 * self._plane.accuracy:.0f}% of frames separated"

    def _fit_camera(self) -> None:
        p = self.plotter
        p.renderer.reset_camera(render=False)  # (the plotter's reset_camera always renders)
        p.renderer.camera.azimuth = 30
        p.renderer.camera.elevation = 20
        p.renderer.reset_camera(render=False)
        p.renderer.camera.zoom(1.35)
        self._home = camera_copy(p.renderer)

    # ---- new dims: every coordinate written in place ------------------------------------
    def _dims_steps(self, m, facts, dims):
        """Generator: show ``dims`` (facts already computed) in the existing actors."""
        if "points" not in self.meshes:
            return
        self._shown_dims = dims
        self._facts = facts
        self._plane = facts["plane"]
        self.separation = None if self._plane is None else self._plane.accuracy
        self.meshes["points"].points[:] = facts["Y3"]
        self._recolour()
        yield
        Y3c = self._Y3(m.manifold_means(), dims)
        for name in ("centroids", "edges"):
            if name in self.meshes:
                self.meshes[name].points[:] = Y3c
        span = float(np.ptp(facts["Y3"], axis=0).max()) or 1.0
        if self._plane is not None and "plane" in self.meshes:
            self.meshes["plane"].copy_from(_plane_mesh(self._plane, span))
            sep = self.plotter.actors.get("separation")
            if sep is not None:
                sep.SetText(2, self._separation_note())
        self._marker_radius = 0.018 * span
        if "marker" in self.meshes:
            self.meshes["marker"].copy_from(self._marker_mesh())
        yield
        if self.sentence_box.isChecked():
            self._show_points()
        self._rebuild_overlays(render=False)
        self._rebuild_highlight(render=False)
        self._update_visibility(render=False)
        yield
        self._label_axes(dims)
        self._fit_camera()
        self._move_marker(render=False)
        self.render()

    # ---- colours ----------------------------------------------------------------------
    def _recolour(self) -> None:
        """The corpus points' colours for the current mode: scalars in place, a new lookup table, one key."""
        m = self.session.model
        pts = self.meshes.get("points")
        if m is None or pts is None or self._facts is None:
            return
        f = self._facts
        col = colouring(self.colour_mode, model=m, Y3=f["Y3"], velocity=f["velocity"], state_palette=state_colours,
                        density=f["density"])
        pts.point_data["c"][:] = col.scalars
        mapper = self.actors["points"].mapper
        lut = lookup_table(col.cmap, col.clim, col.n_colors)
        mapper.lookup_table = lut
        mapper.scalar_range = col.clim
        self._point_colouring = col
        if "cycles" not in self.actors:
            self._show_key(col.title, col.legend, lut, col.label_format, col.ticks)
        self.render()

    def _show_key(self, title, legend, lut=None, label_format: str = "%.2f", ticks=None) -> None:
        if legend:
            self.keys.show_legend(title, legend)
        else:
            self.keys.show_bar(title, lut, label_format, ticks)
        self.legend_title = title if legend else None

    def _show_points(self) -> None:
        """All corpus frames, or (``this sentence only``) the current sentence's cycles by phone."""
        m = self.session.model
        if m is None or "points" not in self.actors:
            return
        self._remove("cycles")
        u = self.session.utterance
        only = self.sentence_box.isChecked() and u is not None and u.manifold is not None and len(u.manifold) > 1 \
            and u.segments is not None and len(u.segments)
        self.actors["points"].SetVisibility(not only)
        if only:
            codes, pal, legend = sentence_colouring(u, state_colours)
            cyc = polyline(self._Y3(u.manifold))
            cyc.point_data["c"] = codes
            self._add("cycles", cyc, scalars="c", cmap=pal, clim=(-0.5, len(pal) - 0.5), n_colors=len(pal),
                      show_scalar_bar=False, line_width=3, point_size=6, render_points_as_spheres=True,
                      pickable=False)
            self._show_key("phones of this sentence", legend)
        elif self._point_colouring is not None:
            col = self._point_colouring
            self._show_key(col.title, col.legend, self.actors["points"].mapper.lookup_table, col.label_format,
                           col.ticks)
        self._update_visibility(render=False)
        self.render()

    # ---- the utterance over the cloud ------------------------------------------------------
    def _rebuild_overlays(self, render: bool = True) -> None:
        """The utterance's trajectory and its state path."""
        m = self.session.model
        u = self.session.utterance
        for name in ("trajectory", "state_path"):
            self._remove(name)
        if m is not None and u is not None and u.manifold is not None and len(u.manifold) > 1:
            self._add("trajectory", polyline(self._Y3(u.manifold)), overlay=True, color="#ffee88", line_width=2,
                      pickable=False)
            if u.states is not None and len(u.states):
                pts = path_runs_to_centroids(u.states, self._Y3(m.manifold_means()))
                if len(pts) > 1:
                    self._add("state_path", polyline(pts), overlay=True, color="#ff44cc", line_width=2,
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
                self._add("phone_span", polyline(self._Y3(seg)), overlay=True, color="#00e5ff", line_width=6,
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
