"""Unit selection by dynamic time warping (method §4, eq. 1).

``d[i, j] = ||x_i - y_j||`` and ``D[i, j] = min(D[i-1, j] + d, D[i, j-1] + d, D[i-1, j-1] + 2 d)``,
the symmetric step pattern.  The global cost ``D[n-1, m-1]`` is divided by ``n + m`` (the
pattern's path weight) so that units of different length compare fairly.  The kernels are
numba-compiled; all candidates of one phone are scored in one call.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

__all__ = ["dtw_cost", "dtw_path", "dtw_costs", "dtw_costs_direct", "dtw_costs_of", "dtw_costs_one_by_one",
           "candidate_frames", "CandidateFrames", "frame_index", "local_distances", "aligned_band", "aligned_ranges",
           "dtw_aligned_ranges", "dtw_aligned_frames",
           "dtw_aligned_frames_of"]


@numba.njit(cache=True, nogil=True)
def _dtw_matrix(x, y):  # pragma: no cover - compiled
    n, m = x.shape[0], y.shape[0]
    D = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(x.shape[1]):
                t = x[i, k] - y[j, k]
                s += t * t
            d = np.sqrt(s)
            if i == 0 and j == 0:
                D[i, j] = 2.0 * d
            else:
                best = np.inf
                if i > 0:
                    best = min(best, D[i - 1, j] + d)
                if j > 0:
                    best = min(best, D[i, j - 1] + d)
                if i > 0 and j > 0:
                    best = min(best, D[i - 1, j - 1] + 2.0 * d)
                D[i, j] = best
    return D


@numba.njit(cache=True, nogil=True)
def _dtw_costs(x, feats, starts, stops):  # pragma: no cover - compiled
    # serial on purpose: a numba parallel region leaves OpenMP threads spinning, which then slows
    # the BLAS/LAPACK calls of the later stages several-fold (measured in benchmarks/bench_synth.py)
    out = np.empty(starts.shape[0])
    n = x.shape[0]
    for c in range(starts.shape[0]):
        a, b = starts[c], stops[c]
        m = b - a
        prev = np.empty(m)
        cur = np.empty(m)
        for i in range(n):
            for j in range(m):
                s = 0.0
                for k in range(x.shape[1]):
                    t = x[i, k] - feats[a + j, k]
                    s += t * t
                d = np.sqrt(s)
                if i == 0 and j == 0:
                    cur[j] = 2.0 * d
                else:
                    best = np.inf
                    if i > 0:
                        best = min(best, prev[j] + d)
                    if j > 0:
                        best = min(best, cur[j - 1] + d)
                    if i > 0 and j > 0:
                        best = min(best, prev[j - 1] + 2.0 * d)
                    cur[j] = best
            prev, cur = cur, prev
        out[c] = prev[m - 1] / (n + m)
    return out


@numba.njit(cache=True, nogil=True)
def _dtw_costs_of_products(G, x, Y, x_sq, y_sq, ptr):  # pragma: no cover - compiled
    # G [n, M] = x @ Y.T: the target rows against the candidates' frames side by side, candidate c in
    # columns ptr[c]:ptr[c + 1].  Row by row: the local distances sqrt(|x|^2 + |y|^2 - 2 x.y) of the whole
    # row (near matches from the differences, see local_distances), then each candidate's step of the
    # recursion of _dtw_costs (the same additions and minima, in the same order)
    n, M = G.shape
    C = ptr.shape[0] - 1
    d = np.empty(M)
    prev = np.empty(M)
    cur = np.empty(M)
    for i in range(n):
        for j in range(M):
            d[j] = x_sq[i] + y_sq[j] - 2.0 * G[i, j]
        for j in range(M):
            if d[j] < 1e-6 * (x_sq[i] + y_sq[j]):
                s = 0.0
                for k in range(x.shape[1]):
                    t = x[i, k] - Y[j, k]
                    s += t * t
                d[j] = s
        for j in range(M):
            d[j] = np.sqrt(max(d[j], 0.0))
        for c in range(C):
            a, b = ptr[c], ptr[c + 1]
            if i == 0:
                cur[a] = 2.0 * d[a]
                for j in range(a + 1, b):
                    cur[j] = cur[j - 1] + d[j]
            else:
                cur[a] = prev[a] + d[a]
                for j in range(a + 1, b):
                    cur[j] = min(min(prev[j] + d[j], cur[j - 1] + d[j]), prev[j - 1] + 2.0 * d[j])
        prev, cur = cur, prev
    out = np.empty(C)
    for c in range(C):
        out[c] = prev[ptr[c + 1] - 1] / (n + ptr[c + 1] - ptr[c])
    return out


@numba.njit(cache=True, nogil=True)
def _dtw_costs_of_lanes(G, x, Y, x_sq, y_sq, perm, off, order, lengths):  # pragma: no cover - compiled
    # _dtw_costs_of_products with the recursion run on the candidates side by side: the cells of frame j of
    # every candidate at least j + 1 frames long are contiguous (lanes off[j]:off[j + 1], longest candidates
    # first; lane q is column perm[q] of G), so the step of frame j is one loop over candidates without a
    # dependency between its iterations (the vector units do several at a time), where frame by frame within
    # one candidate each cell waits for the one before.  Every distance and cell gets the same operations in
    # the same order as in _dtw_costs_of_products, so the costs are the same to the bit.
    n, M = G.shape
    J = off.shape[0] - 1
    C = order.shape[0]
    d = np.empty(M)
    dl = np.empty(M)
    prev = np.empty(M)
    cur = np.empty(M)
    for i in range(n):
        xi = x_sq[i]
        near = 0
        for j in range(M):  # one pass the vector units can do; near matches are rare
            v = xi + y_sq[j] - 2.0 * G[i, j]
            near += v < 1e-6 * (xi + y_sq[j])
            d[j] = np.sqrt(max(v, 0.0))
        if near:
            for j in range(M):
                if xi + y_sq[j] - 2.0 * G[i, j] < 1e-6 * (xi + y_sq[j]):
                    s = 0.0
                    for k in range(x.shape[1]):
                        t = x[i, k] - Y[j, k]
                        s += t * t
                    d[j] = np.sqrt(max(s, 0.0))
        for q in range(M):
            dl[q] = d[perm[q]]
        if i == 0:
            for q in range(off[0], off[1]):
                cur[q] = 2.0 * dl[q]
            for j in range(1, J):
                a, p = off[j], off[j - 1]
                for c in range(off[j + 1] - a):
                    cur[a + c] = cur[p + c] + dl[a + c]
        else:
            for q in range(off[0], off[1]):
                cur[q] = prev[q] + dl[q]
            for j in range(1, J):
                a, p = off[j], off[j - 1]
                for c in range(off[j + 1] - a):
                    e = dl[a + c]
                    cur[a + c] = min(min(prev[a + c] + e, cur[p + c] + e), prev[p + c] + 2.0 * e)
        prev, cur = cur, prev
    out = np.empty(C)
    for c in range(C):
        m = lengths[order[c]]
        out[order[c]] = prev[off[m - 1] + c] / (n + m)
    return out


class CandidateFrames(NamedTuple):
    """What :func:`dtw_costs_of` needs of candidates ``features[starts[c]:stops[c]]`` (:func:`candidate_frames`).

    Attributes
    ----------
    Y : np.ndarray [shape=(M, d)], float64
        Their frames side by side (candidate ``c`` in rows ``ptr[c]:ptr[c + 1]``).
    y_sq : np.ndarray [shape=(M,)]
        The frames' squared norms.
    ptr : np.ndarray [shape=(c + 1,)], int
        Where each candidate begins in ``Y``.
    perm, off, order : np.ndarray, int
        The recursion's layout: frame ``j`` of the candidates at least ``j + 1`` frames long, longest first
        (``order``), is in lanes ``off[j]:off[j + 1]``; lane ``q`` holds row ``perm[q]`` of ``Y``.
    lengths : np.ndarray [shape=(c,)], int
    """

    Y: np.ndarray
    y_sq: np.ndarray
    ptr: np.ndarray
    perm: np.ndarray
    off: np.ndarray
    order: np.ndarray
    lengths: np.ndarray


def frame_index(starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frames of candidates ``starts[c]:stops[c]`` side by side [shape=(M,)] and where each one
    begins in that list [shape=(c + 1,)]."""
    starts, stops = np.asarray(starts, np.int64), np.asarray(stops, np.int64)
    lengths = stops - starts
    ptr = np.zeros(len(starts) + 1, np.int64)
    np.cumsum(lengths, out=ptr[1:])
    idx = np.repeat(starts - ptr[:-1], lengths) + np.arange(ptr[-1], dtype=np.int64)
    return idx, ptr


