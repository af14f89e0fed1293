"""Manifold view: every frame a point, colour modes, dims, overlays, picking seeks."""

from __future__ import annotations

import numpy as np
from _apphelpers import non_background_fraction, settle, vtk_click


def test_points_and_colour_modes(loaded, small_model, qtbot):
    mv = loaded.manifold
    pts = mv.meshes["points"]
    assert pts.n_points == small_model.n_frames
    np.testing.assert_allclose(pts.points, small_model.manifold.Y_[:, :3], rtol=1e-5, atol=1e-6)
    assert mv.colour_mode == "opening"  # the default: opening vs closing, as in the paper
    mv.set_colour_mode("density")
    settle(qtbot, loaded)
    c = np.asarray(mv.meshes["points"].point_data["c"])
    assert c.min() >= 0 and c.max() <= 1 and c.std() > 0.05  # density in [0, 1]
    for mode in ("velocity", "phone", "state"):
        mv.set_colour_mode(mode)
        settle(qtbot, loaded)
        c = np.asarray(mv.meshes["points"].point_data["c"])
        assert len(c) == small_model.n_frames
    np.testing.assert_array_equal(c, small_model.states.labels_)
    assert mv.meshes["centroids"].n_points == small_model.states.n_states
    img = mv.plotter.screenshot(return_img=True)
    assert non_background_fraction(img) > 0.02


def test_choose_dims_and_toggles(loaded, small_model, qtbot):
    mv = loaded.manifold
    mv.set_dims((3, 0, 7))
    settle(qtbot, loaded)
    np.testing.assert_allclose(mv.meshes["points"].points, small_model.manifold.Y_[:, [3, 0, 7]], rtol=1e-5, atol=1e-6)
    mv.edge_box.setChecked(True)
    assert mv.actors["edges"].GetVisibility()
    mv.centroid_box.setChecked(False)
    assert not mv.actors["centroids"].GetVisibility()


def test_trajectory_state_path_and_marker(loaded, small_result, small_model, qtbot):
    s = loaded.session
    mv = loaded.manifold
    s.show_result(small_result)
    settle(qtbot, loaded)
    assert mv.meshes["trajectory"].n_points == small_result.n_frames
    assert mv.meshes["state_path"].n_points >= 2
    s.seek_frame(50)
    pos = np.array(mv.actors["marker"].GetPosition())
    np.testing.assert_allclose(pos, small_result.trace.manifold[50, :3], rtol=1e-4, atol=1e-5)
    s.select_state(7)
    assert mv.meshes["state_members"].n_points == int(small_model.states.counts_[7])
    s.select_phone(3)
    assert "phone_span" in mv.meshes


def test_click_on_a_point_seeks_to_that_frame(loaded, small_model, small_corpus, qtbot):
    mv = loaded.manifold
    mv.set_colour_mode("density")
    settle(qtbot, loaded)
    mv.centroid_box.setChecked(False)
    mv.path_box.setChecked(False)
    settle(qtbot, loaded)
    Y = small_model.manifold.Y_[:, :3]
    # an isolated point (far from its nearest neighbour) so the pick is unambiguous
    d = np.linalg.norm(Y[:, None, :] - Y[None, ::7, :], axis=2)
    d[d == 0] = np.inf
    frame = int(np.argmax(d.min(axis=1)))
    x, y = mv.display_position(frame)
    w, h = mv.plotter.ren_win.GetSize()
    assert 0 <= x < w and 0 <= y < h
    vtk_click(qtbot, mv.plotter, x, y)  # a real press + release through the interactor
    s = loaded.session
    assert s.corpus_frame is not None
    picked = s.corpus_frame
    assert np.linalg.norm(Y[picked] - Y[frame]) < 0.05 * np.ptp(Y, axis=0).max()
    assert s.utterance.sentence == small_corpus.frame_sentence(picked)
    assert s.selected_state == int(small_model.states.labels_[picked])


