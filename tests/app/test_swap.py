"""'Use this unit (re-synthesise)' says what the swap changed (issue 24, "Explaining a swap").

The user clicks a target phone in the unit inspector, clicks a candidate, clicks the button; when
the re-synthesis is shown, the report under the DTW plot names the frames whose state path changed
and the LVE before and after -- or, when nothing changed, why.  The test reads the text the user
reads and checks its numbers against the two results.
"""

from __future__ import annotations

import re

import numpy as np
from _apphelpers import settle, wait_jobs
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest

from app.session import result_quantities
from vsynth.synthesis.compare import result_change


def click_row(qtbot, table, row: int, column: int = 1) -> None:
    """A real left click on ``table``'s cell (row, column), scrolled into view first as a user would."""
    item = table.item(row, column)
    table.scrollToItem(item)
    qtbot.wait(10)
    QTest.mouseClick(table.viewport(), Qt.LeftButton, Qt.NoModifier, table.visualItemRect(item).center())
    qtbot.wait(10)


def choose(qtbot, w, k: int, rank: int):
    """Click target phone ``k``, then its candidate of ``rank`` (1-based); returns the unit."""
    uv = w.units
    w.docks["units"].raise_()
    click_row(qtbot, uv.targets, k)
    assert uv.current_target() == k and w.session.selected_phone == k
    settle(qtbot, w)  # the candidates follow in a later turn
    click_row(qtbot, uv.candidates, rank - 1)
    unit = uv.current_candidate()
    assert unit == int(uv.result.trace.selections[k].candidates[rank - 1])
    return unit


def use_unit(qtbot, w):
    """Click 'Use this unit (re-synthesise)' and wait for the re-synthesis to be shown."""
    before = w.session.result
    b = w.units.use_button
    assert b.isVisible() and b.isEnabled()
    QTest.mouseClick(b, Qt.LeftButton, Qt.NoModifier, b.rect().center())
    qtbot.waitUntil(lambda: w.session.result is not before, timeout=60_000)
    wait_jobs(qtbot, w)
    return before, w.session.result


def lve(result, model) -> float:
    return float(result_quantities(result, model.regions)["scores"]["lve_mm2"])


def test_a_swap_that_changes_the_path_reports_the_frames_and_the_lve(loaded, small_result, small_model, qtbot):
    w = loaded
    w.session.show_result(small_result)
    settle(qtbot, w)
    # a phone whose 4th candidate moves the state path (found with the engine, as the test's setup)
    from vsynth.synthesis import resynthesise

    sels = small_result.trace.selections
    k = next(i for i, s in enumerate(sels) if len(s.candidates) > 5 and s.stop - s.start >= 6 and result_change(
        small_result, resynthesise(small_model, small_result, segment=i, unit=int(s.candidates[3]))).frames_changed)
    unit = choose(qtbot, w, k, 4)
    before, after = use_unit(qtbot, w)
    assert after.trace.selections[k].forced == unit

    report = w.units.swap_report
    assert report.isVisible() and report.visibleRegion().boundingRect().height() >= report.fontMetrics().height()
    text = report.text()
    change = result_change(before, after)
    n_cand = len(sels[k].candidates)
    assert text.startswith(f"Unit {unit} (rank 4 of {n_cand}) forced for phone {k} ({sels[k].phone}): ")
    n = len(change.path_changed)
    assert change.frames_changed > 0
    assert f"the state path changed at {change.frames_changed} of {n} frames (" in text
    s0, e0 = change.runs()[0]
    assert f"{s0 / after.fps:.2f}-{e0 / after.fps:.2f} s" in text  # where, in seconds
    a, b = lve(before, small_model), lve(after, small_model)
    m = re.search(r"LVE (\d+\.\d\d) → (\d+\.\d\d) mm² \(([+-]\d+\.\d\d)\)", text)
    assert m, text
    assert (float(m[1]), float(m[2]), float(m[3])) == (round(a, 2), round(b, 2), round(b - a, 2))
    assert f"up to {change.max_move_mm:.2f} mm" in text and not change.identical
    # and the faces A / B are side by side
    assert w.session.comparing and w.mesh_view.pair.labels[0].startswith("A: previous result")
    assert w.mesh_view.pair.labels[1].startswith("B: this result")
    assert not w.errors


