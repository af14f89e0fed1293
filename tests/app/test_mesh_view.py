"""Mesh playback: a 3D view that really renders the face, points updated in place, error colours."""

from __future__ import annotations

import numpy as np
from _apphelpers import non_background_fraction, screen_pixels, settle


def test_renders_the_mean_face_and_a_placeholder_outline(window, small_corpus, qtbot):
    s = window.session
    s.mean_shape = small_corpus.mean_shape()
    s.corpus = small_corpus  # no utterance yet: the mean face, and an outline where the synthesis will be
    view = window.mesh_view
    settle(qtbot, window)  # the views update over the next turns of the event loop
    img = view.plotter.screenshot(return_img=True)
    w = img.shape[1]
    left, right = img[:, : w // 2], img[:, w // 2:]
    assert non_background_fraction(left) > 0.05
    assert 0.002 < non_background_fraction(right) < 0.03  # thin lines and a caption, not a face
    assert np.allclose(view.pair.meshes[0].points, s.mean_shape, atol=1e-4)
    assert view.pair.placeholder == [False, True] and view.pair.labels[0] == "mean face of the corpus"
    assert view.pair.labels[1].startswith("no synthesis yet")


def test_the_faces_have_the_export_look(loaded, small_result, qtbot):
    """Skin, red lips and a dark mouth per vertex (the MP4 export's colours), smooth normals."""
    from vsynth.animation.colours import vertex_colors

    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    pair = loaded.mesh_view.pair
    m = pair.meshes[1]
    expect = (np.clip(vertex_colors(m.n_points, loaded.session.model.regions), 0, 1) * 255).astype(np.uint8)
    np.testing.assert_array_equal(np.asarray(m.point_data["rgb"]), expect)
    assert pair.actors[1].mapper.GetArrayName() == "rgb" and pair.actors[1].prop.interpolation.name == "PHONG"
    lips = np.asarray(loaded.session.model.regions["vermilion"])
    rgb = expect.astype(int)
    assert (rgb[lips, 0] - rgb[lips, 2]).mean() > (rgb[:, 0] - rgb[:, 2]).mean()  # redder lips than skin
    n = np.asarray(m.point_data["Normals"])
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-3)


