"""k-means for the state model (method §4) in small steps, with a cancel check between them.

scikit-learn's ``KMeans.fit`` runs a whole restart - the k-means++ seeding and every Lloyd
iteration - in one call (0.7-1.4 s for 29,000 frames and 200 states), so a cancel in the states
step of a build waited for it.  :func:`kmeans_restarts` runs the same computation in its pieces and
calls :func:`vsynth.jobs.checkpoint` after every seeded centre and every Lloyd iteration: one piece
is at most ``n_frames x n_states x n_dims`` multiply-adds (12 ms at paper scale).

The pieces are scikit-learn's own: its compiled Lloyd iteration and inertia, the k-means++ loop of
``sklearn.cluster._kmeans._kmeans_plusplus`` (BSD-3-Clause, copied step for step so the random draws
are the same), its tolerance, centring and thread counts.  So the fitted clustering is the one
``KMeans(n_clusters, n_init=n_init, random_state=random_state, max_iter=max_iter).fit(X)`` gives,
centres to the last bit (``tests/engine/test_kmeans_steps.py``).  The compiled iteration is a private
name of scikit-learn; should a release move it, :data:`STEPPED` is False and each restart is one
``KMeans`` call again (same result, coarser cancel), and that test fails to say so.
"""

from __future__ import annotations

import numpy as np

from vsynth.jobs import checkpoint
from vsynth.threads import one_blas_thread

__all__ = ["kmeans_restarts", "KMeansFit", "STEPPED", "preload"]

# scikit-learn's compiled pieces of one restart (private names, checked by the tests), set by _load_pieces
_inertia_dense = lloyd_iter_chunked_dense = _euclidean_distances = _openmp_effective_n_threads = None
STEPPED: bool | None = None  # whether scikit-learn has them all; None until the first k-means


def _load_pieces() -> bool:
    """Import scikit-learn's pieces into this module on first use; returns :data:`STEPPED`.

    Not at import: ``sklearn.cluster`` brings ``scipy.stats`` and takes 1.7-1.9 s to import, which every
    process that loads a model only to synthesise (``vsynth synth``, live mode, a Dask worker's first row)
    paid through ``vsynth.model``.  (A test that stands in for a piece calls this first.)"""
    global STEPPED, _inertia_dense, lloyd_iter_chunked_dense, _euclidean_distances, _openmp_effective_n_threads
    if STEPPED is None:
        try:
            from sklearn.cluster._k_means_common import _inertia_dense
            from sklearn.cluster._k_means_lloyd import lloyd_iter_chunked_dense
            from sklearn.metrics.pairwise import _euclidean_distances
            from sklearn.utils._openmp_helpers import _openmp_effective_n_threads
        except ImportError:  # pragma: no cover - a scikit-learn that moved them
            STEPPED = False
        else:
            STEPPED = True
    return STEPPED


def preload() -> None:
    """Start importing scikit-learn's pieces on a thread of its own, so that a build pays for the import while it
    reads and multiplies frames (most of which happens outside the GIL) rather than at its first k-means; the
    k-means waits for it, if it is still running, on Python's import lock."""
    import threading

    if STEPPED is None:
        threading.Thread(target=_load_pieces, name="vsynth-import-sklearn", daemon=True).start()


class KMeansFit:
    """The fitted clustering: ``labels_``, ``cluster_centers_``, ``inertia_``, ``n_iter_`` (as ``KMeans``)."""

    def __init__(self, labels, centers, inertia, n_iter):
        self.labels_, self.cluster_centers_, self.inertia_, self.n_iter_ = labels, centers, inertia, n_iter


