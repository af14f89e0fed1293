"""Batch synthesis (``vsynth synth MODEL --batch LIST|DIR --out DIR``), in-process; the cluster runs are in
test_cluster.py."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from vsynth.errors import ParameterError
from vsynth.jobs import run

TEXTS = ("Maybe the baby will wave back.", "Open the window, please.", "Five bright fish swam by.")


def make_batch_folder(folder: Path, n: int = 3) -> Path:
    """``n`` spoken sentences (wav + HTK labels), one with a transcript only, and an unreadable ``bad.wav``."""
    from vsynth.io.audio import write_wav
    from vsynth.io.labels import write_labels
    from vsynth.speaker.generate import speak

    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        sp = speak(TEXTS[i % len(TEXTS)], rng=np.random.default_rng(i),
                   voice={"voice": "en", "rate": 150 + 10 * i, "pitch": 50, "range": 50})
        write_wav(folder / f"s{i}.wav", sp.audio, sp.sr)
        write_labels(folder / f"s{i}.lab", sp.segments, format="htk")
    (folder / "bad.wav").write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunk")
    return folder


def summary_rows(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="", encoding="utf-8") as f:
        return {r["id"]: r for r in csv.DictReader(f)}


@pytest.fixture(scope="module")
def batch_folder(tmp_path_factory):
    return make_batch_folder(tmp_path_factory.mktemp("batch") / "in")


def test_batch_writes_a_result_per_row_and_a_summary_and_resumes(small_model, batch_folder, tmp_path):
    from vsynth.synthesis import Result
    from vsynth.synthesis.batch import batch_job

    out = tmp_path / "out"
    rows = run(batch_job(small_model, batch_folder, out))
    assert [r["id"] for r in rows] == ["bad", "s0", "s1", "s2"]
    s = summary_rows(out)
    assert s["bad"]["status"] == "error" and "bad.wav" in s["bad"]["error"] and s["bad"]["output"] == ""
    assert all(s[f"s{i}"]["status"] == "ok" and float(s[f"s{i}"]["realtime_x"]) > 0 for i in range(3))
    r0 = Result.load(out / "s0.npz")
    assert r0.n_frames == int(s["s0"]["frames"]) and r0.meta["phone_source"]
    names = sorted(p.name for p in out.iterdir())
    assert names[1:] == ["s0.npz", "s1.npz", "s2.npz", "summary.csv"] and names[0].startswith("basis-")
    before = (out / "s1.npz").stat().st_mtime_ns
    (out / "s0.npz").unlink()
    rows = run(batch_job(small_model, batch_folder, out))  # resumes: only s0 (and the failing row) run again
    s = summary_rows(out)
    assert s["s0"]["status"] == "ok" and s["s1"]["status"] == s["s2"]["status"] == "done before"
    assert s["s1"]["synthesis_s"] != ""  # its timings kept from the first run
    assert (out / "s1.npz").stat().st_mtime_ns == before and (out / "s0.npz").is_file()


def test_batch_csv_list_with_transcript_and_relative_paths(small_model, batch_folder, tmp_path):
    from vsynth.synthesis.batch import batch_job, read_batch

    lst = batch_folder / "list.csv"
    lst.write_text('id,audio,labels,text\nfirst,s0.wav,s0.lab,\nsecond,s1.wav,,"Open the window, please."\n',
                   encoding="utf-8")
    rows = read_batch(lst)
    assert [(r.id, Path(r.audio).name, r.labels and Path(r.labels).name, r.text) for r in rows] == [
        ("first", "s0.wav", "s0.lab", None), ("second", "s1.wav", None, "Open the window, please.")]
    out = run(batch_job(small_model, lst, tmp_path / "o"))
    assert [(r["id"], r["status"], r["phones"]) for r in out] == [("first", "ok", "labels"), ("second", "ok", "text")]
    lst.unlink()


@pytest.mark.parametrize("content, message", [
    ("file,labels\na.wav,\n", "no 'audio' column"),
    ("audio\na.wav\na.wav\n", "appears twice"),
    ("id,audio\n../x,a.wav\n", "cannot name a file"),
    ("audio\n", "no utterances"),
])
def test_bad_batch_lists_are_one_error_naming_the_file(tmp_path, content, message):
    from vsynth.synthesis.batch import read_batch

    lst = tmp_path / "list.csv"
    lst.write_text(content, encoding="utf-8")
    with pytest.raises(ParameterError, match=message) as e:
        read_batch(lst)
    assert str(lst) in str(e.value)


def test_cli_batch(small_model_path, batch_folder, tmp_path, capsys):
    from vsynth.cli import main

    code = main(["synth", str(small_model_path), "--batch", str(batch_folder), "--out", str(tmp_path / "o"), "-q",
                 "--cluster", "none"])
    cap = capsys.readouterr()
    assert code == 1  # one row failed; the others are written
    assert "1 error, 3 ok" in cap.out and "bad" in cap.err
    assert main(["synth", str(small_model_path), "--batch", str(batch_folder), "-q"]) == 2
    assert "--out DIR" in capsys.readouterr().err


def test_a_folder_batch_pairs_each_audio_file_as_find_by_stem_does(tmp_path):
    """The folder is listed once; each audio file gets the label file (in LABEL_SUFFIXES order, any case) or else
    the transcript of its stem, exactly as :func:`vsynth.io.kinds.find_by_stem` finds them one by one."""
    from vsynth.io.kinds import AUDIO_SUFFIXES, LABEL_SUFFIXES, TEXT_SUFFIXES, find_by_stem
    from vsynth.synthesis.batch import read_batch

    for name in ("a.wav", "a.lab", "b.WAV", "b.txt", "c.flac", "d.wav", "d.lab", "d.TextGrid", "e.txt", "f.wav",
                 "f.LAB", "f.txt"):
        (tmp_path / name).write_text("Hello there.\n" if name.endswith(".txt") else "x")
    expected = []
    for p in sorted(tmp_path.iterdir()):
        if p.suffix.lower() in AUDIO_SUFFIXES:
            labels = find_by_stem(p.stem, [tmp_path], LABEL_SUFFIXES)
            text = find_by_stem(p.stem, [tmp_path], TEXT_SUFFIXES) if labels is None else None
            expected.append((p.stem, p.name, labels and labels.name, text and "Hello there."))
    got = [(r.id, Path(r.audio).name, r.labels and Path(r.labels).name, r.text) for r in read_batch(tmp_path)]
    assert got == expected and [g[0] for g in got] == ["a", "b", "c", "d", "f"]


def test_rows_go_a_few_to_a_task_with_progress_in_utterances():
    from vsynth.synthesis.batch import rows_per_task

    assert rows_per_task(200, 1) == rows_per_task(200, 2) == 4  # the same tasks for 1 and 2 workers
    assert rows_per_task(5, 2) == rows_per_task(0, 2) == 1  # a small batch: a row a task, spread over the workers
    assert rows_per_task(40, 2) == 2


def test_a_batch_removes_the_temporary_files_killed_writers_left_for_its_rows_only(small_model, batch_folder,
                                                                                    tmp_path):
    from vsynth.synthesis.batch import batch_job

    out = tmp_path / "out"
    out.mkdir()
    left = [out / ".s0.npz.tmp-4242", out / ".s2.npz.tmp-7"]  # as a worker killed mid-write leaves them
    kept = [out / ".notes.txt.tmp-99", out / ".s1.npz.tmp-draft", out / "s1.npz.tmp-5"]  # not a writer's of a row
    for p in left + kept:
        p.write_bytes(b"partial")
    run(batch_job(small_model, batch_folder, out))
    assert not any(p.exists() for p in left)
    assert all(p.exists() for p in kept)
