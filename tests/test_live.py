"""Live synthesis from a fake input stream: chunked features, fixed-lag Viterbi, incremental MLPG."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.errors import ParameterError
from vsynth.live import LiveSynthesiser, PhoneStream
from vsynth.synthesis import SynthesisConfig


def _stream(model, y, sr, segments=None, *, transcript=None, chunk_s=0.05, lag=4):
    """Push ``y`` in chunks through a live synthesiser given phone ``segments`` or a ``transcript``."""
    phones = None if segments is None else PhoneStream(segments)
    live = LiveSynthesiser(model, sr=sr, phones=phones, transcript=transcript, lag_frames=lag)
    step = max(int(chunk_s * sr), 1)
    frames = []
    for i in range(0, len(y), step):
        frames += live.push(y[i:i + step], final=i + step >= len(y))
    return live, frames


def test_a_streamed_sentence_matches_the_offline_synthesis(small_model, small_corpus):
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(5)
    seg = small_corpus.segments[5]
    live, frames = _stream(small_model, y, sr, seg)
    # live mode has no phonetic-prior term yet; it blends its fixed-lag posteriors where offline blends the full ones
    off = synthesise(small_model, y, sr, seg, config=SynthesisConfig(prior_weight=0.0))
    assert [f.index for f in frames] == list(range(off.n_frames))
    states = np.array([f.state for f in frames])
    # not 1: streaming floors the log-mel spectrogram below the running peak and subtracts the running band
    # means (the offline front end uses the whole utterance's); with the MFCC front end this was 0.8, with the
    # articulatory one (whose input the running means move more in the first half second) 0.74 on generator 3,
    # 0.69 on generator 4's model
    assert (states == off.trace.state_path).mean() > 0.65
    np.testing.assert_array_equal(live.contact, off.trace.contact)  # the same contact term
    truth = np.asarray(small_corpus.sentence_frames(5))
    V = np.stack([f.vertices for f in frames])
    live_err = np.linalg.norm(V - truth, axis=2).mean()
    off_err = np.linalg.norm(off.meshes - truth, axis=2).mean()
    assert live_err < 1.5 * off_err + 0.1  # close to the offline quality
    np.testing.assert_allclose(V, small_model.meshes(live.positions), atol=1e-3)


def test_live_mode_blends_the_fixed_lag_posteriors_and_decides_the_same_states(small_model, small_corpus):
    """The state posteriors and the articulation gain reach live mode: with them the decided states are the best
    path's, frame for frame, but MLPG blends each frame's fixed-lag posteriors (several states where the evidence
    is ambiguous), so the lips differ from the best path's; the trace keeps the posteriors for the debugger.  The
    posteriors are at ``live_posterior_temperature``: offline's temperature does not change live mode."""
    from vsynth.live.result import live_result

    y, sr = small_corpus.audio(2)
    seg = small_corpus.segments[2]
    runs = {}
    for name, cfg in (("default", None), ("best path", SynthesisConfig(live_posterior_temperature=0.0)),
                      ("best path, no gain", SynthesisConfig(live_posterior_temperature=0.0, articulation_gain=1.0)),
                      ("offline best path", SynthesisConfig(posterior_temperature=0.0))):
        live = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), lag_frames=2, config=cfg)
        for i in range(0, len(y), sr // 20):
            live.push(y[i:i + sr // 20], final=i + sr // 20 >= len(y))
        runs[name] = live
    post, best, plain = runs["default"], runs["best path"], runs["best path, no gain"]
    assert post.config.live_posterior_temperature == SynthesisConfig().live_posterior_temperature > 0
    # live mode blends at its own temperature: the offline one does not reach it
    assert post.posteriors.temperature == SynthesisConfig().live_posterior_temperature
    np.testing.assert_array_equal(np.asarray(runs["offline best path"].positions), np.asarray(post.positions))
    assert best.posteriors is None and best.posterior_rows == []
    assert post.states == best.states == plain.states
    P = np.stack(post.posterior_rows)
    assert P.shape == (post.n_frames, small_model.states.n_states)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-5)
    assert ((P > 0).sum(axis=1) > 1).mean() > 0.2  # a blend on a good share of the frames, not a one-hot path
    assert np.abs(np.asarray(post.positions) - np.asarray(best.positions)).max() > 1e-2
    assert np.abs(np.asarray(best.positions) - np.asarray(plain.positions)).max() > 1e-2  # the gain acts live too
    r = live_result(post)
    np.testing.assert_array_equal(r.trace.posteriors, P)
    assert live_result(best).trace.posteriors is None


def test_output_does_not_depend_on_the_chunking(small_model, small_corpus):
    y, sr = small_corpus.audio(2)
    y = y[: int(1.2 * sr)]
    seg = small_corpus.segments[2]
    a, fa = _stream(small_model, y, sr, seg, chunk_s=0.02)
    b, fb = _stream(small_model, y, sr, seg, chunk_s=0.137)
    # the features agree to float rounding (< 1e-4: the resampler and the FFTs see other snippet edges) ...
    assert np.abs(a.features - b.features).max() < 1e-3
    # ... and every frame is decided from the same future (frame t from t + lag, however many frames a chunk
    # brought): the same path, and the same lips to within a micron (the posteriors MLPG blends follow the
    # features' rounding continuously, where the path's argmin does not: 6e-4 in PCA coefficients)
    assert [f.state for f in fa] == [f.state for f in fb]
    assert np.abs(small_model.meshes(a.positions) - small_model.meshes(b.positions)).max() < 1e-3  # mm


def test_a_typed_transcript_gives_the_same_lips_however_the_audio_is_chunked(small_model, small_corpus):
    # the transcript's best partial path revises the phones as audio comes: each frame takes them as the audio
    # reached it, so a batch of chunks (a server catching up) gives what 20 ms pushes give
    y, sr = small_corpus.audio(3)
    text = small_corpus.sentences[3].text
    a, fa = _stream(small_model, y, sr, transcript=text, chunk_s=0.02)
    b, fb = _stream(small_model, y, sr, transcript=text, chunk_s=0.6)
    assert [f.phone for f in fa] == [f.phone for f in fb] and [f.state for f in fa] == [f.state for f in fb]
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-3)


def test_frames_come_out_a_fixed_lag_behind_the_audio(small_model, small_corpus):
    y, sr = small_corpus.audio(1)
    lag = 3
    live = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(small_corpus.segments[1]), lag_frames=lag)
    step = int(0.05 * sr)
    for i in range(0, min(len(y), sr) - step, step):
        live.push(y[i:i + step])
        received = live.received_s
        # every frame whose inputs are complete is decided, and none earlier than that
        expect = int(np.floor((received - live.algorithmic_latency_s) * live.fps)) + 1
        assert abs(live.n_frames - max(expect, 0)) <= 1
    assert live.algorithmic_latency_s < 0.15 + live.frontend.lookahead_s  # + the front end's look-ahead (17 ms)


