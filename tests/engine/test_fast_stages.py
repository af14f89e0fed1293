"""The optimised synthesis stages against straightforward references on small inputs.

Each fast path (one matrix product for the DTW's local distances and the recursion on the candidates side by
side, runs of relevant example frames for ``S^d``, per-state banded columns for MLPG, the mesh product in
pieces of frames, integer codes for the context cost) must give what the plain formulation gives, within the
tolerance its docstring states (most: the same bits).
"""

import numpy as np

from vsynth.stages.mlpg import Contact, StatePrecisions, mlpg
from vsynth.stages.ranking import (
    aligned_band,
    candidate_frames,
    dtw_aligned_frames,
    dtw_aligned_ranges,
    dtw_costs,
    dtw_costs_direct,
    dtw_costs_of,
    dtw_costs_one_by_one,
    dtw_path,
    local_distances,
)
from vsynth.stages.viterbi import range_state_distances, segment_state_distances


def _dtw_loop(x, y):
    """Eq. 1 by the textbook double loop, every distance from the differences."""
    n, m = len(x), len(y)
    D = np.full((n, m), np.inf)
    for i in range(n):
        for j in range(m):
            d = float(np.sqrt(((x[i] - y[j]) ** 2).sum()))
            if i == j == 0:
                D[i, j] = 2 * d
            else:
                D[i, j] = min(D[i - 1, j] + d if i else np.inf, D[i, j - 1] + d if j else np.inf,
                              D[i - 1, j - 1] + 2 * d if i and j else np.inf)
    return D[-1, -1] / (n + m)


def test_dtw_costs_by_one_product_equal_the_double_loop(rng):
    feats = rng.normal(size=(300, 19)) * 3.0 + 5.0      # offset from 0: the product's cancellation shows
    starts = rng.integers(0, 280, 25)
    stops = starts + rng.integers(1, 20, 25)
    x = rng.normal(size=(9, 19)) * 3.0 + 5.0
    want = np.array([_dtw_loop(x, feats[a:b]) for a, b in zip(starts, stops)])
    got = dtw_costs(x, feats, starts, stops)
    assert np.allclose(got, want, rtol=1e-9, atol=0)
    assert np.array_equal(np.argsort(got, kind="stable"), np.argsort(want, kind="stable"))
    assert np.allclose(dtw_costs_direct(x, feats, starts, stops), want, rtol=1e-12, atol=0)
    # precomputed squared norms give the same costs
    sq = (feats ** 2).sum(1)
    assert np.allclose(dtw_costs(x, feats, starts, stops, squared_norms=sq), got, rtol=1e-12, atol=0)
    # a unit that is the target itself costs exactly 0 (the near-match distances are recomputed directly)
    assert dtw_costs(feats[40:47], feats, np.array([40]), np.array([47]))[0] == 0.0
    assert len(dtw_costs(x, feats, np.zeros(0, int), np.zeros(0, int))) == 0


def test_dtw_costs_side_by_side_are_the_one_by_one_costs_to_the_bit(rng):
    feats = rng.normal(size=(400, 7)) * 2.0 + 3.0
    for lengths in ([1], [5, 5, 5], [1, 30, 2, 30, 7, 1, 12], list(rng.integers(1, 25, 60))):
        starts = rng.integers(0, 400 - max(lengths), len(lengths))
        stops = starts + np.asarray(lengths)
        frames = candidate_frames(feats, starts, stops)
        for n in (1, 2, 9):
            x = rng.normal(size=(n, 7)) * 2.0 + 3.0
            got = dtw_costs_of(x, frames)
            assert np.array_equal(got, dtw_costs_one_by_one(x, frames))
            want = np.array([_dtw_loop(x, feats[a:b]) for a, b in zip(starts, stops)])
            assert np.allclose(got, want, rtol=1e-9, atol=0)
    # a candidate that is the target itself costs exactly 0 wherever it sits among the others
    starts, stops = np.array([0, 40, 100, 40]), np.array([30, 47, 103, 41])
    assert dtw_costs_of(feats[40:47], candidate_frames(feats, starts, stops))[1] == 0.0
    try:
        candidate_frames(feats, np.array([3]), np.array([3]))
    except ValueError as exc:
        assert "at least one frame" in str(exc)
    else:
        raise AssertionError("an empty candidate was accepted")


