"""Unit-selection inspector and state / Viterbi debugger."""

from __future__ import annotations

import numpy as np
import pytest
from _apphelpers import settle
from PySide6.QtCore import Qt

from app.views.states import INF_COLOUR, heatmap_lut


def test_unit_inspector_lists_targets_and_candidates(loaded, small_result, small_model, qtbot):
    s = loaded.session
    s.show_result(small_result)
    settle(qtbot, loaded)
    uv = loaded.units
    sels = small_result.trace.selections
    assert uv.targets.rowCount() == len(sels)
    s.select_phone(6)
    assert uv.current_target() == 6
    settle(qtbot, loaded)  # its candidates follow in a later turn of the event loop
    sel = sels[6]
    assert uv.candidates.rowCount() == len(sel.candidates)
    costs = [float(uv.candidates.item(r, 2).text()) for r in range(uv.candidates.rowCount())]
    assert costs == sorted(costs)  # ranked
    assert int(uv.candidates.item(0, 1).text()) == int(sel.candidates[0])
    qtbot.waitUntil(lambda: uv.alignments_done >= 1, timeout=10_000)
    path = uv.dtw_path.getData()
    assert path[0][0] == 0 and path[1][0] == 0  # starts at (0, 0)
    assert path[0][-1] == sel.stop - sel.start - 1
    # choose the 4th candidate: the request carries (segment, unit)
    uv.candidates.selectRow(3)
    got = []
    uv.resynthesise_requested.connect(lambda k, u: got.append((k, u)))
    uv.use_button.click()
    assert got == [(6, int(sel.candidates[3]))]
    from _apphelpers import wait_jobs

    wait_jobs(qtbot, loaded)  # the window re-synthesises with it
    assert s.result.trace.selections[6].forced == int(sel.candidates[3]) and s.previous is small_result


def test_selecting_in_the_inspector_highlights_everywhere(loaded, small_result, qtbot):
    s = loaded.session
    s.show_result(small_result)
    settle(qtbot, loaded)
    loaded.units.targets.selectRow(9)
    assert s.selected_phone == 9
    assert loaded.timeline.regions["phones"].isVisible()
    assert "phone_span" in loaded.manifold.meshes


def test_heatmaps_mark_inf_path_and_repairs(loaded, small_result, qtbot):
    s = loaded.session
    s.show_result(small_result)
    settle(qtbot, loaded)
    sv = loaded.states
    sv.viterbi.rows_box.setCurrentIndex(sv.viterbi.rows_box.findData("all"))
    img = sv.heat["d"]["image"].image
    L, N = small_result.trace.Sd.shape
    assert img.shape == (L, N)
    inf = ~np.isfinite(small_result.trace.Sd)
    assert inf.any()
    assert (img[inf] == 254).all() and (img[~inf] < 254).all()
    lut = heatmap_lut()
    assert tuple(lut[254]) == INF_COLOUR and not (lut[:254] == lut[254]).all(axis=1).any()
    _, y = sv.heat["D"]["path"].getData()
    np.testing.assert_array_equal(y, small_result.trace.state_path)
    assert len(sv.heat["d"]["repairs"]) == len(small_result.trace.repairs)
    sv.click(1.0, float(small_result.trace.state_path[60]))
    assert s.selected_state == int(small_result.trace.state_path[60])
    assert abs(s.time - 1.0) < 1e-9