def kmeans_restarts(X: np.ndarray, n_clusters: int, *, n_init: int, random_state, max_iter: int = 300,
                    tol: float = 1e-4):
    """scikit-learn's ``KMeans(n_clusters, n_init=n_init, random_state=random_state, max_iter=max_iter,
    tol=tol).fit(X)`` (k-means++ seeding, Lloyd iterations), with a :func:`~vsynth.jobs.checkpoint`
    after every seeded centre and every iteration.  Returns the best restart (a :class:`KMeansFit`,
    or the ``KMeans`` itself when :data:`STEPPED` is False), chosen by scikit-learn's rule."""
    rng = random_state if isinstance(random_state, np.random.RandomState) else np.random.RandomState(random_state)
    if not _load_pieces():  # pragma: no cover
        return _restarts_whole(X, n_clusters, n_init, rng, max_iter, tol)
    from sklearn.utils.extmath import row_norms

    X = np.array(X, dtype=np.float64, order="C")  # KMeans's own copy, centred in place as it does
    tol_abs = float(np.mean(np.var(X, axis=0)) * tol) if tol else 0.0
    X_mean = X.mean(axis=0)
    X -= X_mean
    weights = np.ones(len(X), dtype=X.dtype)
    norms = row_norms(X, squared=True)
    n_threads = _openmp_effective_n_threads()
    best = None
    for _ in range(n_init):
        checkpoint()
        centres = _seed(X, n_clusters, norms, weights, rng)
        # KMeans runs the iterations with BLAS on one thread (nested parallelism): so do we, through the
        # process-wide counted limit (plain nested limits from several threads undo each other)
        with one_blas_thread():
            fit = _lloyd(X, weights, centres, max_iter, tol_abs, n_threads)
        if best is None or (fit.inertia_ < best.inertia_ and not _same_clustering(fit.labels_, best.labels_)):
            best = fit
    best.cluster_centers_ += X_mean
    return best


def _seed(X, n_clusters, norms, weights, rng):
    """k-means++ with 2 + log(k) local trials: ``_kmeans_plusplus`` of scikit-learn, a check per centre."""
    n = len(X)
    centres = np.empty((n_clusters, X.shape[1]), dtype=X.dtype)
    trials = 2 + int(np.log(n_clusters))
    first = rng.choice(n, p=weights / weights.sum())
    centres[0] = X[first]
    closest = _euclidean_distances(centres[0, np.newaxis], X, Y_norm_squared=norms, squared=True)
    potential = closest @ weights
    for c in range(1, n_clusters):
        checkpoint()
        draws = rng.uniform(size=trials) * potential
        ids = np.searchsorted(np.cumsum(weights * closest), draws)
        np.clip(ids, None, closest.size - 1, out=ids)  # rounding can put a draw past the end
        dist = _euclidean_distances(X[ids], X, Y_norm_squared=norms, squared=True)
        np.minimum(closest, dist, out=dist)
        pots = dist @ weights.reshape(-1, 1)
        b = np.argmin(pots)
        potential, closest = pots[b], dist[b]
        centres[c] = X[ids[b]]
    return centres


def _lloyd(X, weights, centres, max_iter, tol, n_threads) -> KMeansFit:
    """Lloyd iterations from ``centres``: ``_kmeans_single_lloyd`` of scikit-learn, a check per iteration."""
    k = len(centres)
    new = np.zeros_like(centres)
    labels = np.full(len(X), -1, dtype=np.int32)
    old = labels.copy()
    in_cluster = np.zeros(k, dtype=X.dtype)
    shift = np.zeros(k, dtype=X.dtype)
    strict, n_iter = False, 0
    while n_iter < max_iter:
        n_iter += 1
        checkpoint()
        lloyd_iter_chunked_dense(X, weights, centres, new, in_cluster, labels, shift, n_threads)
        centres, new = new, centres
        if np.array_equal(labels, old):
            strict = True
            break
        if (shift ** 2).sum() <= tol:
            break
        old[:] = labels
    if not strict:  # the labels of the final centres
        checkpoint()
        lloyd_iter_chunked_dense(X, weights, centres, centres, in_cluster, labels, shift, n_threads,
                                 update_centers=False)
    return KMeansFit(labels, centres, float(_inertia_dense(X, weights, centres, labels, n_threads)), n_iter)


def _restarts_whole(X, n_clusters, n_init, rng, max_iter, tol):  # pragma: no cover - see STEPPED
    from sklearn.cluster import KMeans

    best = None
    for _ in range(n_init):
        checkpoint()
        km = KMeans(n_clusters=n_clusters, n_init=1, random_state=rng, max_iter=max_iter, tol=tol).fit(X)
        if best is None or (km.inertia_ < best.inertia_ and not _same_clustering(km.labels_, best.labels_)):
            best = km
    return best


def _same_clustering(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether every cluster of ``a`` is within one cluster of ``b`` (scikit-learn's test)."""
    pairs = np.unique(np.stack([a, b], 1), axis=0)
    return len(pairs) == len(np.unique(pairs[:, 0]))
