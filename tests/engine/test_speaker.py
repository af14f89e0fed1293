"""The virtual speaker: physics of the generated motion, determinism, phone coverage."""

from collections import defaultdict

import numpy as np
import pytest

from vsynth.phones import PHONES
from vsynth.speaker.generate import face_model, load_sentences, rearticulate, speak, speak_many
from vsynth.speech.espeak import espeak_segments
from vsynth.stages.pca import ShapePCA


@pytest.fixture(scope="module")
def spoken():
    texts = [s.text for s in load_sentences("train")[:40]]
    return speak_many(texts, rngs=[np.random.default_rng(i) for i in range(len(texts))])


def _at_centres(spoken, fn):
    out = defaultdict(list)
    for sp in spoken:
        values = fn(sp)
        for a, b, lab in sp.segments:
            out[lab].append(values[min(int(round((a + b) / 2 * 60)), len(values) - 1)])
    return {k: np.array(v) for k, v in out.items()}


def test_lips_close_at_bilabials_and_open_wide_for_aa(spoken):
    gap = _at_centres(spoken, lambda sp: face_model().lip_gap(sp.frames))
    bilabial = np.concatenate([gap[p] for p in ("p", "b", "m")])
    assert len(bilabial) > 100
    assert np.mean(bilabial < 0.3) >= 0.97          # closed (mm, measurement noise ~0.03 mm)
    vowels = np.concatenate([gap[v] for v in ("ax", "ih", "iy", "eh", "uw")])
    assert np.median(gap["aa"]) > 1.4 * np.median(vowels)
    assert np.median(gap["aa"]) > 8.0


def test_rounded_vowels_protrude_and_labiodentals_tuck(spoken):
    fm = face_model()
    up, lo = fm.n_angles // 4, 3 * fm.n_angles // 4
    prot = _at_centres(spoken, lambda sp: sp.frames[:, [up, lo], 2].mean(1))
    spread = np.concatenate([prot["iy"], prot["ih"]])
    assert np.median(np.concatenate([prot["uw"], prot["w"]])) > np.median(spread) + 2.5
    lower_z = _at_centres(spoken, lambda sp: sp.frames[:, lo, 2])
    lower_y = _at_centres(spoken, lambda sp: fm.lip_gap(sp.frames))
    fv_z = np.concatenate([lower_z["f"], lower_z["v"]])
    other = np.concatenate([lower_z[p] for p in ("t", "d", "s", "n")])
    assert np.median(fv_z) < np.median(other) - 2.0   # lower lip pulled back under the upper teeth
    assert np.median(np.concatenate([lower_y["f"], lower_y["v"]])) < np.median(
        np.concatenate([lower_y[p] for p in ("t", "d", "s", "n")]))


def test_motion_is_smooth(spoken):
    for sp in spoken:
        v = np.diff(sp.articulation, axis=0) * 60.0            # per second
        acc = np.diff(v, axis=0) * 60.0
        jaw_speed = np.abs(v[:, 0])
        assert jaw_speed.max() < 150.0                          # deg/s: physiological range
        assert np.abs(acc[:, 0]).max() < 6000.0
        # most energy of the jaw trajectory lies below 8 Hz
        spec = np.abs(np.fft.rfft(sp.articulation[:, 0] - sp.articulation[:, 0].mean())) ** 2
        freqs = np.fft.rfftfreq(len(sp.articulation), 1 / 60)
        assert spec[freqs < 8].sum() / spec.sum() > 0.97


def test_opening_and_closing_differ(spoken):
    v = np.concatenate([np.diff(sp.articulation[:, 0]) * 60 for sp in spoken])
    # closing movements are stiffer than opening ones: the jaw covers the same distance in
    # fewer frames, at a higher mean speed
    assert (v < 0).sum() < 0.97 * (v > 0).sum()
    assert np.mean(-v[v < 0]) > 1.03 * np.mean(v[v > 0])