def test_local_distances_are_accurate_for_near_matches(rng):
    y = rng.normal(size=(50, 12)) + 100.0                 # large norms, tiny differences
    x = y[:5] + 1e-6 * rng.normal(size=(5, 12))
    want = np.linalg.norm(x[:, None] - y[None], axis=-1)
    assert np.allclose(local_distances(x, y), want, rtol=1e-9, atol=0)


def test_aligned_ranges_are_the_aligned_band(rng):
    for n, m, tol in ((7, 11, 0), (12, 5, 2), (1, 6, 4), (6, 1, 1), (9, 9, 3)):
        x, y = rng.normal(size=(n, 4)), rng.normal(size=(m, 4))
        _, path = dtw_path(x, y)
        band = aligned_band(path, n, m, tol)
        lo, hi = dtw_aligned_ranges(x, y, tol)
        cols = np.arange(m)[None, :]
        assert np.array_equal((cols >= lo[:, None]) & (cols <= hi[:, None]), band)
    # several candidates of one feature matrix in one call, as frame numbers
    feats = rng.normal(size=(40, 4))
    x = rng.normal(size=(6, 4))
    starts, stops = np.array([0, 12, 30]), np.array([9, 13, 40])
    lo, hi = dtw_aligned_frames(x, feats, starts, stops, 2)
    for c, (a, b) in enumerate(zip(starts, stops)):
        r0, r1 = dtw_aligned_ranges(x, feats[a:b], 2)
        assert np.array_equal(lo[c], r0 + a) and np.array_equal(hi[c], r1 + a)


def test_range_state_distances_equal_the_masked_minimum(rng):
    F, w, N, n = 60, 10, 7, 6
    V = rng.normal(size=(F, w)).astype(np.float32)
    U = rng.normal(size=(n, w)).astype(np.float32)
    labels = rng.integers(0, N, F).astype(np.int32)
    labels[labels == 3] = 4                               # a state without examples stays infinite
    units = [(5, 17), (30, 38), (44, 60)]
    lo = np.empty((3, n), np.int64)
    hi = np.empty((3, n), np.int64)
    parts = []
    for k, (a, b) in enumerate(units):
        r0 = rng.integers(0, b - a, n)
        r1 = np.minimum(r0 + rng.integers(0, 4, n), b - a - 1)
        lo[k], hi[k] = a + r0, a + r1
        cols = np.arange(b - a)[None, :]
        parts.append((cols >= r0[:, None]) & (cols <= r1[:, None]))
    ex = np.concatenate([np.arange(a, b) for a, b in units])
    want = segment_state_distances(U, V[ex], labels[ex], N, np.concatenate(parts, axis=1))
    got = range_state_distances(U, V, labels, N, lo, hi)
    assert np.array_equal(np.isfinite(got), np.isfinite(want)) and not np.isfinite(got[:, 3]).any()
    f = np.isfinite(want)
    assert np.allclose(got[f], want[f], rtol=1e-5, atol=1e-5)
    # the brute force: every relevant pair
    brute = np.full((n, N), np.inf)
    for k in range(3):
        for r in range(n):
            for e in range(lo[k, r], hi[k, r] + 1):
                brute[r, labels[e]] = min(brute[r, labels[e]], np.linalg.norm(U[r].astype(float) - V[e]))
    assert np.allclose(got[f], brute[f], rtol=1e-6, atol=0)


