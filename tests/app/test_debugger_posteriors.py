"""The Viterbi debugger shows the state posteriors MLPG blends (issue 23, item 3): the user picks "state
posteriors" for the lower heatmap in the top bar, sees each frame's posterior over the rows of S^d on a linear
0-1 scale with its own colour bar, the path and repairs over it, and goes back to S^D; a result without
posteriors leaves the choice disabled."""

from __future__ import annotations

import copy

import numpy as np
from _apphelpers import settle
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from app.views.viterbi import heatmap_lut, log_image
from vsynth.synthesis.result import Repair


def choose_lower(qtbot, vt, label: str) -> None:
    """Open the lower heatmap's choice with a click and click the item ``label`` in its list, as a user would."""
    box = vt.lower_box
    qtbot.mouseClick(box, Qt.LeftButton, pos=box.rect().center())
    view = box.view()
    qtbot.waitUntil(lambda: view.isVisible(), timeout=5_000)
    row = box.findText(label)
    assert row >= 0, label
    rect = view.visualRect(box.model().index(row, 0))
    qtbot.wait(QApplication.doubleClickInterval() + 50)  # (the popup takes a click this soon as the opening's)
    QTest.mouseClick(view.viewport(), Qt.LeftButton, Qt.NoModifier, rect.center())
    qtbot.waitUntil(lambda: not view.isVisible(), timeout=5_000)


def _bars(vt) -> dict[int, list]:
    """The colour bars in the heatmaps' layout, by layout row (1: S^d, 2: the lower heatmap)."""
    out: dict[int, list] = {}
    for item, cells in vt.glw.ci.items.items():
        if type(item).__name__ == "ColorBarItem":
            for row, _col in cells:
                out.setdefault(row, []).append(item)
    return out


def _one_bar_each(vt) -> None:
    bars = _bars(vt)
    assert sorted(bars) == [1, 2] and all(len(b) == 1 for b in bars.values()), bars
    assert bars[1][0] is vt.heat["d"]["bar"] and bars[2][0] is vt.heat["D"]["bar"]