def test_first_shape_component_is_jaw_opening(spoken):
    frames = np.concatenate([sp.frames for sp in spoken])
    jaw = np.concatenate([sp.articulation[:, 0] for sp in spoken])
    rnd = np.concatenate([sp.articulation[:, 3] for sp in spoken])
    pca = ShapePCA(30).fit(frames)
    z = pca.transform(frames)
    assert abs(np.corrcoef(z[:, 0], jaw)[0, 1]) > 0.9
    assert abs(np.corrcoef(z[:, 1], rnd)[0, 1]) > 0.8     # second: rounding / protrusion, as in the paper
    cum = np.cumsum(pca.explained_variance_ratio_)
    assert 0.90 < cum[9] < 0.99 and cum[29] > 0.99           # a realistic scree, not 7 exact dimensions


def test_faster_speech_undershoots(spoken):
    slow = speak("Bob hopes to buy a boat.", rng=np.random.default_rng(5),
                 voice={"voice": "en", "rate": 120, "pitch": 50, "range": 50}, variation=0.0)
    fast = speak("Bob hopes to buy a boat.", rng=np.random.default_rng(5),
                 voice={"voice": "en", "rate": 320, "pitch": 50, "range": 50}, variation=0.0)
    assert np.ptp(fast.articulation[:, 0]) < 0.9 * np.ptp(slow.articulation[:, 0])


def test_repeated_syllables_reach_their_vowels():
    """At diadochokinetic rates (5-6 syllables a second) the speaker opens every vowel well past its
    consonants, as a real one does (the issue-23 articulograph: 10-15 mm on every /a/ of "sa sa sa", closed
    on every /s/).  Generator 3 stayed nearly shut: contrasts of -0.8 to 1.6 mm on "sa", "ta" and "ma"."""
    from vsynth.evaluation.syllables import syllable_contrasts, syllable_takes

    takes = syllable_takes("espeak:en")            # the stimuli as the evaluation says them
    allc = []
    for name in ("pa pa pa", "ma ma ma", "sa sa sa", "ta ta ta", "pa ta ka"):
        sp = takes[name]
        contrast = syllable_contrasts(face_model().lip_gap(sp.frames), sp.segments, fps=60.0)
        assert len(contrast) == 6, name
        assert contrast.min() >= 2.5, (name, contrast.round(1))   # mm: every syllable, not on average
        allc.append(contrast)
    assert np.mean(np.concatenate(allc)) >= 5.0
    ma = takes["ma ma ma"]
    gap = face_model().lip_gap(ma.frames)
    mids = [gap[int(round((a + b) / 2 * 60))] for a, b, lab in ma.segments if lab == "m"]
    assert max(mids) < 0.3                                          # ... and every m still closes


def test_deterministic_for_a_seed_and_varied_across_takes():
    from vsynth.speech.espeak import synthesize

    a = speak("A purple plum fell.", rng=np.random.default_rng(3))
    synthesize("Something else first, to change eSpeak NG's internal state.")
    b = speak("A purple plum fell.", rng=np.random.default_rng(3))
    assert np.array_equal(a.frames, b.frames) and np.array_equal(a.audio, b.audio)
    c = rearticulate(a, rng=np.random.default_rng(4))
    assert c.frames.shape == a.frames.shape and not np.allclose(c.frames, a.frames)
    assert np.array_equal(c.audio, a.audio) and c.segments == a.segments


def test_zero_length_events_are_split_and_pauses_become_silence():
    onsets = np.array([0, 1000, 1000, 1000, 4000, 4000, 6000])
    names = ["", "p", "ˈɑː", "t", "s", "", ""]
    seg, stress = espeak_segments(onsets, names, 8000, 16000)
    assert np.all(seg.durations > 0)
    assert seg.labels[:4] == ("sil", "p", "aa", "t")
    assert np.allclose(seg.starts[1:4], [1000 / 16000, 2000 / 16000, 3000 / 16000])
    assert stress[2] == 1 and seg.labels[-1] == "sil" and seg.ends[-1] == 0.5


def test_training_sentences_cover_every_phone():
    from vsynth.speech.align import text_phones_many

    seen = {"sil"}
    for words in text_phones_many([s.text for s in load_sentences("train")]):
        for _, phones in words:
            seen.update(phones)
    assert set(PHONES) <= seen, sorted(set(PHONES) - seen)


