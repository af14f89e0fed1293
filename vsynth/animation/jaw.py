"""The jaw: a 1-D morph-target model (paper §5), lower teeth attached, and a per-frame fit.

The model is the alpha blend of two extreme shapes, ``pose(a) = closed + a (opened - closed)``:
``a = 0`` is the closed jaw, ``a = 1`` the open one (the virtual speaker's extremes are its jaw
at 0 and 12 degrees with neutral lips, so ``12 a`` is the jaw rotation in degrees).  Values a
little outside [0, 1] are allowed (``ALPHA_BOUNDS``) because a synthetic frame may open or close
slightly beyond the stored extremes.

The fit (:meth:`JawModel.fit`) finds, for every frame, the ``a`` that minimises the mean
Euclidean distance between the posed model and the frame over the *jaw region* by a bounded
1-D line search (``scipy.optimize.minimize_scalar(method='bounded')``).  The jaw region is, by
default, the ``lower`` face region minus the ``lip`` region and minus a perioral margin (vertices
within ``LIP_MARGIN`` = 0.75 lip half-widths of a lip vertex): the lips move on their own and
drag the skin next to them, the chin and cheeks further down follow the jaw.  With no regions
it is the vertices that move by at least a quarter of the largest vertex displacement between
the extremes.  The mean distance
(not its square) is used so a few vertices moved by something else (lip tucking, noise) pull
the fit less than under least squares.

Extremes for corpora that do not store them (:meth:`JawModel.from_frames`) come from the
frames with the least and most *jaw opening*: the displacement of the chin landmark (region
``landmark_chin``; else the centroid of the ``lower`` region; else of all vertices) along the
principal direction of its motion over the corpus, signed so that opening moves it away from
the upper face (``landmark_nose`` or the ``upper`` region centroid).  Each extreme is the mean
of the ``n_average`` frames at that end, which averages the measurement noise away.

The lower teeth are a small generated arch mesh (:func:`teeth_arch`) placed behind the lower
lip in the closed pose and carried by the rigid motion that best explains the jaw region's
movement between the extremes (Kabsch fit over the vertices that move most), then blended with
the same ``a`` as the face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.errors import ParameterError, VSynthError
from vsynth.io.rows import evenly_spread

__all__ = [
    "ALPHA_BOUNDS",
    "LIP_MARGIN",
    "VIRTUAL_SPEAKER_JAW_DEGREES",
    "JawModel",
    "Teeth",
    "jaw_opening",
    "jaw_region",
    "teeth_arch",
]

ALPHA_BOUNDS = (-0.25, 1.5)
VIRTUAL_SPEAKER_JAW_DEGREES = 12.0  # the open extreme of the virtual speaker
LIP_MARGIN = 0.75  # perioral margin excluded from the jaw region, in lip-region half widths


@dataclass
class Teeth:
    """Lower-teeth geometry: vertices in the closed and open jaw poses, and triangles."""

    closed: np.ndarray  # [n, 3] float32
    opened: np.ndarray  # [n, 3] float32
    faces: np.ndarray   # [m, 3] int32

    def pose(self, alpha) -> np.ndarray:
        """Vertices [shape=(n, 3)] for a scalar ``alpha``, [shape=(L, n, 3)] for an array."""
        a = np.asarray(alpha, dtype=np.float32)
        d = self.opened - self.closed
        if a.ndim == 0:
            return self.closed + a * d
        return self.closed[None] + a.reshape(-1, 1, 1) * d[None]


def jaw_region(regions: dict | None, closed: np.ndarray | None = None, opened: np.ndarray | None = None,
               *, margin: float = LIP_MARGIN, min_share: float = 0.25) -> np.ndarray:
    """Default jaw-region vertex indices.

    The ``lower`` region minus the ``lip`` region and minus the perioral tissue the lips drag
    along: vertices closer to a lip vertex (in the ``closed`` shape) than ``margin`` times the
    lip region's half width.  The margin is dropped when it would leave fewer than 50 vertices.
    With no ``lower`` region: the vertices that move at least ``min_share`` of the largest
    displacement between the extremes.
    """
    regions = regions or {}
    if "lower" in regions and len(regions["lower"]):
        lip = np.asarray(regions.get("lip", []), np.int64)
        idx = np.setdiff1d(np.asarray(regions["lower"], np.int64), lip)
        if len(idx) and len(lip) >= 3 and closed is not None and margin > 0:
            from scipy.spatial import cKDTree

            c = np.asarray(closed, np.float64)
            P = c[lip] - c[lip].mean(0)
            half_width = 0.5 * np.ptp(P @ np.linalg.svd(P, full_matrices=False)[2][0])
            far = cKDTree(c[lip]).query(c[idx])[0] > margin * half_width
            if far.sum() >= 50:
                idx = idx[far]
        if len(idx):
            return idx
    if closed is None or opened is None:
        raise VSynthError("no 'lower' region and no jaw extremes to derive the jaw region from")
    mag = np.linalg.norm(np.asarray(opened, np.float64) - np.asarray(closed, np.float64), axis=1)
    if not mag.max() > 0:
        raise VSynthError("the jaw extremes are identical; the jaw model would not move")
    return np.flatnonzero(mag >= min_share * mag.max())


def _kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None):
    """Rotation R and translation t with ``b ~ a @ R.T + t`` (weighted least squares)."""
    w = np.ones(len(a)) if w is None else np.asarray(w, float)
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    H = ((a - ca) * w[:, None]).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d])
    R = Vt.T @ D @ U.T
    return R, cb - ca @ R.T


def teeth_arch(centre, width_axis, up_axis, forward_axis, half_width: float, *, n_teeth: int = 10,
               n_per_tooth: int = 4, height: float | None = None, thickness: float | None = None,
               depth: float | None = None):
    """A lower dental arch as a closed band of triangles.

    Parameters
    ----------
    centre : array [3]
        The middle of the incisal edge (top front of the arch).
    width_axis, up_axis, forward_axis : array [3]
        Unit vectors: speaker's left, up, out of the face.
    half_width : float
        Half the arch width at its front (sets the size; height, thickness and depth scale with it
        unless given).

    Returns
    -------
    vertices [shape=(n, 3)] float32, faces [shape=(m, 3)] int32
    """
    c = np.asarray(centre, float)
    ex, ey, ez = (np.asarray(v, float) / np.linalg.norm(v) for v in (width_axis, up_axis, forward_axis))
    h = 0.42 * half_width if height is None else height
    th = 0.14 * half_width if thickness is None else thickness
    dep = 1.1 * half_width if depth is None else depth
    n_u = n_teeth * n_per_tooth + 1
    phi = np.linspace(-np.pi / 2, np.pi / 2, n_u)
    # a parabola-like arch: x = hw sin(phi), back = dep (1 - cos(phi))
    u = np.linspace(0, n_teeth, n_u)
    notch = 1.0 - 0.12 * np.abs(np.sin(np.pi * u)) ** 0.5  # incisal edge scallops between teeth
    verts = []
    for side in (0.0, 1.0):  # 0 = labial (front) surface, 1 = lingual (back) surface
        hw = half_width - side * th
        d = dep - side * th
        for level in (0.0, 1.0):  # top (incisal) and bottom (gum line)
            x = hw * np.sin(phi)
            back = d * (1.0 - np.cos(phi)) + side * th
            top = (1.0 - notch) * -h if level == 0.0 else -h * np.ones_like(phi)
            pts = c + x[:, None] * ex + top[:, None] * ey - back[:, None] * ez
            verts.append(pts)
    V = np.concatenate(verts)  # 4 rows of n_u: front-top, front-bottom, back-top, back-bottom
    FT, FB, BT, BB = (k * n_u for k in range(4))
    j = np.arange(n_u - 1)
    faces = []

    def strip(r0, r1, flip=False):
        a, b, cc, dd = r0 + j, r0 + j + 1, r1 + j, r1 + j + 1
        t1, t2 = np.stack([a, cc, dd], 1), np.stack([a, dd, b], 1)
        if flip:
            t1, t2 = t1[:, ::-1], t2[:, ::-1]
        faces.extend([t1, t2])

    strip(FT, FB)            # labial surface
    strip(BT, BB, flip=True)  # lingual surface
    strip(BT, FT)            # incisal edge (top)
    strip(FB, BB)            # bottom
    F = np.concatenate(faces)
    # end caps
    for k in (0, n_u - 1):
        q = np.array([FT + k, FB + k, BB + k, BT + k])
        tris = np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        F = np.concatenate([F, tris if k == 0 else tris[:, ::-1]])
    return V.astype(np.float32), F.astype(np.int32)


def _frame_of_reference(closed, opened, regions):
    """Mouth centre, axes (left, up, forward), half width, lower inner lip point; or None."""
    regions = regions or {}
    lip_key = "inner_contour" if len(regions.get("inner_contour", [])) else "lip"
    lips = np.asarray(regions.get(lip_key, []), np.int64)
    if len(lips) < 4:
        return None
    closed = np.asarray(closed, float)
    P = closed[lips]
    centre = P.mean(0)
    Q = P - centre
    # the face is a curved sheet: its thinnest principal axis is the forward axis; the mouth's
    # widest axis (orthogonal to it) is left-right
    _, _, Vt = np.linalg.svd(closed - closed.mean(0), full_matrices=False)
    fwd = Vt[2]
    if (centre - closed.mean(0)) @ fwd < 0:  # lips stick out of the face
        fwd = -fwd
    Qp = Q - np.outer(Q @ fwd, fwd)
    left = np.linalg.svd(Qp, full_matrices=False)[2][0]
    left = left - (left @ fwd) * fwd
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    upper = np.asarray(regions.get("upper", []), np.int64)
    if len(upper):
        ref_up = closed[upper].mean(0) - centre
    else:  # the jaw opens downwards
        ref_up = -(np.asarray(opened, float) - closed)[jaw_region(regions, closed, opened)].mean(0)
    if ref_up @ up < 0:
        up, left = -up, -left
    proj = Q @ left
    half_width = 0.5 * (proj.max() - proj.min())
    if "landmark_lower_lip" in regions and len(regions["landmark_lower_lip"]):
        lower_lip = closed[int(np.asarray(regions["landmark_lower_lip"]).ravel()[0])]
    else:  # the lowest lip point near the middle
        mid = np.abs(proj) < 0.3 * half_width
        cand = lips[mid] if mid.any() else lips
        lower_lip = closed[cand[np.argmin(closed[cand] @ up)]]
    return centre, left, up, fwd, half_width, lower_lip


class JawModel:
    """The alpha-blend jaw model.

    Parameters
    ----------
    closed, opened : np.ndarray [shape=(V, 3)]
        The extreme shapes (``alpha`` 0 and 1).
    teeth : Teeth, or (vertices [n, 3], faces [m, 3]) in the closed pose, or None, or False
        Lower teeth.  ``None`` generates an arch from ``regions`` when they locate the lips
        (else no teeth); ``False`` means no teeth.
    regions : dict, optional
        Vertex index lists (``lip``, ``lower``, ``inner_contour``, ``landmark_*``) used for the
        default jaw region and for placing the teeth.
    region : array of int, optional
        The jaw region to fit over (default :func:`jaw_region`).
    """

    def __init__(self, closed, opened, *, teeth=None, regions: dict | None = None, region=None):
        closed = np.asarray(closed, dtype=np.float32)
        opened = np.asarray(opened, dtype=np.float32)
        if closed.ndim != 2 or closed.shape[1] != 3 or closed.shape != opened.shape:
            raise VSynthError(f"jaw extremes must both be [V, 3]; got {closed.shape} and {opened.shape}")
        if not (np.isfinite(closed).all() and np.isfinite(opened).all()):
            raise VSynthError("jaw extremes hold NaN or infinite values")
        self.closed = closed
        self.opened = opened
        self.delta = opened - closed
        self.regions = {k: np.asarray(v, np.int64) for k, v in (regions or {}).items()}
        self.region = np.asarray(region, np.int64) if region is not None else jaw_region(self.regions, closed, opened)
        if len(self.region) == 0 or self.region.min() < 0 or self.region.max() >= len(closed):
            raise VSynthError("the jaw region is empty or indexes past the mesh")
        # the rigid motion that carries the teeth: Kabsch over the vertices that move most
        mag = np.linalg.norm(self.delta[self.region], axis=1)
        core = self.region[mag >= 0.75 * mag.max()] if mag.max() > 0 else self.region
        self.rotation, self.translation = _kabsch(closed[core].astype(float), opened[core].astype(float))
        self.teeth_geometry: Teeth | None = None
        if teeth is None:
            ref = _frame_of_reference(closed, opened, self.regions)
            if ref is not None:
                _, left, up, fwd, hw, lower_lip = ref
                tip = lower_lip + 0.06 * hw * up - 0.22 * hw * fwd
                # the arch front at the tip; its width follows the mouth
                v, f = teeth_arch(tip, left, up, fwd, 0.72 * hw)
                self.teeth_geometry = self._attach(v, f)
        elif teeth is not False:
            if isinstance(teeth, Teeth):
                self.teeth_geometry = teeth
            else:
                v, f = teeth
                self.teeth_geometry = self._attach(np.asarray(v, np.float32), np.asarray(f, np.int32))

    def _attach(self, vertices, faces) -> Teeth:
        opened = vertices.astype(float) @ self.rotation.T + self.translation
        return Teeth(vertices.astype(np.float32), opened.astype(np.float32), np.asarray(faces, np.int32))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def virtual_speaker(cls) -> JawModel:
        """The virtual speaker's jaw: its face at 0 and 12 degrees with neutral lips."""
        from vsynth.speaker.generate import face_model

        face = face_model()
        ext = face.deform(np.array([[0.0, 0.0, 0.0, 0.1, 0.1, 0.0, 0.0],
                                    [VIRTUAL_SPEAKER_JAW_DEGREES, 0.0, 0.0, 0.1, 0.1, 0.0, 0.0]]))
        return cls(ext[0], ext[1], regions=face.regions(), teeth=face.lower_teeth(ext[0]))  # its own teeth

    @classmethod
    def from_frames(cls, frames, regions: dict | None = None, *, n_average: int = 5, **kw) -> JawModel:
        """Extremes from the frames with the least and most jaw opening (see :func:`jaw_opening`)."""
        frames = _as_frames(frames)
        if len(frames) < 2:
            raise VSynthError("at least two frames are needed to derive jaw extremes")
        opening = jaw_opening(frames, regions)
        order = np.argsort(opening, kind="stable")
        n = max(1, min(int(n_average), len(frames) // 2))
        lo, hi = np.sort(order[:n]), np.sort(order[-n:])
        closed = np.asarray(frames[lo], np.float64).mean(0)
        opened = np.asarray(frames[hi], np.float64).mean(0)
        model = cls(closed, opened, regions=regions, **kw)
        model.derived_from = {"closed_frames": lo.tolist(), "open_frames": hi.tolist()}
        return model

    @classmethod
    def from_corpus(cls, corpus, **kw) -> JawModel:
        """The corpus's stored extremes (``jaw_closed.npy``/``jaw_open.npy``), else derived from its frames."""
        ext = corpus.jaw_extremes()
        regions = dict(corpus.regions)
        if ext is not None:
            return cls(ext[0], ext[1], regions=regions, **kw)
        return cls.from_frames(corpus.frames, regions, **kw)

    @classmethod
    def from_model(cls, model, **kw) -> JawModel:
        """The model's copy of the extremes, else derived from its (PCA-reconstructed) frames."""
        regions = dict(getattr(model, "regions", {}) or {})
        if getattr(model, "jaw", None) is not None:
            return cls(model.jaw[0], model.jaw[1], regions=regions, **kw)
        pos = np.asarray(model.positions)
        sample = evenly_spread(len(pos), 20000)
        if sample is not None:
            pos = pos[sample]
        frames = model.meshes(pos)
        return cls.from_frames(frames, regions, **kw)

    @classmethod
    def for_result(cls, result, model=None) -> JawModel:
        """A jaw model for ``result``: ``model``'s if given, else the virtual speaker's when the
        vertex count matches, else derived from the result's own frames (regions unknown)."""
        if model is not None:
            jm = cls.from_model(model)
        else:
            from vsynth.speaker.generate import face_model

            if result.meshes.shape[1] == face_model().n_vertices:
                jm = cls.virtual_speaker()
            else:
                jm = cls.from_frames(result.meshes, None)
        if jm.n_vertices != result.meshes.shape[1]:
            raise VSynthError(f"the jaw model has {jm.n_vertices} vertices but the result {result.meshes.shape[1]}")
        return jm

    # ------------------------------------------------------------------ use
    @property
    def n_vertices(self) -> int:
        return len(self.closed)

    def pose(self, alpha) -> np.ndarray:
        """Vertices [shape=(V, 3)] for a scalar ``alpha``, [shape=(L, V, 3)] for an array."""
        a = np.asarray(alpha, dtype=np.float32)
        if a.ndim == 0:
            return self.closed + a * self.delta
        return self.closed[None] + a.reshape(-1, 1, 1) * self.delta[None]

    def teeth(self, alpha) -> np.ndarray:
        """Lower-teeth vertices for ``alpha`` (see :meth:`Teeth.pose`)."""
        if self.teeth_geometry is None:
            raise VSynthError("this jaw model has no teeth")
        return self.teeth_geometry.pose(alpha)

    @property
    def teeth_faces(self) -> np.ndarray | None:
        return None if self.teeth_geometry is None else self.teeth_geometry.faces

    def fit(self, meshes, *, region=None, bounds=ALPHA_BOUNDS, loss: str = "mean", xatol: float = 1e-4) -> np.ndarray:
        """Jaw parameter per frame by bounded 1-D line search.

        Parameters
        ----------
        meshes : np.ndarray [shape=(L, V, 3)] (or one [V, 3])
        region : array of int, optional
            Vertices to compare (default: the model's jaw region).
        bounds : (float, float)
        loss : {'mean', 'rms'}
            Mean Euclidean vertex distance (default) or root mean square distance.
        xatol : float
            Absolute tolerance on alpha.

        Returns
        -------
        np.ndarray [shape=(L,)], float32 (a 0-d array for one mesh)
        """
        from scipy.optimize import minimize_scalar

        m = np.asarray(meshes, dtype=np.float64)
        single = m.ndim == 2
        if single:
            m = m[None]
        if m.ndim != 3 or m.shape[1:] != self.closed.shape:
            raise VSynthError(f"meshes of shape {np.shape(meshes)} do not match the jaw model ({self.n_vertices}, 3)")
        if loss not in ("mean", "rms"):
            raise ParameterError(f"loss={loss!r} is not one of mean, rms")
        lo, hi = float(bounds[0]), float(bounds[1])
        if not lo < hi:
            raise ParameterError(f"bounds={bounds} must be increasing")
        idx = self.region if region is None else np.asarray(region, np.int64)
        c = self.closed[idx].astype(np.float64)
        d = self.delta[idx].astype(np.float64)
        out = np.empty(len(m), dtype=np.float32)
        for t in range(len(m)):
            r0 = c - m[t, idx]  # pose(a) - mesh = r0 + a d

            if loss == "mean":
                def f(a, r0=r0):
                    return np.sqrt(((r0 + a * d) ** 2).sum(1)).mean()
            else:
                def f(a, r0=r0):
                    return np.sqrt(((r0 + a * d) ** 2).sum(1).mean())
            out[t] = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": xatol}).x
        return out[0] if single else out

    def residual(self, meshes, alpha, *, region=None) -> np.ndarray:
        """Mean vertex distance [shape=(L,)] between the posed jaw model and ``meshes`` over the region."""
        idx = self.region if region is None else np.asarray(region, np.int64)
        m = np.asarray(meshes, np.float64).reshape(-1, self.n_vertices, 3)
        p = self.pose(np.atleast_1d(alpha)).astype(np.float64)
        return np.linalg.norm(p[:, idx] - m[:, idx], axis=2).mean(1)


def _as_frames(frames):
    if getattr(frames, "ndim", 0) != 3 or frames.shape[2] != 3:
        raise VSynthError(f"frames must be [n, V, 3]; got {getattr(frames, 'shape', None)}")
    return frames


def jaw_opening(frames, regions: dict | None = None, *, chunk: int = 4096) -> np.ndarray:
    """Jaw opening per frame [shape=(n,)] (arbitrary length units; larger = more open).

    The displacement of the chin landmark (else the ``lower``-region centroid, else the mesh
    centroid) along the first principal direction of its motion, signed so that opening moves
    it away from the upper face (``landmark_nose``, else the ``upper`` region, else the rest of
    the mesh).
    """
    frames = _as_frames(frames)
    regions = regions or {}

    def track(key_order):
        for key in key_order:
            idx = np.asarray(regions.get(key, []), np.int64)
            if len(idx):
                out = np.empty((len(frames), 3))
                for a in range(0, len(frames), chunk):
                    out[a:a + chunk] = np.asarray(frames[a:a + chunk][:, idx], np.float64).mean(1)
                return out
        return None

    p = track(["landmark_chin", "lower"])
    if p is None:
        p = np.empty((len(frames), 3))
        for a in range(0, len(frames), chunk):
            p[a:a + chunk] = np.asarray(frames[a:a + chunk], np.float64).mean(1)
    ref = track(["landmark_nose", "upper"])
    centred = p - p.mean(0)
    _, _, Vt = np.linalg.svd(centred, full_matrices=False)
    u = Vt[0]
    opening = centred @ u
    if ref is not None:
        dist = np.linalg.norm(p - ref, axis=1)
    else:
        dist = -p[:, 1]  # no upper face known: assume y is up and the jaw opens downwards
    if np.corrcoef(opening, dist)[0, 1] < 0 if np.std(opening) > 0 and np.std(dist) > 0 else False:
        opening = -opening
    return opening