def test_a_longer_lag_agrees_with_a_short_one_mostly(small_model, small_corpus):
    y, sr = small_corpus.audio(4)
    y = y[: int(1.5 * sr)]
    seg = small_corpus.segments[4]
    _, short = _stream(small_model, y, sr, seg, lag=2)
    _, long_ = _stream(small_model, y, sr, seg, lag=40)
    agree = np.mean([a.state == b.state for a, b in zip(short, long_)])
    assert len(short) == len(long_) and agree > 0.7


def test_no_phones_yet_still_moves_and_bad_settings_are_refused(small_model, small_corpus):
    y, sr = small_corpus.audio(0)
    live = LiveSynthesiser(small_model, sr=sr, lag_frames=2)  # no phone source: every frame is 'sil'
    frames = live.push(y[: sr // 2], final=True)
    assert len(frames) == int(round(0.5 * small_model.fps)) and np.isfinite(live.positions).all()
    with pytest.raises(ParameterError, match="lag_frames=99"):
        LiveSynthesiser(small_model, sr=sr, lag_frames=99)



def test_a_shorter_window_lookahead_decides_frames_sooner_and_keeps_the_quality(small_model, small_corpus):
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(5)
    seg = small_corpus.segments[5]
    full = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), lag_frames=2)
    short = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), lag_frames=2, window_lookahead=0)
    # the same audio decides two more frames: the window's last two frames are not waited for
    assert short.algorithmic_latency_s == pytest.approx(full.algorithmic_latency_s - 2 / full.fps)
    half = y[: sr]
    full.push(half)
    short.push(half)
    assert short.n_frames == full.n_frames + 2
    expect = int(np.floor((short.received_s - short.algorithmic_latency_s) * short.fps)) + 1
    assert abs(short.n_frames - expect) <= 1
    frames = short.push(y[sr:], final=True)
    full.push(y[sr:], final=True)
    assert short.n_frames == full.n_frames and frames[-1].index == short.n_frames - 1
    assert 0.5 < np.mean(np.array(short.states) == np.array(full.states)) < 1  # other distances, a similar path
    off = synthesise(small_model, y, sr, seg, prior_weight=0.0)
    truth = np.asarray(small_corpus.sentence_frames(5))
    err = {k: np.linalg.norm(small_model.meshes(s.positions) - truth, axis=2).mean() for k, s in
           (("full", full), ("short", short))}
    off_err = np.linalg.norm(off.meshes - truth, axis=2).mean()
    assert err["short"] < 1.5 * off_err + 0.1 and err["short"] < 1.25 * err["full"]