def test_mlpg_with_contact_equals_the_dense_penalised_solution(rng):
    N, k, L = 5, 4, 12
    means = rng.normal(size=(N, 2 * k))
    A = rng.normal(size=(N, 2 * k, 2 * k))
    covs = A @ A.transpose(0, 2, 1) + 0.5 * np.eye(2 * k)
    states = rng.integers(0, N, L)
    rows = rng.normal(size=(2, k))
    offset = rng.normal(size=2)
    frames = np.array([0, 3, 4, 11])
    targets = rng.normal(size=(4, 2))
    weights = rng.uniform(0.5, 3.0, (4, 2))
    AtA = np.zeros((L * k, L * k))
    Atb = np.zeros(L * k)
    for t in range(L):
        s = states[t]
        W = np.zeros((2 * k, L * k))
        W[:k, t * k:(t + 1) * k] = np.eye(k)
        if t == 0:
            W, mu, P = W[:k], means[s, :k], np.linalg.inv(covs[s, :k, :k])
        else:
            W[k:, t * k:(t + 1) * k] = np.eye(k)
            W[k:, (t - 1) * k:t * k] = -np.eye(k)
            mu, P = means[s], np.linalg.inv(covs[s])
        AtA += W.T @ P @ W
        Atb += W.T @ P @ mu
    for i, t in enumerate(frames):   # w ||G c_t + g0 - target||^2
        sl = slice(t * k, (t + 1) * k)
        AtA[sl, sl] += rows.T @ np.diag(weights[i]) @ rows
        Atb[sl] += rows.T @ (weights[i] * (targets[i] - offset))
    dense = np.linalg.solve(AtA, Atb).reshape(L, k)
    contact = Contact(frames=frames, rows=rows, offset=offset, targets=targets, weights=weights)
    assert np.allclose(mlpg(states, StatePrecisions(means, covs, coupled_dims=k), contact=contact), dense, atol=1e-5)
    # one frame
    one = mlpg(states[:1], StatePrecisions(means, covs, coupled_dims=k))
    assert np.allclose(one[0], means[states[0], :k], atol=1e-5)


def test_parallel_map_keeps_order_raises_and_nests(monkeypatch):
    import threading

    from vsynth.threads import parallel_map, set_compute_threads

    set_compute_threads(2)
    try:
        names = parallel_map(lambda x: (x * x, threading.current_thread().name), range(20))
        assert [v for v, _ in names] == [x * x for x in range(20)]
        # a call from a pool thread runs there (no waiting on itself)
        inner = parallel_map(lambda x: parallel_map(lambda y: y + x, range(3)), range(4))
        assert inner == [[x, x + 1, x + 2] for x in range(4)]

        def bad(x):
            if x == 3:
                raise ValueError("three")
            return x
        try:
            parallel_map(bad, range(6))
        except ValueError as exc:
            assert str(exc) == "three"
        else:
            raise AssertionError("the exception was lost")
        set_compute_threads(1)
        assert {n for _, n in parallel_map(lambda x: (x, threading.current_thread().name), range(5))} == \
            {threading.current_thread().name}
    finally:
        set_compute_threads(None)
    monkeypatch.setenv("VSYNTH_THREADS", "3")
    from vsynth.threads import compute_threads
    assert compute_threads() == 3


def test_submit_runs_beside_the_caller_and_parallel_map_uses_the_caller():
    import threading

    from vsynth.threads import parallel_map, set_compute_threads, submit

    me = threading.current_thread().name
    set_compute_threads(2)
    try:
        started, release = threading.Semaphore(0), threading.Event()

        def blocker():
            started.release()
            release.wait(10)
            return threading.current_thread().name

        pending = [submit(blocker), submit(blocker)]          # both pool threads busy
        assert started.acquire(timeout=10) and started.acquire(timeout=10)
        assert not any(p.done() for p in pending)             # they run while the caller goes on
        # with every pool thread busy the map still finishes: the caller takes the items itself
        names = parallel_map(lambda x: threading.current_thread().name, range(8))
        assert names == [me] * 8
        release.set()
        assert all(p.result().startswith("vsynth-compute") for p in pending)
        failing = submit(lambda: 1 / 0)
        try:
            failing.result()
        except ZeroDivisionError:
            pass
        else:
            raise AssertionError("the exception was lost")
        set_compute_threads(1)                                # inline, finished when it returns
        inline = submit(lambda: threading.current_thread().name)
        assert inline.done() and inline.result() == me
    finally:
        release.set()
        set_compute_threads(None)


