"""The phonetic prior and the confidence that weighs the acoustic evidence against it."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.synthesis import SynthesisConfig, synthesise
from vsynth.synthesis.prior import Evidence, confidence, evidence, phonetic_prior


def test_weighing_follows_the_audio_when_confident_and_the_prior_when_not():
    Sd = np.array([[1.0, 3.0, np.inf], [1.0, 3.0, np.inf]], np.float32)
    D = np.array([[2.0, 0.0, 0.5], [2.0, 0.0, 0.5]], np.float32)
    S = Evidence(confidence=np.array([1.0, 0.0], np.float32), prior_distances=D, weight=1.0).weigh(Sd)
    assert np.argmin(S[0]) == 0  # confident: the acoustic best
    assert np.argmin(S[1]) == 1  # no confidence: the prior's best
    assert np.isfinite(S).all()  # a state without examples is the row's worst acoustic cost, not impossible
    assert S[0, 2] > S[0, 1] > S[0, 0]


def test_at_a_silence_a_state_without_examples_costs_the_rows_worst_so_the_prior_decides():
    """Which units were ranked for a silence says nothing about the mouth: at a silent frame a state without a
    relevant example costs the row's worst acoustic cost, not one (median) more, so at the low confidence a silence
    has the prior's rest state wins even when no ranked unit passes through it."""
    Sd = np.array([[1.0, 1.2, np.inf]] * 2, np.float32)  # state 2: the prior's rest state, no relevant example
    D = np.array([[0.20, 0.08, 0.04]] * 2, np.float32)
    c = np.array([0.05, 0.05], np.float32)
    S = Evidence(confidence=c, prior_distances=D, weight=0.5, silence=np.array([True, False])).weigh(Sd)
    assert np.argmin(S[0]) == 2  # silent: the prior decides
    assert np.argmin(S[1]) == 1  # speech: a state the units support comes first
    assert S[0, 2] - S[1, 2] == pytest.approx(-0.05)  # the confidence times the margin of one median


def test_interpolation_baseline_is_the_prior(small_model, small_corpus):
    from vsynth.evaluation.baselines import viseme_interpolation

    y, sr = small_corpus.audio(3)
    seg = small_corpus.segments[3]
    L = max(int(round(len(y) / sr * small_model.fps)), 2)
    np.testing.assert_allclose(viseme_interpolation(small_model, y, sr, seg),
                               small_model.meshes(phonetic_prior(small_model, seg, L)), atol=1e-5)


def _take(voice="flite:awb", i=2):
    from vsynth.evaluation.evaluate import heldout_takes

    return heldout_takes(n_sentences=i + 1, voice=voice)[i][0]


def test_confidence_is_lower_when_the_phones_do_not_match_the_audio(small_model):
    from vsynth.io.labels import Segments
    from vsynth.synthesis.stages import target_features

    t = _take()
    L = len(t.frames)
    feats = target_features(small_model, t.audio, t.sr, L)
    right = confidence(small_model, feats, t.segments)
    s = t.segments
    wrong = Segments(starts=s.starts, ends=s.ends, labels=tuple(reversed(s.labels)))  # the same times, other phones
    assert right.shape == (L,) and 0 <= right.min() and right.max() <= 1
    assert right.mean() > 1.5 * confidence(small_model, feats, wrong).mean()
    assert evidence(small_model, feats, s, config=SynthesisConfig(prior_weight=0)) is None


