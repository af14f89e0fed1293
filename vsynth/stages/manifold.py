"""The speech manifold (method §3): state matrix, distance matrix D and PCA of D.

Each frame is a state ``M_i = [gamma (x_i - mu), beta (x'_i - mu')]``: its shape parameters
``x`` (PCA coefficients) and their frame difference ``x'``, each part scaled into [-1, 1] so
that velocity does not drown under position.  ``D_ij = ||M_i - M_j||`` and a PCA of D gives
the low-dimensional space ``Y`` where speech traces elliptical open/close cycles.

``exact`` stores D's upper triangle of float32 tiles (1.7 GB for 28,937 frames) and takes a randomized SVD of
the column-centred matrix; ``landmark``, the Nystrom-style version for long corpora: PCA of the distances among
``m`` landmark states, then every state placed by its distances to the landmarks (memory O(n m)).
"""

from __future__ import annotations

import numba
import numpy as np

from vsynth.errors import ParameterError
from vsynth.io.rows import evenly_spread
from vsynth.jobs import checkpoint

__all__ = ["velocities", "StateScaling", "Manifold", "pairwise_distances", "SymmetricDistances",
           "MANIFOLD_MODES"]

MANIFOLD_MODES = ("exact", "landmark", "auto")
"""How :class:`Manifold` embeds the distance matrix (``auto``: exact up to ``max_exact`` frames)."""