def test_heldout_split_is_fixed_and_disjoint():
    train = {s.text for s in load_sentences("train")}
    held = [s for s in load_sentences("heldout")]
    assert len(train) + len(held) >= 150 and len(held) >= 20
    assert not train & {s.text for s in held}


def test_small_corpus_is_a_valid_corpus(small_corpus):
    c = small_corpus
    assert c.n_sentences == 24 and c.fps == 60
    assert 4000 < c.n_vertices < 4600
    assert all(s.split == "train" for s in c.sentences)
    assert "lip" in c.regions and c.jaw_extremes() is not None
    art = c.extra("articulation")
    assert art.shape == (c.n_frames, 8)


def test_corpus_generation_is_deterministic(tmp_path, small_corpus):
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.speaker.generate import generate_corpus

    a = load_corpus(run(generate_corpus(tmp_path / "a", seed=0, n_sentences=4)))
    b = load_corpus(run(generate_corpus(tmp_path / "b", seed=1, n_sentences=4)))
    assert a.fingerprint != b.fingerprint
    # the first sentences of the session's 24-sentence corpus (same seed) are byte-identical
    assert np.array_equal(np.asarray(a.frames), np.asarray(small_corpus.frames[: a.n_frames]))
    assert a.segments == small_corpus.segments[:4]


# ----------------------------------------------------------------- kinematics (issue 14)
# reference: a MOCHA-TIMIT utterance (lip aperture range 12.6 mm, closing 152 mm/s, opening
# 87 mm/s) and published lip/jaw kinematics; metric: the mid-lip landmarks of the corpus

@pytest.fixture(scope="module")
def kinematics(spoken):
    from vsynth.speaker.kinematics import sentence_kinematics

    face = face_model()
    rest = face.deform(np.zeros((1, 8)))[0]
    return [sentence_kinematics(sp.frames, sp.segments, sp.stress, face.regions(), rest, fps=60.0) for sp in spoken]


def test_lips_close_faster_than_they_open_at_real_speeds(kinematics):
    closing = np.array([k["closing_mm_s"] for k in kinematics])
    opening = np.array([k["opening_mm_s"] for k in kinematics])
    assert 80.0 <= np.median(opening) <= 250.0 and 80.0 <= np.median(closing) <= 250.0
    assert 1.2 <= np.median(closing) / np.median(opening) <= 2.0
    assert np.mean(closing > opening) >= 0.7                 # in most sentences, not just on average
    assert closing.max() < 400.0                             # no physiologically impossible peaks


def test_lip_aperture_range_is_that_of_real_speech(kinematics):
    from vsynth.speaker.kinematics import REAL_APERTURE_RANGE_MM

    ratio = np.array([k["aperture_range_mm"] for k in kinematics]) / REAL_APERTURE_RANGE_MM
    assert 0.7 <= np.median(ratio) <= 1.5
    assert np.mean((ratio >= 0.7) & (ratio <= 1.5)) >= 0.8


def test_jaw_opens_8_to_15_mm_on_stressed_open_vowels(kinematics):
    drop = np.concatenate([k["jaw_open_mm"] for k in kinematics])
    assert len(drop) >= 30
    assert 8.0 <= np.median(drop) <= 15.0
    assert np.mean((drop >= 6.0) & (drop <= 17.0)) >= 0.85


def test_rounded_vowels_protrude_3_to_8_mm(kinematics):
    prot = np.concatenate([k["protrusion_mm"] for k in kinematics])
    assert len(prot) >= 30
    assert 3.0 <= np.median(prot) <= 8.0
    assert np.percentile(prot, 90) < 10.0