def test_a_swap_that_changes_nothing_says_why(loaded, small_corpus, small_model, qtbot):
    """With one unit per phone (K = 1), forcing a phone's best candidate forces the unit it already used."""
    from vsynth.synthesis import SynthesisConfig, synthesise

    y, sr = small_corpus.audio(3)
    one = synthesise(small_model, y, sr, small_corpus.segments[3], config=SynthesisConfig(n_units=1),
                     truth=np.asarray(small_corpus.sentence_frames(3)), meta={"text": small_corpus.sentences[3].text})
    w = loaded
    w.session.show_result(one)
    settle(qtbot, w)
    sels = one.trace.selections
    k = next(i for i, s in enumerate(sels)
             if len(s.candidates) > 1 and set(np.asarray(s.used).tolist()) == {int(s.candidates[0])})
    unit = choose(qtbot, w, k, 1)
    before, after = use_unit(qtbot, w)
    assert result_change(before, after).identical
    text = w.units.swap_report.text()
    assert w.units.swap_report.isVisible()
    assert text.startswith(f"Unit {unit} (rank 1 of {len(sels[k].candidates)}) forced for phone {k} ")
    assert f"nothing changed. Why: unit {unit} was already the only unit used for phone {k}." in text
    assert f"LVE {lve(before, small_model):.2f} mm² in both." in text
    assert not w.session.comparing  # nothing to compare: the faces are identical
    assert not w.errors


def test_a_swap_whose_path_stays_the_same_says_why(loaded, small_result, small_model, qtbot):
    """A training sentence is synthesised with its own units among the candidates: the neighbouring phones'
    own units (exact matches) overlap a phone's frames, so forcing another unit often leaves every state as it
    was.  The report says so, and why (the failure the workflow test met on generator 4); with MLPG on the state
    posteriors (the default) the faces may still move a little, and the report says that is why."""
    w = loaded
    w.session.show_result(small_result)
    settle(qtbot, w)
    from vsynth.synthesis import resynthesise

    sels = small_result.trace.selections
    k = next(i for i, s in enumerate(sels) if len(s.candidates) > 5 and s.phone != "sil" and result_change(
        small_result, resynthesise(small_model, small_result, segment=i, unit=int(s.candidates[3]))).frames_changed
        == 0)
    unit = choose(qtbot, w, k, 4)
    before, after = use_unit(qtbot, w)
    change = result_change(before, after)
    assert after.trace.selections[k].forced == unit and change.frames_changed == 0
    text = w.units.swap_report.text()
    assert w.units.swap_report.isVisible()
    n_cand, ph = len(sels[k].candidates), sels[k].phone
    assert text.startswith(f"Unit {unit} (rank 4 of {n_cand}) forced for phone {k} ({ph}): ")
    assert (f"the state path is identical at every frame: during phone {k} ({sels[k].phone}, "
            f"frames {sels[k].start}-{sels[k].stop})") in text
    assert f"reachable from unit {unit}'s frames or from the neighbouring phones' units" in text
    if change.identical:
        assert "nothing changed. Why:" in text and not w.session.comparing
    else:  # the posteriors moved the faces: A and B are there to compare
        assert "the state path is the same; the faces moved by up to" in text
        assert "MLPG follows the state posteriors around the path (posterior_temperature 0.5)" in text
        assert w.session.comparing
    assert not w.errors


def test_another_result_takes_the_report_away(loaded, small_result, small_model, qtbot):
    """The report is about the swap's result only: showing another result clears it."""
    w = loaded
    w.session.show_result(small_result)
    settle(qtbot, w)
    sels = small_result.trace.selections
    k = next(i for i, s in enumerate(sels) if len(s.candidates) > 5)
    choose(qtbot, w, k, 3)
    use_unit(qtbot, w)
    assert w.units.swap_report.isVisible()
    w.session.show_result(small_result)
    settle(qtbot, w)
    assert not w.units.swap_report.isVisible() and w.units.swap_report.text() == ""
