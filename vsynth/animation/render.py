"""Offscreen rendering of results to frames and to MP4 with the audio muxed in (paper §5).

One :class:`MeshRenderer` (a ``pyvista.Plotter(off_screen=True)``) is built per video and the
mesh points are updated in place for every frame, so the cost per frame is one render and one
read-back.  Views: the synthetic sequence alone, or a *real* sequence (the result's ground
truth or any given [L, V, 3] array) beside it, with the phone under the playhead burnt in.

Video is written by the ffmpeg binary shipped with ``imageio-ffmpeg``: raw RGB frames are piped
in, H.264 (``libx264``, ``yuv420p``, even frame sizes) comes out, and the audio (written to a
temporary WAV) is encoded as AAC in the same pass.  Everything goes to a temporary file beside
the target that is renamed into place at the end; closing the job generator (cancel) or any
error removes it.

Meshes are shown in the y-up, z-towards-the-viewer convention of the virtual speaker (and of
VOCASET/FLAME); pass ``view_up``/``view_dir`` for other captures.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vsynth.animation.colours import (
    BACKGROUND,
    LIP,
    MOUTH,
    SHADING,
    SKIN,
    TEETH,
    VertexNormals,
    regions_for,
    vertex_colors,
)
from vsynth.animation.video import write_mp4_job
from vsynth.errors import ParameterError, VSynthError
from vsynth.jobs import Job, Progress, run, uninterrupted

__all__ = [
    "LIP",
    "SKIN",
    "TEETH",
    "VIEWS",
    "MeshRenderer",
    "frame_labels",
    "playback_result",
    "regions_for",
    "render_frames",
    "render_video",
    "render_video_job",
    "vertex_colors",
    "view_direction",
]



@contextlib.contextmanager
def _egl_windows():
    """Off-screen EGL windows for the video renderer (Linux), for the windows made inside the block only.

    VTK reads ``VTK_DEFAULT_OPENGL_WINDOW`` whenever it makes a window, so the variable is set while
    :class:`MeshRenderer` makes its plotter and put back after: left set, it turned every window the process
    made later into an EGL window, and a studio view (or a test's) embedded in Qt as one aborts.  A value the
    user set is left alone."""
    key = "VTK_DEFAULT_OPENGL_WINDOW"
    if not sys.platform.startswith("linux") or key in os.environ:
        yield
        return
    os.environ[key] = "vtkEGLRenderWindow"
    try:
        yield
    finally:
        os.environ.pop(key, None)


def pyvista():
    """The ``pyvista`` module with its plotting half loaded.

    The import runs inside :func:`~vsynth.jobs.uninterrupted`: a SIGTERM that cut a VTK extension's
    import short left a half-initialised module behind, and the interpreter crashed (SIGSEGV) on its way
    out instead of exiting 143."""
    with uninterrupted():
        import pyvista as pv

        pv.Plotter  # noqa: B018 - pyvista loads its plotting modules lazily, on first access
    return pv


def _even(n: int) -> int:
    return int(n) + (int(n) % 2)


def check_size(size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ParameterError(f"size={size!r} must be (width, height)") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ParameterError(f"size={size!r} must be between 16 and 8192 pixels a side")
    return _even(w), _even(h)


# ----------------------------------------------------------------------------- helpers
def playback_result(frames, faces, *, fps: float, audio, sr: int, segments, n_components: int = 20,
                    meta: dict | None = None):
    """A :class:`~vsynth.result.Result` that plays recorded (or virtual-speaker) frames back.

    The paper's "real data played back using the animation system": ``meshes`` (and ``truth``)
    are the frames themselves; ``positions``/``basis`` are their shape PCA (``n_components``
    modes fitted to these frames), so the glTF export has morph targets; the state path is all
    zeros and there are no unit selections.
    """
    from vsynth.io.labels import Segments
    from vsynth.stages.pca import ShapePCA
    from vsynth.synthesis.result import Result, Trace

    frames = np.asarray(frames, np.float32)
    if frames.ndim != 3 or frames.shape[2] != 3 or len(frames) < 2:
        raise VSynthError(f"frames must be [n >= 2, V, 3]; got {frames.shape}")
    k = int(min(n_components, len(frames), frames.shape[1] * 3))
    pca = ShapePCA(k, solver="full").fit(frames)
    pos = pca.transform(frames)
    L = len(frames)
    if not isinstance(segments, Segments):
        raise VSynthError("segments must be a vsynth.labels.Segments")
    trace = Trace(selections=[], Sd=np.zeros((L, 0), np.float32), SD=np.zeros((L, 0), np.float32),
                  state_path=np.zeros(L, np.int64), repairs=[], positions=pos,
                  velocities=np.gradient(pos, axis=0).astype(np.float32) * np.float32(fps),
                  manifold=np.zeros((L, 0), np.float32), mfcc=np.zeros((L, 0), np.float32))
    return Result(meshes=frames, faces=np.asarray(faces, np.int32), fps=float(fps),
                  audio=np.asarray(audio, np.float32), sr=int(sr), segments=segments, trace=trace,
                  basis_mean=pca.mean_, basis=pca.components_, meta=dict(meta or {"source": "playback"}),
                  truth=frames)


def frame_labels(segments, n_frames: int, fps: float) -> list[str]:
    """The segment label at every frame time ``i / fps`` ('' where no segment covers it)."""
    t = np.arange(n_frames) / float(fps)
    starts, ends = np.asarray(segments.starts), np.asarray(segments.ends)
    idx = np.searchsorted(starts, t, side="right") - 1
    out = []
    for i, ti in zip(idx, t):
        out.append(segments.labels[i] if 0 <= i < len(starts) and ti < ends[i] + 1e-9 else "")
    return out


VIEWS = {"frontal": (0.0, 0.0, 1.0), "three_quarter": (np.sin(np.deg2rad(38.0)), 0.12, np.cos(np.deg2rad(38.0)))}


def view_direction(view: str = "frontal") -> np.ndarray:
    """Unit vector from the face towards the camera for a named view (``VIEWS``): ``frontal``
    (the default) or ``three_quarter`` (38 degrees to the speaker's left, slightly from above)."""
    if view not in VIEWS:
        raise ParameterError(f"view={view!r} is not one of {', '.join(VIEWS)}")
    d = np.asarray(VIEWS[view], float)
    return d / np.linalg.norm(d)


def _polydata(points: np.ndarray, faces: np.ndarray):
    pv = pyvista()
    f = np.asarray(faces, np.int64)
    cells = np.hstack([np.full((len(f), 1), 3, np.int64), f]).ravel()
    return pv.PolyData(np.array(points, dtype=np.float32, copy=True), cells)


class MeshRenderer:
    """An offscreen renderer for one or more mesh views side by side (built once, reused).

    Parameters
    ----------
    faces : np.ndarray [shape=(F, 3)]
    n_vertices : int
    size : (int, int)
        Width and height of *one* view in pixels (made even); the image is ``n_views`` wide.
    n_views : int
    titles : list of str, optional
        A caption per view ("real", "synthetic").
    extent : np.ndarray [shape=(n, 3)], optional
        Points the camera must frame (e.g. all frames' bounds); default: set by the first frame.
    colors : np.ndarray [shape=(V, 3)], optional
        RGB per vertex in [0, 1] (default: plain skin).
    teeth_faces : np.ndarray [shape=(m, 3)], optional
        Triangles of a teeth mesh drawn in every view (its vertices given to :meth:`render`).
    view_up, view_dir : 3-vectors
        Camera up and the direction from the face towards the camera.
    label_size : int, optional
        Font size of the burnt-in label (default scales with the height).
    mouth_backdrop : np.ndarray [shape=(4, 3)], optional
        A dark quad drawn behind the mouth (the oral cavity).
    antialias : {'fxaa', 'msaa', None}
        Anti-aliasing: FXAA (default), 4x multisampling, or none (fastest).
    """

    def __init__(self, faces, n_vertices: int, *, size=(640, 480), n_views: int = 1, titles=None, extent=None,
                 colors=None, teeth_faces=None, view_up=(0.0, 1.0, 0.0), view_dir=(0.0, 0.0, 1.0),
                 label_size: int | None = None, background=BACKGROUND, mouth_backdrop: np.ndarray | None = None,
                 antialias: str | None = "fxaa"):
        self.w, self.h = check_size(size)
        self.n_views = int(n_views)
        self.faces = np.asarray(faces, np.int32)
        self.n_vertices = int(n_vertices)
        self._normals = VertexNormals(self.faces, self.n_vertices)
        self.view_up = np.asarray(view_up, float)
        self.view_dir = np.asarray(view_dir, float) / np.linalg.norm(view_dir)
        if antialias not in (None, "fxaa", "msaa"):
            raise ParameterError(f"antialias={antialias!r} is not one of fxaa, msaa, None")
        pv = pyvista()
        # a signal waits until the plotter is whole (close() of half a plotter crashed)
        with uninterrupted(), _egl_windows():
            self.plotter = pv.Plotter(off_screen=True, window_size=(self.w * self.n_views, self.h),
                                      shape=(1, self.n_views), border=False)
            self.plotter.set_background(background)
            # software GL: no anti-aliasing ~25 ms a 640x480 frame, FXAA ~33 ms, 4x MSAA ~40 ms
            self.plotter.ren_win.SetMultiSamples(4 if antialias == "msaa" else 0)
            self.meshes, self.teeth_meshes, self.labels = [], [], []
            rest = np.zeros((self.n_vertices, 3), np.float32)
            fs = label_size or max(8, int(round(self.h / 26)))
            for i in range(self.n_views):
                self.plotter.subplot(0, i)
                self.plotter.renderer.SetUseFXAA(antialias == "fxaa")
                m = _polydata(rest, self.faces)
                m.point_data["Normals"] = np.zeros((self.n_vertices, 3), np.float32)
                m.point_data.active_normals_name = "Normals"
                kw = dict(smooth_shading=False, **SHADING)
                if colors is not None:
                    m.point_data["rgb"] = (np.clip(np.asarray(colors, float), 0, 1) * 255).astype(np.uint8)
                    actor = self.plotter.add_mesh(m, scalars="rgb", rgb=True, show_scalar_bar=False, **kw)
                else:
                    actor = self.plotter.add_mesh(m, color=SKIN, **kw)
                actor.GetProperty().SetInterpolationToPhong()  # our own smooth normals, updated per frame
                self.meshes.append(m)
                if teeth_faces is not None:
                    tf = np.asarray(teeth_faces, np.int32)
                    t = _polydata(np.zeros((int(tf.max()) + 1, 3), np.float32), tf)
                    self.plotter.add_mesh(t, color=TEETH, specular=0.4, ambient=0.25)
                    self.teeth_meshes.append(t)
                if mouth_backdrop is not None:
                    self.plotter.add_mesh(_polydata(mouth_backdrop, [[0, 1, 2], [0, 2, 3]]), color=MOUTH, ambient=0.6,
                                          lighting=True)
                if titles:
                    self.plotter.add_text(str(titles[i]), position="upper_right", font_size=fs, color="white")
                self.labels.append(self.plotter.add_text(" ", position="upper_left", font_size=fs, color="white"))
            self._camera_set = False
            if extent is not None:
                self._set_camera(np.asarray(extent, float).reshape(-1, 3))

    def _set_camera(self, pts: np.ndarray) -> None:
        lo, hi = pts.min(0), pts.max(0)
        centre = 0.5 * (lo + hi)
        up = self.view_up / np.linalg.norm(self.view_up)
        right = np.cross(up, self.view_dir)
        rel = pts - centre
        half_w = np.abs(rel @ right).max()
        half_h = np.abs(rel @ up).max()
        depth = np.abs(rel @ self.view_dir).max()
        tan = np.tan(np.deg2rad(30.0) / 2)
        aspect = self.w / self.h
        dist = 1.22 * max(half_h / tan, half_w / (tan * aspect)) + depth
        for i in range(self.n_views):
            self.plotter.subplot(0, i)
            cam = self.plotter.camera
            cam.focal_point = tuple(centre)
            cam.position = tuple(centre + dist * self.view_dir)
            cam.up = tuple(up)
            cam.view_angle = 30.0
            self.plotter.renderer.ResetCameraClippingRange()
            cam.clipping_range = (max(dist - 4 * depth - 200.0, 1.0), dist + 4 * depth + 200.0)
        self._camera_set = True

    def camera_matrix(self, view: int = 0) -> np.ndarray:
        """The 4x4 world -> normalised-device matrix of ``view`` (for projecting points to pixels)."""
        self.plotter.subplot(0, view)
        cam = self.plotter.renderer.GetActiveCamera()
        m = cam.GetCompositeProjectionTransformMatrix(self.w / self.h, -1, 1)
        return np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])

    def project(self, points: np.ndarray, view: int = 0) -> np.ndarray:
        """Pixel coordinates [shape=(n, 2)] (x right, y down, in one view's image) of 3-D points."""
        M = self.camera_matrix(view)
        p = np.c_[np.asarray(points, float), np.ones(len(points))] @ M.T
        ndc = p[:, :2] / p[:, 3:4]
        x = (ndc[:, 0] + 1) * 0.5 * self.w
        y = (1 - (ndc[:, 1] + 1) * 0.5) * self.h
        return np.stack([x, y], 1)

    def render(self, views: list, *, label: str | None = None, teeth: list | None = None) -> np.ndarray:
        """One image [shape=(h, w * n_views, 3)], uint8, of the given vertex arrays (one per view)."""
        if len(views) != self.n_views:
            raise ParameterError(f"{len(views)} vertex arrays for {self.n_views} views")
        if not self._camera_set:
            self._set_camera(np.concatenate([np.asarray(v, float) for v in views]))
        for i, (m, v) in enumerate(zip(self.meshes, views)):
            v = np.asarray(v, np.float32)
            if v.shape != (self.n_vertices, 3):
                raise ParameterError(f"vertices of shape {v.shape} for a mesh of {self.n_vertices}")
            m.points[:] = v
            m.GetPoints().Modified()
            m.point_data["Normals"][:] = self._normals(v)
            m.GetPointData().GetNormals().Modified()
            if teeth is not None and self.teeth_meshes:
                tv = np.asarray(teeth[i], np.float32)
                self.teeth_meshes[i].points[:] = tv
                self.teeth_meshes[i].GetPoints().Modified()
            if label is not None:
                self._set_text(self.labels[i], label if i == 0 else "")
        with uninterrupted():  # VTK calls back into pyvista's Python algorithms: a signal waits for the frame
            self.plotter.render()
            img = self.plotter.screenshot(return_img=True)
        return np.ascontiguousarray(img[..., :3])

    @staticmethod
    def _set_text(actor, text: str) -> None:
        text = text or " "
        if hasattr(actor, "SetText") and actor.__class__.__name__ == "CornerAnnotation":
            actor.SetText(2, text)
        elif hasattr(actor, "SetInput"):
            actor.SetInput(text)
        else:  # pragma: no cover
            actor.SetText(2, text)

    def close(self) -> None:
        try:
            with uninterrupted():
                self.plotter.close()
        except Exception:  # pragma: no cover - teardown of a half-built plotter
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def mouth_backdrop(regions, ref: np.ndarray, view_dir) -> np.ndarray | None:
    """A dark quad behind the mouth (the oral cavity seen through the lips)."""
    if not regions or not len(regions.get("lip", [])):
        return None
    P = ref[np.asarray(regions["lip"], np.int64)].astype(float)
    c = P.mean(0)
    d = np.asarray(view_dir, float) / np.linalg.norm(view_dir)
    up = np.array([0.0, 1.0, 0.0]) - d[1] * d
    up /= np.linalg.norm(up)
    right = np.cross(up, d)
    hw = 0.9 * np.abs((P - c) @ right).max()
    hh = 1.2 * np.abs((P - c) @ up).max() + 0.6 * hw
    back = c - d * (0.9 * hw)
    return np.array([back - hw * right - hh * up, back + hw * right - hh * up, back + hw * right + hh * up,
                     back - hw * right + hh * up], np.float32)


