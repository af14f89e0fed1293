"""MediaPipe FaceMesh for vsynth: the lower-face landmark subset, its triangles, the tracker, and
head-pose normalisation.

FaceMesh (``mediapipe`` 0.10.14, the ``vsynth[video]`` extra) gives 478 landmarks per face (468
mesh points and, with ``refine_landmarks``, 10 iris points) in image coordinates: x and y
normalised by the image width and height, z relative depth in units of the image width.
vsynth converts them to pixels with y up and z towards the camera, like its other captures
(x lateral, y up).  mediapipe is imported only when a tracker is made, so ``vsynth`` itself runs
without it.
"""

from __future__ import annotations

import os
import warnings
from functools import lru_cache

import numpy as np

from vsynth.errors import ParameterError

__all__ = [
    "CHIN",
    "LIP_INNER",
    "LIP_OUTER",
    "LOWER_FACE",
    "NOSE",
    "PUPILS",
    "STABLE",
    "FaceTracker",
    "frontal_frame",
    "lower_face_triangles",
    "require_mediapipe",
    "similarity_fit",
    "weighted_similarity_fit",
]

# The lower face: the 209 mesh points at or below the nose tip on a frontal portrait (scikit-image's
# ``astronaut``), plus the nose-base point 98 for symmetry: nose base, cheeks, lips, jaw line, chin.
LOWER_FACE = tuple(sorted({
    0, 1, 2, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 32, 37, 38, 39, 40, 41, 42, 43, 44, 57, 58, 60, 61, 62, 72,
    73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 83, 84, 85, 86, 87, 88, 89, 90, 91, 92, 94, 95, 96, 97, 99, 106, 125,
    132, 135, 136, 138, 140, 141, 146, 148, 149, 150, 152, 164, 165, 167, 169, 170, 171, 172, 175, 176, 178, 179,
    180, 181, 182, 183, 184, 185, 186, 191, 192, 194, 199, 200, 201, 202, 204, 206, 207, 208, 210, 211, 212, 213,
    214, 215, 216, 237, 238, 239, 240, 241, 242, 250, 262, 267, 268, 269, 270, 271, 272, 273, 274, 287, 288, 289,
    290, 291, 292, 302, 303, 304, 305, 306, 307, 308, 309, 310, 311, 312, 313, 314, 315, 316, 317, 318, 319, 320,
    321, 322, 324, 325, 326, 327, 328, 335, 354, 361, 364, 365, 367, 369, 370, 375, 376, 377, 378, 379, 391, 392,
    393, 394, 395, 396, 397, 400, 401, 402, 403, 404, 405, 406, 407, 408, 409, 410, 411, 415, 416, 418, 421, 422,
    423, 424, 425, 426, 427, 428, 430, 431, 432, 433, 434, 435, 436, 438, 439, 455, 457, 458, 459, 460, 461, 462,
    98}))
LIP_OUTER = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185)
"""Outer lip contour, in order around the mouth (from the image-left corner, lower lip first)."""
LIP_INNER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191)
"""Inner lip contour, in the same order."""
UPPER_LIP_MID, LOWER_LIP_MID = 13, 14
"""Inner-lip midpoints: their distance is the lip aperture."""
MOUTH_CORNERS = (61, 291)
CHIN = (152, 148, 176, 149, 377, 400, 378, 175, 199, 200, 171, 396, 208, 428, 32, 262, 140, 369)
CHIN_TIP = 152
NOSE = (1, 2, 4, 19, 94, 97, 98, 99, 326, 327, 328, 141, 370, 164, 167, 393, 240, 460, 75, 305, 79, 309, 238,
        458, 20, 250, 242, 462, 125, 354, 241, 461)
NOSE_TIP = 1
STABLE = (6, 168, 197, 195, 8, 9, 151, 10, 133, 362, 33, 263)
"""Landmarks that move little in speech: nose bridge, forehead, inner and outer eye corners."""
PUPILS = (468, 473)
EYE_INNER = (133, 362)
FOREHEAD = 10
EXTRA = "video"


def require_mediapipe():
    """Import mediapipe's FaceMesh solution, or say which extra to install."""
    os.environ.setdefault("GLOG_minloglevel", "2")  # mediapipe's C++ start-up chatter
    try:
        from mediapipe.python.solutions import face_mesh
    except ImportError:
        raise ParameterError("importing or tracking video needs MediaPipe FaceMesh: "
                             f"pip install 'vsynth[{EXTRA}]' (mediapipe==0.10.14)") from None
    return face_mesh


@lru_cache(maxsize=1)
def _tesselation_edges() -> frozenset:
    return frozenset(tuple(sorted(e)) for e in require_mediapipe().FACEMESH_TESSELATION)


def lower_face_triangles(subset=LOWER_FACE) -> np.ndarray:
    """Triangles [shape=(m, 3)] over ``subset`` (indices into it) from MediaPipe's tesselation.

    A triangle is any three subset points pairwise joined by tesselation edges.
    """
    edges = _tesselation_edges()
    pos = {v: i for i, v in enumerate(subset)}
    nbr: dict[int, set] = {v: set() for v in subset}
    for a, b in edges:
        if a in pos and b in pos:
            nbr[a].add(b)
            nbr[b].add(a)
    tris = set()
    for a in subset:
        for b in nbr[a]:
            if b <= a:
                continue
            for c in nbr[a] & nbr[b]:
                if c > b:
                    tris.add((pos[a], pos[b], pos[c]))
    return np.array(sorted(tris), np.int32).reshape(-1, 3)