def test_a_shorter_window_lookahead_does_not_depend_on_the_chunking(small_model, small_corpus):
    y, sr = small_corpus.audio(2)
    y = y[: int(1.2 * sr)]
    seg = small_corpus.segments[2]
    out = []
    for step in (int(0.02 * sr), int(0.137 * sr)):
        live = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(seg), lag_frames=2, window_lookahead=1)
        for i in range(0, len(y), step):
            live.push(y[i:i + step], final=i + step >= len(y))
        out.append(live)
    assert out[0].states == out[1].states
    # the same lips to within a micron (see test_output_does_not_depend_on_the_chunking)
    assert np.abs(small_model.meshes(out[0].positions) - small_model.meshes(out[1].positions)).max() < 1e-3  # mm
    with pytest.raises(ParameterError, match="window_lookahead=3 is outside the allowed range 0-2"):
        LiveSynthesiser(small_model, sr=sr, window_lookahead=3)

# ---- a typed transcript, aligned on the fly (vsynth.live_align) ------------------------------------
def _boundaries(seg, fps):
    """Start frame of every non-silent segment, with its label."""
    return [(round(a * fps), lab) for a, lab in zip(seg.starts, seg.labels) if lab != "sil"]


def test_the_transcript_aligner_finds_the_phone_boundaries_of_corpus_sentences(small_model, small_corpus):
    errors = []
    for i in (0, 3, 5, 7):
        y, sr = small_corpus.audio(i)
        truth = small_corpus.segments[i]
        live, _ = _stream(small_model, y, sr, transcript=list(truth.labels))
        got, want = _boundaries(live.phones.committed, live.fps), _boundaries(truth, live.fps)
        assert [g[1] for g in got] == [w[1] for w in want]  # the transcript's phones, in order
        e = np.abs(np.array([g[0] for g in got]) - np.array([w[0] for w in want]))
        assert np.median(e) <= 3, i
        errors.append(e)
    assert np.median(np.concatenate(errors)) <= 2


def test_the_whole_transcript_is_aligned_by_the_end_of_the_stream(small_model, small_corpus):
    # sentences 1 and 6 lost their last phones with the beam used before (80 / 13 per feature dimension)
    from vsynth.live.align import BEAM_ARTICULATORY

    for i in (1, 6):
        y, sr = small_corpus.audio(i)
        live, _ = _stream(small_model, y, sr, transcript=small_corpus.sentences[i].text)
        assert live.phones.aligner.beam == BEAM_ARTICULATORY
        got = [lab for lab in live.phones.committed.labels if lab != "sil"]
        assert got == live.phones.aligner.phones, i


