"""Manifold view: every frame a point, colour modes, dims, overlays, picking seeks."""

from __future__ import annotations

import numpy as np
import pytest
from _apphelpers import non_background_fraction


def test_points_and_colour_modes(loaded, small_model, qtbot):
    mv = loaded.manifold
    pts = mv.meshes["points"]
    assert pts.n_points == small_model.n_frames
    np.testing.assert_allclose(pts.points, small_model.manifold.Y_[:, :3], rtol=1e-5, atol=1e-6)
    c = np.asarray(pts.point_data["c"])
    assert c.min() >= 0 and c.max() <= 1 and c.std() > 0.05  # density in [0, 1]
    for mode in ("velocity", "phone", "state"):
        mv.set_colour_mode(mode)
        c = np.asarray(mv.meshes["points"].point_data["c"])
        assert len(c) == small_model.n_frames
    np.testing.assert_array_equal(c, small_model.states.labels_)
    assert mv.meshes["centroids"].n_points == small_model.states.n_states
    img = mv.plotter.screenshot(return_img=True)
    assert non_background_fraction(img) > 0.02


def test_choose_dims_and_toggles(loaded, small_model):
    mv = loaded.manifold
    mv.set_dims((3, 0, 7))
    np.testing.assert_allclose(mv.meshes["points"].points, small_model.manifold.Y_[:, [3, 0, 7]], rtol=1e-5, atol=1e-6)
    mv.edge_box.setChecked(True)
    assert mv.actors["edges"].GetVisibility()
    mv.centroid_box.setChecked(False)
    assert not mv.actors["centroids"].GetVisibility()


def test_trajectory_state_path_and_marker(loaded, small_result, small_model):
    s = loaded.session
    mv = loaded.manifold
    s.show_result(small_result)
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
    mv.centroid_box.setChecked(False)
    mv.path_box.setChecked(False)
    mv.render()
    qtbot.wait(20)
    Y = small_model.manifold.Y_[:, :3]
    # an isolated point (far from its nearest neighbour) so the pick is unambiguous
    d = np.linalg.norm(Y[:, None, :] - Y[None, ::7, :], axis=2)
    d[d == 0] = np.inf
    frame = int(np.argmax(d.min(axis=1)))
    x, y = mv.display_position(frame)
    w, h = mv.plotter.ren_win.GetSize()
    if not (0 <= x < w and 0 <= y < h):
        pytest.skip("point outside the view")
    assert mv.pick_display(x, y)
    s = loaded.session
    assert s.corpus_frame is not None
    picked = s.corpus_frame
    assert np.linalg.norm(Y[picked] - Y[frame]) < 0.05 * np.ptp(Y, axis=0).max()
    assert s.utterance.sentence == small_corpus.frame_sentence(picked)
    assert s.selected_state == int(small_model.states.labels_[picked])


def test_click_on_a_centroid_selects_the_state(loaded, small_model, qtbot):
    mv = loaded.manifold
    mv.render()
    qtbot.wait(20)
    C = small_model.states.centroids_[:, :3]
    d = np.linalg.norm(C[:, None] - C[None], axis=2)
    d[d == 0] = np.inf
    k = int(np.argmax(d.min(axis=1)))  # the most isolated centroid
    x, y = mv.display_position(k, "centroids")
    assert mv.pick_display(x, y)
    assert loaded.session.selected_state == k
    assert mv.meshes["state_members"].n_points == int(small_model.states.counts_[k])


def test_pick_frame_switches_sentence(loaded, small_corpus):
    f = small_corpus.sentences[7].frame_start + 11
    loaded.manifold.pick_frame(f)
    assert loaded.session.utterance.sentence == 7 and loaded.session.corpus_frame == f


def test_without_a_model_shows_a_hint(window):
    assert "points" not in window.manifold.meshes
