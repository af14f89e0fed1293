"""The session model: evented fields, utterances, seeking and selection (no widgets)."""

from __future__ import annotations

import dataclasses

import numpy as np

from app.session import Session, Utterance


def test_session_has_no_widgets_and_emits_per_field(small_corpus, small_model):
    s = Session()
    seen = []
    s.events.time.connect(lambda t: seen.append(("time", t)))
    s.events.utterance.connect(lambda u: seen.append(("utterance", u.kind)))
    s.corpus, s.model = small_corpus, small_model
    s.show_sentence(2, time=0.5)
    assert ("utterance", "sentence") in seen and ("time", 0.5) in seen
    u = s.utterance
    sen = small_corpus.sentences[2]
    assert u.n_frames == sen.n_frames and u.frame0 == sen.frame_start
    assert u.states is not None and len(u.states) == u.n_frames
    assert u.manifold.shape == (u.n_frames, small_model.manifold.Y_.shape[1])
    assert s.frame == int(0.5 * small_corpus.fps)
    assert s.corpus_frame == sen.frame_start + s.frame
    # setting the same value again emits nothing
    n = len(seen)
    s.time = 0.5
    assert len(seen) == n


def test_seek_corpus_frame_switches_sentence(small_corpus, small_model):
    s = Session(corpus=small_corpus, model=small_model)
    target = small_corpus.sentences[5].frame_start + 17
    s.seek_corpus_frame(target)
    assert s.utterance.sentence == 5
    assert s.corpus_frame == target
    assert s.selected_frame == target


def test_seek_clamps_and_segment_lookup(small_corpus):
    s = Session(corpus=small_corpus)
    s.show_sentence(0)
    s.seek(-3)
    assert s.time == 0.0
    s.seek(1e6)
    assert s.time == s.utterance.duration
    assert s.frame == s.utterance.n_frames - 1
    seg = s.utterance.segments
    k = 3
    assert s.utterance.segment_at(float(seg.starts[k]) + 1e-4) == k
    s.select_phone(k)
    assert s.selected_phone == k and abs(s.time - seg.starts[k]) < 1e-3
    s.select_phone(10_000)
    assert s.selected_phone == -1


def test_results_keep_previous_and_swap(small_corpus, small_model, small_result):
    s = Session(corpus=small_corpus, model=small_model)
    s.show_result(small_result)
    assert s.utterance.kind == "result" and s.previous is None
    u = s.utterance
    assert u.real is not None and u.synth is not None and len(u.units) == len(small_result.trace.selections)
    other = Utterance.from_result(small_result, small_model)  # any distinct object will do
    fake = dataclasses.replace(small_result)  # a distinct result with the same content
    s.show_result(fake, keep_previous=True)
    assert s.result is fake and s.previous is small_result
    s.swap_results()
    assert s.result is small_result and s.previous is fake
    assert other.n_frames == u.n_frames


def test_select_state_range(small_model):
    s = Session(model=small_model)
    s.select_state(5)
    assert s.selected_state == 5
    s.select_state(small_model.states.n_states)
    assert s.selected_state == -1
    assert np.isscalar(s.frame)