class FaceTracker:
    """FaceMesh in tracking mode (``static_image_mode=False``) on a stream of RGB frames.

    ``process(rgb)`` returns the landmarks of every face found, [shape=(n_faces, 478, 3)] float64 in
    pixels, x right, y up, z towards the camera (so a larger ``y`` is higher in the picture).
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, *, static: bool = False, max_faces: int = 2, min_confidence: float = 0.5):
        fm = require_mediapipe()
        self._mesh = fm.FaceMesh(static_image_mode=static, refine_landmarks=True, max_num_faces=max_faces,
                                 min_detection_confidence=min_confidence, min_tracking_confidence=min_confidence)

    def process(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        with warnings.catch_warnings():  # protobuf deprecation noise inside mediapipe 0.10.14
            warnings.filterwarnings("ignore", message=".*GetPrototype.*")
            res = self._mesh.process(np.ascontiguousarray(rgb[..., :3]))
        faces = res.multi_face_landmarks or []
        out = np.empty((len(faces), 478, 3))
        for k, face in enumerate(faces):
            a = np.array([(p.x, p.y, p.z) for p in face.landmark])
            out[k, :, 0] = a[:, 0] * w
            out[k, :, 1] = -a[:, 1] * h
            out[k, :, 2] = -a[:, 2] * w
        return out

    def close(self) -> None:
        self._mesh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def similarity_fit(points: np.ndarray, ref: np.ndarray):
    """Per-frame similarity transforms (Umeyama) mapping ``points`` onto ``ref``.

    Parameters
    ----------
    points : np.ndarray [shape=(T, k, 3)]
    ref : np.ndarray [shape=(k, 3)]

    Returns
    -------
    scale : np.ndarray [shape=(T,)]
    R : np.ndarray [shape=(T, 3, 3)]
    t : np.ndarray [shape=(T, 3)]
        ``ref ~ scale * points @ R.T + t`` frame by frame.
    """
    P = np.asarray(points, np.float64)
    Q = np.asarray(ref, np.float64)
    mp_, mq = P.mean(1, keepdims=True), Q.mean(0)
    Pc, Qc = P - mp_, Q - mq
    H = np.einsum("tki,kj->tij", Pc, Qc)  # sum_k p q^T
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("tij,tjk->tik", U, Vt)))
    D = np.ones((len(P), 3))
    D[:, 2] = d
    R = np.einsum("tji,tj,tkj->tik", Vt, D, U)  # V diag(d) U^T
    var = (Pc ** 2).sum(axis=(1, 2))
    scale = (S * D).sum(1) / np.maximum(var, 1e-12)
    t = mq - scale[:, None] * np.einsum("tij,tj->ti", R, mp_[:, 0])
    return scale, R, t


def weighted_similarity_fit(points: np.ndarray, ref: np.ndarray, weights: np.ndarray, *, iterations: int = 6):
    """Per-frame similarity transforms mapping ``points`` onto ``ref``, each coordinate of each point
    weighted: the least-squares estimate when the points' x, y and z errors have different variances
    (weights their inverses).  Gauss-Newton from :func:`similarity_fit`'s solution, on the rotation
    vector, the log scale and the translation.

    Parameters
    ----------
    points : np.ndarray [shape=(T, k, 3)]
    ref : np.ndarray [shape=(k, 3)]
    weights : np.ndarray [shape=(k, 3)]
        Non-negative; equal weights give :func:`similarity_fit`'s result.

    Returns
    -------
    scale, R, t : as :func:`similarity_fit`.
    """
    from scipy.spatial.transform import Rotation

    P = np.asarray(points, np.float64)
    Q = np.asarray(ref, np.float64)
    W = np.asarray(weights, np.float64)
    scale, R, t = similarity_fit(P, Q)
    eye = np.broadcast_to(np.eye(3), P.shape + (3,))
    for _ in range(iterations):
        Y = scale[:, None, None] * np.einsum("tij,tkj->tki", R, P)
        r = Y + t[:, None] - Q
        # d(residual) / d(rotation vector, log scale, translation): -[Y]x, Y, I
        cross = np.zeros(P.shape + (3,))
        cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = Y[..., 2], -Y[..., 1], Y[..., 0]
        cross[..., 1, 0], cross[..., 2, 0], cross[..., 2, 1] = -Y[..., 2], Y[..., 1], -Y[..., 0]
        J = np.concatenate([cross, Y[..., None], eye], -1)
        A = np.einsum("tkdi,kd,tkdj->tij", J, W, J)
        b = -np.einsum("tkdi,kd,tkd->ti", J, W, r)
        step = np.linalg.solve(A, b[..., None])[..., 0]
        R = np.einsum("tij,tjk->tik", Rotation.from_rotvec(step[:, :3]).as_matrix(), R)
        scale = scale * np.exp(step[:, 3])
        t = t + step[:, 4:]
    return scale, R, t


def frontal_frame(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A rotation and origin that put a reference face (all 478 landmarks) upright and frontal.

    x runs from the image-left inner eye corner to the other, y from the nose tip up to the forehead
    (made orthogonal to x), z = x cross y (towards the camera); the origin is the nose tip.
    """
    x = ref[EYE_INNER[1]] - ref[EYE_INNER[0]]
    if x[0] < 0:
        x = -x
    x /= np.linalg.norm(x)
    y = ref[FOREHEAD] - ref[NOSE_TIP]
    y -= (y @ x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return np.stack([x, y, z]), ref[NOSE_TIP].copy()