def test_click_on_a_centroid_selects_the_state(loaded, small_model, qtbot):
    mv = loaded.manifold
    settle(qtbot, loaded)
    C = small_model.manifold_means()[:, :3]
    d = np.linalg.norm(C[:, None] - C[None], axis=2)
    d[d == 0] = np.inf
    k = int(np.argmax(d.min(axis=1)))  # the most isolated centroid
    mv.centroid_box.setChecked(True)
    settle(qtbot, loaded)
    x, y = mv.display_position(k, "centroids")
    vtk_click(qtbot, mv.plotter, x, y)
    assert loaded.session.selected_state == k
    assert mv.meshes["state_members"].n_points == int(small_model.states.counts_[k])


def test_pick_frame_switches_sentence(loaded, small_corpus):
    f = small_corpus.sentences[7].frame_start + 11
    loaded.manifold.pick_frame(f)
    assert loaded.session.utterance.sentence == 7 and loaded.session.corpus_frame == f


def test_without_a_model_shows_a_hint(window):
    assert "points" not in window.manifold.meshes


def test_a_drag_rotates_and_selects_nothing(loaded, qtbot):
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    mv = loaded.manifold
    cam0 = mv.plotter.camera.position
    w = mv.plotter
    QTest.mousePress(w, Qt.LeftButton, Qt.NoModifier, QPoint(100, 100))
    for x in range(105, 200, 10):
        QTest.mouseMove(w, QPoint(x, 110))
    QTest.mouseRelease(w, Qt.LeftButton, Qt.NoModifier, QPoint(200, 110))
    qtbot.wait(10)
    assert loaded.session.selected_state == -1
    assert mv.plotter.camera.position != cam0


def test_exactly_one_colour_key_with_the_right_title(loaded, qtbot):
    mv = loaded.manifold
    expected = {"density": "density (relative)", "velocity": "opening velocity (mm/frame)", "state": "state index"}
    for mode in ("density", "velocity", "state", "density", "opening", "phone", "velocity"):
        mv.set_colour_mode(mode)
        settle(qtbot, loaded)
        if mode in expected:
            assert mv.scalar_bar_titles() == [expected[mode]]
            assert mv.legend_labels() == []
        else:
            assert mv.scalar_bar_titles() == []
            labels = mv.legend_labels()
            if mode == "opening":
                assert labels == ["opening (v > 0)", "closing (v <= 0)"]
            else:
                phones = set(loaded.session.model.frame_phone.tolist())
                assert 2 <= len(labels) <= 17 and set(labels) - {"other"} <= phones


def test_plane_of_symmetry_and_its_accuracy(loaded, small_model):
    mv = loaded.manifold
    assert mv.actors["plane"].GetVisibility()
    assert 0.5 < mv.separation <= 1.0
    assert mv.separation_text() == f"opening / closing plane: {100 * mv.separation:.0f}% of frames separated"
    mv.plane_box.setChecked(False)
    assert not mv.actors["plane"].GetVisibility()


def test_axes_name_the_dims_and_the_camera_refits(loaded, small_model, qtbot):
    mv = loaded.manifold
    assert mv.axis_labels() == ("dim 1", "dim 2", "dim 3")
    mv.plotter.camera.zoom(8.0)
    far = mv.plotter.camera.parallel_scale, mv.plotter.camera.view_angle
    before = np.array(mv.plotter.camera.position)
    mv.dim_boxes[2].setValue(6)
    settle(qtbot, loaded)
    assert mv.axis_labels() == ("dim 1", "dim 2", "dim 6")
    # the camera is re-fitted to the new cloud: every point is in view again
    w, h = mv.plotter.ren_win.GetSize()
    xy = np.array([mv.display_position(i) for i in range(0, small_model.n_frames, 97)])
    assert ((xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)).mean() > 0.98
    assert not np.allclose(before, mv.plotter.camera.position) or far is None


