"""A corpus whose meshes other processes write (the cluster's corpus generation): the sentence is reserved
here, its frames written elsewhere into the temporary folder, then filled in order.  The corpus is the same,
byte for byte, as one written whole; a task of a job that ended writes nothing."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest

from vsynth.corpus import CorpusWriter, load_corpus
from vsynth.errors import CorpusError
from vsynth.io.labels import Segments

V = 5


def _sentences(n=3):
    rng = np.random.default_rng(7)
    out = []
    for i in range(n):
        T = 20 + 7 * i
        sr = 16000
        audio = (0.1 * np.sin(np.arange(int(T / 60 * sr)) * 0.05)).astype(np.float32)
        dur = len(audio) / sr
        seg = Segments(starts=np.array([0.0, dur / 2]), ends=np.array([dur / 2, dur]), labels=("sil", "aa"))
        out.append((f"s{i}", f"sentence {i}", rng.normal(size=(T, V, 3)).astype(np.float32), audio, sr, seg,
                    rng.normal(size=(T, 7))))
    return out


def _files(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _writer(path):
    return CorpusWriter(path, fps=60, n_vertices=V, faces=np.array([[0, 1, 2]], np.int32), licence="test")


def _whole_corpus(path, sentences) -> None:
    """The corpus of ``sentences`` written in this process, each sentence whole (the reference)."""
    with _writer(path) as w:
        for sid, text, frames, audio, sr, seg, art in sentences:
            w.add_sentence(sid, text, frames, audio, sr, seg, extras={"articulation": art})


def _assert_same_files(x, y) -> None:
    a, b = _files(x), _files(y)
    assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k]] == []


def test_frames_written_by_another_process_give_the_same_corpus_byte_for_byte(tmp_path):
    sentences = _sentences()
    _whole_corpus(tmp_path / "whole" / "c", sentences)
    with _writer(tmp_path / "reserved" / "c") as w:
        starts = [w.reserve_sentence(sid, text, len(frames), audio, sr, seg)
                  for sid, text, frames, audio, sr, seg, _ in sentences]
        target = w.frame_target()
        with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:  # last sentence first
            digests = list(pool.map(target.write, starts[::-1], [s[2] for s in sentences][::-1]))[::-1]
        for digest, s in zip(digests, sentences):
            w.fill_sentence(digest, extras={"articulation": s[6]})
    _assert_same_files(tmp_path / "whole" / "c", tmp_path / "reserved" / "c")
    c = load_corpus(tmp_path / "reserved" / "c")
    assert np.array_equal(c.sentence_frames(1), sentences[1][2])


def test_a_task_of_a_job_that_ended_writes_nothing(tmp_path):
    (sid, text, frames, audio, sr, seg, art), = _sentences(1)
    w = _writer(tmp_path / "c")
    start = w.reserve_sentence(sid, text, len(frames), audio, sr, seg)
    old = w.frame_target()
    w.abort()
    with pytest.raises(CorpusError, match="storage this process shares"):
        old.write(start, frames)
    assert list(tmp_path.iterdir()) == []  # no file made by the late write
    with _writer(tmp_path / "c") as again:  # the same temporary folder (same process), a new job
        again.reserve_sentence(sid, text, len(frames), audio, sr, seg)
        with pytest.raises(CorpusError, match="not the file this task was asked to write"):
            old.write(start, frames + 1)
        again.fill_sentence(again.frame_target().write(start, frames), extras={"articulation": art})
    assert np.array_equal(load_corpus(tmp_path / "c").frames, frames)


def test_a_reserved_sentence_never_filled_is_an_error_and_leaves_nothing(tmp_path):
    sentences = _sentences(2)
    with pytest.raises(CorpusError, match="frames of sentence s1 were never written"):
        with _writer(tmp_path / "c") as w:
            for sid, text, frames, audio, sr, seg, _ in sentences:
                w.reserve_sentence(sid, text, len(frames), audio, sr, seg)
            w.fill_sentence(w.frame_target().write(0, sentences[0][2]), extras={"articulation": sentences[0][6]})
    assert list(tmp_path.iterdir()) == []


def test_bad_frames_from_a_worker_are_refused_with_the_sentence(tmp_path):
    (sid, text, frames, audio, sr, seg, art), = _sentences(1)
    with _writer(tmp_path / "c") as w:
        start = w.reserve_sentence(sid, text, len(frames), audio, sr, seg)
        bad = frames.copy()
        bad[3, 1, 2] = np.inf
        with pytest.raises(CorpusError, match="sentence s0: frame 3 holds NaN or infinite"):
            w.frame_target().write(start, bad, where="sentence s0")
        w.abort()
    assert list(tmp_path.iterdir()) == []


def _write_with_audio(target, start, frames, name, audio, sr):
    return target.write(start, frames, audio=(name, audio, sr))


def test_audio_written_with_the_frames_by_another_process_gives_the_same_corpus(tmp_path):
    """Reserved with ``audio=None``, a sentence's audio file is written by the process that writes its frames
    (the cluster's meshes task); a temporary file a killed writer left in audio/ is gone from the corpus; a
    late write of a job that ended writes neither frames nor audio."""
    sentences = _sentences()
    _whole_corpus(tmp_path / "whole" / "c", sentences)
    with _writer(tmp_path / "reserved" / "c") as w:
        starts = [w.reserve_sentence(sid, text, len(frames), None, sr, seg)
                  for sid, text, frames, audio, sr, seg, _ in sentences]
        assert not list((w.tmp / "audio").iterdir())  # not written here
        (w.tmp / "audio" / ".s1.wav.tmp-123").write_bytes(b"half a file")  # what a killed writer leaves
        target = w.frame_target()
        with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
            digests = list(pool.map(_write_with_audio, [target] * 3, starts, [s[2] for s in sentences],
                                    [f"audio/{s[0]}.wav" for s in sentences], [s[3] for s in sentences],
                                    [s[4] for s in sentences]))
        for digest, s in zip(digests, sentences):
            w.fill_sentence(digest, extras={"articulation": s[6]})
    _assert_same_files(tmp_path / "whole" / "c", tmp_path / "reserved" / "c")

    (sid, text, frames, audio, sr, seg, art), = _sentences(1)
    late = _writer(tmp_path / "late")
    start = late.reserve_sentence(sid, text, len(frames), None, sr, seg)
    old = late.frame_target()
    late.abort()
    with pytest.raises(CorpusError):
        old.write(start, frames, audio=(f"audio/{sid}.wav", audio, sr))
    assert not (tmp_path / "late").exists() and not any(p.name.startswith(".late") for p in tmp_path.iterdir())
