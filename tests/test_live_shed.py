"""Load shedding in simulated time: a slow step is injected, the audio arrives on a simulated clock.

No wall clock is read: the synthesiser's clock is a :class:`SimClock` that only the injected slow steps
advance (real computation takes no simulated time), so every figure here is exact and load-free.
"""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.errors import ParameterError
from vsynth.live import LiveSynthesiser, PhoneStream
from vsynth.live.shed import SHED_STEPS, ShedController, ShedPolicy

CHUNK_S = 0.05


class SimClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def slow(monkeypatch, clock, target: str, cost, *, until=None):
    """Make ``target`` (``module:function``) cost ``cost(*args)`` simulated seconds per call (until the
    simulated time ``until``)."""
    import importlib

    mod, name = target.split(":")
    mod = importlib.import_module(mod)
    real = getattr(mod, name)

    def wrapped(*a, **k):
        if until is None or clock.t < until:
            clock.t += cost(*a)
        return real(*a, **k)

    monkeypatch.setattr(mod, name, wrapped)


def stream(model, y, sr, seg, *, shed, clock, n_repeat=1):
    """Audio arriving in real time on ``clock`` (chunk ``k`` complete at ``(k + 1) * CHUNK_S``); each
    push takes everything that arrived while the previous one ran.  Returns the synthesiser and the
    latency of every decided frame (decided minus spoken, simulated seconds)."""
    y = np.tile(y, n_repeat)
    live = LiveSynthesiser(model, sr=sr, phones=PhoneStream(seg), shed=shed, clock=clock)
    step = int(CHUNK_S * sr)
    n = int(np.ceil(len(y) / step))
    arrival = (np.arange(n) + 1) * CHUNK_S
    lat = np.full(int(round(len(y) / sr * live.fps)) + 2, np.nan)
    k = pushes = 0
    while k < n:
        pushes += 1
        assert pushes <= n  # bounded: at most one push per chunk
        clock.t = max(clock.t, arrival[k])  # idle until the next chunk has arrived
        j = k
        while j + 1 < n and arrival[j + 1] <= clock.t:
            j += 1
        for f in live.push(y[k * step:(j + 1) * step], final=j == n - 1, arrived_at=arrival[k]):
            lat[f.index] = f.ready_at - (f.index + 0.5) / live.fps
        k = j + 1
    return live, lat[: live.n_frames]


@pytest.fixture
def sentence(small_corpus):
    y, sr = small_corpus.audio(3)
    return y, sr, small_corpus.segments[3]


def _bound(live, policy):
    """What shedding promises: the algorithmic latency, a chunk and the budget (plus a chunk's worth of
    frames for the one that waited longest in a push)."""
    return live.algorithmic_latency_s + 2 * CHUNK_S + policy.budget_s


def _after_learning(live, lat):
    """The latencies once the costs were learnt (the first pushes run on estimates of 0, and the share of
    the examples the beam keeps is known only once the coarse search ran): from 1 s on."""
    assert lat.max() < 1.0  # bounded before that too
    return lat[int(1.0 * live.fps):]