def test_synthesis_does_not_depend_on_the_compute_threads(small_model, small_corpus):
    from vsynth.synthesis import SynthesisConfig, synthesise
    from vsynth.threads import set_compute_threads

    y, sr = small_corpus.audio(3)
    seg = small_corpus.segments[3]
    out = {}
    try:
        for n in (1, 3):
            set_compute_threads(n)
            for name, cfg in (("default", SynthesisConfig()), ("paper", SynthesisConfig.paper()),
                              ("leave-one-out", SynthesisConfig(exclude_sentences=(3,)))):
                out[n, name] = synthesise(small_model, y, sr, seg, config=cfg)
    finally:
        set_compute_threads(None)
    for name in ("default", "paper", "leave-one-out"):
        a, b = out[1, name], out[3, name]
        assert np.array_equal(a.meshes, b.meshes) and np.array_equal(a.trace.Sd, b.trace.Sd)
        assert np.array_equal(a.trace.manifold, b.trace.manifold)
        for sa, sb in zip(a.trace.selections, b.trace.selections):
            assert np.array_equal(sa.candidates, sb.candidates) and np.array_equal(sa.costs, sb.costs)
    # leaving the sentence out removes its units from every candidate list, and only those
    units = small_model.units
    for sa, sb in zip(out[1, "default"].trace.selections, out[1, "leave-one-out"].trace.selections):
        assert not (units.sentence[sb.candidates] == 3).any()
        assert set(sb.candidates) == {c for c in sa.candidates if units.sentence[c] != 3}


def test_mesh_product_in_pieces_is_the_one_product(small_model, rng):
    from vsynth.synthesis.job import mesh_product, meshes_and_trace
    from vsynth.threads import one_blas_thread, set_compute_threads

    k = small_model.pca.components_.shape[0]
    try:
        for L in (2, 23, 24, 49, 157, 301):
            z = (rng.normal(size=(L, k)) * 3.0).astype(np.float32)
            v = np.diff(z, axis=0, prepend=z[:1])
            with one_blas_thread():   # as synthesis computes them
                want = small_model.meshes(z)
                trace = small_model.to_manifold(z, v, fast=True)
            for n in (1, 2, 3):
                set_compute_threads(n)
                got = mesh_product(small_model, z)
                assert got.dtype == want.dtype and np.array_equal(got, want), (L, n)
                meshes, manifold, done = meshes_and_trace(small_model, z, v)
                assert np.array_equal(meshes, want) and np.array_equal(manifold, trace), (L, n)
                assert set(done) == {"meshes", "manifold"}
    finally:
        set_compute_threads(None)


def test_context_codes_compare_like_the_names(small_model):
    from vsynth.synthesis import SynthesisConfig
    from vsynth.synthesis.prepare import prepare

    prep = prepare(small_model, SynthesisConfig())
    units = small_model.units
    for d in (1, 2):
        codes, vocab = prep.context_codes(d)
        names = (*units.neighbours(d), *units.neighbour_visemes(d))
        for c, a in zip(codes, names):
            assert c.shape == a.shape and all(vocab[str(x)] == y for x, y in zip(a, c))
        # equal codes are equal names, across the four arrays
        flat_c, flat_a = np.concatenate(codes), np.concatenate([np.asarray(a, str) for a in names])
        for code in np.unique(flat_c):
            assert len(set(flat_a[flat_c == code])) == 1
        assert "no such phone" not in vocab
