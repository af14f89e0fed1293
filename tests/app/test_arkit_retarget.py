"""The studio's ARKit weight row on the timeline (solved in a worker when a result is shown) and
File > Retarget to mesh… (a job writing the retargeted frames; bad meshes get a one-line dialog)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from _apphelpers import click_menu, pg_click, settle, wait_jobs

HEAD = Path(__file__).parents[1] / "engine" / "fixtures" / "cgal_head" / "head.obj"


def test_arkit_row_shows_the_shown_results_weights(loaded, small_result, small_model, qtbot, monkeypatch):
    import vsynth.animation.arkit_files as af
    from vsynth.jobs import run

    threads = []
    real = af.solve_result_job

    def spy(*a, **k):
        threads.append(threading.current_thread())
        return (yield from real(*a, **k))

    monkeypatch.setattr(af, "solve_result_job", spy)
    tl = loaded.timeline
    track = tl.arkit
    assert track.weights is None and "synthesis result" in track.hint.toPlainText()  # a sentence: no weights
    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    assert threads and threads[0] is not threading.main_thread()  # solved off the UI thread
    rig, want = run(real(small_result, model=small_model))
    assert track.weights.shape == (small_result.n_frames, len(rig.names)) == want.shape
    assert np.allclose(track.weights, want, atol=1e-9)
    # the curves drawn are the weights that move most, in seconds, each named in the legend
    spread = np.ptp(want, axis=0)
    top = np.argsort(-spread, kind="stable")[: len(track.curves)]
    assert [lab.toPlainText() for lab in track.labels] == [rig.names[i] for i in top]
    for c, lab, i in zip(track.curves, track.labels, top):
        x, y = c.getData()
        assert np.allclose(y, want[:, i]) and abs(x[-1] - (small_result.n_frames - 0.5) / small_result.fps) < 1e-9
        # named at its peak (or after it), or as near it as the row's right edge allows
        assert lab.isVisible() and lab.pos().x() >= min(x[np.argmax(y)], lab_edge(tl, lab)) - 1e-9
    boxes = sorted(tl.plots["ARKit"].vb.mapSceneToView(lab.mapToScene(lab.boundingRect())).boundingRect().getCoords()
                   for lab in track.labels)
    assert all(a[2] <= b[0] + 1e-6 for a, b in zip(boxes, boxes[1:]))  # no name covers another
    ticks = tl.plots["ARKit"].getAxis("left")._tickLevels[0]  # the weight axis: 0 to the largest weight drawn
    assert ticks[0] == (0.0, "0") and abs(ticks[-1][0] - want[:, top].max()) < 1e-9
    assert not track.hint.isVisible()
    # a click on the row seeks there, like every row
    t = 0.4 * small_result.n_frames / small_result.fps
    pg_click(qtbot, tl.glw, tl.plots["ARKit"], t, 0.5)
    assert abs(loaded.session.time - t) < 0.02
    assert abs(tl.playheads["ARKit"].value() - loaded.session.time) < 1e-9
    # back to the sentence: the row empties; the result again: its weights come back without a new solve
    solves = track.solves
    loaded.session.show_sentence(1)
    settle(qtbot, loaded)
    assert track.weights is None and all(c.getData()[0] is None or len(c.getData()[0]) == 0 for c in track.curves)
    loaded.session.show_result()
    settle(qtbot, loaded)
    assert track.solves == solves and np.allclose(track.weights, want)


def lab_edge(tl, lab) -> float:
    """The right-most centre a name can have without being cut at the row's right edge (seconds)."""
    vb = tl.plots["ARKit"].vb
    return vb.viewRange()[0][1] - lab.textItem.boundingRect().width() / 2 * vb.viewPixelSize()[0]


@pytest.mark.parametrize("size", [(1280, 800), (1600, 1000), (800, 600)])
def test_arkit_names_are_never_cut_at_the_rows_edges(loaded, small_result, qtbot, size):
    from PySide6.QtTest import QTest

    tl = loaded.timeline
    loaded.resize(*size)
    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    vb = tl.plots["ARKit"].vb

    def cut() -> list[str]:
        view = vb.sceneBoundingRect()
        return [lab.toPlainText() for lab in tl.arkit.labels if lab.isVisible()
                and (lab.sceneBoundingRect().right() > view.right() + 0.5
                     or lab.sceneBoundingRect().left() < view.left() - 0.5)
                and view.left() <= vb.mapViewToScene(lab.pos()).x() <= view.right()]

    assert tl.arkit.labels[0].isVisible() and cut() == []
    # the user zooms in with the wheel near the row's right end: still no name cut at an edge
    pos = tl.glw.mapFromScene(vb.mapViewToScene(pg_point(0.9 * small_result.duration, 0.5)))
    span = np.ptp(vb.viewRange()[0])
    for _ in range(3):
        QTest.mouseMove(tl.glw.viewport(), pos)
        wheel(tl.glw.viewport(), pos, 120)
        settle(qtbot, loaded)
        assert cut() == []
    assert np.ptp(vb.viewRange()[0]) < 0.8 * span  # it did zoom


def pg_point(x, y):
    from PySide6.QtCore import QPointF

    return QPointF(float(x), float(y))


