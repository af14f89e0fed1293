"""Steadying a talking-face video before its landmarks are read: the first of the video importer's two
tracking passes (see :mod:`.video`).

FaceMesh's landmarks of a still face depend on where, how large and how turned the face is in the
picture: a head that moves leaves a non-rigid error in them that no rigid pose fit removes, and that
reaches the upper lip.  So each video is tracked twice.  The first pass keeps only the image positions
of :data:`.facemesh.STABLE` (nose bridge, forehead, eye corners), on about :data:`FIRST_PASS_HZ` frames
a second; from them, a similarity in the image plane (turn, scale, shift) per frame maps the face onto
its mean position over the video, interpolated between the frames tracked and smoothed along time
(Savitzky-Golay, order 2, :data:`SMOOTH_S`).  The second pass tracks each frame warped by its similarity
(bicubic), so FaceMesh sees an upright face that keeps still; the pose fit then removes what is left
(turns out of the image plane, the smoothing's residue).
"""

from __future__ import annotations

import numpy as np

from vsynth.corpus.importers import facemesh as fmesh

__all__ = ["FIRST_PASS_HZ", "SMOOTH_S", "UNSEEN", "first_pass_step", "image_similarities", "stable_points",
           "steady_frame"]

SMOOTH_S = 0.6
"""Savitzky-Golay window of the per-frame similarities, in seconds."""
FIRST_PASS_HZ = 12.5
"""The first pass tracks frames at about this rate (every 2nd at 25 or 30 fps); the rest are interpolated."""
UNSEEN = np.full((len(fmesh.STABLE), 2), np.nan)
""":func:`stable_points` of a frame the first pass skips."""


def first_pass_step(rate: float) -> int:
    """Track every ``step``-th frame in the first pass (:data:`FIRST_PASS_HZ`)."""
    return max(1, int(rate // FIRST_PASS_HZ))


def image_similarities(points: np.ndarray, rate: float, smooth_s: float = SMOOTH_S) -> np.ndarray:
    """Per-frame similarities in the image plane taking each frame's face onto the mean face.

    Parameters
    ----------
    points : np.ndarray [shape=(T, k, 2)]
        Image positions (pixels, x right, y down) of the same landmarks in every frame; NaN where the
        face was lost.
    rate : float
        Frames per second.

    Returns
    -------
    np.ndarray [shape=(T, 4)]
        ``(a, b, tx, ty)`` per frame: a point ``p`` of frame ``t`` goes to ``[[a, -b], [b, a]] p + (tx, ty)``.
        Frames without a face take the similarity interpolated from their neighbours (the identity when
        no frame has a face).
    """
    P = np.asarray(points, np.float64)
    T = len(P)
    ok = np.isfinite(P).all(axis=(1, 2))
    out = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    if not ok.any():
        return out
    Q = P[ok].mean(0)
    mp, mq = P[ok].mean(1, keepdims=True), Q.mean(0)
    Pc, Qc = P[ok] - mp, Q - mq
    norm = (Pc ** 2).sum((1, 2))
    a = (Pc * Qc).sum((1, 2)) / norm
    b = (Pc[..., 0] * Qc[:, 1] - Pc[..., 1] * Qc[:, 0]).sum(1) / norm
    t = mq - np.stack([a * mp[:, 0, 0] - b * mp[:, 0, 1], b * mp[:, 0, 0] + a * mp[:, 0, 1]], 1)
    sim = np.column_stack([a, b, t])
    frames = np.arange(T)
    for j in range(4):
        out[:, j] = np.interp(frames, frames[ok], sim[:, j])
    win = max(5, int(round(smooth_s * rate)) // 2 * 2 + 1)
    if win > T:
        win = T if T % 2 else T - 1
    if smooth_s > 0 and win >= 5:
        from scipy.signal import savgol_filter

        out = savgol_filter(out, win, 2, axis=0, mode="interp")
    return out


def steady_frame(rgb: np.ndarray, sim: np.ndarray) -> np.ndarray:
    """An RGB frame warped by one of :func:`image_similarities`' similarities (bicubic, same size).

    OpenCV's warp (``opencv-contrib-python`` comes with mediapipe): PIL's takes as long as FaceMesh."""
    import cv2

    a, b, tx, ty = (float(v) for v in sim)
    h, w = rgb.shape[:2]
    rgb = np.ascontiguousarray(rgb[..., :3])
    # what the warp brings in from outside the picture takes the colour of its edge, not a hard black border
    edge = np.concatenate([rgb[0], rgb[-1], rgb[:, 0], rgb[:, -1]]).mean(0)
    return cv2.warpAffine(rgb, np.array([[a, -b, tx], [b, a, ty]]), (w, h), flags=cv2.INTER_CUBIC,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=tuple(float(v) for v in edge))


def stable_points(faces: np.ndarray) -> np.ndarray:
    """The image positions (pixels, y down) [shape=(k, 2)] of the face's :data:`.facemesh.STABLE` landmarks,
    from :meth:`.facemesh.FaceTracker.process`'s faces (y up); NaN unless there is exactly one face (a frame
    with several is steadied like its neighbours, and the second pass reports it)."""
    if len(faces) != 1:
        return np.full((len(fmesh.STABLE), 2), np.nan)
    p = faces[0][list(fmesh.STABLE), :2].copy()
    p[:, 1] = -p[:, 1]
    return p
