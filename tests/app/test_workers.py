"""Jobs in worker threads: results, progress, errors as one line, and cancel with cleanup."""

from __future__ import annotations

import time

import pytest
from PySide6.QtWidgets import QWidget

from app.workers import JobRunner
from vsynth.errors import CorpusError
from vsynth.jobs import Progress


@pytest.fixture
def runner(qtbot):
    parent = QWidget()
    qtbot.addWidget(parent)
    errors = []
    r = JobRunner(parent, lambda title, msg: errors.append(msg))
    r.errors = errors
    yield r
    r.cancel()
    r.wait_all(10_000)


def _counting(n, log, delay=0.01):
    try:
        for i in range(n):
            time.sleep(delay)
            yield Progress("count", (i + 1) / n, f"{i + 1} of {n}")
        return n * 10
    finally:
        log.append("closed")


def test_result_and_progress_arrive_in_gui_thread(qtbot, runner):
    got, progress, log = [], [], []
    runner.run(_counting(5, log), name="count", title="Counting", on_result=got.append, dialog=False,
               on_progress=progress.append)
    qtbot.waitUntil(lambda: not runner.active, timeout=5000)
    assert got == [50]
    assert [p.fraction for p in progress][-1] == 1.0
    assert log == ["closed"]


def test_cancel_closes_the_job_in_the_worker(qtbot, runner):
    log, got, cancelled = [], [], []
    w = runner.run(_counting(10_000, log, 0.002), name="long", title="Long", on_result=got.append, dialog=True,
                   on_cancel=lambda: cancelled.append(True))
    qtbot.waitUntil(lambda: w.last_progress is not None, timeout=5000)
    w.quit()
    qtbot.waitUntil(lambda: w.done, timeout=5000)
    assert log == ["closed"] and got == [] and cancelled == [True] and w.cancelled


def test_errors_are_one_line_messages(qtbot, runner):
    def bad():
        yield Progress("x", 0.0)
        raise CorpusError("frames hold NaN", path="/data/c/frames.npy", row=12)

    def crash():
        yield Progress("x", 0.0)
        raise RuntimeError("boom")  # superqt would swallow a bare RuntimeError

    runner.run(bad(), name="bad", title="Bad", dialog=False)
    runner.run(crash(), name="crash", title="Crash", dialog=False)
    qtbot.waitUntil(lambda: not runner.active, timeout=5000)
    assert "/data/c/frames.npy, row 12: frames hold NaN" in runner.errors
    assert any("boom" in e and "\n" not in e for e in runner.errors)


def test_cancelled_generation_leaves_no_partial_corpus(qtbot, runner, tmp_path):
    from vsynth.speaker.generate import generate_corpus

    out = tmp_path / "corpus"
    w = runner.run(generate_corpus(out, seed=3, n_sentences=12), name="gen", title="Generating", dialog=True)
    w.yielded.connect(lambda p: w.quit() if p.step == "speak" else None)
    qtbot.waitUntil(lambda: w.done, timeout=60_000)
    assert w.cancelled and w.last_progress.fraction < 0.9
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary directory left beside it either