def test_noise_for_audio_falls_back_on_the_phones(small_model):
    """Audio that carries no speech at all (noise in place of the voice): with the prior the hybrid stays
    near what the phones say (viseme interpolation's shapes); without it, it follows the noise, away from them.
    Either way it is no worse than the phones alone: MLPG on the state posteriors averages what the noise
    suggests, so the hybrid without the prior need not be worse than with it against the truth, and its
    distance from the phones' shapes is what shows the prior at work."""
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.metrics import score

    t = _take()
    noise = np.random.default_rng(0).normal(0, 0.05, len(t.audio)).astype(np.float32)
    on = synthesise(small_model, noise, t.sr, t.segments)
    off = synthesise(small_model, noise, t.sr, t.segments, prior_weight=0.0)
    interp = viseme_interpolation(small_model, noise, t.sr, t.segments)
    lve = {k: score(v[:len(t.frames)], t.frames[:len(v)], regions=small_model.regions, fps=60.0)["lve_mm2"]
           for k, v in (("on", on.meshes), ("off", off.meshes), ("interp", interp))}
    assert on.trace.confidence.mean() < 0.3
    n = min(len(on.meshes), len(off.meshes), len(interp))
    near = {k: np.linalg.norm(v[:n] - interp[:n], axis=2).mean() for k, v in (("on", on.meshes), ("off", off.meshes))}
    assert near["on"] < 0.5 * near["off"], near
    assert lve["on"] <= 1.1 * lve["interp"]


def test_confidence_is_saved_with_the_result(small_model, tmp_path):
    from vsynth.synthesis import Result

    t = _take()
    r = synthesise(small_model, t.audio, t.sr, t.segments)
    assert not np.allclose(r.trace.confidence, 1.0)
    back = Result.load(r.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.trace.confidence, r.trace.confidence)
    paper = synthesise(small_model, t.audio, t.sr, t.segments, config=SynthesisConfig.paper())
    assert np.all(paper.trace.confidence == 1.0)


@pytest.mark.parametrize("weight", [0.0, 1.0])
def test_prior_weight_is_a_lever(weight):
    from vsynth.synthesis.config import levers

    lv = {x.name: x for x in levers()}["prior_weight"]
    assert lv.flag == "--prior-weight" and lv.range == (0.0, 100.0)
    assert SynthesisConfig(prior_weight=weight).prior_weight == weight
    assert SynthesisConfig.paper().prior_weight == 0.0


def test_leading_silence_rests_unless_the_audio_says_otherwise(small_model):
    """Held-out s007 ("We watched the white whale ..."): in the leading silence the prior gives the audio no
    weight and keeps the mouth near the speaker's own rest (within 1 mm of the truth's opening) and never more
    open than it (on generator 3 the acoustic evidence opened it wide), and a non-silent stretch labelled silence
    counts as evidence again.  (Until s13 the test asked for no more opening than the acoustic evidence alone
    gives; on the states clustered in the state space that evidence closes the lips in this silence, 0.1 mm
    against the truth's 2.9, so the comparison is now with the truth the test is about.)"""
    from vsynth.evaluation.evaluate import heldout_takes
    from vsynth.evaluation.metrics import opening

    t, _ = heldout_takes(n_sentences=1)[0]
    up, lo = int(small_model.regions["landmark_upper_lip"][0]), int(small_model.regions["landmark_lower_lip"][0])
    n = int(t.segments.ends[0] * 60) - 3  # the leading silence, before the anticipation of the first phone
    rest = synthesise(small_model, t.audio, t.sr, t.segments)
    truth = opening(t.frames[:n], up, lo, vertical=True).mean()
    ours = opening(rest.meshes[:n], up, lo, vertical=True).mean()
    assert rest.trace.confidence[:n].max() < 0.2
    assert ours <= truth + 0.25 and abs(ours - truth) < 1.0, (ours, truth)
    # speech where the labels say silence: the front end hears it, the confidence rises
    seg = t.segments
    from vsynth.io.labels import Segments

    all_sil = Segments(starts=seg.starts[:1], ends=seg.ends[-1:], labels=("sil",))
    from vsynth.synthesis.stages import target_features

    c = confidence(small_model, target_features(small_model, t.audio, t.sr, len(t.frames)), all_sil)
    assert c[n + 20:n + 60].mean() > 0.5 > c[:n].mean()