def wheel(widget, pos, delta: int) -> None:
    """A real wheel event (one notch = 120) at ``pos`` in ``widget``."""
    from PySide6.QtCore import QPoint, QPointF, Qt
    from PySide6.QtGui import QWheelEvent
    from PySide6.QtWidgets import QApplication

    p = QPointF(pos)
    ev = QWheelEvent(p, QPointF(widget.mapToGlobal(pos)), QPoint(0, 0), QPoint(0, delta), Qt.NoButton,
                     Qt.NoModifier, Qt.NoScrollPhase, False)
    QApplication.sendEvent(widget, ev)


@pytest.fixture
def dialogs(monkeypatch):
    """The file dialogs answer with what the test puts in ``answers`` (open path, then (save path, filter))."""
    from PySide6.QtWidgets import QFileDialog

    answers = {}
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(answers["open"]), "")))
    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(lambda *a, **k: answers["save"]))
    return answers


def retarget_via_menu(qtbot, w, result, dialogs, mesh, out, kind: str) -> None:
    """Show ``result``, then File > Retarget to mesh…, answering the dialogs with ``mesh`` and ``(out, kind)``."""
    w.session.show_result(result)
    settle(qtbot, w)
    dialogs["open"] = mesh
    dialogs["save"] = (str(out), kind)
    click_menu(qtbot, w, "File", "Retarget to mesh…")


def test_retarget_to_mesh_writes_the_frames(loaded, small_result, qtbot, tmp_path, dialogs):
    pytest.importorskip("mediapipe", reason="the vsynth[video] extra (in the test extra) is needed")
    from vsynth.animation.retarget import retarget_job
    from vsynth.corpus.importers.meshio import read_mesh
    from vsynth.jobs import run

    w = loaded
    retarget_via_menu(qtbot, w, small_result, dialogs, HEAD, tmp_path / "head", "One .npy array (*.npy)")
    wait_jobs(qtbot, w)
    out = tmp_path / "head.npy"
    frames = np.load(out)
    v, f = read_mesh(HEAD)
    want, _, _ = run(retarget_job(small_result, v, f))
    assert frames.shape == want.shape and frames.shape[0] == small_result.n_frames
    assert np.abs(frames - want).max() < 1e-3
    assert w.messages[-1].startswith(f"retargeted onto head.obj: {small_result.n_frames} frames")
    dialogs["save"] = (str(tmp_path / "plys"), "A folder of PLY frames (*)")
    click_menu(qtbot, w, "File", "Retarget to mesh…")
    wait_jobs(qtbot, w)
    plys = sorted((tmp_path / "plys").glob("frame_*.ply"))
    assert len(plys) == small_result.n_frames
    got, _ = read_mesh(plys[10])
    assert np.abs(got - frames[10]).max() < 1e-3
    assert not w.errors


def test_retarget_a_bad_mesh_shows_one_line(loaded, small_result, qtbot, tmp_path, dialogs):
    from PySide6.QtWidgets import QMessageBox

    w = loaded
    assert not w.act["retarget"].isEnabled()  # no result yet
    w.session.show_result(small_result)
    settle(qtbot, w)
    assert w.act["retarget"].isEnabled()
    bad = tmp_path / "broken.obj"
    bad.write_text("v 1 2\nf 1 2 x\n")
    dialogs["open"] = bad
    dialogs["save"] = (str(tmp_path / "out"), "A folder of OBJ frames (*)")
    click_menu(qtbot, w, "File", "Retarget to mesh…")
    wait_jobs(qtbot, w)
    assert len(w.errors) == 1 and str(bad) in w.errors[0] and "\n" not in w.errors[0]
    assert "Traceback" not in w.errors[0]
    boxes = [b for b in w.findChildren(QMessageBox) if b.isVisible()]
    assert boxes and boxes[-1].text() == w.errors[0]
    assert not (tmp_path / "out").exists()


def test_cancel_a_retarget_writes_nothing(loaded, small_result, qtbot, tmp_path, dialogs, monkeypatch):
    """Cancel clicked while the job is inside its landmark search (held there until the click, no clock)."""
    pytest.importorskip("mediapipe", reason="the vsynth[video] extra (in the test extra) is needed")
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QPushButton

    import vsynth.animation.mesh_landmarks as ml

    entered, released = threading.Event(), threading.Event()
    real = ml.find_landmarks

    def held(*a, **k):
        entered.set()
        assert released.wait(60), "the test never clicked cancel"
        return real(*a, **k)

    monkeypatch.setattr(ml, "find_landmarks", held)
    w = loaded
    retarget_via_menu(qtbot, w, small_result, dialogs, HEAD, tmp_path / "frames", "A folder of OBJ frames (*)")
    qtbot.waitUntil(entered.is_set, timeout=30_000)
    dlg = w.jobs.worker("retarget").ui
    qtbot.waitUntil(dlg.isVisible, timeout=30_000)
    button = next(b for b in dlg.findChildren(QPushButton) if b.text().replace("&", "") == "Cancel")
    qtbot.mouseClick(button, Qt.LeftButton)
    released.set()
    wait_jobs(qtbot, w)
    assert w.messages[-1] == "retargeting cancelled; nothing was written"
    assert not (tmp_path / "frames").exists() and list(tmp_path.iterdir()) == []
    assert not w.errors