def test_heatmaps_follow_the_path_with_a_label_on_every_row(loaded, small_result, qtbot):
    """At the panel's default size: rows near the path in path order, the view around the path at the
    playhead with every row labelled, the colour bars inside the panel; the whole matrix a click away."""
    from _apphelpers import pg_click

    from app.views.viterbi import ROW_PX

    s, sv = loaded.session, loaded.states
    loaded.docks["states"].raise_()
    s.show_result(small_result)
    s.seek(0.4 * small_result.duration)
    settle(qtbot, loaded)
    tr = small_result.trace
    vt = sv.viterbi
    assert vt.row_mode == "path" and vt.following
    rows = vt.rows
    assert set(np.unique(tr.state_path)) <= set(rows.tolist()) and len(rows) < tr.Sd.shape[1]
    first = [int(np.flatnonzero(tr.state_path == r)[0]) if (tr.state_path == r).any() else None for r in rows]
    visits = [f for f in first if f is not None]
    assert visits == sorted(visits)  # the path's states in the order the path reaches them: a diagonal
    img = sv.heat["d"]["image"].image
    assert img.shape == (tr.Sd.shape[0], len(rows))
    _, y = sv.heat["d"]["path"].getData()
    np.testing.assert_array_equal(rows[y.astype(int)], tr.state_path)  # the path follows the real state ids
    # legible: rows ROW_PX tall with every row labelled where the path's rows around the playhead fit;
    # where the path jumps further, smaller rows (labels on every few rows, never piled up) so the whole
    # path stays in view (tests/app/test_debugger_path.py)
    lo, hi = vt.visible_rows()
    f = s.frame
    assert lo <= vt.row_of(int(tr.state_path[f])) <= hi
    axis = vt.heat["d"]["axis"]
    step = axis.row_step(lo, hi, sv.heat["d"]["plot"].vb.height())
    assert step == 1 if vt.row_height_px() >= ROW_PX - 0.5 else step >= 2
    shown = axis.labels_shown()
    in_view = [str(int(rows[i])) for i in range(len(rows)) if lo <= i <= hi and i % step == 0]
    assert shown == in_view and len(shown) >= 3
    # one colour bar per heatmap, inside the panel, levels = the finite log10 range
    view = vt.glw.viewport().rect()
    for key, S in (("d", tr.Sd), ("D", tr.SD)):
        sub = np.asarray(S)[:, rows]
        fin = np.isfinite(sub) & (sub > 0)
        bar = sv.heat[key]["bar"]
        lo_, hi_ = bar.levels()
        assert abs(lo_ - np.log10(sub[fin].min())) < 1e-6 and abs(hi_ - np.log10(sub[fin].max())) < 1e-6
        assert view.contains(vt.glw.mapFromScene(bar.sceneBoundingRect()).boundingRect())
        title = sv.heat[key]["plot"].titleLabel
        assert view.contains(vt.glw.mapFromScene(title.sceneBoundingRect()).boundingRect())
    bars = [it for it in vt.glw.ci.items if type(it).__name__ == "ColorBarItem"]
    assert len(bars) == 2
    # a real click on the path's row at the playhead selects that state and seeks there
    t = (f + 0.5) / small_result.fps
    pg_click(qtbot, vt.glw, sv.heat["d"]["plot"], t, vt.row_of(int(tr.state_path[f])))
    assert s.selected_state == int(tr.state_path[f]) and abs(s.time - t) < 0.05
    # the whole matrix is a click away, and following comes back
    qtbot.mouseClick(vt.all_button, Qt.LeftButton)
    assert not vt.following and vt.visible_rows() == (-0.5, len(rows) - 0.5)
    qtbot.mouseClick(vt.follow_box, Qt.LeftButton, pos=vt.follow_box.rect().center())
    # following again, at the same zoom, around the playhead's state (the view is made afresh at the click's
    # time, so it may sit a row from the paged view it had)
    lo2, hi2 = vt.visible_rows()
    assert vt.following and hi2 - lo2 == pytest.approx(hi - lo) and abs(lo2 - lo) <= 1.0 + 1e-6
    assert lo2 <= vt.row_of(int(tr.state_path[s.frame])) <= hi2
    # ordered by manifold position: the same rows, sorted by the states' mean first manifold dim
    vt.rows_box.setCurrentIndex(vt.rows_box.findData("manifold"))
    pos = loaded.session.model.manifold_means()[:, 0]
    assert sorted(vt.rows.tolist()) == sorted(rows.tolist()) and np.all(np.diff(pos[vt.rows]) >= 0)