def test_aligned_segments_never_change_and_do_not_depend_on_the_chunking(small_model, small_corpus):
    from vsynth.live.align import TranscriptAligner

    y, sr = small_corpus.audio(2)
    live = LiveSynthesiser(small_model, sr=sr)
    live.push(y, final=True)
    feats = live.features  # the causal live features of the whole sentence
    phones = list(small_corpus.segments[2].labels)
    finals = []
    for step in (1, 7, 50):
        al = TranscriptAligner(small_model, phones, fps=live.fps)
        before, streamed = [], False
        for a in range(0, len(feats), step):
            seg = al.push(feats[a:a + step], final=a + step >= len(feats))
            now = list(zip(seg.starts, seg.ends, seg.labels))
            assert now[:len(before)] == before  # what was emitted stays as it was
            if a + step < len(feats) and now:
                streamed = True
                assert seg.ends[-1] * live.fps <= al.n_frames - al.stable  # only segments the audio is past
            before = now
        assert streamed  # segments come out while the audio is still arriving
        finals.append(before)
    assert finals[0] == finals[1] == finals[2]


def test_live_synthesis_from_a_typed_transcript_opens_and_closes_the_lips(small_model):
    from _lips import assert_opens_and_closes, gaps_by_class

    from vsynth.speaker.generate import face_model, load_sentences, speak

    fm = face_model()
    closed, open_gap, other = [], [], []
    for i, s in enumerate(load_sentences("heldout")[:4]):
        sp = speak(s.text, rng=np.random.default_rng(100 + i))
        live, frames = _stream(small_model, sp.audio, sp.sr, transcript=s.text)  # text -> eSpeak NG phones
        assert [f.index for f in frames] == list(range(live.n_frames))
        gap = fm.lip_gap(np.stack([f.vertices for f in frames]))
        c, o, x = gaps_by_class(gap, sp.segments, fps=live.fps)  # judged against the speaker's true phones
        closed += c
        open_gap += o
        other += x
    assert_opens_and_closes(closed, open_gap, other)


def test_a_transcript_and_labels_together_are_refused(small_model, small_corpus):
    with pytest.raises(ParameterError, match="not both"):
        LiveSynthesiser(small_model, sr=16000, phones=PhoneStream(small_corpus.segments[0]), transcript="hello")


def test_the_closure_guard_keeps_live_lips_open_away_from_closing_phones(small_model):
    from vsynth.speaker.generate import load_sentences, speak
    from vsynth.stages.contact import CLOSURE_MM, ContactModel, pair_gaps
    from vsynth.synthesis import SynthesisConfig

    cm = ContactModel.from_model(small_model)
    shut = {True: 0, False: 0}
    n_open = 0
    for i, s in enumerate(load_sentences("heldout")[:3]):
        sp = speak(s.text, rng=np.random.default_rng(200 + i))
        for guard in (True, False):
            live = LiveSynthesiser(small_model, sr=sp.sr, phones=PhoneStream(sp.segments),
                                   config=SynthesisConfig(closure_guard=guard))
            frames = live.push(sp.audio, final=True)
            V = np.stack([f.vertices for f in frames])
            far = cm.open_frames(sp.segments, fps=live.fps, n_frames=len(V), margin=3)
            shut[guard] += int((pair_gaps(V, cm.pairs).max(1)[far] <= CLOSURE_MM).sum())
            n_open += int(far.sum()) if guard else 0
            if guard:  # the path stays out of the closed-lip states wherever the guard applies
                closed = live._prep.closed_states
                assert closed.any() and not closed[np.asarray(live.states)[far]].any()
    assert n_open > 0
    # at the meshes: never more closed frames, and few (MLPG's smoothing next to a closure can still shut the
    # lips a frame beyond the margin: 2 and 2 on generator 4 with the one-frame front end)
    assert shut[True] <= shut[False]
    assert shut[True] <= 0.05 * n_open