def local_distances(x: np.ndarray, y: np.ndarray, y_sq: np.ndarray | None = None) -> np.ndarray:
    """``||x_i - y_j||`` [shape=(n, M)], float64, by one matrix product (``y_sq``: the rows' squared
    norms, when precomputed).

    The product's rounding error in a squared distance is of the order of ``1e-16 (|x|^2 + |y|^2)``;
    where the squared distance is below ``1e-6 (|x|^2 + |y|^2)`` (near matches, whose square root that
    error would dominate) it is computed again from the differences, so every distance is within a
    relative ``1e-9`` of the direct one and an exact match is exactly 0.
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    y_sq = np.einsum("ij,ij->i", y, y) if y_sq is None else y_sq
    x_sq = np.einsum("ij,ij->i", x, x)
    d = x @ y.T
    d *= -2.0
    d += x_sq[:, None]
    d += y_sq[None, :]
    if d.size and d.min() < 1e-6 * (x_sq.max() + y_sq.max()):  # else no entry can be a near match
        i, j = np.nonzero(d < 1e-6 * (x_sq[:, None] + y_sq[None, :]))
        if len(i):
            t = x[i] - y[j]
            d[i, j] = np.einsum("ij,ij->i", t, t)
    np.maximum(d, 0.0, out=d)
    return np.sqrt(d, out=d)


def candidate_frames(features: np.ndarray, starts: np.ndarray, stops: np.ndarray, *,
                     squared_norms: np.ndarray | None = None) -> CandidateFrames:
    """What :func:`dtw_costs_of` needs of candidates ``features[starts[c]:stops[c]]`` (each at least one frame):
    their frames side by side, the frames' squared norms and the recursion's layout (synthesis keeps them per
    phone: :func:`vsynth.synthesis.prepare.Prepared.candidates`)."""
    idx, ptr = frame_index(starts, stops)
    lengths = np.diff(ptr)
    if (lengths < 1).any():
        raise ValueError("every DTW candidate needs at least one frame")
    Y = np.asarray(features, np.float64)[idx]
    y_sq = np.einsum("ij,ij->i", Y, Y) if squared_norms is None else np.asarray(squared_norms, np.float64)[idx]
    order = np.argsort(-lengths, kind="stable")
    J = int(lengths.max(initial=0))
    counts = (lengths[order][None, :] > np.arange(J)[:, None]).sum(1)   # candidates with a frame j
    off = np.zeros(J + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    perm = np.concatenate([ptr[order[:k]] + j for j, k in enumerate(counts)]) if J else np.zeros(0, np.int64)
    return CandidateFrames(Y, y_sq, ptr, perm.astype(np.int64), off, order.astype(np.int64), lengths)


def dtw_costs_of(x: np.ndarray, frames: CandidateFrames) -> np.ndarray:
    """:func:`dtw_costs` of ``x`` against :func:`candidate_frames`."""
    if len(frames.ptr) <= 1:
        return np.zeros(0)
    x = np.ascontiguousarray(x, np.float64)
    return _dtw_costs_of_lanes(x @ frames.Y.T, x, frames.Y, np.einsum("ij,ij->i", x, x), frames.y_sq, frames.perm,
                               frames.off, frames.order, frames.lengths)


def dtw_costs_one_by_one(x: np.ndarray, frames: CandidateFrames) -> np.ndarray:
    """:func:`dtw_costs_of` with the recursion run candidate by candidate, frame by frame (the reference for
    its side-by-side layout: the same costs to the bit)."""
    if len(frames.ptr) <= 1:
        return np.zeros(0)
    x = np.ascontiguousarray(x, np.float64)
    return _dtw_costs_of_products(x @ frames.Y.T, x, frames.Y, np.einsum("ij,ij->i", x, x), frames.y_sq,
                                  frames.ptr)


def dtw_costs(x: np.ndarray, features: np.ndarray, starts: np.ndarray, stops: np.ndarray, *,
              squared_norms: np.ndarray | None = None) -> np.ndarray:
    """Normalised DTW cost of ``x`` against many candidates.

    The local distances of all candidates come from one matrix product, as in :func:`local_distances`
    (formed row by row in the compiled recursion); :func:`dtw_costs_direct` is the same recursion
    computing each distance from the differences (the reference; the costs agree to a relative ``1e-9``).

    Parameters
    ----------
    x : np.ndarray [shape=(n, d)]
        Target segment features.
    features : np.ndarray [shape=(F, d)]
        Feature matrix the candidates index into.
    starts, stops : np.ndarray [shape=(c,)], int
        Candidate ``c`` is ``features[starts[c]:stops[c]]``.
    squared_norms : np.ndarray [shape=(F,)], optional
        ``(features ** 2).sum(1)``, when the caller keeps it.

    Returns
    -------
    np.ndarray [shape=(c,)]
        ``D[n-1, m-1] / (n + m)`` for each candidate.
    """
    return dtw_costs_of(x, candidate_frames(features, starts, stops, squared_norms=squared_norms))


def dtw_costs_direct(x: np.ndarray, features: np.ndarray, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """:func:`dtw_costs` with every local distance computed from the differences (the reference)."""
    return _dtw_costs(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(features, np.float64),
                      np.asarray(starts, np.int64), np.asarray(stops, np.int64))


def dtw_cost(x: np.ndarray, y: np.ndarray) -> float:
    """Normalised DTW cost between two sequences [shape=(n, d)] and [shape=(m, d)]."""
    return float(_dtw_matrix(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(y, np.float64))[-1, -1]
                 / (len(x) + len(y)))


@numba.njit(cache=True, nogil=True)
def _backtrack(D, x, y):  # pragma: no cover - compiled
    i, j = D.shape[0] - 1, D.shape[1] - 1
    out = np.empty((D.shape[0] + D.shape[1], 2), np.int64)
    n = 0
    out[n, 0], out[n, 1] = i, j
    n += 1
    while i > 0 or j > 0:
        s = 0.0
        for k in range(x.shape[1]):
            t = x[i, k] - y[j, k]
            s += t * t
        d = np.sqrt(s)
        best, bi, bj = np.inf, i, j
        if i > 0 and j > 0 and D[i - 1, j - 1] + d < best:  # the diagonal step costs 2d, the others d
            best, bi, bj = D[i - 1, j - 1] + d, i - 1, j - 1
        if i > 0 and D[i - 1, j] < best:
            best, bi, bj = D[i - 1, j], i - 1, j
        if j > 0 and D[i, j - 1] < best:
            best, bi, bj = D[i, j - 1], i, j - 1
        i, j = bi, bj
        out[n, 0], out[n, 1] = i, j
        n += 1
    return out[:n][::-1].copy()


def dtw_path(x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Normalised cost and the optimal alignment path [shape=(p, 2)] of (i, j) pairs, from (0, 0)."""
    x = np.ascontiguousarray(x, np.float64)
    y = np.ascontiguousarray(y, np.float64)
    D = _dtw_matrix(x, y)
    return float(D[-1, -1] / (len(x) + len(y))), _backtrack(D, x, y)