def _views_for(result, side_by_side: bool, real):
    syn = np.asarray(result.meshes)
    if not side_by_side and real is None:
        return [syn], None
    if real is None:
        real = result.truth
        if real is None:
            raise VSynthError("the result has no ground truth to show beside it; give the real meshes "
                              "(--real FILE.npy)")
    real = np.asarray(real)
    if real.ndim != 3 or real.shape[1:] != syn.shape[1:]:
        raise VSynthError(f"real meshes of shape {real.shape} do not match the result's {syn.shape}")
    return [real, syn], ["real", "synthetic"]


def render_frames(result, *, size=(640, 480), side_by_side: bool = False, real=None, labels: bool = True,
                  jaw=None, teeth: bool = False, model=None, colors=None,
                  view: str = "frontal") -> Iterator[np.ndarray]:
    """Yield one RGB image [shape=(h, w * n_views, 3)], uint8, per frame of ``result``.

    Parameters
    ----------
    result : vsynth.result.Result
    size : (int, int)
        One view's size; side by side doubles the width.
    side_by_side : bool
        Show the real sequence (``real``, else ``result.truth``) left of the synthetic one.
    real : np.ndarray [shape=(L', V, 3)], optional
        Real meshes; frames beyond its end repeat its last frame.
    labels : bool
        Burn in the phone label (and time) at each frame.
    teeth : bool
        Draw the lower teeth posed by the jaw fitted to every frame (``jaw``, default
        :meth:`vsynth.animation.jaw.JawModel.for_result`).
    model : vsynth.model.Model, optional
        Gives the regions (lip colour) and the jaw model for imported corpora.
    colors : np.ndarray [shape=(V, 3)], optional
        RGB per vertex in [0, 1], e.g. an error heatmap (default
        :func:`~vsynth.animation.colours.vertex_colors`).
    view : {'frontal', 'three_quarter'}
        Camera direction (see :func:`view_direction`).
    """
    view_dir = view_direction(view)
    views, titles = _views_for(result, side_by_side, real)
    L = result.n_frames
    V = result.meshes.shape[1]
    regions = regions_for(V, model)
    cols = vertex_colors(V, regions) if colors is None else colors
    names = frame_labels(result.segments, L, result.fps) if labels else None
    teeth_seq = None
    if teeth:
        from vsynth.animation.jaw import JawModel

        jaw = jaw or JawModel.for_result(result, model)
        if jaw.teeth_geometry is not None:
            teeth_seq = [jaw.teeth(jaw.fit(np.asarray(v[:L]))) for v in views]
    sample = np.concatenate([np.asarray(v[:: max(1, len(v) // 50)], np.float32).reshape(-1, 3) for v in views])
    ref = np.asarray(views[-1][0], np.float32)
    backdrop = mouth_backdrop(regions, ref, view_dir) if teeth_seq is not None else None
    renderer = MeshRenderer(result.faces, V, size=size, n_views=len(views), titles=titles, extent=sample,
                            colors=cols, teeth_faces=None if teeth_seq is None else jaw.teeth_faces,
                            mouth_backdrop=backdrop, view_dir=view_dir)
    try:
        for t in range(L):
            vs = [v[min(t, len(v) - 1)] for v in views]
            label = None
            if names is not None:
                label = f"{names[t] or '-'}   {t / result.fps:5.2f} s"
            th = None if teeth_seq is None else [ts[min(t, len(ts) - 1)] for ts in teeth_seq]
            yield renderer.render(vs, label=label, teeth=th)
    finally:
        renderer.close()


def render_video_job(result, path, *, size=(640, 480), side_by_side: bool = False, real=None, labels: bool = True,
                     teeth: bool = False, jaw=None, model=None, audio: bool = True, force: bool = False,
                     crf: int = 20, view: str = "frontal") -> Job[Path]:
    """Render ``result`` to an MP4 at its fps with its audio (a job yielding Progress; returns the path).

    See :func:`render_frames` for the options; ``audio=False`` writes a silent video.
    """
    path = Path(path)
    if path.exists() and not force:
        raise VSynthError("already exists; pass force=True (--force) to overwrite it", path=path)
    check_size(size)
    view_direction(view)
    yield Progress("render", 0.0, "setting up the renderer")
    frames = render_frames(result, size=size, side_by_side=side_by_side, real=real, labels=labels, teeth=teeth,
                           jaw=jaw, model=model, view=view)
    try:
        return (yield from write_mp4_job(frames, result.n_frames, path, fps=result.fps,
                                         audio=result.audio if audio else None, sr=result.sr, force=force,
                                         crf=crf))
    finally:
        frames.close()


def render_video(result, path, **kw) -> Path:
    """:func:`render_video_job` run to completion."""
    return run(render_video_job(result, path, **kw))