def test_repair_list_jumps_and_contact_frames_are_marked(loaded, small_result, qtbot):
    import copy

    s, sv = loaded.session, loaded.states
    r = copy.copy(small_result)
    r.trace = copy.copy(small_result.trace)
    L = r.n_frames
    contact = np.zeros(L, np.int8)
    contact[10:14] = 1
    contact[40:43] = 2
    contact[80:85] = 1
    r.trace.contact = contact
    from vsynth.synthesis.result import Repair

    r.trace.repairs = list(r.trace.repairs) + [Repair(frame=57, segments=[3], added=1, method="units")]
    s.show_result(r)
    settle(qtbot, loaded)
    vt = sv.viterbi
    assert vt.contact_runs() == 3
    np.testing.assert_allclose(vt.contact_bars.opts["x0"], np.array([10, 40, 80]) / r.fps)
    assert vt.repair_list.count() == len(r.trace.repairs)
    item = vt.repair_list.item(vt.repair_list.count() - 1)
    assert item.text().startswith("frame 57 (")
    from PySide6.QtCore import Qt

    vt.repair_list.scrollToItem(item)
    qtbot.mouseClick(vt.repair_list.viewport(), Qt.LeftButton, pos=vt.repair_list.visualItemRect(item).center())
    assert s.frame == 57 and s.selected_state == int(r.trace.state_path[57])


def test_closure_guard_frames_are_marked_in_the_debugger(loaded, small_result, qtbot):
    from app.view_data import runs

    g = np.asarray(small_result.trace.guarded, bool)
    assert g.any() and not g.all()      # the default synthesis guards the frames away from p, b, m
    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    vt = loaded.states.viterbi
    a, b, v = runs(g.astype(np.int64))
    assert vt.guard_runs() == int((v > 0).sum())
    np.testing.assert_allclose(vt.guard_bars.opts["x0"], a[v > 0] / small_result.fps)
    assert "closure guard" in vt.legend.text()


def test_confidence_in_the_audio_is_shown_under_the_heatmaps(loaded, small_result, qtbot):
    c = np.asarray(small_result.trace.confidence)
    assert c.shape == (small_result.n_frames,) and 0 <= c.min() and c.max() <= 1 and not np.allclose(c, 1.0)
    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    vt = loaded.states.viterbi
    x, y = vt.confidence_curve.getData()
    np.testing.assert_allclose(y, c)
    np.testing.assert_allclose(x, (np.arange(len(c)) + 0.5) / small_result.fps)
    assert f"mean {c.mean():.2f}" in vt.confidence_plot.titleLabel.text
    assert "confidence in the audio" in vt.legend.text()
    assert vt.confidence_plot.getViewBox().linkedView(0) is vt.heat["d"]["plot"].getViewBox()  # one time axis
    # MLPG followed the state posteriors (the default): the path's certainty is the magenta curve beside it
    g = np.asarray(small_result.trace.certainty)
    assert 0 <= g.min() and g.max() <= 1 and not np.allclose(g, 1.0)
    gx, gy = vt.strip.certainty_curve.getData()
    np.testing.assert_allclose(gy, g)
    np.testing.assert_allclose(gx, x)
    assert f"path certainty, mean {g.mean():.2f}" in vt.confidence_plot.titleLabel.text


def test_state_panel(loaded, small_model):
    s = loaded.session
    sv = loaded.states
    k = small_model.pca.components_.shape[0]
    s.select_state(11)
    assert sv.state_spin.value() == 11
    assert f"{int(small_model.states.counts_[11])} member frames" in sv.facts.text()
    assert "trace position" in sv.facts.text()
    expect = small_model.meshes(small_model.states.means_[11, :k][None].astype(np.float32))[0]
    np.testing.assert_allclose(sv.mean_shape(), expect, atol=1e-4)
    T = small_model.states.transitions_
    assert sv.outgoing.count() == int(T[11].sum() - T[11, 11])
    assert sv.incoming.count() == int(T[:, 11].sum() - T[11, 11])
    item = sv.outgoing.item(0)
    target = int(item.text())
    sv.outgoing.itemClicked.emit(item)
    assert s.selected_state == target
    img = sv.mean_plotter.screenshot(return_img=True)
    from _apphelpers import non_background_fraction

    assert non_background_fraction(img) > 0.05
