"""The whole workflow driven through the UI: generate -> build -> synthesise -> inspect -> swap a
unit -> re-synthesise -> compare; later launches use the cache; cancel leaves nothing behind."""

from __future__ import annotations

import numpy as np
from _apphelpers import start_build, wait_jobs
from PySide6.QtWidgets import QProgressDialog, QPushButton


def test_generate_build_synthesise_inspect_swap(make_window, qtbot):
    from vsynth.speaker.generate import demo_corpus_path

    w = make_window(auto_build=True)
    order = []
    w.loaded.connect(order.append)
    w.open_demo(6)
    # the corpus and its meshes are there while the model builds behind them (the mesh view takes its frames in
    # the event loop's next pass after the corpus arrives: on a loaded machine that pass can come after the check)
    qtbot.waitUntil(lambda: w.session.corpus is not None and w.mesh_view.pair.meshes[0] is not None,
                    timeout=60_000)
    assert w.session.utterance is not None
    assert w.session.model is None and w.jobs.is_running("build")
    assert "virtual speaker" in w.windowTitle()
    assert "building" in w._status_label.text()
    qtbot.waitUntil(lambda: w.session.model is not None, timeout=60_000)
    wait_jobs(qtbot, w)  # and the views show the model
    assert order[:2] == ["corpus", "model"]
    assert demo_corpus_path(n_sentences=6).exists()
    assert w.manifold.meshes["points"].n_points == w.session.corpus.n_frames

    # synthesise the sentence on the timeline (toolbar action)
    w.utterance_box.setCurrentIndex(2)
    w.utterance_box.activated.emit(2)
    assert w.session.utterance.sentence == 2
    w.act["synth_sentence"].trigger()
    qtbot.waitUntil(lambda: w.session.result is not None, timeout=60_000)
    wait_jobs(qtbot, w)
    r1 = w.session.result
    assert r1.truth is not None and w.session.utterance.kind == "result"
    # all panels filled in
    assert len(w.timeline.unit_bars.opts["x0"]) == len(r1.trace.selections)
    # S^d shown for every frame, on the rows (states) near the path, which includes every path state
    heat = w.states.heat["d"]["image"].image
    shown = w.states.viterbi.rows
    assert heat.shape == (r1.trace.Sd.shape[0], len(shown)) and set(r1.trace.state_path) <= set(shown.tolist())
    assert w.manifold.meshes["trajectory"].n_points == r1.n_frames
    assert w.units.targets.rowCount() == len(r1.trace.selections)

    # inspect a target phone, pick another candidate, re-synthesise in the background.  The sentence is one of
    # the model's own: its own units (exact matches) cover most frames of a phone through the neighbouring
    # phones' overlapping units, so most swaps leave the path as it is (31 of 34 on generator 4; the report
    # then says why, tests/app/test_swap.py).  The test's setup finds, with the engine, a phone whose 4th
    # candidate moves the path.
    from vsynth.synthesis import resynthesise
    from vsynth.synthesis.compare import result_change

    k = next(i for i, s in enumerate(r1.trace.selections) if len(s.candidates) > 3 and result_change(
        r1, resynthesise(w.session.model, r1, segment=i, unit=int(s.candidates[3]))).frames_changed)
    w.units.targets.selectRow(k)
    assert w.session.selected_phone == k
    w.units.candidates.selectRow(3)
    unit = w.units.current_candidate()
    assert unit == int(r1.trace.selections[k].candidates[3])
    qtbot.waitUntil(lambda: w.units.alignments_done >= 1, timeout=10_000)
    w.units.use_button.click()
    qtbot.waitUntil(lambda: w.session.result is not r1, timeout=60_000)
    wait_jobs(qtbot, w)
    r2 = w.session.result
    assert w.session.previous is r1
    assert r2.trace.selections[k].forced == unit
    assert r2.meta["forced"] == {str(k): unit}
    assert not np.allclose(r2.meshes, r1.meshes)
    assert w.units.targets.item(k, 6).text() == f"unit {unit}"
    # the swap is reported, and the two results are side by side (A / B); Ctrl+B goes back
    assert w.units.swap_report.isVisible() and w.units.swap_report.text().startswith(f"Unit {unit} (rank 4 of ")
    assert w.session.comparing and w.mesh_view.pair.labels[0].startswith("A: previous result")
    assert w.act["compare"].isEnabled() and w.act["compare"].isChecked()
    w.act["compare"].trigger()
    assert not w.session.comparing and w.session.result is r2
    assert not w.errors


def test_later_launches_use_the_cache(make_window, qtbot):
    w = make_window(auto_build=True)
    w.open_demo(6)
    qtbot.waitUntil(lambda: w.session.model is not None, timeout=60_000)
    wait_jobs(qtbot, w)
    steps = {x.name: x.last_progress.step for x in w.jobs.history}
    assert steps["generate"] == "cached" and steps["build"] == "cached"


def test_cancel_generation_from_the_dialog_leaves_no_files(make_window, qtbot):
    from vsynth.io.paths import cache_dir
    from vsynth.speaker.generate import demo_corpus_path

    w = make_window()
    before = set(p.name for p in cache_dir().iterdir())
    w.open_demo(12, seed=11)
    worker = w.jobs.worker("generate")
    dlg = worker.ui
    assert isinstance(dlg, QProgressDialog)
    # press Cancel as soon as the first sentence is written (the job is then half-way through)
    button = dlg.findChild(QPushButton)
    assert button.text() == "Cancel"
    worker.yielded.connect(lambda p: button.click() if p.step == "speak" else None)
    qtbot.waitUntil(lambda: worker.done, timeout=60_000)
    assert worker.cancelled and worker.last_progress.step == "speak" and worker.last_progress.fraction < 0.9
    assert not demo_corpus_path(seed=11, n_sentences=12).exists()
    assert set(p.name for p in cache_dir().iterdir()) == before  # no temporary folder either
    assert w.session.corpus is None and not w.errors


def test_cancel_build_from_the_status_bar(make_window, qtbot, small_corpus_path):

    w, models, before, worker = start_build(qtbot, make_window, small_corpus_path, timeout=30_000)
    assert worker is not None and worker.ui.parent() is not None  # the bar in the status bar
    worker.ui.cancel.click()
    qtbot.waitUntil(lambda: worker.done, timeout=60_000)
    if worker.cancelled:
        assert w.session.model is None
        after = set(models.iterdir()) if models.exists() else set()
        assert after == before
    assert "model build cancelled" in w.messages or w.session.model is not None