def velocities(positions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Frame differences ``x_i - x_{i-1}`` within sentences.

    Parameters
    ----------
    positions : np.ndarray [shape=(n, k)]
    offsets : np.ndarray [shape=(n_sentences + 1,)]
        Sentence boundaries; no difference is taken across them: the first frame of a
        sentence gets the forward difference ``x_1 - x_0`` instead.

    Returns
    -------
    np.ndarray [shape=(n, k)], float32
    """
    v = np.empty_like(positions, dtype=np.float32)
    v[1:] = positions[1:] - positions[:-1]
    for a, b in zip(offsets[:-1], offsets[1:]):
        if b - a >= 2:
            v[a] = v[a + 1]
        elif b - a == 1:
            v[a] = 0.0
    return v


class StateScaling:
    """Centre and scale position and velocity parts into [-1, 1] (``gamma``, ``beta``).

    Attributes
    ----------
    mu_, mu_v_ : np.ndarray [shape=(k,)]
    gamma_, beta_ : float
    """

    def fit(self, positions: np.ndarray, velocities: np.ndarray) -> StateScaling:
        self.mu_ = positions.mean(0).astype(np.float32)
        self.mu_v_ = velocities.mean(0).astype(np.float32)
        self.gamma_ = float(1.0 / max(np.abs(positions - self.mu_).max(), 1e-12))
        self.beta_ = float(1.0 / max(np.abs(velocities - self.mu_v_).max(), 1e-12))
        return self

    def transform(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """State matrix ``M`` [shape=(n, 2k)], float32."""
        return np.hstack([self.gamma_ * (positions - self.mu_),
                          self.beta_ * (velocities - self.mu_v_)]).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _finish_distances(d, aa, bb):  # pragma: no cover - compiled
    # in place, float32, the operations of the numpy version in its order: sqrt(max(-2 d + aa + bb, 0))
    m2 = np.float32(-2.0)
    zero = np.float32(0.0)
    for i in range(d.shape[0]):
        for j in range(d.shape[1]):
            t = (d[i, j] * m2 + aa[i]) + bb[j]
            d[i, j] = np.sqrt(t if t > zero else zero)


def pairwise_distances(A: np.ndarray, B: np.ndarray, *, out: np.ndarray | None = None,
                       block: int | None = None) -> np.ndarray:
    """Euclidean distances [shape=(len(A), len(B))], float32, computed in row blocks (a cancel
    check between blocks, :func:`vsynth.jobs.checkpoint`).

    Each block's product ``A B'`` is written where the distances go, then turned into distances
    ``sqrt(max(|a|^2 + |b|^2 - 2 a.b, 0))`` in place by a compiled pass (its row slices spread over the
    compute threads, :func:`vsynth.threads.parallel_map`): one pass over the block, no temporaries."""
    from vsynth.stages.pca import chunk_rows
    from vsynth.threads import parallel_map

    A = np.asarray(A, np.float32)
    B = np.asarray(B, np.float32)
    out = np.empty((len(A), len(B)), np.float32) if out is None else out
    block = block or chunk_rows(B.size, at_most=4096)
    bb = (B.astype(np.float64) ** 2).sum(1).astype(np.float32)
    for a in range(0, len(A), block):
        checkpoint()
        blk = A[a:a + block]
        target = out[a:a + block]
        d = target if target.flags.c_contiguous and target.dtype == np.float32 else np.empty(target.shape, np.float32)
        np.matmul(blk, B.T, out=d)
        aa = (blk.astype(np.float64) ** 2).sum(1).astype(np.float32)
        step = max(1, -(-len(d) // 8)) if d.size >= 2 ** 20 else len(d)  # slices for the threads
        parallel_map(lambda p: _finish_distances(*p), [(d[r:r + step], aa[r:r + step], bb)
                                                       for r in range(0, len(d), step)])
        if d is not target:
            target[...] = d
    return out


@numba.njit(cache=True, nogil=True)
def _finish_tile(S, P, sq_rows, sq_cols, c0, c1, rows, cols):  # pragma: no cover - compiled
    # S [shape=(rows, c1 - c0)] holds the products a_i.a_j; P[:, c0:c1] gets, float32, the operations of
    # _finish_distances, sqrt(max(-2 d + |a_i|^2 + |a_j|^2, 0)); each row's and column's sum (float64) added to
    # rows and cols; returns the tile's sum of squares (float64).  The sums run in 16 lanes by column (j mod 16),
    # added in a fixed order: vector units without sums that depend on the data's alignment in memory.
    m2 = np.float32(-2.0)
    zero = np.float32(0.0)
    w = c1 - c0
    lane = np.zeros(16)
    sl = np.zeros(16)
    tail = 0.0
    for i in range(P.shape[0]):
        a = sq_rows[i]
        lane[:] = 0.0
        j = 0
        while j + 16 <= w:
            for k in range(16):
                t = (S[i, j + k] * m2 + a) + sq_cols[c0 + j + k]
                v = np.sqrt(t if t > zero else zero)
                P[i, c0 + j + k] = v
                x = np.float64(v)
                lane[k] += x
                cols[j + k] += x
                sl[k] += x * x
            j += 16
        r = 0.0
        for k in range(16):
            r += lane[k]
        for jj in range(j, w):
            t = (S[i, jj] * m2 + a) + sq_cols[c0 + jj]
            v = np.sqrt(t if t > zero else zero)
            P[i, c0 + jj] = v
            x = np.float64(v)
            r += x
            cols[jj] += x
            tail += x * x
        rows[i] += r
    s = 0.0
    for k in range(16):
        s += sl[k]
    return s + tail


@numba.njit(cache=True, nogil=True)
def _finish_diagonal_tile(S, P, sq_rows, rows):  # pragma: no cover - compiled
    # as _finish_tile for the tile P[:, :b] on the diagonal, from the upper triangle of S, mirrored: exactly symmetric.
    # In 32 x 32 blocks, so that the mirrored writes (down a column) stay within 32 rows of the panel.
    m2 = np.float32(-2.0)
    zero = np.float32(0.0)
    s = 0.0
    b = P.shape[0]
    for bi in range(0, b, 32):
        for bj in range(bi, b, 32):
            for i in range(bi, min(bi + 32, b)):
                a = sq_rows[i]
                for j in range(max(bj, i), min(bj + 32, b)):
                    t = (S[i, j] * m2 + a) + sq_rows[j]
                    v = np.sqrt(t if t > zero else zero)
                    P[i, j] = v
                    P[j, i] = v
                    x = np.float64(v)
                    rows[i] += x
                    if j != i:
                        rows[j] += x
                        s += 2.0 * x * x
                    else:
                        s += x * x
    return s


class SymmetricDistances:
    """The Euclidean distances among the rows of ``A`` [shape=(n, d)], stored as their upper triangle of square
    tiles, float32: for each tile row ``I`` (``tile`` rows), the panel ``D[I, I0:]`` of the tiles from the
    diagonal on (about half the memory of the full matrix).

    Every product ``D @ Q`` reads each stored tile once and uses it twice, ``D[I, J] Q[J]`` and
    ``D[I, J]' Q[I]`` (``D' Q = D Q``), while the tile is in cache.  Tiles on the diagonal are exactly
    symmetric (their upper triangle, mirrored).  The tiles are formed in one pass that also takes the column
    sums, the sum of squares and, optionally, a first product ``D @ sketch``, so D is read fewer times than it
    would be formed, centred and multiplied.  The values are :func:`pairwise_distances`'s (the same
    operations on each element; the products' sums may run in another order).  Tile rows are spread over
    :func:`vsynth.threads.parallel_map`'s threads in a fixed number of groups, each with its own
    accumulators summed in a fixed order, BLAS on one thread per call: the results do not depend on the
    number of threads; a cancel is checked between rounds of tile rows.

    Attributes
    ----------
    shape : tuple[int, int]
    panels : list of np.ndarray
        ``panels[r]`` [shape=(rows of tile row r, n - its first row)] = ``D[I, I0:]``.
    col_sums_ : np.ndarray [shape=(n,)], float64
        Column (= row) sums of the full matrix.
    sum_squares_ : float
        Sum of the squares of every element of the full matrix.
    sketch_ : np.ndarray [shape=(n, w)] or None
        ``D @ sketch``, float64.
    """

    GROUPS = 4
    """Accumulator groups (tile rows ``g, g + GROUPS, ...`` in group ``g``): the threads' share of the work."""

    def __init__(self, A: np.ndarray, *, tile: int = 1024, sketch: np.ndarray | None = None, memory=None):
        A = np.ascontiguousarray(A, np.float32)
        n = len(A)
        self.shape = (n, n)
        self.tile = int(tile)
        self._A = A
        self._sq = (A.astype(np.float64) ** 2).sum(1).astype(np.float32)  # as pairwise_distances's aa, bb
        shapes = [(shape, np.float32) for shape in self.panel_shapes(n, self.tile)]
        arena = memory is not None and memory.reset().fits(*shapes)  # the panels in a vsynth.memory.Arena if they fit
        self.panels = [memory.array(*shape) if arena else np.empty(*shape) for shape in shapes]
        parts = self._by_rows(self._form_row, None if sketch is None else np.ascontiguousarray(
            np.asarray(sketch).T, np.float32))
        self.col_sums_ = _ordered_sum([p[0] for p in parts])
        self.sum_squares_ = float(sum(p[1] for p in parts))
        self.sketch_ = None if sketch is None else _ordered_sum([p[2] for p in parts]).T
        self._A = self._sq = None

    @property
    def nbytes(self) -> int:
        return sum(p.nbytes for p in self.panels)

    @staticmethod
    def panel_shapes(n: int, tile: int = 1024) -> list[tuple[int, int]]:
        """The shapes of the panels of ``n`` rows' distances (float32), tile row by tile row."""
        return [(min(a + tile, n) - a, n - a) for a in range(0, n, tile)]

    def _bounds(self) -> list[tuple[int, int]]:
        n = self.shape[0]
        return [(a, min(a + self.tile, n)) for a in range(0, n, self.tile)]

    def _by_rows(self, work, Qt):
        """``work(row, Qt, acc)`` for every tile row, the rows in groups (see the class); returns the groups'
        accumulators ``[column sums, sum of squares, (D Q)']``."""
        from vsynth.threads import one_blas_thread, parallel_map

        n = self.shape[0]
        rows = len(self._bounds())
        G = self.GROUPS
        w = 0 if Qt is None else Qt.shape[0]
        accs = [[np.zeros(n), 0.0, np.zeros((w, n))] for _ in range(min(G, rows))]
        with one_blas_thread():
            for r0 in range(0, rows, G):
                checkpoint()
                parallel_map(lambda g, r0=r0: work(r0 + g, Qt, accs[g]), range(min(G, rows - r0)))
        return accs

    # The products are taken as Q' D[I, J]' and Q' D[I, J] (w x tile by tile x tile, into (D Q)'): OpenBLAS runs
    # these 20-25 % faster than D[I, J] Q for a width of 20.  Each tile is multiplied in a contiguous scratch
    # tile and finished from there into its panel (strided output slows the product by 15-20 %).

    def _form_row(self, r: int, omega_t, acc) -> None:
        bounds = self._bounds()
        i0, i1 = bounds[r]
        A, sums, yt = self._A, acc[0], acc[2]
        P = self.panels[r]
        S = np.empty((i1 - i0, self.tile), np.float32)
        sq_rows, sq_cols = self._sq[i0:i1], self._sq[i0:]
        for j0, j1 in bounds[r:]:
            c0, c1 = j0 - i0, j1 - i0
            scratch = S[:, :j1 - j0]
            np.matmul(A[i0:i1], A[j0:j1].T, out=scratch)
            rows, cols = np.zeros(i1 - i0), np.zeros(j1 - j0)
            if j0 == i0:
                acc[1] += _finish_diagonal_tile(scratch, P, sq_rows, rows)
            else:  # an upper tile stands for itself and its mirror image
                acc[1] += 2.0 * _finish_tile(scratch, P, sq_rows, sq_cols, c0, c1, rows, cols)
                sums[j0:j1] += cols
            sums[i0:i1] += rows
            if omega_t is not None:
                blk = P[:, c0:c1]
                yt[:, i0:i1] += omega_t[:, j0:j1] @ blk.T
                if j0 != i0:
                    yt[:, j0:j1] += omega_t[:, i0:i1] @ blk

    def _product_row(self, r: int, Qt, acc) -> None:
        bounds = self._bounds()
        i0, i1 = bounds[r]
        P, yt = self.panels[r], acc[2]
        for j0, j1 in bounds[r:]:
            blk = P[:, j0 - i0:j1 - i0]
            yt[:, i0:i1] += Qt[:, j0:j1] @ blk.T
            if j0 != i0:
                yt[:, j0:j1] += Qt[:, i0:i1] @ blk

    def matmul(self, Q: np.ndarray) -> np.ndarray:
        """``D @ Q`` (= ``D' @ Q``) [shape=(n, k)], float64, from float32 tile products."""
        Qt = np.ascontiguousarray(np.asarray(Q).T, np.float32)
        return _ordered_sum([acc[2] for acc in self._by_rows(self._product_row, Qt)]).T

    def full(self) -> np.ndarray:
        """The full matrix (for tests: n^2 memory)."""
        out = np.empty(self.shape, np.float32)
        for (i0, i1), P in zip(self._bounds(), self.panels):
            out[i0:i1, i0:] = P
            out[i0:, i0:i1] = P.T
        return out