def test_the_screen_shows_both_faces_on_the_dark_background(loaded, small_result, qtbot):
    """Read back from the X server, not from VTK: each half of the pair shows a face (a result: truth
    and synthesis), and its corners are the background colour (a native window nobody draws into shows
    noise or black)."""
    from app.views._native import NativeInteractor

    loaded.session.show_result(small_result)
    pair = loaded.mesh_view.pair
    assert isinstance(pair.plotter, NativeInteractor)  # X11 (Xvfb): the native-window views
    settle(qtbot, loaded)
    qtbot.wait(100)
    img = screen_pixels(pair.plotter)
    h, w = img.shape[:2]
    for half in (img[:, : w // 2], img[:, w // 2:]):
        assert 0.05 < non_background_fraction(half) < 0.8
    corners = np.array([img[5, 5], img[5, w - 6], img[h - 6, 5], img[h - 6, w - 6]])
    assert non_background_fraction(corners) == 0.0, corners


def test_uncovering_the_window_shows_the_faces_again_without_rendering(loaded, qtbot):
    """Another window over the studio and taken away again (an expose): the native 3D view shows
    its last frame again from VTK's framebuffer, without a new render."""
    from PySide6.QtWidgets import QWidget

    plotter = loaded.mesh_view.pair.plotter
    settle(qtbot, loaded)
    qtbot.wait(100)
    before = screen_pixels(plotter)
    cover = QWidget()
    cover.setStyleSheet("background: white")
    cover.setGeometry(loaded.geometry())
    cover.show()
    qtbot.waitExposed(cover)
    qtbot.wait(100)
    assert non_background_fraction(screen_pixels(plotter)) > 0.9  # the cover is what is seen
    n = plotter.renders
    cover.close()
    qtbot.wait(200)
    settle(qtbot, loaded)
    after = screen_pixels(plotter)
    assert plotter.renders == n
    assert np.abs(after.astype(int) - before.astype(int)).max(axis=-1).mean() < 2.0


def test_qopenglwidget_views_on_request(monkeypatch, small_corpus, qtbot):
    """VSYNTH_STUDIO_VIEWS=fbo (for a native Wayland session) gives pyvistaqt's QOpenGLWidget, and the
    face is on screen just the same."""
    from app.views._native import NativeInteractor
    from app.views.mesh import MeshPair

    monkeypatch.setenv("VSYNTH_STUDIO_VIEWS", "fbo")
    pair = MeshPair()
    qtbot.addWidget(pair)
    pair.resize(640, 320)
    pair.show()
    qtbot.waitExposed(pair)
    assert not isinstance(pair.plotter, NativeInteractor)
    pair.build(small_corpus.mean_shape(), small_corpus.faces)
    pair.render_now()
    qtbot.wait(100)
    img = screen_pixels(pair.plotter)
    assert 0.05 < non_background_fraction(img) < 0.8
    pair.close_plotter()


def test_frames_update_points_in_place(loaded, small_corpus, qtbot):
    s = loaded.session
    view = loaded.mesh_view
    mesh, actor = view.pair.meshes[0], view.pair.actors[0]
    r0 = view.pair.renders
    for f in (0, 10, 20, 30):
        s.seek_frame(f)
        settle(qtbot, loaded)  # the event loop turns between the steps, as between a user's key presses
    assert view.pair.meshes[0] is mesh and view.pair.actors[0] is actor  # never rebuilt per frame
    assert view.pair.renders - r0 == 3  # frame 0 was already shown
    np.testing.assert_allclose(mesh.points, small_corpus.frames[30], atol=1e-5)
    s.seek_frame(30)
    settle(qtbot, loaded)
    assert view.pair.renders - r0 == 3  # same frame: no render


def test_renders_are_coalesced_into_a_later_turn(loaded, small_corpus, qtbot):
    """Several seeks in one callback: the points follow at once, the pair renders once, afterwards."""
    s = loaded.session
    view = loaded.mesh_view
    r0 = view.pair.renders
    for f in (5, 15, 25):
        s.seek_frame(f)
    np.testing.assert_allclose(view.pair.meshes[0].points, small_corpus.frames[25], atol=1e-5)
    assert view.pair.renders == r0  # nothing rendered inside the callback that moved the playhead
    shown = []
    view.frame_shown.connect(shown.append)
    settle(qtbot, loaded)
    assert view.pair.renders - r0 == 1 and shown == [25]


def test_result_pair_and_error_colours(loaded, small_result, qtbot):
    s = loaded.session
    view = loaded.mesh_view
    s.show_result(small_result)
    settle(qtbot, loaded)
    s.seek_frame(40)
    np.testing.assert_allclose(view.pair.meshes[0].points, small_result.truth[40], atol=1e-5)
    np.testing.assert_allclose(view.pair.meshes[1].points, small_result.meshes[40], atol=1e-5)
    assert view.error_box.isEnabled()
    view.error_box.setChecked(True)
    a = view.pair.actors[1]
    assert view.pair.error_shown and a.mapper.GetArrayName() == "error"
    err = np.asarray(view.pair.meshes[1].point_data["error"])
    expect = np.linalg.norm(small_result.truth[40] - small_result.meshes[40], axis=1)
    np.testing.assert_allclose(err, expect, rtol=1e-4, atol=1e-5)
    view.error_box.setChecked(False)
    assert not view.pair.error_shown and a.mapper.GetArrayName() == "rgb"  # the face's own colours again


def test_transport_scrub_and_play(loaded, qtbot):
    s = loaded.session
    t = loaded.mesh_view.transport
    t.slider.setValue(25)
    assert s.frame == 25
    t.play_button.click()
    assert s.playing
    qtbot.waitUntil(lambda: s.frame > 30, timeout=3000)
    t.play_button.click()
    assert not s.playing
    assert "frame" in t.time_label.text()


def test_point_data_corpus_shows_points(window, qtbot):
    """Imported EMA corpora have no triangles: the view draws points."""
    from app.session import Utterance

    pts = np.random.default_rng(0).normal(size=(5, 12, 3)).astype(np.float32)
    u = Utterance(kind="sentence", title="ema", fps=60.0, n_frames=5, audio=np.zeros(400, np.float32), sr=16000,
                  real=pts, faces=np.zeros((0, 3), np.int32))
    window.session.utterance = u
    settle(qtbot, window)
    m = window.mesh_view.pair.meshes[0]
    assert m.n_points == 12 and m.n_cells in (0, 12)  # vertices only
    assert window.mesh_view.pair.actors[0].prop.style == "Points"


def test_one_fixed_error_scale_shared_by_compare(loaded, small_result, small_model, qtbot):
    from app.quantities import error_scale_mm
    from app.views.mesh import ERROR_BAR_TITLE
    from vsynth.synthesis import resynthesise

    s, view = loaded.session, loaded.mesh_view
    s.show_result(small_result)
    view.error_box.setChecked(True)
    settle(qtbot, loaded)
    scale = s.error_scale_mm
    assert scale == error_scale_mm(small_result.truth, small_result.meshes) > 0
    assert view.error_bar_range() == (0.0, scale) and view.scale_box.value() == scale
    bars = list(view.pair.plotter.scalar_bars.keys())
    assert bars == [ERROR_BAR_TITLE]
    bar = view.pair.plotter.scalar_bars[ERROR_BAR_TITLE]
    assert bar.GetPosition()[1] < 0.1 and bar.GetOrientation() == 0  # along the bottom, off the face
    sel = small_result.trace.selections[2]
    other = int(sel.candidates[min(3, len(sel.candidates) - 1)])
    second = resynthesise(small_model, small_result, segment=2, unit=other)
    s.show_result(second, keep_previous=True)
    settle(qtbot, loaded)
    assert s.error_scale_mm == scale and view.error_bar_range() == (0.0, scale)
    s.swap_results()
    settle(qtbot, loaded)
    assert s.result is small_result and view.error_bar_range() == (0.0, scale)
    view.scale_box.setValue(7.5)  # the user sets the scale: every result uses it
    settle(qtbot, loaded)
    assert s.error_scale_mm == 7.5 and view.error_bar_range() == (0.0, 7.5)
    s.swap_results()
    settle(qtbot, loaded)
    assert view.error_bar_range() == (0.0, 7.5)
    assert list(view.pair.plotter.scalar_bars.keys()) == [ERROR_BAR_TITLE]


def test_summary_shows_the_error_numbers(loaded, small_result, small_model, qtbot):
    from app.quantities import result_scores

    loaded.session.show_result(small_result)
    settle(qtbot, loaded)
    sc = result_scores(small_result, small_model.regions)
    text = loaded.info.toPlainText()
    assert (f"LVE {sc['lve_mm2']:.2f} mm², MVE {sc['mve_mm']:.2f} mm, "
            f"velocity RMSE {sc['vel_rmse_mm_s']:.1f} mm/s") in text
    assert "closure" in text


def test_no_synthesis_label_is_readable(window, small_corpus, qtbot):
    window.session.mean_shape = small_corpus.mean_shape()
    window.session.corpus = small_corpus
    settle(qtbot, window)
    right = window.mesh_view.pair.labels[1]
    assert right.startswith("no synthesis yet") and all(ord(c) < 128 for c in right)  # no glyph the font lacks


def test_playback_renders_fill_the_widget_at_full_resolution(loaded, small_result, qtbot):
    """The 3D views draw into native windows: every playback frame is rendered at the widget's own
    size (nothing is rendered smaller and left in a corner), and the face is on screen."""
    s = loaded.session
    pair = loaded.mesh_view.pair
    s.show_result(small_result)
    settle(qtbot, loaded)
    full = pair.full_size()
    assert pair.render_size() == full
    loaded.mesh_view.transport.play_button.click()  # play, as the user does
    r0 = pair.renders
    qtbot.waitUntil(lambda: pair.renders >= r0 + 3, timeout=10_000)
    assert pair.render_size() == full
    assert non_background_fraction(pair.plotter.screenshot(return_img=True)) > 0.05
    loaded.mesh_view.transport.play_button.click()  # pause
    settle(qtbot, loaded)
    assert not s.playing and pair.render_size() == full
    assert non_background_fraction(pair.plotter.screenshot(return_img=True)) > 0.05


def test_the_startup_stand_in_face_is_never_seen(window, small_corpus, qtbot):
    """The warm-up draws a stand-in face once at startup and hides it: the user sees an empty pair,
    and then the corpus's own face."""
    window.warm_up()
    settle(qtbot, window)
    pair = window.mesh_view.pair
    assert all(not a.GetVisibility() for a in pair.actors)
    qtbot.wait(100)
    assert non_background_fraction(screen_pixels(pair.plotter)) < 0.01
    window.session.mean_shape = small_corpus.mean_shape()
    window.session.corpus = small_corpus
    settle(qtbot, window)
    assert pair.actors[0].GetVisibility() and pair.outline_actors[1].GetVisibility()  # the mean face; an outline
    assert pair.meshes[0].n_points == small_corpus.n_vertices
    assert non_background_fraction(screen_pixels(pair.plotter)) > 0.05


def test_a_closed_view_ignores_resizes_and_input(qtbot):
    """After shutdown closed its render window, Qt may still resize the widget or send it input:
    nothing reaches the released VTK objects (pytest-qt fails the test on an exception in a handler)."""
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    from app.views.mesh import MeshPair

    pair = MeshPair()
    qtbot.addWidget(pair)
    pair.resize(400, 200)
    pair.show()
    qtbot.waitExposed(pair)
    pair.close_plotter()
    pair.resize(500, 260)
    QTest.mouseClick(pair.plotter, Qt.LeftButton, Qt.NoModifier, QPoint(20, 20))
    n = pair.plotter.renders
    qtbot.wait(50)
    assert pair.plotter.renders == n  # nothing rendered after close


def test_playback_draws_at_most_one_3d_view_per_turn_of_the_event_loop(loaded, small_result, qtbot):
    """While playing, the mesh pair draws every frame and the manifold's marker follows twice a
    second: between two turns of the event loop (the event dispatcher wakes once per pass, and each
    pass also delivers input and paints) at most one 3D view renders, so input and paints never wait
    for two software-GL renders in a row -- also on a machine whose cores are busy."""
    from PySide6.QtCore import QAbstractEventDispatcher

    s = loaded.session
    s.show_result(small_result)
    settle(qtbot, loaded)
    pair, manifold = loaded.mesh_view.pair.plotter, loaded.manifold.plotter
    counts: list[int] = []

    def on_turn():
        counts.append(pair.renders + manifold.renders)

    dispatcher = QAbstractEventDispatcher.instance()
    dispatcher.awake.connect(on_turn)
    loaded.clock.set_loop(True)
    loaded.clock.play()
    m0, p0 = manifold.renders, pair.renders
    qtbot.wait(2500)
    loaded.clock.pause()
    dispatcher.awake.disconnect(on_turn)
    assert manifold.renders - m0 >= 3  # the marker did follow
    assert pair.renders - p0 >= 5  # and the faces moved
    steps = np.diff(counts)
    assert steps.max() <= 1, np.bincount(steps)