@numba.njit(cache=True, nogil=True)
def _aligned_ranges(x, y, tolerance):  # pragma: no cover - compiled
    path = _backtrack(_dtw_matrix(x, y), x, y)
    n, m = x.shape[0], y.shape[0]
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    for p in range(path.shape[0] - 1, -1, -1):  # backwards: a row's smallest column is written last
        lo[path[p, 0]] = path[p, 1]
    for p in range(path.shape[0]):
        hi[path[p, 0]] = path[p, 1]
    for i in range(n):
        lo[i] = max(lo[i] - tolerance, 0)
        hi[i] = min(hi[i] + tolerance, m - 1)
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _aligned_ranges_many(x, feats, starts, stops, tolerance):  # pragma: no cover - compiled
    lo = np.empty((starts.shape[0], x.shape[0]), np.int64)
    hi = np.empty((starts.shape[0], x.shape[0]), np.int64)
    for c in range(starts.shape[0]):
        a, b = _aligned_ranges(x, feats[starts[c]:stops[c]], tolerance)
        lo[c] = a + starts[c]
        hi[c] = b + starts[c]
    return lo, hi


def dtw_aligned_ranges(x: np.ndarray, y: np.ndarray, tolerance: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`aligned_ranges` of the DTW path of ``x`` against ``y`` (:func:`dtw_path`), in one compiled call."""
    return _aligned_ranges(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(y, np.float64),
                           int(tolerance))


@numba.njit(cache=True, nogil=True)
def _aligned_ranges_pairs(x, rows, feats, starts, stops, tolerance):  # pragma: no cover - compiled
    # pair p: target rows rows[p, 0]:rows[p, 1] of x against feats[starts[p]:stops[p]], the rows' first and last
    # frames one after the other (pair p's from ptr[p])
    P = starts.shape[0]
    ptr = np.zeros(P + 1, np.int64)
    for p in range(P):
        ptr[p + 1] = ptr[p] + rows[p, 1] - rows[p, 0]
    lo = np.empty(ptr[P], np.int64)
    hi = np.empty(ptr[P], np.int64)
    for p in range(P):
        a, b = _aligned_ranges(x[rows[p, 0]:rows[p, 1]], feats[starts[p]:stops[p]], tolerance)
        for r in range(a.shape[0]):
            lo[ptr[p] + r] = a[r] + starts[p]
            hi[ptr[p] + r] = b[r] + starts[p]
    return lo, hi, ptr


def dtw_aligned_frames_of(x: np.ndarray, rows: np.ndarray, features: np.ndarray, starts: np.ndarray,
                          stops: np.ndarray, tolerance: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`dtw_aligned_frames` of many (target rows, candidate) pairs in one compiled call: pair ``p`` aligns
    ``x[rows[p, 0]:rows[p, 1]]`` with ``features[starts[p]:stops[p]]``; its first and last frames [shape=(n_p,)]
    each."""
    rows = np.asarray(rows, np.int64).reshape(-1, 2)
    lo, hi, ptr = _aligned_ranges_pairs(np.ascontiguousarray(x, np.float64), rows,
                                        np.ascontiguousarray(features, np.float64), np.asarray(starts, np.int64),
                                        np.asarray(stops, np.int64), int(tolerance))
    return [(lo[a:b], hi[a:b]) for a, b in zip(ptr[:-1], ptr[1:])]


def dtw_aligned_frames(x: np.ndarray, features: np.ndarray, starts: np.ndarray, stops: np.ndarray,
                       tolerance: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dtw_aligned_ranges` of ``x`` against each candidate ``features[starts[c]:stops[c]]``, as frame
    numbers of ``features``: first and last [shape=(c, n)], inclusive (one compiled call)."""
    return _aligned_ranges_many(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(features, np.float64),
                                np.asarray(starts, np.int64), np.asarray(stops, np.int64), int(tolerance))


def aligned_ranges(path: np.ndarray, n_rows: int, n_cols: int, tolerance: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`aligned_band` as a run of columns per row: the first and last column [shape=(n_rows,)]
    (inclusive) of each target row's band.  ``path`` is a DTW path (monotone, every row on it)."""
    rows = path[:, 0]
    first = np.searchsorted(rows, np.arange(n_rows), side="left")
    last = np.searchsorted(rows, np.arange(n_rows), side="right") - 1
    lo = np.maximum(path[first, 1] - tolerance, 0)
    hi = np.minimum(path[last, 1] + tolerance, n_cols - 1)
    return lo, hi


def aligned_band(path: np.ndarray, n_rows: int, n_cols: int, tolerance: int) -> np.ndarray:
    """Boolean mask [shape=(n_rows, n_cols)]: for each target row, the example columns the DTW
    path aligns to it, widened by ``tolerance`` frames on either side."""
    lo = np.full(n_rows, n_cols, np.int64)
    hi = np.full(n_rows, -1, np.int64)
    np.minimum.at(lo, path[:, 0], path[:, 1])
    np.maximum.at(hi, path[:, 0], path[:, 1])
    cols = np.arange(n_cols)[None, :]
    return (cols >= (lo - tolerance)[:, None]) & (cols <= (hi + tolerance)[:, None])