def test_the_lower_heatmap_shows_the_state_posteriors_and_back(loaded, small_result, qtbot):
    s, vt = loaded.session, loaded.states.viterbi
    loaded.docks["states"].raise_()
    r = copy.copy(small_result)
    r.trace = copy.copy(small_result.trace)
    r.trace.repairs = list(r.trace.repairs) + [Repair(frame=40, segments=[2], added=1, method="units")]
    s.show_result(r)
    s.seek(0.4 * r.duration)
    settle(qtbot, loaded)
    tr, fps = r.trace, r.fps
    P = np.asarray(tr.posteriors)
    L = len(tr.state_path)
    assert P.shape == tr.Sd.shape
    assert vt.lower_mode == "SD" and vt.lower_box.isEnabled()
    D = vt.heat["D"]
    sd_image = np.array(D["image"].image)
    sd_levels = D["bar"].levels()
    assert "S^D" in D["plot"].titleLabel.text and D["bar"].getAxis("left").labelText == "log10"
    _one_bar_each(vt)

    choose_lower(qtbot, vt, "state posteriors")
    settle(qtbot, loaded)
    assert vt.lower_mode == "posteriors"
    rows = vt.rows
    img = np.asarray(D["image"].image)
    # the posteriors of the shown rows, on the same rows and time axis as S^d, linear 0-1 -> colour 0-253
    assert img.shape == (L, len(rows)) == np.asarray(vt.heat["d"]["image"].image).shape
    np.testing.assert_array_equal(img, np.round(P[:, rows] * 253).astype(np.uint8))
    assert img.max() <= 253  # no cell in the inf colour
    bar = D["bar"]
    assert bar.levels() == (0.0, 1.0) and bar.getAxis("left").labelText == "posterior"
    # the colour the user sees in a cell is the colour bar's at that cell's posterior
    lut, cmap = heatmap_lut(), bar.colorMap()
    f = int(np.argmin(np.abs(tr.certainty - 0.5)))
    for p, idx in ((tr.certainty[f], img[f, vt.row_of(int(tr.state_path[f]))]), (0.0, 0), (1.0, 253)):
        want = np.array(cmap.map(float(p), mode="byte")[:3], int)
        assert np.abs(lut[idx][:3].astype(int) - want).max() <= 3, (p, idx)
    assert "state posteriors" in D["plot"].titleLabel.text and "S^D" not in D["plot"].titleLabel.text
    _one_bar_each(vt)
    # the magenta path, the playhead and the repairs are still drawn over it
    x, y = D["path"].getData()
    np.testing.assert_array_equal(rows[y.astype(int)], tr.state_path)
    np.testing.assert_allclose(x, (np.arange(L) + 0.5) / fps)
    assert D["playhead"].value() == s.time
    assert [line.value() for line in D["repairs"]] == [(rep.frame + 0.5) / fps for rep in tr.repairs]
    assert all(line.scene() is D["plot"].scene() for line in D["repairs"])
    # the info line says how many states MLPG blends
    blend = (P > 0.1).sum(axis=1).mean()
    assert f"posteriors: {blend:.1f} states > 0.1 a frame" in vt.info.text()
    share = 100 * P[:, rows].sum() / P.sum()
    assert f"{share:.0f} % of their mass in the rows shown" in vt.info.toolTip()
    # another row choice keeps the posteriors, on the new rows
    vt.rows_box.setFocus()
    QTest.keyClick(vt.rows_box, Qt.Key_End)  # "all states"
    settle(qtbot, loaded)
    assert vt.row_mode == "all" and len(vt.rows) == P.shape[1]
    np.testing.assert_array_equal(D["image"].image, np.round(P * 253).astype(np.uint8))
    QTest.keyClick(vt.rows_box, Qt.Key_Home)
    settle(qtbot, loaded)

    choose_lower(qtbot, vt, "S^D accumulated")
    settle(qtbot, loaded)
    assert vt.lower_mode == "SD"
    np.testing.assert_array_equal(D["image"].image, sd_image)
    np.testing.assert_array_equal(D["image"].image, log_image(np.asarray(tr.SD)[:, vt.rows])[0])
    assert D["bar"].levels() == sd_levels and D["bar"].getAxis("left").labelText == "log10"
    assert "S^D" in D["plot"].titleLabel.text and "posteriors" not in vt.info.text()
    _one_bar_each(vt)


def test_a_result_without_posteriors_leaves_the_choice_disabled(loaded, small_result, qtbot):
    s, vt = loaded.session, loaded.states.viterbi
    loaded.docks["states"].raise_()
    s.show_result(small_result)
    settle(qtbot, loaded)
    choose_lower(qtbot, vt, "state posteriors")
    settle(qtbot, loaded)
    assert vt.lower_mode == "posteriors"
    r = copy.copy(small_result)
    r.trace = copy.copy(small_result.trace)
    r.trace.posteriors = None  # MLPG followed the best path alone (posterior_temperature 0, --paper, live)
    s.show_result(r)
    settle(qtbot, loaded)
    box = vt.lower_box
    assert not box.isEnabled() and "no state posteriors" in box.toolTip()
    assert box.currentText() == "S^D accumulated"  # and S^D is what is shown
    D = vt.heat["D"]
    np.testing.assert_array_equal(D["image"].image, log_image(np.asarray(r.trace.SD)[:, vt.rows])[0])
    assert D["bar"].getAxis("left").labelText == "log10" and "S^D" in D["plot"].titleLabel.text
    qtbot.mouseClick(box, Qt.LeftButton, pos=box.rect().center())  # a click on it does nothing
    qtbot.wait(50)
    assert not box.view().isVisible() and vt.lower_mode == "SD"
    _one_bar_each(vt)
    s.show_result(small_result)  # a result with them: the choice is back
    settle(qtbot, loaded)
    assert box.isEnabled() and "no state posteriors" not in box.toolTip()