def test_closed_lips_touch_over_a_band_of_the_midline(spoken):
    from vsynth.speaker.kinematics import contact_length_mm

    face = face_model()
    lengths = []
    for sp in spoken:
        for a, b, lab in sp.segments:
            if lab in ("p", "b", "m"):
                mid = min(int(round((a + b) / 2 * 60)), len(sp.frames) - 1)
                lengths.append(contact_length_mm(sp.frames[mid], face))
    lengths = np.array(lengths)
    assert 2.0 <= np.median(lengths) <= 5.0
    assert np.mean(lengths >= 1.5) >= 0.85
    # an open mouth has no contact
    assert contact_length_mm(face.deform(np.array([[8.0, 2.0, 0, 0.1, 0.1, 0, 0, 0]]))[0], face) == 0.0


def _energy_vs_jaw(takes):
    from vsynth.speaker.articulation import is_vowel
    from vsynth.speaker.prosody import syllable_prosody

    face = face_model()
    jv = int(face.regions()["landmark_jaw"][0])
    rest = face.deform(np.zeros((1, 8)))[0]
    energy, jaw, label = [], [], []
    for sp in takes:
        pr = syllable_prosody(sp.audio, sp.sr, sp.segments, is_vowel)
        drop = np.linalg.norm(sp.frames[:, jv] - rest[jv], axis=1)
        for i, (a, b, lab) in enumerate(sp.segments):
            i0, i1 = int(round(a * 60)), min(int(round(b * 60)) + 1, len(drop))
            if is_vowel(lab) and i1 > i0:
                energy.append(pr.energy_db[i])
                jaw.append(drop[i0:i1].max())
                label.append(lab)
    energy, jaw, label = np.array(energy), np.array(jaw), np.array(label)
    raw = np.corrcoef(energy, jaw)[0, 1]
    for lab in set(label):                                   # within each vowel: the per-instance part
        m = label == lab
        energy[m] -= energy[m].mean()
        jaw[m] -= jaw[m].mean()
    return raw, np.corrcoef(energy, jaw)[0, 1]


def test_syllable_energy_drives_jaw_opening(spoken):
    raw, within = _energy_vs_jaw(spoken)
    assert 0.3 <= raw <= 0.6                                 # moderate, as documented
    # the per-instance variation follows the audio only through the coupling
    takes = [rearticulate(sp, rng=np.random.default_rng(1000 + i), coupling=0.0) for i, sp in enumerate(spoken[:24])]
    _, within_uncoupled = _energy_vs_jaw(takes)
    _, within_coupled = _energy_vs_jaw(spoken[:24])
    assert within_coupled > 0.15 and within_uncoupled < 0.1
    # and a second coupled take of the same audio still differs
    again = rearticulate(spoken[0], rng=np.random.default_rng(77))
    assert not np.allclose(again.articulation[:, 0], spoken[0].articulation[:, 0], atol=0.05)


def test_tongue_tip_shows_on_dental_and_alveolar_consonants(spoken):
    face = face_model()
    reg = face.regions()
    tip = reg["tongue"]
    upper_edge = face.rest[face.n_skin + face.n_angles + face.n_angles // 4]   # upper incisal edge, midline
    lower_edge = int(reg["landmark_jaw"][0])
    at = _at_centres(spoken, lambda sp: np.stack([sp.frames[:, tip, 1].mean(1), sp.frames[:, tip, 2].mean(1),
                                                  sp.frames[:, lower_edge, 1], sp.frames[:, lower_edge, 2]], 1))
    dental = np.concatenate([at[p] for p in ("th", "dh")])
    alveolar = np.concatenate([at[p] for p in ("t", "d", "l")])
    open_v = np.concatenate([at[p] for p in ("aa", "ae")])
    # on th/dh the tip is between the incisal edges, as far forward as the lower incisors
    assert np.median(dental[:, 0]) > np.median(dental[:, 2]) and np.median(dental[:, 0]) < upper_edge[1] + 1.0
    assert np.median(dental[:, 1]) > np.median(dental[:, 3]) - 1.5
    # on t/d/l it is up at the teeth; on open vowels it lies low, behind the lower teeth
    assert np.median(alveolar[:, 0]) > np.median(open_v[:, 0]) + 4.0
    assert np.median(open_v[:, 0]) < np.median(open_v[:, 2]) - 2.0