def test_a_slow_mlpg_makes_latency_grow_without_shedding_and_stay_bounded_with_it(small_model, sentence,
                                                                                   monkeypatch):
    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.trajectory:mlpg", lambda *a: 0.025)  # 3 frames a chunk: 75 ms per 50
    policy = ShedPolicy()
    queued, lat0 = stream(small_model, y, sr, seg, shed=None, clock=clock)
    assert lat0[-1] > 1.0 and lat0[-1] > lat0[len(lat0) // 2] + 0.5  # it queues: latency grows with the stream
    clock.t = 0.0
    live, lat = stream(small_model, y, sr, seg, shed=policy, clock=clock)
    assert live.n_frames == queued.n_frames == len(lat) and np.isfinite(lat).all()
    assert _after_learning(live, lat).max() <= _bound(live, policy)
    half = len(lat) // 2
    slope = np.polyfit(np.arange(half, len(lat)) / live.fps, lat[half:], 1)[0]
    assert abs(slope) < 0.05  # s of latency per s of audio: not growing
    counts = live.shed_counts
    assert counts["frames"] > 0 and counts["search"] == 0 and counts["lag"] == 0  # the first step was enough
    assert min(live.frame_shed) == 0 and max(live.frame_shed) == 1


def test_slow_distances_are_shed_by_the_coarse_search(small_model, sentence, monkeypatch):
    y, sr, seg = sentence
    clock = SimClock()
    # the distances cost 150 us per (target row x example): the full search of a chunk takes 2.7 chunks
    slow(monkeypatch, clock, "vsynth.live.synthesiser:segment_state_distances",
         lambda U, V, *a: 1.5e-4 * len(U) * len(V))
    policy = ShedPolicy()
    full, lat0 = stream(small_model, y, sr, seg, shed=None, clock=clock)
    assert lat0[-1] > 1.0
    clock.t = 0.0
    live, lat = stream(small_model, y, sr, seg, shed=policy, clock=clock)
    assert _after_learning(live, lat).max() <= _bound(live, policy)
    c = live.shed_counts
    assert c["search"] > 0 and c["frames"] > 0  # the steps before it were taken too
    # the coarse search is still a search: most states agree with the full one
    agree = np.mean(np.asarray(live.states) == np.asarray(full.states))
    assert agree > 0.3


def test_when_nothing_else_helps_the_lag_is_advanced_without_the_search(small_model, sentence, monkeypatch):
    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.synthesiser:accumulate", lambda *a: 0.03)  # per row: 3 rows a chunk
    from vsynth.live.posteriors import FixedLagPosteriors

    free_steps, advance = [], FixedLagPosteriors.advance

    def spy(self, row, *, free=False):
        free_steps.append(free)
        return advance(self, row, free=free)

    monkeypatch.setattr(FixedLagPosteriors, "advance", spy)
    policy = ShedPolicy()
    live, lat = stream(small_model, y, sr, seg, shed=policy, clock=clock)
    assert _after_learning(live, lat).max() <= _bound(live, policy)
    c = live.shed_counts
    assert c["lag"] > 0 and c["search"] >= c["lag"] and c["frames"] > 0
    assert 3 in live.frame_shed
    # greedy frames still follow the transitions (or are counted as lifted rows)
    T = small_model.states.transitions_
    s = np.asarray(live.states)
    steps_ok = T[s[:-1], s[1:]].mean()
    assert steps_ok > 0.9
    # a row whose constraint was lifted (greedy: no successor had an example) is a free step for the posteriors'
    # forward pass as well, as a Viterbi break is
    assert live.free_rows > 0 and sum(free_steps) == live.free_rows
    assert np.isfinite(live.positions).all()


def test_full_quality_returns_when_the_load_goes(small_model, sentence, monkeypatch):
    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.trajectory:mlpg", lambda *a: 0.03, until=1.5)
    live, lat = stream(small_model, y, sr, seg, shed=ShedPolicy(), clock=clock, n_repeat=2)
    levels = np.asarray(live.frame_shed)
    assert levels[: int(1.5 * live.fps)].max() >= 1
    assert (levels[-int(2 * live.fps):] == 0).all()  # the last 2 s at full quality


def test_no_policy_never_sheds(small_model, sentence, monkeypatch):
    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.trajectory:mlpg", lambda *a: 0.025)
    live, lat = stream(small_model, y, sr, seg, shed=None, clock=clock)
    assert set(live.frame_shed) == {0} and all(v == 0 for v in live.shed_counts.values())
    assert live.shedding is None and lat[-1] > 1.0


def test_the_controller_takes_the_lowest_level_that_fits_and_counts_every_step():
    c = ShedController(ShedPolicy(budget_s=0.1, release=0.5))
    assert c.choose(0.0, [0.05, 0.04, 0.02, 0.01]) == 0
    assert c.choose(0.07, [0.05, 0.04, 0.02, 0.01]) == 2  # audio that waited already: less work fits
    assert c.choose(0.2, [0.05, 0.04, 0.02, 0.01]) == 3  # nothing fits: the cheapest
    c.learn("mlpg", 0.03, 10)
    assert c.cost["mlpg"] == pytest.approx(0.003)
    c.learn("mlpg", 0.01, 10)  # cheaper: the estimate comes down by half the difference
    assert c.cost["mlpg"] == pytest.approx(0.002)
    c.learn("mlpg", 0.05, 10)  # dearer: at once
    assert c.cost["mlpg"] == pytest.approx(0.005)
    c.count(3, frames=4, skipped=3)
    c.count(1, frames=2, skipped=1)
    assert c.counts == {"frames": 4, "search": 4, "lag": 4}
    assert [s.name for s in SHED_STEPS] == ["frames", "search", "lag"]
    assert c.summary().startswith("shed: 4 frames not rendered")
    c.after(0.3)
    assert c.late_pushes == 1 and c.max_delay_s == 0.3
    with pytest.raises(ParameterError, match="budget_s=0"):
        ShedPolicy(budget_s=0)


def test_a_shed_live_run_saves_and_loads_as_a_result_with_its_shed_levels(small_model, sentence, monkeypatch,
                                                                          tmp_path):
    from vsynth.errors import VSynthError
    from vsynth.live.result import live_result
    from vsynth.synthesis.result import Result

    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.synthesiser:accumulate", lambda *a: 0.03)
    live, _ = stream(small_model, y, sr, seg, shed=ShedPolicy(), clock=clock)
    r = live_result(live)
    assert r.n_frames == live.n_frames and r.meta["live"] and r.meta["shed"] == live.shed_counts
    assert np.array_equal(r.trace.shed, live.frame_shed) and r.trace.shed.max() == 3
    assert r.trace.SD.shape == (live.n_frames, small_model.states.n_states)
    q = Result.load(r.save(tmp_path / "live.npz"))
    assert np.array_equal(q.trace.shed, r.trace.shed) and np.array_equal(q.trace.state_path, r.trace.state_path)
    r.trace.shed[0] = 7  # a level no step has: refused on load
    with pytest.raises(VSynthError, match="shed"):
        Result.load(r.save(tmp_path / "bad.npz"))
    empty = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg))
    with pytest.raises(VSynthError, match="no frames"):
        live_result(empty)


def test_the_end_of_the_stream_is_shed_too_when_its_waiting_frames_would_be_late(small_model, sentence, monkeypatch):
    """The push that ends the stream decides every frame still waiting for the lag, not only the frames it
    advances: with each MLPG solve costing 25 ms, solving them one by one would blow the budget, so it sheds."""
    y, sr, seg = sentence
    clock = SimClock()
    slow(monkeypatch, clock, "vsynth.live.trajectory:mlpg", lambda *a: 0.025)
    live = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), shed=ShedPolicy(), clock=clock, lag_frames=4)
    step = int(CHUNK_S * sr)
    for k in range(0, len(y), step):  # as the app reads a source: the stream ends with an empty final push
        clock.t = max(clock.t, (k + step) / sr)
        live.push(y[k:k + step], arrived_at=k / sr)
    waiting = live.n_rows - live.n_frames
    assert waiting >= live.lag
    t0 = clock.t
    frames = live.push(np.zeros(0, np.float32), final=True, arrived_at=t0)
    assert len(frames) >= waiting and live.n_frames == live.n_rows
    assert frames[-1].shed >= 1  # one solve for the push, not one per frame
    assert frames[-1].ready_at - t0 <= ShedPolicy().budget_s
