"""The optimised build stages against straightforward references on small inputs (issue 28 item 8).

The manifold's distance matrix is formed as the upper triangle of tiles with its column sums, sum of squares and
the range finder's first product in the same pass, and every product with it reads each tile once for both of
its halves (``D' Q = D Q``).  The plain formulation - the full matrix, centred in memory, the range finder's
chunked products - must give the same model to float32 rounding, whatever the number of threads.
"""

import numpy as np
import pytest

from vsynth.stages.manifold import Manifold, SymmetricDistances, pairwise_distances
from vsynth.stages.pca import randomized_pca, sketch_matrix
from vsynth.threads import set_compute_threads


def _states(rng, n, d=24):
    """Points along a noisy closed curve (as speech's open/close cycles), offset from the origin."""
    t = rng.uniform(0, 2 * np.pi, n)
    X = np.stack([np.cos(k * t) / k for k in range(1, d + 1)], 1) + 0.05 * rng.normal(size=(n, d))
    return (X + 0.5).astype(np.float32)


def _plain_manifold(M, n_dims, power_iterations=None):
    """The exact manifold as the plain algorithm states it: D in full, column-centred in memory, randomized SVD
    (with :class:`Manifold`'s power iterations unless told)."""
    power_iterations = Manifold(n_dims).power_iterations if power_iterations is None else power_iterations
    D = pairwise_distances(M, M)
    col_mean = (D.astype(np.float64).sum(0) / len(D)).astype(np.float32)
    D -= col_mean
    total = (D.astype(np.float64) ** 2).sum() / (len(D) - 1)
    Vt, var = randomized_pca(D, np.zeros(len(D)), n_dims, n_iter=power_iterations, random_state=0)
    US = D.astype(np.float64) @ Vt.T
    signs = np.sign(Vt[np.arange(len(Vt)), np.abs(Vt).argmax(1)])
    return US * signs, Vt * signs[:, None], var / total, col_mean


@pytest.mark.parametrize("n, tile", [(1500, 1024), (1337, 256), (300, 64), (40, 16), (2, 1024)])
def test_symmetric_distances_equal_the_full_matrix_and_its_sums(rng, n, tile):
    A = _states(rng, n)
    omega = rng.normal(size=(n, 7)).astype(np.float32)
    S = SymmetricDistances(A, tile=tile, sketch=omega)
    ref = pairwise_distances(A, A).astype(np.float64)
    full = S.full()
    # float32 rounding of the same operations: |a|^2 + |b|^2 - 2 a.b in float32, whose sums may run in another order
    scale = 2 * (A.astype(np.float64) ** 2).sum(1).max()
    assert np.abs(full.astype(np.float64) ** 2 - ref ** 2).max() <= 1e-6 * scale
    assert np.array_equal(full, full.T)
    assert np.allclose(S.col_sums_, ref.sum(0), rtol=1e-6, atol=0)
    assert np.isclose(S.sum_squares_, (ref ** 2).sum(), rtol=1e-6)
    assert np.allclose(S.sketch_, ref @ omega, rtol=0, atol=1e-5 * np.abs(ref @ omega).max())
    Q = rng.normal(size=(n, 5))
    want = ref @ Q.astype(np.float32)
    assert np.allclose(S.matmul(Q), want, rtol=0, atol=1e-5 * np.abs(want).max())


def test_symmetric_distances_store_the_upper_triangle_of_tiles(rng):
    n, tile = 900, 128
    S = SymmetricDistances(_states(rng, n), tile=tile)
    assert S.nbytes <= 4 * (n * n + n * tile) / 2  # about half the full matrix's n^2 float32 values


def test_symmetric_distances_do_not_depend_on_the_compute_threads(rng):
    A = _states(rng, 1100)
    omega = rng.normal(size=(1100, 5)).astype(np.float32)
    out = []
    try:
        for threads in (1, 2, 3):
            set_compute_threads(threads)
            S = SymmetricDistances(A, tile=160, sketch=omega)
            out.append((S.panels[0], S.panels[-1], S.col_sums_, S.sum_squares_, S.sketch_, S.matmul(omega)))
    finally:
        set_compute_threads(None)
    for other in out[1:]:
        for a, b in zip(out[0], other):
            assert np.array_equal(a, b)


def test_exact_manifold_equals_the_plain_algorithm(rng):
    """Coordinates, axes and variance shares to float32 rounding (1e-4 of the largest coordinate; the axes'
    principal angles below 0.05 degrees); the column means to float32 rounding."""
    M = _states(rng, 2500)
    Y, Vt, evr, col_mean = _plain_manifold(M, 6)
    m = Manifold(6, mode="exact").fit(M)
    assert np.abs(m.Y_ - Y).max() <= 1e-4 * np.abs(Y).max()
    cos = np.linalg.svd(m.components_.astype(np.float64) @ Vt.T, compute_uv=False)
    assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 0.05
    assert np.allclose(m.explained_variance_ratio_, evr, rtol=1e-5)
    assert np.allclose(m.col_mean_, col_mean, rtol=1e-6, atol=0)
    # the out-of-sample map of the fitted states gives back their coordinates
    assert np.abs(m.transform(M[::5]) - m.Y_[::5]).max() <= 1e-3 * np.abs(Y).max()
    # the landmark mode embeds its landmarks' D the same way
    land = Manifold(6, mode="landmark", n_landmarks=700).fit(M)
    Yl, *_ = _plain_manifold(M[land.landmarks_], 6)
    assert np.abs(land.transform(M[land.landmarks_]) - Yl).max() <= 1e-3 * np.abs(Yl).max()


def test_randomized_pca_takes_a_precomputed_sketch_and_products(rng):
    X = _states(rng, 600, d=40)
    mean = X.mean(0).astype(np.float64)
    ref = randomized_pca(X, mean, 5, random_state=3)
    calls = []

    def matmul(A, B):
        calls.append("X B")
        return A.astype(np.float64) @ B

    def tmatmul(A, B):
        calls.append("X' B")
        return A.T.astype(np.float64) @ B

    sketch = X.astype(np.float64) @ sketch_matrix(40, 15, 3)
    got = randomized_pca(X, mean, 5, random_state=3, matmul=matmul, tmatmul=tmatmul, sketch=sketch)
    assert np.allclose(got[0], ref[0], atol=1e-5) and np.allclose(got[1], ref[1], rtol=1e-5)
    assert calls == ["X' B", "X B"] * 3 + ["X' B"]  # the sketch replaces the first product


def _floor_by_eigenvalues(C, rel=1e-9):
    """floor_covariances as the plain algorithm states it: every matrix's eigenvalues, floored if any is low."""
    C = np.asarray(C, np.float64)
    floor = rel * float(np.trace(C, axis1=1, axis2=2).mean() / C.shape[-1])
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    w, V = np.linalg.eigh(C)
    if w.min() >= floor:
        return None
    return ((V * np.maximum(w, floor)[:, None, :]) @ np.swapaxes(V, 1, 2)).astype(np.float32)


def test_floor_covariances_decides_by_cholesky_as_by_eigenvalues(rng):
    from vsynth.model.guards import floor_covariances

    X = rng.normal(size=(70, 30, 12))
    C = np.einsum("nki,nkj->nij", X, X) / 30          # positive definite
    assert _floor_by_eigenvalues(C) is None
    assert np.array_equal(floor_covariances(C), C.astype(np.float32))   # returned as they are
    low = C.copy()
    v = rng.normal(size=12)
    low[40] = np.outer(v, v)                          # rank one: eigenvalues at 0, below the floor
    np.testing.assert_array_equal(floor_covariances(low), _floor_by_eigenvalues(low))
