"""Shape PCA of all frames (method §3): position parameters and the scree.

Three solvers: ``em`` (the EM algorithm for PCA of Roweis 1998, as in the original work),
``randomized`` (the Halko et al. range finder over chunked products) and ``full`` (exact SVD via
scikit-learn, small data only).  Large
corpora are fitted on an evenly spread sample of frames and projected in chunks, so the frames
can stay memory-mapped.
"""

from __future__ import annotations

import numba
import numpy as np

from vsynth.errors import ParameterError
from vsynth.io.rows import evenly_spread, row_blocks
from vsynth.jobs import checkpoint

__all__ = ["CHUNK_WORK", "chunk_rows", "chunked_lstsq", "chunked_matmul", "column_sums", "ShapePCA", "em_pca",
           "randomized_pca", "sketch_matrix", "sketch_width"]

_SOLVERS = ("em", "randomized", "full")

CHUNK_VALUES = 2 ** 21
"""Values in one chunk of an element-wise pass over the frames (the mean, the total variance)."""

CHUNK_WORK = 2 ** 31
"""Multiply-adds in one chunk of a long product: a build checks for a cancel between chunks, and one
chunk of this size takes about 0.1-0.25 s on one core of this machine (docs/benchmarks.md)."""


def chunk_rows(work_per_row: float, *, at_most: int = 8192) -> int:
    """Rows per chunk of a row-blocked product costing ``work_per_row`` multiply-adds a row."""
    return int(max(16, min(at_most, CHUNK_WORK // max(int(work_per_row), 1))))


def _as_matrix(frames) -> np.ndarray:
    """(n, V, 3) or (n, D) -> (n, D) view without copying a memmap."""
    return frames.reshape(len(frames), -1)


@numba.njit(cache=True, nogil=True)
def _add_columns(X, acc):  # pragma: no cover - compiled
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            acc[j] += np.float64(X[i, j])


def column_sums(X: np.ndarray) -> np.ndarray:
    """``X.sum(0, dtype=np.float64)`` [shape=(d,)] of a float32 block in one compiled pass, row after row as
    numpy adds them (the same sums to the bit), without numpy's float64 casting buffers."""
    acc = np.zeros(X.shape[1])
    _add_columns(np.ascontiguousarray(X, np.float32), acc)
    return acc


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"})
def _centred_sum_of_squares(X, mean):  # pragma: no cover - compiled
    # sum((X - mean) ** 2) in float64 in one pass, without float64 copies of X ("reassoc": the sum may
    # use the vector units; it is the same sum to float64 rounding)
    s = 0.0
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            t = np.float64(X[i, j]) - mean[j]
            s += t * t
    return s


def em_pca(X: np.ndarray, n_components: int, *, mean: np.ndarray, max_iter: int = 100, tol: float = 1e-5,
           random_state: int | None = 0) -> tuple[np.ndarray, int]:
    """Principal subspace of ``X - mean`` by the EM algorithm for PCA (Roweis 1998).

    Alternates ``Z = (C^T C)^-1 C^T Xc`` (E-step) and ``C = Xc Z^T (Z Z^T)^-1`` (M-step) until
    the subspace stops moving.  ``Xc`` is never formed: products are taken with ``X`` and
    corrected by the mean, so a memory-mapped ``X`` is read, not copied.

    Returns
    -------
    basis : np.ndarray [shape=(n_components, D)]
        Orthonormal rows spanning the principal subspace (not yet ordered).
    n_iter : int
    """
    rng = np.random.default_rng(random_state)
    n, d = X.shape
    C = rng.standard_normal((d, n_components)).astype(np.float64)
    mu = mean.astype(np.float64)
    prev = None
    it = 0  # iterations run, returned
    for step in range(1, max_iter + 1):
        it = step
        # E-step: latent coordinates of every frame
        CtC_inv = np.linalg.inv(C.T @ C)
        XC = chunked_matmul(X, C.astype(np.float32)) - (mu @ C)[None, :]       # (n, k) = Xc C
        Z = XC @ CtC_inv                                                        # (n, k)
        # M-step: new basis
        XtZ = _chunked_tmatmul(X, Z.astype(np.float32)) - np.outer(mu, Z.sum(0))  # (d, k) = Xc^T Z
        C = XtZ @ np.linalg.inv(Z.T @ Z)
        Q, _ = np.linalg.qr(C)
        if prev is not None:
            # principal angles between successive subspaces
            s = np.linalg.svd(prev.T @ Q, compute_uv=False)
            if 1.0 - s.min() < tol:
                break
        prev = Q
    Q, _ = np.linalg.qr(C)
    return Q.T, it


def chunked_lstsq(A: np.ndarray, B: np.ndarray, *, block: int = 2048, groups: int = 2) -> np.ndarray:
    """The minimum-norm least-squares solution of ``A X = B`` [shape=(n, m) and (n, k)] -> [shape=(m, k)],
    float64, with ``A`` read in row blocks: a QR factor ``R`` and ``Q' B`` are updated block by block
    (a cancel check between rounds of blocks), then ``R X = Q' B`` is solved as ``numpy.linalg.lstsq`` would
    solve the whole system (the same solution: ``|A X - B|`` and ``|R X - Q' B|`` differ by a constant).

    The blocks are dealt to ``groups`` independent factorisations (block ``i`` to group ``i % groups``), run
    on :func:`vsynth.threads.parallel_map`'s threads with BLAS on one thread (LAPACK's QR gains nothing from
    a second BLAS thread at this size, two factorisations at once take half the time), and their factors are
    stacked and factorised once more (a tall-skinny QR tree): the result does not depend on the number of
    threads."""
    import scipy.linalg as sl

    from vsynth.threads import one_blas_thread, parallel_map

    m, k = A.shape[1], B.shape[1]
    parts = [[np.zeros((0, m)), np.zeros((0, k))] for _ in range(max(1, groups))]

    def update(part, a):
        R, QtB = part
        stacked = np.vstack([R, np.asarray(A[a:a + block], np.float64)])
        rhs = np.vstack([QtB, np.asarray(B[a:a + block], np.float64)])
        # Q' rhs without forming Q (LAPACK ormqr): half the work of qr(mode="economic") and Q.T @ rhs
        BtQ, part[0] = sl.qr_multiply(stacked, rhs.T, mode="right", overwrite_a=True)
        part[1] = BtQ.T

    starts = list(range(0, len(A), block))
    G = len(parts)
    with one_blas_thread():
        for r in range(0, len(starts), G):
            checkpoint()
            parallel_map(lambda g, r=r: update(parts[g], starts[r + g]), range(min(G, len(starts) - r)))
        used = [p for p in parts if len(p[0])]
        if len(used) > 1:
            checkpoint()
            R, QtB = np.vstack([p[0] for p in used]), np.vstack([p[1] for p in used])
            BtQ, R = sl.qr_multiply(R, QtB.T, mode="right", overwrite_a=True)
            QtB = BtQ.T
        else:
            R, QtB = used[0] if used else (np.zeros((0, m)), np.zeros((0, k)))
    checkpoint()
    X, *_ = np.linalg.lstsq(R, QtB, rcond=np.finfo(np.float64).eps * max(A.shape))
    return X


def chunked_matmul(X, B, chunk: int | None = None) -> np.ndarray:
    """``X @ B`` [shape=(n, k)], float64, in row chunks of ``X`` (a cancel check between chunks)."""
    chunk = chunk or chunk_rows(X.shape[1] * B.shape[1])
    out = np.empty((len(X), B.shape[1]), dtype=np.float64)
    for a, block in row_blocks(X, chunk):
        out[a:a + chunk] = block.astype(np.float32, copy=False) @ B
    return out


def _chunked_tmatmul(X, Z, chunk: int | None = None) -> np.ndarray:
    chunk = chunk or chunk_rows(X.shape[1] * Z.shape[1])
    out = np.zeros((X.shape[1], Z.shape[1]), dtype=np.float64)
    for a, block in row_blocks(X, chunk):
        out += block.astype(np.float32, copy=False).T @ Z[a:a + chunk]
    return out


def sketch_matrix(d: int, width: int, random_state: int | None = 0) -> np.ndarray:
    """The range finder's Gaussian test matrix [shape=(d, width)], float32, as :func:`randomized_pca` draws it
    (so a caller can form ``X @ omega`` while it forms ``X``, and pass it as ``sketch``)."""
    return np.random.default_rng(random_state).standard_normal((d, width)).astype(np.float32)


def sketch_width(shape: tuple[int, int], k: int, n_oversamples: int = 10) -> int:
    """Columns of :func:`randomized_pca`'s test matrix for ``k`` components of an ``shape`` matrix."""
    return min(k + n_oversamples, shape[0], shape[1])


def randomized_pca(X, mean: np.ndarray, k: int, *, n_oversamples: int = 10, n_iter: int = 3,
                   random_state: int | None = 0, matmul=None, tmatmul=None,
                   sketch: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` principal axes of ``X - mean`` by the randomized range finder (Halko et al. 2011).

    The same algorithm as scikit-learn's randomized PCA, written over chunked products with the
    un-centred (possibly memory-mapped) ``X``, so the data is never copied or centred in memory, and
    with LAPACK calls that release the GIL (an app running a build in a worker thread stays
    responsive).  The products are float32 (``X``'s precision; the QR steps are float64).

    ``matmul(X, B)`` and ``tmatmul(X, B)`` compute ``X @ B`` and ``X' @ B`` (default: chunked over rows;
    for a symmetric ``X`` both may be one product, :class:`vsynth.stages.manifold.SymmetricDistances`);
    ``sketch``, if given, is ``X @ sketch_matrix(d, width, random_state)`` computed by the caller.
    Each power iteration costs two passes over ``X``; ``n_iter`` of them, the first product and the last
    make ``2 n_iter + 2`` passes.

    Returns
    -------
    components : np.ndarray [shape=(k, D)]
    variances : np.ndarray [shape=(k,)]
    """
    import scipy.linalg as sl

    matmul = matmul or chunked_matmul
    tmatmul = tmatmul or _chunked_tmatmul
    n, d = X.shape
    width = sketch_width((n, d), k, n_oversamples)
    mu = mean.astype(np.float64)
    omega = sketch_matrix(d, width, random_state)
    Y = (matmul(X, omega) if sketch is None else sketch) - (mu @ omega)[None]
    Q, _ = sl.qr(Y, mode="economic", check_finite=False)
    for _ in range(n_iter):  # power iterations sharpen the spectrum
        Z = tmatmul(X, Q.astype(np.float32)) - np.outer(mu, Q.sum(0))
        Z, _ = sl.qr(Z, mode="economic", check_finite=False)
        Y = matmul(X, Z.astype(np.float32)) - (mu @ Z)[None]
        Q, _ = sl.qr(Y, mode="economic", check_finite=False)
    B = (tmatmul(X, Q.astype(np.float32)) - np.outer(mu, Q.sum(0))).T
    _, sv, Vt = np.linalg.svd(B, full_matrices=False)
    return Vt[:k], sv[:k] ** 2 / max(n - 1, 1)


class ShapePCA:
    """PCA of mesh frames.

    Parameters
    ----------
    n_components : int
        Components kept (100 in the original work).
    solver : {'randomized', 'em', 'full'}
    max_fit_frames : int
        Fit on at most this many frames (an evenly spread sample); all frames are projected.
    max_iter, tol : EM settings.
    power_iterations : int
        Power iterations of the randomized solver (each costs two passes over the fitted frames).  Two: on the
        default corpus they capture the variance of the solver run to convergence within 1.0e-6 (three: 3.5e-7),
        the trailing components being near-degenerate either way (docs/benchmarks.md, issue 28).
    random_state : int

    Attributes
    ----------
    mean_ : np.ndarray [shape=(D,)]
    components_ : np.ndarray [shape=(n_components, D)], orthonormal rows, by decreasing variance
    explained_variance_ : np.ndarray [shape=(n_components,)]
    explained_variance_ratio_ : np.ndarray [shape=(n_components,)]
        Share of the *total* variance of the frames (the scree).
    total_variance_ : float
    n_iter_ : int (EM only)
    """

    def __init__(self, n_components: int = 100, *, solver: str = "randomized", max_fit_frames: int = 40_000,
                 max_iter: int = 100, tol: float = 1e-5, power_iterations: int = 2, random_state: int | None = 0):
        self.n_components = n_components
        self.power_iterations = power_iterations
        self.solver = solver
        self.max_fit_frames = max_fit_frames
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    def sample_index(self, n: int) -> np.ndarray | None:
        """The frames the fit uses of ``n`` (an evenly spread sample), or None for every frame."""
        return evenly_spread(n, self.max_fit_frames)

    def fit_frames(self, frames, *, out: np.ndarray | None = None) -> np.ndarray:
        """The frames :meth:`fit` fits on [shape=(m, D)]: ``frames`` itself (as a matrix) when they are at most
        ``max_fit_frames``, else the evenly spread sample read into memory (:func:`vsynth.io.rows.gather_rows`:
        the rows straight from the file into their place).  A caller may read it ahead (on another thread, while
        it does something else) and pass it to :meth:`fit` as ``sample``.  ``out``: where the sample goes, if
        one is taken (float32, [shape=(max_fit_frames, D)])."""
        from vsynth.io.rows import gather_rows

        X = _as_matrix(frames)
        idx = self.sample_index(len(X))
        return X if idx is None else gather_rows(X, idx, out)

    def fit(self, frames, *, sample: np.ndarray | None = None) -> ShapePCA:
        """Fit on ``frames`` [shape=(n, V, 3) or (n, D)]; ``sample``: :meth:`fit_frames` of them, if read already."""
        if self.solver not in _SOLVERS:
            raise ParameterError(f"solver={self.solver!r} is not one of {', '.join(_SOLVERS)}")
        X = _as_matrix(frames)
        n, d = X.shape
        if not 1 <= self.n_components <= min(n, d):
            raise ParameterError(f"n_components={self.n_components} is outside the allowed range 1-{min(n, d)} "
                                 f"({n} frames x {d} coordinates)")
        if sample is not None and np.shape(sample) != (min(n, self.max_fit_frames), d):
            raise ParameterError(f"a sample of shape {np.shape(sample)} is not the fit frames of {n} x {d} frames")
        X = self.fit_frames(frames) if sample is None else _as_matrix(sample)
        n = len(X)
        mean = np.zeros(d)
        # the mean and variance passes are bound by memory, not multiply-adds: at most CHUNK_VALUES values
        # (a float64 copy of 16 MiB) a chunk, so a cancel acts within one such chunk (rows capped at 8192 made
        # one chunk of a 24-sentence corpus an 850 MB temporary and a 3 s wait)
        rows = max(16, min(8192, CHUNK_VALUES // max(d, 1)))
        for _, block in row_blocks(X, rows):
            mean += column_sums(block)
        mean /= n
        total = 0.0
        for _, block in row_blocks(X, rows):
            total += _centred_sum_of_squares(np.ascontiguousarray(block, np.float32), mean)
        total /= max(n - 1, 1)
        self.n_iter_ = 0
        if self.solver == "em":
            basis, self.n_iter_ = em_pca(X, self.n_components, mean=mean, max_iter=self.max_iter, tol=self.tol,
                                         random_state=self.random_state)
            # order within the subspace by the variance of the projections
            Z = chunked_matmul(X, basis.T.astype(np.float32)) - (mean @ basis.T)[None, :]
            cov = Z.T @ Z / max(n - 1, 1)
            w, V = np.linalg.eigh(cov)
            order = np.argsort(w)[::-1]
            comps = (V[:, order].T @ basis)
            var = w[order]
        elif self.solver == "randomized":
            comps, var = randomized_pca(X, mean, self.n_components, n_iter=self.power_iterations,
                                        random_state=self.random_state)
        else:
            from sklearn.decomposition import PCA

            pca = PCA(n_components=self.n_components, svd_solver="full")
            pca.fit(np.asarray(X, dtype=np.float32))
            comps, var = pca.components_.astype(np.float64), pca.explained_variance_.astype(np.float64)
        # a deterministic sign: the largest-magnitude coordinate of each component is positive
        signs = np.sign(comps[np.arange(len(comps)), np.abs(comps).argmax(1)])
        comps *= signs[:, None]
        self.mean_ = mean.astype(np.float32)
        self.components_ = comps.astype(np.float32)
        self.explained_variance_ = var
        self.total_variance_ = total
        self.explained_variance_ratio_ = var / total if total > 0 else np.zeros_like(var)
        return self

    def transform(self, frames, *, chunk: int | None = None, memory=None) -> np.ndarray:
        """Project frames [shape=(n, V, 3) or (n, D)] -> coefficients [shape=(n, n_components)], float32.
        ``memory``: a :class:`vsynth.memory.Arena` for the read buffers of memory-mapped frames (none of it in use)."""
        X = _as_matrix(frames)
        out = np.empty((len(X), len(self.components_)), dtype=np.float32)
        C = self.components_.T
        offset = self.mean_ @ C
        chunk = chunk or chunk_rows(C.size)
        for a, block in row_blocks(X, chunk, memory=memory):  # memory-mapped: the next block is read meanwhile
            out[a:a + chunk] = block.astype(np.float32, copy=False) @ C - offset
        return out

    def inverse_transform(self, coefficients: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """Coefficients [shape=(n, k)] (k <= n_components) -> frames [shape=(n, D)], float32 (written into
        ``out`` [shape=(n, D)] when given, e.g. a slice of a larger array)."""
        z = np.asarray(coefficients, dtype=np.float32)
        out = np.matmul(z, self.components_[: z.shape[1]], out=out)
        out += self.mean_  # in place: one frame-sized array, not two
        return out
