"""The two faces side by side in one render window, with the MP4 export's look.

Skin, red lips and the dark inside of the mouth per vertex (:func:`vsynth.animation.colours.vertex_colors`),
the export's material (:data:`~vsynth.animation.colours.SHADING`) and smooth vertex normals recomputed
for every frame (:class:`~vsynth.animation.colours.VertexNormals`, Phong interpolation), so the creases
show no facets.  A face with no data (no synthesis yet, no recording) is a *placeholder*: a grey
outline of the face -- its boundary and the lip contours -- under its caption, never a face.

Both meshes are built once per topology; every frame writes ``mesh.points[:]`` and the normals (and
the error scalars) and renders once.  The two viewports share one camera.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from PySide6.QtWidgets import QVBoxLayout, QWidget

from app.face_look import face_colours, face_look
from vsynth.animation.colours import SHADING, VertexNormals

from ._defer import cancel, post
from ._vtk import camera_copy, is_points, make_interactor, restore_camera, surface

__all__ = ["ERROR_BAR_TITLE", "OUTLINE_COLOUR", "FaceSurface", "MeshPair", "face_colours"]

ERROR_BAR_TITLE = "vertex error (mm)"
OUTLINE_COLOUR = "#7a808c"
UPPER_LEFT = 2  # vtkCornerAnnotation's corner index


def _rgb_mode(mapper, array: str, direct: bool) -> None:
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray(array)
    if direct:
        mapper.SetColorModeToDirectScalars()
    else:
        mapper.SetColorModeToMapScalars()
    mapper.ScalarVisibilityOn()


class FaceSurface:
    """One face in ``plotter``'s current renderer with the export's look (see module doc):
    ``set_points`` moves it and recomputes its normals.  Point data (no triangles) is drawn as points."""

    def __init__(self, plotter, points, faces, regions=None, *, name: str, normals=None, colours=None):
        points_only = is_points(faces)
        self.normals = normals if normals is not None or points_only else VertexNormals(faces, len(points))
        self.mesh = surface(points, faces)
        self.mesh.point_data["rgb"] = colours if colours is not None else face_colours(len(points), regions)
        self.mesh.point_data["error"] = np.zeros(len(points), np.float32)
        kw = dict(style="points", point_size=6, render_points_as_spheres=True) if points_only else {}
        if self.normals is not None:
            self.mesh.point_data["Normals"] = self.normals(np.asarray(points, np.float32))
            self.mesh.point_data.active_normals_name = "Normals"
        self.actor = plotter.add_mesh(self.mesh, scalars="error", clim=(0.0, 3.0), cmap="inferno",
                                      show_scalar_bar=False, name=name, render=False, smooth_shading=False,
                                      **SHADING, **kw)
        if self.normals is not None:
            self.actor.GetProperty().SetInterpolationToPhong()  # the normals above, updated per frame
        _rgb_mode(self.actor.mapper, "rgb", direct=True)

    def set_points(self, points) -> None:
        self.mesh.points[:] = points
        if self.normals is not None:
            self.mesh.point_data["Normals"][:] = self.normals(np.asarray(points, np.float32))
            self.mesh.GetPointData().GetNormals().Modified()


class MeshPair(QWidget):
    """Two faces in one render window: recording (left) and synthesis (right), one shared camera."""

    def __init__(self, parent=None):
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.plotter = make_interactor(self, shape=(1, 2), lights="face")
        lay.addWidget(self.plotter)
        self.meshes: list = [None, None]
        self.actors: list = [None, None]
        self._surfaces: list = [None, None]
        self.outlines: list = [None, None]  # the placeholders' outline meshes
        self.outline_actors: list = [None, None]
        self.placeholder = [False, False]
        self._topology = None
        self._normals = None
        self._bars: list = [None, None]
        self._captions: list = [None, None]  # the vtkCornerAnnotation over each face
        self.labels: tuple[str, str] | None = None
        self.error_shown = False
        self.renders = 0
        self.on_rendered = None  # called after every render (MeshView: frame_shown)
        self._home = None
        self.plotter.link_views()

    # ---- building ----------------------------------------------------------------------
    def build(self, points: np.ndarray, faces: np.ndarray, regions: dict | None = None) -> bool:
        """(Re)build both faces (and their outlines) if the topology changed; returns True when it did."""
        faces = np.asarray(faces)
        key = (len(points), faces.shape, hash(faces.tobytes()[:4096]))
        if key == self._topology:
            return False
        self._topology = key
        p = self.plotter
        look = face_look(len(points), faces, regions)  # prepared by the worker that read the corpus
        self._normals, colours, edges = look.normals, look.colours, look.edges
        for k in range(2):
            p.subplot(0, k)
            for a in (self.actors[k], self.outline_actors[k]):
                if a is not None:
                    p.remove_actor(a, render=False)
            face = FaceSurface(p, points, faces, regions, name=f"face{k}", normals=self._normals, colours=colours)
            self._surfaces[k] = face
            self.meshes[k], self.actors[k] = face.mesh, face.actor
            lines = np.hstack([np.full((len(edges), 1), 2), edges]).ravel() if len(edges) else np.zeros(0, np.int64)
            outline = pv.PolyData(np.array(points, np.float32, copy=True), lines=lines)  # lines only, no points
            self.outlines[k] = outline
            self.outline_actors[k] = p.add_mesh(outline, color=OUTLINE_COLOUR, line_width=1.5, name=f"outline{k}",
                                                render=False, lighting=False, pickable=False)
            self.outline_actors[k].SetVisibility(False)
            self.placeholder[k] = False
        p.subplot(0, 1)
        for title in list(p.scalar_bars.keys()):
            p.remove_scalar_bar(title, render=False)
        # horizontal along the bottom of the synthetic face's viewport: never over the face
        bar = p.add_scalar_bar(ERROR_BAR_TITLE, mapper=self.actors[1].mapper, vertical=False, n_labels=4,
                               fmt="%.1f", position_x=0.2, position_y=0.015, height=0.07, width=0.6,
                               title_font_size=11, label_font_size=10, color="#c8ccd4", render=False)
        self.error_shown = False  # the new faces show their own colours
        bar.SetVisibility(False)
        self._bars[1] = bar
        self._frame_faces()
        return True

    def _frame_faces(self) -> None:
        p = self.plotter
        p.subplot(0, 0)
        p.view_xy(render=False)
        p.renderer.reset_camera(render=False)  # (the plotter's reset_camera always renders)
        p.renderer.camera.zoom(1.25)  # (the plotter's camera getter may render)
        self._home = camera_copy(p.renderer)

    def reset_camera(self) -> None:
        """The faces seen from the front again, as when they were first shown (View ▸ Reset camera)."""
        if self._home is None:
            return
        restore_camera(self.plotter.renderers[0], self._home)
        self.render()

    # ---- per utterance / per frame --------------------------------------------------------
    def set_labels(self, left: str, right: str) -> None:
        """The two captions; made once, then only their text changes (a new text actor is a new
        texture and a noticeably slower first render in software GL)."""
        p = self.plotter
        if (left, right) == self.labels:
            return
        self.labels = (left, right)
        for k, text in enumerate((left, right)):
            if self._captions[k] is not None:
                self._captions[k].SetText(UPPER_LEFT, text)
                continue
            p.subplot(0, k)
            self._captions[k] = p.add_text(text, position="upper_left", font_size=11, color="#c8ccd4",
                                           name=f"label{k}", render=False)
        p.subplot(0, 0)

    def set_points(self, k: int, points) -> None:
        """Show face ``k`` with ``points`` [shape=(V, 3)] (its normals follow)."""
        if self.meshes[k] is None:
            return
        self._surfaces[k].set_points(points)
        self.placeholder[k] = False
        if not self.actors[k].GetVisibility() or self.outline_actors[k].GetVisibility():
            self.actors[k].SetVisibility(True)
            self.outline_actors[k].SetVisibility(False)

    def set_placeholder(self, k: int, points) -> None:
        """Face ``k`` has no data: its outline (at ``points``, e.g. the mean face) instead of a face."""
        if self.meshes[k] is None:
            return
        self.outlines[k].points[:] = points
        self.placeholder[k] = True
        if self.actors[k].GetVisibility() or not self.outline_actors[k].GetVisibility():
            self.actors[k].SetVisibility(False)
            self.outline_actors[k].SetVisibility(True)

    def set_error(self, err: np.ndarray | None, clim: float | None = None) -> None:
        """Colour the synthetic face by ``err`` per vertex (None: its own colours)."""
        a = self.actors[1]
        if a is None:
            return
        show = err is not None
        if show:
            self.meshes[1].point_data["error"][:] = err
            if clim is not None and tuple(a.mapper.scalar_range) != (0.0, float(clim)):
                a.mapper.scalar_range = (0.0, float(clim))
        if show != self.error_shown:
            _rgb_mode(a.mapper, "error" if show else "rgb", direct=not show)
            self.error_shown = show
        if self._bars[1] is not None:
            self._bars[1].SetVisibility(show)

    # ---- rendering -----------------------------------------------------------------------
    def render(self) -> None:
        """Render on a later turn of the event loop (coalesced: one render per turn at most, never
        in the same callback as another view's render)."""
        post(("render", id(self)), self.render_now, self)

    def full_size(self) -> tuple[int, int]:
        dpr = self.plotter.devicePixelRatioF() or 1.0
        return max(1, round(self.plotter.width() * dpr)), max(1, round(self.plotter.height() * dpr))

    def render_size(self) -> tuple[int, int]:
        """The size (pixels) the frames are rendered at."""
        return tuple(int(x) for x in self.plotter.ren_win.GetSize())

    def render_now(self) -> None:
        cancel(("render", id(self)))
        self.renders += 1
        self.plotter.render()
        if self.on_rendered is not None:
            self.on_rendered()

    def warm_up(self) -> None:
        """Draw a stand-in face once, with and without error colours, then take it away: software
        GL compiles a shader program and rasterises the captions' and bar's text on the first render
        that needs them (~20 ms of the first corpus's first frame); this moves that to startup.
        Does nothing once a real face is shown."""
        if self._topology is not None or getattr(self, "closed_", False):
            return
        stand_in = pv.Sphere(radius=1.0, theta_resolution=8, phi_resolution=8)
        faces = stand_in.faces.reshape(-1, 4)[:, 1:]
        self.build(np.asarray(stand_in.points), faces)
        self.set_labels("recording", "synthesis")
        self.set_error(np.linspace(0, 1, stand_in.n_points, dtype=np.float32), 1.0)
        self.plotter.render()
        self.set_error(None)
        self.set_placeholder(1, np.asarray(stand_in.points))
        self.plotter.render()
        for k in range(2):
            self.actors[k].SetVisibility(False)
            self.outline_actors[k].SetVisibility(False)
        self._topology = ("stand-in",)  # any real face rebuilds the pair
        self.set_labels("", "")
        self.plotter.render()

    def hide_faces(self) -> None:
        """Nothing to show: no face, no outline."""
        for k in range(2):
            for a in (self.actors[k], self.outline_actors[k]):
                if a is not None:
                    a.SetVisibility(False)

    def close_plotter(self) -> None:
        self.closed_ = True  # drops this view's deferred steps
        self.plotter.close()
