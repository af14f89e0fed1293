"""What a unit swap changed (vsynth.synthesis.compare.result_change) and what a ranking cost is made
of (cost_breakdown): the studio's swap report and its one cost definition (issue 24)."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.synthesis import SynthesisConfig, resynthesise, synthesise
from vsynth.synthesis.compare import cost_breakdown, result_change


@pytest.fixture(scope="module")
def result(small_model, small_corpus):
    y, sr = small_corpus.audio(3)
    return synthesise(small_model, y, sr, small_corpus.segments[3], truth=np.asarray(small_corpus.sentence_frames(3)))


def test_a_swap_that_moves_the_path_reports_its_frames(small_model, result):
    # the lowest-ranked candidate of a phone (longest first) moves the path somewhere: many swaps change
    # nothing (the path's states stay reachable), so take the first that does
    sels = result.trace.selections
    order = sorted((i for i, s in enumerate(sels) if len(s.candidates) > 3), key=lambda i: sels[i].start - sels[i].stop)
    for k in order[:8]:
        unit = int(sels[k].candidates[-1])
        after = resynthesise(small_model, result, segment=k, unit=unit)
        ch = result_change(result, after)
        if not ch.identical:
            break
    expect = np.asarray(result.trace.state_path) != np.asarray(after.trace.state_path)
    np.testing.assert_array_equal(ch.path_changed, expect)
    assert ch.swaps == {k: unit} and k in ch.segments
    move = np.linalg.norm(np.asarray(result.meshes) - np.asarray(after.meshes), axis=2)
    assert ch.max_move_mm == pytest.approx(move.max(), rel=1e-5)
    if ch.frames_changed:
        runs = ch.runs()
        assert sum(b - a for a, b in runs) == ch.frames_changed
        assert all(expect[a:b].all() and (a == 0 or not expect[a - 1]) for a, b in runs)
    assert not ch.identical
    # a reason only when the path stayed and the faces moved: MLPG follows the state posteriors
    assert ch.reason == "" if ch.frames_changed else "MLPG follows the state posteriors" in ch.reason


def _variant(result, k, *, forced_meta=None, **sel_changes):
    """``result`` with selection ``k`` changed and (optionally) a unit forced in its meta; same frames."""
    import copy
    import dataclasses

    r = copy.copy(result)
    r.trace = copy.copy(result.trace)
    sels = list(result.trace.selections)
    sels[k] = dataclasses.replace(sels[k], **sel_changes)
    r.trace.selections = sels
    r.meta = {**result.meta, "forced": forced_meta or {}}
    return r


def test_a_swap_that_changes_nothing_says_why(result):
    assert result_change(result, result).reason == "the two results have the same units and the same state path"
    k = 1
    sel = result.trace.selections[k]
    u = int(sel.candidates[0])
    # the phone already used only that unit
    before = _variant(result, k, n_used=1)
    ch = result_change(before, _variant(before, k, forced_meta={str(k): u}, forced=u))
    assert ch.identical and ch.swaps == {k: u} and ch.segments == []
    assert ch.reason == f"unit {u} was already the only unit used for phone {k}"
    # the units changed, but the path (and the faces) did not
    ch = result_change(result, _variant(result, k, forced_meta={str(k): u}, forced=u))
    assert ch.identical and ch.segments == [k]
    assert ch.reason.startswith(f"the state path is identical at every frame: during phone {k} ({sel.phone}, "
                                f"frames {sel.start}-{sel.stop})")


def test_the_cost_breakdown_is_the_ranking_cost(small_model, small_corpus, result):
    sel = result.trace.selections[2]
    b = cost_breakdown(small_model, result, 2)
    np.testing.assert_array_equal(b.candidates, sel.candidates)
    assert b.median is not None and b.median > 0
    np.testing.assert_allclose(b.dtw / b.median + b.context, sel.costs, rtol=1e-9)
    assert (b.context >= -1e-9).all()  # the phonetic-context part is a non-negative mismatch cost
    assert b.rank_of(int(sel.candidates[1])) == 1 and b.rank_of(-5) == -1
    # without the context cost, the ranking cost is the DTW cost itself
    y, sr = small_corpus.audio(3)
    plain = synthesise(small_model, y, sr, small_corpus.segments[3], config=SynthesisConfig(context_weight=0.0))
    b0 = cost_breakdown(small_model, plain, 2)
    assert b0.median is None
    np.testing.assert_allclose(b0.dtw, plain.trace.selections[2].costs, rtol=1e-9)
