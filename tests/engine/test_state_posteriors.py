"""MLPG on the state posteriors (``SynthesisConfig.posterior_temperature``): forward-backward and the expected
statistics, against brute force and the dense normal equations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vsynth.stages.mlpg import StatePrecisions, mlpg
from vsynth.stages.viterbi import accumulate, backtrack, state_posteriors
from vsynth.synthesis.config import MIN_TEMPERATURE


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _brute_posteriors(Sd, T, free, temperature, steps=None):
    """Every path's likelihood summed: exp(-cost / scale) times its steps' weights (``steps[k, j]``; 1 each)."""
    L, N = Sd.shape
    scale = np.median(Sd[np.isfinite(Sd)]) * temperature
    P = np.zeros((L, N))
    for path in itertools.product(range(N), repeat=L):
        if not all(free[t] or T[path[t - 1], path[t]] for t in range(1, L)):
            continue
        cost = sum(Sd[t, path[t]] for t in range(L))
        if np.isfinite(cost):
            w = np.exp(-cost / scale)
            if steps is not None:
                w *= np.prod([1.0 if free[t] else steps[path[t - 1], path[t]] for t in range(1, L)])
            for t in range(L):
                P[t, path[t]] += w
    return P / P.sum(1, keepdims=True)


def test_state_posteriors_are_the_normalised_sum_over_every_allowed_path(rng):
    L, N = 6, 3
    Sd = rng.uniform(0.5, 2.0, (L, N))
    Sd[2, 1] = np.inf                              # a state without relevant examples
    T = rng.uniform(size=(N, N)) > 0.4
    np.fill_diagonal(T, True)
    free = np.zeros(L, bool)
    free[4] = True                                 # a lifted break
    for temperature in (0.3, 1.0, 3.0):
        got = state_posteriors(Sd, T, temperature=temperature, free_rows=free, floor=0.0)
        assert np.allclose(got, _brute_posteriors(Sd, T, free, temperature), atol=1e-12)
        assert got[2, 1] == 0.0


def test_with_transition_probabilities_the_posteriors_are_the_hmms(rng):
    """Each path weighed by its steps' probabilities too (an HMM); the same evidence with every allowed step
    weighing 1 gives other posteriors."""
    L, N = 6, 3
    Sd = rng.uniform(0.5, 2.0, (L, N))
    T = np.array([[1, 1, 1], [0, 1, 1], [1, 0, 1]], bool)
    P = np.where(T, rng.uniform(0.1, 1.0, (N, N)), 0.0)
    P /= P.sum(1, keepdims=True)
    free = np.zeros(L, bool)
    free[3] = True
    got = state_posteriors(Sd, T, temperature=0.5, free_rows=free, floor=0.0, probabilities=P)
    assert np.allclose(got, _brute_posteriors(Sd, T, free, 0.5, steps=P), atol=1e-12)
    assert not np.allclose(got, state_posteriors(Sd, T, temperature=0.5, free_rows=free, floor=0.0), atol=1e-3)


def test_transition_probabilities_count_the_corpus_steps_within_sentences():
    from vsynth.stages.states import transition_probabilities

    labels = np.array([0, 0, 1, 2, 2, 2, 0, 1, 1, 2])   # two sentences: frames 0-5 and 6-9
    offsets = np.array([0, 6, 10])
    T = np.ones((3, 3), bool)
    T[2, 1] = False                                     # a step no one took, forbidden
    P = transition_probabilities(labels, offsets, T, smoothing=0.0)
    # 0 -> 0 once, 0 -> 1 twice; 1 -> 2 twice, 1 -> 1 once; 2 -> 2 twice (2 -> 0 at the boundary is not a step)
    np.testing.assert_allclose(P, [[1 / 3, 2 / 3, 0], [0, 1 / 3, 2 / 3], [0, 0, 1]])
    S = transition_probabilities(labels, offsets, T, smoothing=1.0)
    np.testing.assert_allclose(S[2], [1 / 4, 0, 3 / 4])  # a pseudo-step on each allowed step, none on 2 -> 1
    np.testing.assert_allclose(S.sum(1), 1.0)
    flat = transition_probabilities(labels, offsets, T, smoothing=1e9)
    np.testing.assert_allclose(flat, T / T.sum(1, keepdims=True), atol=1e-8)
    with pytest.raises(ValueError, match="smoothing"):
        transition_probabilities(labels, offsets, T, smoothing=-1.0)


def test_at_a_small_temperature_the_posteriors_are_the_best_path(rng):
    L, N = 40, 12
    T = rng.uniform(size=(N, N)) > 0.5
    np.fill_diagonal(T, True)
    Sd = rng.uniform(1.0, 5.0, (L, N))
    walk = [0]                                     # a path the transitions allow, made clearly the best
    for _ in range(L - 1):
        walk.append(int(rng.choice(np.flatnonzero(T[walk[-1]]))))
    Sd[np.arange(L), walk] = 0.2
    SD, bp = accumulate(Sd, T)
    best = backtrack(SD, bp)
    assert np.array_equal(best, walk)
    got = state_posteriors(Sd, T, temperature=MIN_TEMPERATURE, path=best)
    assert np.array_equal(got.argmax(1), best) and (got.max(1) > 0.99).all()
    # where the scaled pass underflows, the best path stands in: at frame 9 the state that leads on (2) is a
    # whole median behind state 0, which cannot reach frame 10's only state (1)
    T3 = np.ones((3, 3), bool)
    T3[0, 1] = False
    far = np.ones((20, 3))
    far[9] = [0.0, np.inf, 1.0]
    far[10] = [np.inf, 0.0, np.inf]
    SD, bp = accumulate(far, T3)
    best = backtrack(SD, bp)
    assert best[9] == 2
    got = state_posteriors(far, T3, temperature=1e-4, path=best)
    assert np.array_equal(got, np.eye(3)[best])
    with pytest.raises(ValueError, match="underflow"):
        state_posteriors(far, T3, temperature=1e-4)


def _block_covariances(rng, N, k, m):
    """Covariances whose structure is the one StatePrecisions assumes: the first m dimensions (positions and
    velocities) jointly, each other dimension with its own velocity only."""
    covs = np.zeros((N, 2 * k, 2 * k))
    idx = np.r_[0:m, k:k + m]
    for n in range(N):
        A = rng.normal(size=(2 * m, 2 * m))
        covs[n][np.ix_(idx, idx)] = A @ A.T + 0.5 * np.eye(2 * m)
        for d in range(m, k):
            B = rng.normal(size=(2, 2))
            covs[n][np.ix_([d, d + k], [d, d + k])] = B @ B.T + 0.5 * np.eye(2)
    return covs


def _dense_expected(means, covs, G):
    """argmax_c sum_t sum_j G[t, j] log N(o_t; mu_j, C_j), by the dense normal equations."""
    L, N = G.shape
    k = means.shape[1] // 2
    AtA = np.zeros((L * k, L * k))
    Atb = np.zeros(L * k)
    for t in range(L):
        W = np.zeros((2 * k, L * k))
        W[:k, t * k:(t + 1) * k] = np.eye(k)
        if t:
            W[k:, t * k:(t + 1) * k] = np.eye(k)
            W[k:, (t - 1) * k:t * k] = -np.eye(k)
        else:
            W = W[:k]
        for j in range(N):
            if G[t, j] == 0:
                continue
            mu, C = (means[j], covs[j]) if t else (means[j, :k], covs[j, :k, :k])
            P = np.linalg.inv(C)
            AtA += G[t, j] * W.T @ P @ W
            Atb += G[t, j] * W.T @ P @ mu
    return np.linalg.solve(AtA, Atb).reshape(L, k)


def test_mlpg_on_posteriors_solves_the_expected_likelihood(rng):
    N, k, m, L = 5, 4, 2, 9
    means = rng.normal(size=(N, 2 * k))
    covs = _block_covariances(rng, N, k, m)
    G = rng.uniform(size=(L, N)) * (rng.uniform(size=(L, N)) > 0.4)
    G[:, 0] += 0.1
    G /= G.sum(1, keepdims=True)
    prec = StatePrecisions(means, covs, coupled_dims=m)
    got = mlpg(np.zeros(L, np.int64), prec, occupancy=G)
    assert np.allclose(got, _dense_expected(means, covs, G), atol=1e-5)
    # one-hot posteriors are the best path's system
    states = rng.integers(0, N, L)
    onehot = np.eye(N)[states]
    assert np.allclose(mlpg(states, prec, occupancy=onehot), mlpg(states, prec), atol=1e-6)
    # two equally likely states: the trajectory lies between their means
    half = np.zeros((L, N))
    half[:, 1] = half[:, 3] = 0.5
    mid = mlpg(np.zeros(L, np.int64), prec, occupancy=half)
    lo, hi = np.minimum(means[1, :k], means[3, :k]), np.maximum(means[1, :k], means[3, :k])
    assert ((mid[L // 2] > lo - 1e-6) & (mid[L // 2] < hi + 1e-6)).all()


def test_synthesis_on_the_posteriors_reports_the_best_path_and_moves_the_trajectory(small_model, small_corpus):
    from vsynth.errors import ParameterError
    from vsynth.synthesis import SynthesisConfig, synthesise

    y, sr = small_corpus.audio(0)
    seg = small_corpus.segments[0]
    hard = synthesise(small_model, y, sr, seg, config=SynthesisConfig())
    soft = synthesise(small_model, y, sr, seg, config=SynthesisConfig(posterior_temperature=1.0))
    assert np.array_equal(hard.trace.state_path, soft.trace.state_path)     # the best path is still reported
    gap = np.abs(soft.trace.positions - hard.trace.positions).max()
    assert 1e-2 < gap < 10 * np.abs(hard.trace.positions).max()
    assert np.isfinite(soft.meshes).all()
    with pytest.raises(ParameterError, match="posterior_temperature=0.01 must be 0"):
        SynthesisConfig(posterior_temperature=0.01)


def test_the_corpus_step_frequencies_weigh_the_posteriors_offline_and_live(small_model, small_corpus):
    """``transitions='frequencies'``: the same best path, other posteriors (rows still distributions over states
    the transitions allow), and live mode's smoother weighs its steps the same way."""
    from vsynth.errors import ParameterError
    from vsynth.live import LiveSynthesiser
    from vsynth.synthesis import SynthesisConfig, synthesise

    y, sr = small_corpus.audio(2)
    seg = small_corpus.segments[2]
    binary = synthesise(small_model, y, sr, seg, config=SynthesisConfig(transitions="binary"))
    freq = synthesise(small_model, y, sr, seg, config=SynthesisConfig(transitions="frequencies"))
    assert np.array_equal(binary.trace.state_path, freq.trace.state_path)  # eq. 3 keeps the binary T
    g = np.asarray(freq.trace.posteriors, np.float64)
    np.testing.assert_allclose(g.sum(1), 1.0, atol=1e-5)
    assert np.abs(g - np.asarray(binary.trace.posteriors)).max() > 0.05
    assert np.abs(freq.trace.positions - binary.trace.positions).max() > 1e-2
    from vsynth.live.stream import PhoneStream

    rows = {}
    for kind in ("binary", "frequencies"):
        live = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), lag_frames=2,
                               config=SynthesisConfig(transitions=kind))
        for i in range(0, len(y), sr // 20):
            live.push(y[i:i + sr // 20], final=i + sr // 20 >= len(y))
        rows[kind] = np.stack(live.posterior_rows)
    np.testing.assert_allclose(rows["frequencies"].sum(1), 1.0, atol=1e-5)
    assert np.abs(rows["frequencies"] - rows["binary"]).max() > 0.05
    with pytest.raises(ParameterError, match="transitions='uniform' is not one of frequencies, binary"):
        SynthesisConfig(transitions="uniform")


def test_the_articulation_gain_opens_vowels_further_and_keeps_closures(small_model, small_corpus):
    """A gain above 1 moves MLPG's targets away from the rest pose: the lips open further at the open vowels,
    every p, b, m still closes, and a gain of 1 is the state means themselves."""
    from vsynth.evaluation.metrics import _landmark, opening, score
    from vsynth.synthesis import SynthesisConfig, synthesise
    from vsynth.synthesis.prepare import articulated_means
    from vsynth.synthesis.prior import phone_means

    assert articulated_means(small_model, 1.0) is np.asarray(small_model.states.means_)
    k = small_model.positions.shape[1]
    rest = phone_means(small_model)["sil"]
    g = articulated_means(small_model, 1.5)
    np.testing.assert_allclose(g[:, :k] - rest, 1.5 * (small_model.states.means_[:, :k] - rest), rtol=1e-5, atol=1e-4)
    y, sr = small_corpus.audio(1)
    seg = small_corpus.segments[1]
    up, lo = _landmark(small_model.regions, "landmark_upper_lip"), _landmark(small_model.regions, "landmark_lower_lip")
    curves = {}
    for gain in (1.0, 1.3):
        r = synthesise(small_model, y, sr, seg, config=SynthesisConfig(articulation_gain=gain))
        curves[gain] = opening(r.meshes, up, lo, vertical=True)
        truth = np.asarray(small_corpus.sentence_frames(1))[:len(r.meshes)]
        scores = score(r.meshes[:len(truth)], truth, regions=small_model.regions, fps=small_model.fps, segments=seg)
        assert scores["closure_rate"] == 1.0, gain
    fps = small_model.fps
    vowels = [i for i, p in enumerate(seg.labels) if p in ("aa", "ae", "ah", "ao", "aw", "ay")]
    assert vowels
    peaks = {gain: np.array([c[int(seg.starts[i] * fps):int(seg.ends[i] * fps) + 1].max() for i in vowels])
             for gain, c in curves.items()}
    assert (peaks[1.3] > peaks[1.0]).mean() >= 0.75 and peaks[1.3].mean() > peaks[1.0].mean() + 0.5


def test_the_path_certainty_is_kept_saved_and_checked(small_model, small_corpus, tmp_path):
    """The posterior of the path's state at each frame is in the trace (all 1 for the best path alone), goes
    through a result file, and a file whose certainty is not a probability is refused in one line."""
    import json

    from vsynth.errors import VSynthError
    from vsynth.io.npfiles import save_npz
    from vsynth.synthesis import Result, SynthesisConfig, synthesise

    y, sr = small_corpus.audio(0)
    seg = small_corpus.segments[0]
    soft = synthesise(small_model, y, sr, seg)
    c = soft.trace.certainty
    assert c.shape == (soft.n_frames,) and 0 <= c.min() and c.max() <= 1 and 0.2 < c.mean() < 1.0
    assert np.allclose(synthesise(small_model, y, sr, seg, config=SynthesisConfig(posterior_temperature=0.0))
                       .trace.certainty, 1.0)
    path = soft.save(tmp_path / "r.npz")
    np.testing.assert_array_equal(Result.load(path).trace.certainty, c)
    with np.load(path, allow_pickle=False) as z:
        h = json.loads(str(z["header"]))
        arrays = {k: z[k] for k in z.files if k != "header"}
    arrays["certainty"] = np.full_like(c, 1.5)
    save_npz(tmp_path / "bad.npz", h, arrays)
    with pytest.raises(VSynthError, match="member 'certainty' has shape .* or values outside 0-1"):
        Result.load(tmp_path / "bad.npz")


def test_the_state_posteriors_are_kept_saved_and_checked(small_model, small_corpus, tmp_path):
    """The whole posterior matrix MLPG blended is in the trace (rows summing to 1, the certainty its value at the
    path; None for the best path alone), goes through a result file to the bit, an older file without it still
    loads, and a file whose posteriors are of the wrong shape or not probabilities is refused in one line."""
    import json

    from vsynth.errors import VSynthError
    from vsynth.io.npfiles import save_npz
    from vsynth.synthesis import Result, SynthesisConfig, synthesise

    y, sr = small_corpus.audio(0)
    seg = small_corpus.segments[0]
    soft = synthesise(small_model, y, sr, seg)
    tr = soft.trace
    P = tr.posteriors
    L = soft.n_frames
    assert P.dtype == np.float32 and P.shape == tr.Sd.shape == (L, small_model.states.n_states)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-5)
    assert 0 <= P.min() and P.max() <= 1 and (P > 0).sum(axis=1).mean() > 1.05  # it blends, somewhere
    np.testing.assert_array_equal(P[np.arange(L), tr.state_path], tr.certainty)
    assert synthesise(small_model, y, sr, seg, config=SynthesisConfig(posterior_temperature=0.0)).trace.posteriors \
        is None
    path = soft.save(tmp_path / "r.npz")
    back = Result.load(path).trace
    assert back.posteriors.dtype == np.float32
    np.testing.assert_array_equal(back.posteriors, P)
    np.testing.assert_array_equal(back.certainty, tr.certainty)
    with np.load(path, allow_pickle=False) as z:
        h = json.loads(str(z["header"]))
        arrays = {k: z[k] for k in z.files if k != "header"}
    old = {k: v for k, v in arrays.items() if k != "posteriors"}  # a result saved before the member existed
    save_npz(tmp_path / "old.npz", h, old)
    assert Result.load(tmp_path / "old.npz").trace.posteriors is None
    bad_values = P.copy()
    bad_values[3, 0] = 1.5
    nan = P.copy()
    nan[5, 2] = np.nan
    for name, bad in (("columns", P[:, :-1]), ("frames", P[:-1]), ("flat", P.ravel()), ("above", bad_values),
                      ("below", -P), ("nan", nan)):
        save_npz(tmp_path / f"bad_{name}.npz", h, {**arrays, "posteriors": bad})
        with pytest.raises(VSynthError, match=r"member 'posteriors' has shape .* or values outside 0-1") as e:
            Result.load(tmp_path / f"bad_{name}.npz")
        assert "\n" not in str(e.value) and f"expected ({L}, {P.shape[1]})" in str(e.value), name