def test_the_aligner_floors_its_templates_variances(small_model):
    """The articulatory features' viseme posteriors are nearly constant within many phones: unfloored, those
    templates' tiny variances make one frame's cost spread so wide that the beam prunes the right path (a model of
    24 sentences lost the last phones of 3 of 66 validation takes with the floor at 1e-3)."""
    from vsynth.live.align import VAR_FLOOR, TranscriptAligner, phone_templates

    _, _, raw = phone_templates(small_model, var_floor=1e-12)
    _, _, floored = phone_templates(small_model)
    assert (raw < VAR_FLOOR).mean() > 0.1 and floored.min() == VAR_FLOOR
    al = TranscriptAligner(small_model, ["hh", "ah", "l", "ow"], fps=small_model.fps)
    np.testing.assert_allclose(1.0 / al._ivar, floored)
    with pytest.raises(ParameterError, match="var_floor=0 is outside the allowed range"):
        TranscriptAligner(small_model, ["hh", "ah"], fps=small_model.fps, var_floor=0)


def test_live_examples_are_the_units_whose_phonetic_context_matches(small_model, small_corpus):
    """Live mode cannot rank units by DTW over a phone it has not heard yet; it ranks them by their phonetic context
    (the neighbours known so far) and, among equal contexts, by duration, and uses every frame of the best ones."""
    from vsynth.live.stream import unit_contexts
    from vsynth.synthesis.prepare import prepare
    from vsynth.synthesis.stages import context_examples

    prep = prepare(small_model, SynthesisConfig())
    u = small_model.units
    left, right = (np.asarray(x, str) for x in u.neighbours(1))
    phone = max(u.counts(), key=lambda p: u.counts()[p] if p != "sil" else 0)
    cand = u.of_phone(phone)
    lefts, counts = np.unique(left[cand], return_counts=True)
    L = str(lefts[np.argmax(counts)])  # the commonest left neighbour of the commonest phone
    same = cand[left[cand] == L]
    assert len(same) >= 3
    n = 6
    V, lab = context_examples(small_model, prep, phone, left=L, right=None, n_frames=n, n_units=3)
    want = same[np.argsort(np.abs((u.seg_stop[same] - u.seg_start[same]) - n), kind="stable")[:3]]
    frames = np.concatenate([np.arange(u.start[k], u.stop[k]) for k in want])
    np.testing.assert_array_equal(V, prep.V[frames])
    np.testing.assert_array_equal(lab, np.asarray(small_model.states.labels_)[frames])
    # the right neighbour counts once it is known
    R = str(right[same][0])
    V2, _ = context_examples(small_model, prep, phone, left=L, right=R, n_frames=n, n_units=1)
    first = same[right[same] == R]
    assert any(np.array_equal(V2, prep.V[np.arange(u.start[k], u.stop[k])]) for k in first)

    # which neighbours a frame's ranking knows: the segments known when its row's audio had arrived
    seg = small_corpus.segments[2]
    fps = small_model.fps
    j = next(i for i in range(1, len(seg.labels) - 1) if seg.labels[i] != "sil")
    i = int(np.ceil(seg.starts[j] * fps))  # a frame of segment j, early in it
    phones = PhoneStream(seg)
    lab = seg.labels[j]
    early = unit_contexts(phones, i, i + 1, [lab], fps=fps, horizons=[seg.starts[j] + 0.001])[0]
    late = unit_contexts(phones, i, i + 1, [lab], fps=fps, horizons=[seg.ends[j] + 0.001])[0]
    n_j = int(round((seg.ends[j] - seg.starts[j]) * fps))
    assert early == (lab, seg.labels[j - 1], None, n_j)
    assert late == (lab, seg.labels[j - 1], seg.labels[j + 1], n_j)
    assert unit_contexts(phones, i, i + 1, ["sil"], fps=fps, horizons=[seg.ends[j]])[0] == "sil"
