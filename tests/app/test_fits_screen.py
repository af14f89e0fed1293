"""The window never grows past the screen, whatever the user does (issue 16, problem 2)."""

from __future__ import annotations

from _apphelpers import assert_fits_screen


def test_window_stays_within_the_screen_through_a_session(make_window, small_corpus, small_model, small_result, qtbot):
    w = make_window()
    w.resize(1500, 950)  # the app's default size
    qtbot.wait(20)
    s = w.session
    s.mean_shape = small_corpus.mean_shape()
    s.corpus = small_corpus
    s.model = small_model
    s.show_sentence(0)
    qtbot.wait(20)
    assert_fits_screen(w)
    s.show_result(small_result)
    qtbot.wait(20)
    assert_fits_screen(w)
    w.docks["units"].raise_()
    for k in (1, len(small_result.segments) // 2):
        s.select_phone(k)  # the DTW alignment of the phone's best unit fills in
        qtbot.waitUntil(lambda: "target phone" in w.units.dtw_title.text(), timeout=10_000)
        qtbot.wait(20)
        assert_fits_screen(w)
    for mode in ("density", "phone", "state", "opening"):
        w.manifold.set_colour_mode(mode)
        qtbot.wait(5)
        assert_fits_screen(w)
    w.docks["states"].raise_()
    s.select_state(3)
    qtbot.wait(20)
    assert_fits_screen(w)


def test_the_play_box_shows_whole_sentences(loaded, small_corpus):
    box = loaded.utterance_box
    longest = max((f"{s.id}  {s.text}" for s in small_corpus.sentences), key=len)
    fm = box.view().fontMetrics()
    assert box.view().minimumWidth() >= fm.horizontalAdvance(longest)
    assert box.toolTip() == box.currentText() and box.currentText().startswith(small_corpus.sentences[0].id)


def test_the_default_layout_fits_a_1600_by_1000_screen(window):
    hint = window.minimumSizeHint()
    assert hint.width() <= 1600 and hint.height() <= 1000 - 40, hint  # room for a title bar
