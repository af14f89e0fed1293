"""Live mode's fixed-lag state posteriors against the offline forward-backward they approximate."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.live.posteriors import FixedLagPosteriors, RunningMedian
from vsynth.stages.viterbi import state_posteriors


def _distances(rng, L: int, N: int) -> np.ndarray:
    """Rows that are each a permutation of the same values with the same number of infinities, so every row has
    the same median and live mode's running median is the utterance's (offline's scale)."""
    base = np.concatenate([rng.uniform(1.0, 3.0, N - 3), [np.inf] * 3])
    return np.stack([rng.permutation(base) for _ in range(L)])


def _transitions(rng, N: int) -> np.ndarray:
    T = rng.random((N, N)) < 0.3
    np.fill_diagonal(T, True)
    return T


def test_with_the_whole_future_they_are_the_offline_posteriors():
    rng = np.random.default_rng(4)
    L, N = 40, 12
    Sd, T = _distances(rng, L, N), _transitions(rng, N)
    free = np.zeros(L, bool)
    free[[9, 25]] = True  # repaired breaks: any state may follow any
    live = FixedLagPosteriors(T, temperature=0.3, floor=0.0)
    for t in range(L):
        live.advance(Sd[t], free=free[t])
    off = state_posteriors(Sd, T, temperature=0.3, free_rows=free, floor=0.0)
    got = np.stack([live.posterior(t, L - 1) for t in range(L)])
    np.testing.assert_allclose(got, off, atol=1e-5)
    # and with the steps weighed by transition probabilities, as synthesis weighs them by default
    P = np.where(T, rng.uniform(0.1, 1.0, (N, N)), 0.0)
    P /= P.sum(1, keepdims=True)
    live = FixedLagPosteriors(P, temperature=0.3, floor=0.0)
    for t in range(L):
        live.advance(Sd[t], free=free[t])
    off_p = state_posteriors(Sd, T, temperature=0.3, free_rows=free, floor=0.0, probabilities=P)
    np.testing.assert_allclose(np.stack([live.posterior(t, L - 1) for t in range(L)]), off_p, atol=1e-5)
    assert np.abs(off_p - off).max() > 1e-2


def test_a_short_lag_sees_less_of_the_future_and_the_lag_changes_the_answer():
    rng = np.random.default_rng(5)
    L, N = 30, 10
    Sd, T = _distances(rng, L, N), _transitions(rng, N)
    live = FixedLagPosteriors(T, temperature=0.3)
    for t in range(L):
        live.advance(Sd[t])
    off = state_posteriors(Sd, T, temperature=0.3)
    err = {lag: np.abs(np.stack([live.posterior(t, min(t + lag, L - 1)) for t in range(L)]) - off).max()
           for lag in (0, 2, 8)}
    assert err[0] > err[2] > err[8] > 0  # each frame of look-ahead brings the fixed-lag answer nearer
    for t in range(L):
        p = live.posterior(t, min(t + 2, L - 1))
        assert p.dtype == np.float32 and abs(float(p.sum()) - 1.0) < 1e-5 and (p >= 0).all()
        assert (p[np.isinf(Sd[t])] == 0).all()  # a state with no evidence at t has no posterior there


def test_dropped_rows_cannot_be_asked_for_and_a_row_without_evidence_is_uniform():
    T = np.ones((4, 4), bool)
    live = FixedLagPosteriors(T, temperature=0.2)
    live.advance(np.array([1.0, 2.0, 3.0, 4.0]))
    live.advance(np.full(4, np.inf))  # no state has an example: every state equally likely
    live.advance(np.array([4.0, 3.0, 2.0, 1.0]))
    np.testing.assert_allclose(live.posterior(1, 1), 0.25, atol=1e-6)  # any state may follow: all alike
    live.drop(2)
    with pytest.raises(IndexError, match="frame 1 given rows up to 2: rows 2-2 are kept"):
        live.posterior(1, 2)
    assert live.posterior(2, 2).argmax() == 3
    with pytest.raises(ValueError, match="temperature=0 must be positive"):
        FixedLagPosteriors(T, temperature=0)


def test_the_running_median_is_the_median_of_everything_so_far():
    rng = np.random.default_rng(6)
    x = np.concatenate([rng.normal(size=200), rng.integers(0, 5, 101).astype(float)])  # ties too
    med = RunningMedian()
    assert np.isnan(med.value)
    for i, v in enumerate(x):
        med.add(float(v))
        assert med.value == np.median(x[:i + 1])


def test_the_trajectory_solves_each_window_with_its_frames_posteriors_whatever_the_pushes(small_model):
    """Live MLPG keeps each decided frame's share of the soft system (computed once, when the frame is decided) and
    reads a window's frames from it: every frame's position is the last row of MLPG over the window of decided
    frames ending at it, with those frames' posteriors, however many frames each push brought."""
    from vsynth.live.stream import PhoneStream
    from vsynth.live.trajectory import IncrementalTrajectory
    from vsynth.stages.mlpg import mlpg
    from vsynth.synthesis import SynthesisConfig
    from vsynth.synthesis.prepare import prepare

    config = SynthesisConfig()
    prep = prepare(small_model, config)
    N = small_model.states.n_states
    rng = np.random.default_rng(3)
    L, window = 150, 12
    states = rng.integers(0, N, L)
    occ = np.zeros((L, N), np.float32)
    for t, s in enumerate(states):  # a few states per frame, the decided one the largest
        others = rng.choice(N, 4, replace=False)
        occ[t, others] = rng.uniform(0.05, 0.3, 4)
        occ[t, s] = 1.0
    occ /= occ.sum(axis=1, keepdims=True)
    traj = IncrementalTrajectory(prep, config, fps=small_model.fps, n_components=small_model.pca.components_.shape[0],
                                 window=window)
    t = 0
    while t < L:  # pushes of 0-9 frames: many wrap-arounds of the rows kept
        n = min(int(rng.integers(0, 10)), L - t)
        traj.extend(list(states[t:t + n]), PhoneStream(), 0.0, occupancy=occ[t:t + n])
        t += n
    expect = np.stack([mlpg(states[max(e - window, 0):e], prep.prec, occupancy=occ[max(e - window, 0):e])[-1]
                       for e in range(1, L + 1)])
    np.testing.assert_allclose(traj.positions, expect, atol=1e-4)
    # and the posteriors matter: the decided states alone give other positions
    plain = np.stack([mlpg(states[max(e - window, 0):e], prep.prec)[-1] for e in range(1, L + 1)])
    assert np.abs(traj.positions - plain).max() > 1e-2

    # with look-ahead: each push also hands over the posteriors of the frames after it (here their final ones), and
    # frame t is its own row of MLPG over the window ending at it and the `ahead` frames after it
    ahead = 3
    traj = IncrementalTrajectory(prep, config, fps=small_model.fps, n_components=small_model.pca.components_.shape[0],
                                 window=window, lookahead=ahead)
    t = 0
    while t < L:
        n = min(int(rng.integers(0, 10)), L - t)
        traj.extend(list(states[t:t + n]), PhoneStream(), 0.0, occupancy=occ[t:t + n], ahead=occ[t + n:t + n + ahead])
        t += n
    expect_ahead = np.stack([mlpg(states[max(e - window, 0):min(e + ahead, L)], prep.prec,
                                  occupancy=occ[max(e - window, 0):min(e + ahead, L)])[e - 1 - max(e - window, 0)]
                             for e in range(1, L + 1)])
    np.testing.assert_allclose(traj.positions, expect_ahead, atol=1e-4)
    assert np.abs(expect_ahead - expect).max() > 1e-2  # the frames ahead move the lips
