"""Real human recordings and repeated-syllable stimuli: the voices a model never heard."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.evaluation.real_voices import RECORDINGS, load_recording, real_takes, real_voices_table
from vsynth.evaluation.syllables import CONTRAST_SHARE, STIMULI, syllable_contrasts, syllable_scores, syllable_takes
from vsynth.synthesis import synthesise


def test_every_real_recording_loads_with_phones_covering_it():
    assert {r.name for r in RECORDINGS} == {"arctic_a0009", "arctic_a0007", "alsa"}
    for rec in RECORDINGS:
        audio, sr, seg = load_recording(rec)
        dur = len(audio) / sr
        assert 2.5 < dur < 12 and np.abs(audio).max() > 0.05
        assert seg.ends[-1] == pytest.approx(dur, abs=0.05) and len(seg.labels) > 15
        assert sum(p in ("p", "b", "m", "f", "v") for p in seg.labels) >= 1 or rec.name == "alsa"
    # the hand labels of a0009 say what its transcript says
    audio, sr, seg = load_recording(RECORDINGS[0])
    assert seg.labels[:5] == ("sil", "hh", "iy", "t", "er")


def test_a_missing_recording_is_one_line_naming_the_package(monkeypatch, tmp_path):
    from dataclasses import replace

    from vsynth.errors import VSynthError

    rec = replace(RECORDINGS[2], files=(tmp_path / "alsa" / "Front_Center.wav",))
    with pytest.raises(VSynthError, match="install the apt package alsa-utils"):
        load_recording(rec)


def test_contrast_of_a_hand_made_curve():
    from vsynth.io.labels import Segments

    seg = Segments(starts=np.array([0.0, 0.1, 0.3, 0.4, 0.6]), ends=np.array([0.1, 0.3, 0.4, 0.6, 0.7]),
                   labels=("sil", "m", "aa", "m", "aa"))
    t = np.arange(42) / 60
    opening = np.where((t >= 0.3) & (t < 0.4), 10.0, 0.0) + np.where(t >= 0.6, 6.0, 0.0)
    np.testing.assert_allclose(syllable_contrasts(opening, seg, fps=60), [10.0, 6.0])


def test_spread_round_contrast_of_a_hand_made_width_curve():
    """Each spread vowel against its rounded neighbouring vowels (the larger of their minima), consonants between
    them ignored; a spread vowel with no rounded vowel beside it is left out."""
    from vsynth.evaluation.syllables import rounding_contrasts
    from vsynth.io.labels import Segments

    labels = ("uw", "w", "iy", "w", "uw", "w", "iy", "aa")
    seg = Segments(starts=np.arange(8) * 0.1, ends=np.arange(1, 9) * 0.1, labels=labels)
    t = np.arange(48) / 60
    width = np.full(48, 40.0)
    for i, w in ((0, 36.0), (2, 48.0), (4, 38.0), (6, 45.0)):   # uw 36, iy 48, uw 38, iy 45 mm
        width[(t >= 0.1 * i) & (t < 0.1 * (i + 1))] = w
    # iy 48 between uw 36 and uw 38: 48 - 38; iy 45 after uw 38 (and before aa, not rounded): 45 - 38
    np.testing.assert_allclose(rounding_contrasts(width, seg, fps=60), [10.0, 7.0])
    seg2 = Segments(starts=seg.starts[5:], ends=seg.ends[5:], labels=labels[5:])
    assert len(rounding_contrasts(width, seg2, fps=60)) == 0


def test_wee_woo_alternates_lip_width_in_the_truth_and_the_table_reports_it(small_model):
    """The virtual speaker spreads /iy/ and rounds /uw/ (its lip width alternates, as viseme interpolation's does),
    which the vertical contrast cannot see: interpolation's vowels there open less than the /w/ beside them."""
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.syllables import syllables_table

    sp = syllable_takes("espeak:en", stimuli={"wee woo": STIMULI["wee woo"]})["wee woo"]
    interp = viseme_interpolation(small_model, sp.audio, sp.sr, sp.segments)
    s = syllable_scores(interp, interp, segments=sp.segments, regions=small_model.regions, fps=60.0, truth=sp.frames)
    assert s["rounding_syllables"] == 3
    assert s["truth_rounding_mm"] > 1.0 and s["interp_rounding_mm"] > 1.0
    assert s["rounding_rate"] == 1.0                      # interpolation against itself
    assert s["interp_contrast_mm"] < 0                     # the vertical contrast has the wrong sign here
    table = syllables_table([{"voice": "espeak:en", "stimulus": "wee woo", "method": "hybrid", **s}])
    assert "spread / round" in table and "3 / 3;" in table


@pytest.fixture(scope="module")
def unheard(small_model):
    """Festival's ked (a diphone voice of a real person: in no corpus, and kept out of the front end's
    training) saying "pa pa pa ..." and "ma ma ma ..." through a model it never heard."""
    takes = syllable_takes("festival:ked", stimuli={k: STIMULI[k] for k in ("pa pa pa", "ma ma ma", "ba da ga")})
    from vsynth.evaluation.baselines import viseme_interpolation

    out = {}
    for name, sp in takes.items():
        interp = viseme_interpolation(small_model, sp.audio, sp.sr, sp.segments)
        hyb = synthesise(small_model, sp.audio, sp.sr, sp.segments)
        acoustic = synthesise(small_model, sp.audio, sp.sr, sp.segments, prior_weight=0.0)
        out[name] = (sp, interp, hyb, acoustic)
    return out


def test_an_unheard_voice_opens_and_closes_on_repeated_syllables(small_model, unheard):
    """Every p, b, m closes, and the vowels open past their consonants by the issue's share of what the phones
    alone give: 60 % of interpolation's contrast, on average and on (nearly) every syllable of "pa pa pa" and
    "ma ma ma" (one miss allowed per stimulus on this 24-sentence model).  "ba da ga" is held to the speaker's
    own contrast instead: in festival:ked's timing its vowels after b and d last 60-85 ms and the virtual speaker
    itself opens them only 0.6 mm past their consonants (an eighth of interpolation's 4.8 mm), so a share of
    interpolation's would ask for more than the truth does; the hybrid must open them at least as far as the
    speaker.  The acoustic evidence alone, without the prior, stays below 60 %."""
    share = {}
    for name, (sp, interp, hyb, acoustic) in unheard.items():
        s = syllable_scores(hyb.meshes, interp, segments=sp.segments, regions=small_model.regions, fps=60.0,
                            truth=sp.frames)
        a = syllable_scores(acoustic.meshes, interp, segments=sp.segments, regions=small_model.regions, fps=60.0)
        assert s["syllables"] == 6
        assert s["closure_rate"] == 1.0, name  # every p, b, m closes
        share[name] = (s["contrast_mm"] / s["interp_contrast_mm"], a["contrast_mm"] / a["interp_contrast_mm"],
                       s["contrast_rate"], s["contrast_mm"], s["truth_contrast_mm"])
    for name in ("pa pa pa", "ma ma ma"):
        with_prior, _, rate, _, _ = share[name]
        assert with_prior >= CONTRAST_SHARE and rate >= 5 / 6, share
    _, _, _, contrast, truth_contrast = share["ba da ga"]
    assert truth_contrast > 0.2 and contrast >= truth_contrast, share
    assert share["ma ma ma"][1] < CONTRAST_SHARE <= share["ma ma ma"][0], share


def test_real_voices_table_names_every_recording(small_model):
    from vsynth.evaluation.real_voices import real_voices_job
    from vsynth.jobs import run

    rows = run(real_voices_job(small_model, recordings=RECORDINGS[:1]))
    assert {r["method"] for r in rows} == {"interpolation", "hybrid"}
    text = real_voices_table(rows)
    assert "arctic_a0009" in text and "| labels |" in text
    rec, sp = real_takes(recordings=RECORDINGS[:1])[0]
    assert len(sp.frames) == round(len(sp.audio) / sp.sr * 60) and sp.voice["voice"] == "arctic_a0009"


def test_live_mode_on_a_real_recording_beats_interpolation_and_its_old_self(small_model):
    """A real human recording streamed through live mode (its own phones, lag 2): with the fixed-lag state
    posteriors the lips are nearer the truth than viseme interpolation's (phones alone) and than live mode's old
    best path on the plain state means, and at least as much in step with the truth's opening."""
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.metrics import score
    from vsynth.live import LiveSynthesiser, PhoneStream
    from vsynth.synthesis import SynthesisConfig

    (rec, sp), = real_takes(recordings=RECORDINGS[:1])  # arctic_a0009, a man reading a sentence
    runs = {}
    before = SynthesisConfig(live_posterior_temperature=0.0, articulation_gain=1.0)
    for name, cfg in (("now", None), ("before", before)):
        live = LiveSynthesiser(small_model, sr=sp.sr, phones=PhoneStream(sp.segments), lag_frames=2, config=cfg,
                               keep_trace=False)
        step = sp.sr // 50
        for i in range(0, len(sp.audio), step):
            live.push(sp.audio[i:i + step], final=i + step >= len(sp.audio))
        runs[name] = small_model.meshes(live.positions)
    runs["interpolation"] = viseme_interpolation(small_model, sp.audio, sp.sr, sp.segments)
    s = {}
    for name, p in runs.items():
        n = min(len(p), len(sp.frames))
        s[name] = score(p[:n], sp.frames[:n], regions=small_model.regions, fps=small_model.fps, segments=sp.segments)
    lve = {k: v["lve_mm2"] for k, v in s.items()}
    assert lve["now"] < lve["interpolation"] and lve["now"] < lve["before"], lve
    assert s["now"]["lip_open_r"] >= s["interpolation"]["lip_open_r"] - 0.02, s