def _symmetric_product(D: SymmetricDistances, B: np.ndarray) -> np.ndarray:
    return D.matmul(B)


def _ordered_sum(parts: list) -> np.ndarray:
    out = parts[0].copy()
    for p in parts[1:]:
        out += p
    return out


class Manifold:
    """PCA of the state distance matrix.

    Parameters
    ----------
    n_dims : int
        Dimensions kept (10).
    mode : {'exact', 'landmark', 'auto'}
        ``auto`` is exact up to ``max_exact`` states, landmark beyond.
    n_landmarks : int
    max_exact : int
    power_iterations : int
        Of the range finder on D (each costs two passes over D).  Two: on the default corpus each coordinate is
        within 0.15 % of its spread of the converged solution's (three: 0.02 %; docs/benchmarks.md, issue 28).
    random_state : int

    Attributes
    ----------
    Y_ : np.ndarray [shape=(n, n_dims)]
        Manifold coordinates of the fitted states.
    explained_variance_ratio_ : np.ndarray [shape=(n_dims,)]
        Share of the variance of (column-centred) D held by each dimension.
    mode_ : str
    """

    def __init__(self, n_dims: int = 10, *, mode: str = "auto", n_landmarks: int = 2000, max_exact: int = 40_000,
                 power_iterations: int = 2, random_state: int | None = 0):
        self.n_dims = n_dims
        self.power_iterations = power_iterations
        self.mode = mode
        self.n_landmarks = n_landmarks
        self.max_exact = max_exact
        self.random_state = random_state

    def fitted_states(self, n: int) -> int:
        """How many states the distance matrix of a fit on ``n`` states has (every one, or the landmarks)."""
        return n if self.mode == "exact" or (self.mode == "auto" and n <= self.max_exact) else min(self.n_landmarks, n)

    def fit(self, M: np.ndarray, *, progress=None, transform=None, memory=None) -> Manifold:
        """Fit on the state matrix ``M`` [shape=(n, 2k)].  ``transform`` (optional) computes the landmark mode's
        coordinates of every state in place of :meth:`transform` (e.g. blockwise on a cluster).  ``memory``: a
        :class:`vsynth.memory.Arena` for the distance tiles if they fit (see the build), released once they are gone."""
        from vsynth.stages.pca import randomized_pca, sketch_matrix, sketch_width

        if self.mode not in MANIFOLD_MODES:
            raise ParameterError(f"mode={self.mode!r} is not one of exact, landmark, auto")
        n = len(M)
        if not 1 <= self.n_dims <= min(n - 1, 200):
            raise ParameterError(f"n_dims={self.n_dims} is outside the allowed range 1-{min(n - 1, 200)}")
        mode = self.mode if self.mode != "auto" else ("exact" if n <= self.max_exact else "landmark")
        if mode == "landmark":
            m = min(self.n_landmarks, n)
            if m <= self.n_dims:
                raise ParameterError(f"n_landmarks={self.n_landmarks} must exceed n_dims={self.n_dims}")
            rng = np.random.default_rng(self.random_state)
            idx = np.sort(rng.choice(n, size=m, replace=False))
        else:
            idx = np.arange(n)
        L = np.asarray(M[idx], np.float32)
        m = len(L)
        # D's tiles, its column sums, sum of squares and the range finder's first product in one pass
        omega = sketch_matrix(m, sketch_width((m, m), self.n_dims), self.random_state)
        D = SymmetricDistances(L, sketch=omega, memory=memory)
        col_mean = (D.col_sums_ / m).astype(np.float32)
        # the sum of squares of D - 1 mean' (D is never centred: the range finder subtracts the mean from its
        # products), from the sums: sum(D^2) - 2 mean . sums + m |mean|^2
        mu = col_mean.astype(np.float64)
        total = max(D.sum_squares_ - 2.0 * float(mu @ D.col_sums_) + m * float(mu @ mu), 0.0)
        total /= max(m - 1, 1)
        # randomized SVD of the centred D (vsynth's range finder: its LAPACK calls release the GIL); D' Q = D Q
        Vt, var = randomized_pca(D, mu, self.n_dims, n_iter=self.power_iterations, random_state=self.random_state,
                                 matmul=_symmetric_product, tmatmul=_symmetric_product, sketch=D.sketch_)
        S = np.sqrt(var * max(m - 1, 1))
        US = D.matmul(Vt.T.astype(np.float32)) - (mu @ Vt.T)[None]   # = U S
        del D
        if memory is not None:
            memory.release()  # the tiles are gone: their memory goes before the fast map takes more
        # deterministic signs
        signs = np.sign(Vt[np.arange(len(Vt)), np.abs(Vt).argmax(1)])
        Vt *= signs[:, None]
        self.mode_ = mode
        self.landmarks_ = idx
        self.landmark_states_ = L
        self.col_mean_ = col_mean.astype(np.float32)
        self.components_ = Vt.astype(np.float32)
        self.singular_values_ = S
        self.explained_variance_ratio_ = (S ** 2 / max(len(L) - 1, 1)) / total
        if mode == "exact":
            self.Y_ = (US * signs[None, :]).astype(np.float32)
            self._fit_fast(M)
        else:
            self.Y_ = self.transform(M) if transform is None else transform(M)
            self.fast_states_, self.fast_mean_, self.fast_W_ = None, None, None
        return self

    FAST_LANDMARKS = 600
    """States the exact mode's out-of-sample map measures distances to (:meth:`transform_fast`)."""
    FAST_ROWS = 8192
    """Fitted states (evenly spread) its least squares is fitted on."""

    def _fit_fast(self, M: np.ndarray) -> None:
        """A cheap out-of-sample map for exact mode: Y ~ (d(x, landmarks) - mean) @ W, with
        :attr:`FAST_LANDMARKS` random landmark states (Nystrom-style) and W by least squares over
        :attr:`FAST_ROWS` evenly spread fitted states.

        It only draws the manifold trace (synthesis never reads it).  On the default corpus (28,937 states) its
        error is 0.37 % of the spread of ``Y`` on the states it was not fitted on; the earlier 1,000 landmarks
        fitted on every state gave 0.10 % in 1.96 s, this takes 0.26 s (docs/benchmarks.md, issue 28)."""
        rng = np.random.default_rng(self.random_state)
        m = min(self.FAST_LANDMARKS, len(M))
        idx = np.sort(rng.choice(len(M), size=m, replace=False))
        self.fast_states_ = np.asarray(M[idx], np.float32)
        rows = evenly_spread(len(M), self.FAST_ROWS)
        rows = np.arange(len(M)) if rows is None else rows
        D = pairwise_distances(M[rows], self.fast_states_)
        self.fast_mean_ = D.mean(0)
        D -= self.fast_mean_
        # blocks of 4,096 rows: the block QR refactors R (m x m) once per block, so smaller blocks cost more flops,
        # larger ones keep a cancel waiting; two blocks are two factorisations on the two compute threads
        from vsynth.stages.pca import chunked_lstsq

        self.fast_W_ = chunked_lstsq(D, self.Y_[rows], block=4096).astype(np.float32)

    def transform_fast(self, M: np.ndarray) -> np.ndarray:
        """Approximate :meth:`transform` at a fraction of the cost (exact mode: distances to :attr:`FAST_LANDMARKS`
        landmark states instead of every state; landmark mode: identical to :meth:`transform`)."""
        if getattr(self, "fast_W_", None) is None:
            return self.transform(M)
        d = pairwise_distances(np.asarray(M, np.float32), self.fast_states_)
        return ((d - self.fast_mean_) @ self.fast_W_).astype(np.float32)

    def transform(self, M: np.ndarray, *, block: int = 8192) -> np.ndarray:
        """Manifold coordinates of states [shape=(n, 2k)] -> [shape=(n, n_dims)] from their distances to the
        fitted (or landmark) states."""
        M = np.asarray(M, np.float32)
        out = np.empty((len(M), len(self.components_)), np.float32)
        C = self.components_.T
        off = self.col_mean_ @ C
        for a in range(0, len(M), block):
            checkpoint()
            d = pairwise_distances(M[a:a + block], self.landmark_states_)
            out[a:a + block] = d @ C - off
        return out
