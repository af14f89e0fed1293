"""The states step's k-means runs in small pieces with a cancel check between them (issue 24, "Jobs").

A k-means restart used to be one ``KMeans.fit`` call (0.7-1.4 s at paper scale), so a cancel in the
states step waited for it.  :func:`vsynth.stages.kmeans.kmeans_restarts` checks after every seeded
centre and every Lloyd iteration.  These tests show that it builds the same model as the one call
(same seed, same states, to the last bit) and count the work between two checks, without a clock.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import KMeans

import vsynth.stages.kmeans as km
import vsynth.stages.states as states_mod
from vsynth.stages.states import StateModel


def _clustered(n, d, seed):
    """Frames on a curve with noise, like a manifold: clusters of unequal size, many iterations."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 6, n))
    base = np.stack([np.cos(t * (j + 1)) * (d - j) for j in range(d)], 1)
    return base + 0.3 * rng.normal(size=(n, d))


def test_the_steps_are_the_compiled_ones():
    # a scikit-learn release that moves its private Lloyd iteration falls back to one call per restart:
    # the model stays the same but the cancel is coarse again, so say it here
    assert km._load_pieces() and km.STEPPED


@pytest.mark.parametrize(("n", "d", "k", "n_init", "seed"),
                         [(1500, 6, 30, 3, 0), (4000, 10, 120, 3, 7), (3000, 4, 200, 1, 11)])
def test_stepped_kmeans_is_scikit_learns_kmeans_to_the_last_bit(n, d, k, n_init, seed):
    X = _clustered(n, d, seed)
    ref = KMeans(n_clusters=k, n_init=n_init, random_state=seed, max_iter=300).fit(X)
    ours = km.kmeans_restarts(X, k, n_init=n_init, random_state=seed)
    np.testing.assert_array_equal(ours.labels_, ref.labels_)
    np.testing.assert_array_equal(ours.cluster_centers_, ref.cluster_centers_)
    assert ours.inertia_ == ref.inertia_ and ours.n_iter_ == ref.n_iter_
    np.testing.assert_array_equal(X, _clustered(n, d, seed))  # the caller's frames are not centred in place


def test_the_state_model_equals_the_one_built_with_one_kmeans_call_per_restart(monkeypatch):
    rng = np.random.default_rng(2)
    Y = _clustered(3000, 10, 2)
    positions, velocities = rng.normal(size=(3000, 6)), rng.normal(size=(3000, 6))
    offsets = np.array([0, 700, 1500, 2200, 3000])
    stepped = StateModel(80, random_state=4).fit(Y, positions, velocities, offsets)

    def whole(X, n_clusters, *, n_init, random_state, max_iter=300):  # the code before the split
        return KMeans(n_clusters=n_clusters, n_init=n_init, random_state=random_state, max_iter=max_iter).fit(X)

    monkeypatch.setattr(states_mod, "kmeans_restarts", whole)
    unsplit = StateModel(80, random_state=4).fit(Y, positions, velocities, offsets)
    for name in ("labels_", "centroids_", "counts_", "transitions_", "means_", "covariances_"):
        np.testing.assert_array_equal(getattr(stepped, name), getattr(unsplit, name), err_msg=name)


def test_no_more_than_one_lloyd_iteration_of_work_between_two_checks(monkeypatch):
    n, d, k, n_init = 4000, 10, 120, 3
    X = _clustered(n, d, 7)
    chunks: list[list[tuple[str, int]]] = [[]]  # (piece, multiply-adds) done between consecutive checks
    km._load_pieces()
    real_iter, real_dist, real_check = km.lloyd_iter_chunked_dense, km._euclidean_distances, km.checkpoint

    def lloyd(X, w, centres, *a, **kw):
        chunks[-1].append(("iteration", len(X) * len(centres) * X.shape[1]))
        return real_iter(X, w, centres, *a, **kw)

    def dist(A, B, **kw):
        chunks[-1].append(("seeding", len(A) * len(B) * B.shape[1]))
        return real_dist(A, B, **kw)

    def checkpoint():
        chunks.append([])
        real_check()

    monkeypatch.setattr(km, "lloyd_iter_chunked_dense", lloyd)
    monkeypatch.setattr(km, "_euclidean_distances", dist)
    monkeypatch.setattr(km, "checkpoint", checkpoint)
    fit = km.kmeans_restarts(X, k, n_init=n_init, random_state=7)
    one_iteration = n * k * d
    assert max(sum(w for _, w in c) for c in chunks) <= one_iteration
    assert max(sum(1 for p, _ in c if p == "iteration") for c in chunks) == 1
    # seeding: one centre (2 + log k candidates against every frame) per check
    trials = 2 + int(np.log(k))
    assert max(sum(w for p, w in c if p == "seeding") for c in chunks) <= trials * n * d
    iterations = sum(1 for c in chunks for p, _ in c if p == "iteration")
    assert iterations >= fit.n_iter_ and len(chunks) >= n_init * (k - 1) + iterations


def test_at_paper_scale_one_piece_is_a_small_part_of_a_build_chunk():
    """28,833 frames, 10 manifold dimensions, 200 states: one Lloyd iteration is 58 M multiply-adds,
    under a fortieth of the CHUNK_WORK that bounds the build's other long products (0.1-0.25 s)."""
    from vsynth.stages.pca import CHUNK_WORK

    assert 28_833 * 200 * 10 * 35 <= CHUNK_WORK


def test_a_process_that_only_synthesises_does_not_import_scikit_learn():
    """``vsynth.model`` and the synthesis stages load without scikit-learn (1.7-1.9 s of imports, with
    scipy.stats): k-means imports its pieces when a build first clusters."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; import vsynth.model, vsynth.synthesis, vsynth.synthesis.batch; "
            "print(sorted(m for m in ('sklearn', 'scipy.stats') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"