def test_one_sentences_cycles_coloured_by_phone(loaded, small_corpus, qtbot):
    mv = loaded.manifold
    loaded.session.show_sentence(2)
    mv.sentence_box.setChecked(True)
    settle(qtbot, loaded)
    assert not mv.actors["points"].GetVisibility()
    assert mv.meshes["cycles"].n_points == small_corpus.sentences[2].n_frames
    assert not mv.actors["plane"].GetVisibility() and not mv.plotter.actors["separation"].GetVisibility()
    labels = mv.legend_labels()
    assert labels == list(dict.fromkeys(small_corpus.segments[2].labels))
    assert mv.scalar_bar_titles() == []
    loaded.session.show_sentence(5)
    settle(qtbot, loaded)
    assert mv.meshes["cycles"].n_points == small_corpus.sentences[5].n_frames
    mv.sentence_box.setChecked(False)
    settle(qtbot, loaded)
    assert "cycles" not in mv.actors and mv.actors["points"].GetVisibility()
    assert mv.meshes["points"].n_points == loaded.session.model.n_frames


def test_colour_mode_change_recolours_in_place_after_the_event_loop_runs(loaded, small_model, qtbot):
    """A new colour mode swaps the scalars and the lookup table of the same actor, shows one new key and
    re-renders -- on a later turn of the event loop, not inside the callback that changed the mode."""
    mv = loaded.manifold
    actor, mesh = mv.actors["points"], mv.meshes["points"]
    before = mv.plotter.screenshot(return_img=True)
    r0 = mv.renders
    mv.colour_box.setCurrentIndex(mv.colour_box.findData("state"))
    assert mv.legend_labels() and mv.scalar_bar_titles() == []  # still the opening/closing legend
    settle(qtbot, loaded)
    assert mv.actors["points"] is actor and mv.meshes["points"] is mesh  # no actor rebuilt
    np.testing.assert_array_equal(mesh.point_data["c"], small_model.states.labels_)
    assert actor.mapper.lookup_table.n_values == small_model.states.n_states
    assert tuple(actor.mapper.scalar_range) == (-0.5, small_model.states.n_states - 0.5)
    assert mv.scalar_bar_titles() == ["state index"] and mv.legend_labels() == []
    assert mv.renders > r0
    after = mv.plotter.screenshot(return_img=True)
    assert np.abs(after.astype(int) - before.astype(int)).max(axis=-1).mean() > 0.001  # the picture changed


def test_new_dims_are_written_into_the_existing_actors(loaded, small_model, qtbot):
    mv = loaded.manifold
    kept = {name: mv.actors[name] for name in ("points", "centroids", "plane", "marker")}
    mv.set_dims((4, 1, 2))
    settle(qtbot, loaded)  # the dims' facts come from a worker, then the scene is updated in place
    assert all(mv.actors[name] is a for name, a in kept.items())
    np.testing.assert_allclose(mv.meshes["points"].points, small_model.manifold.Y_[:, [4, 1, 2]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mv.meshes["centroids"].points, small_model.manifold_means()[:, [4, 1, 2]], rtol=1e-5,
                               atol=1e-6)
    assert mv.axis_labels() == ("dim 5", "dim 2", "dim 3")
    assert mv.separation_text().endswith("% of frames separated")


def test_a_new_model_draws_the_manifold_at_most_twice(window, small_corpus, small_model, qtbot):
    """Opening a model builds the scene in steps and draws it when built, and again when its
    worker's density and plane arrive; no step renders on the side (pyvista's camera getter
    renders when the camera was never set: that made 4 renders, 50 ms each in software GL)."""
    s = window.session
    s.mean_shape = small_corpus.mean_shape()
    s.corpus = small_corpus
    settle(qtbot, window)
    qtbot.wait(100)
    mv = window.manifold
    n = mv.plotter.renders
    s.model = small_model
    settle(qtbot, window)
    qtbot.wait(100)
    settle(qtbot, window)
    assert mv.meshes["points"].n_points == small_model.n_frames
    assert mv.plotter.renders - n <= 2, mv.plotter.renders - n
