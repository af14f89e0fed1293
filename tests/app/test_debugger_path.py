"""The Viterbi debugger keeps the whole visible stretch of the magenta path in view (issue 24, "path
order"): the user clicks the timeline (a seek) here and there, and plays; wherever the playhead is,
every frame of the path in the visible time range is on a visible row."""

from __future__ import annotations

import numpy as np
from _apphelpers import pg_click, settle


def _path_out_of_view(vt, trace, fps) -> list[int]:
    (t0, t1), (y0, y1) = vt.heat["d"]["plot"].vb.viewRange()
    _, y = vt.heat["d"]["path"].getData()
    frames = np.arange(len(trace.state_path))
    centre = (frames + 0.5) / fps
    inside = (centre >= t0) & (centre <= t1)
    return [int(f) for f in frames[inside] if not (y0 <= y[f] <= y1)]


def test_the_path_stays_in_view_wherever_the_user_seeks(loaded, small_result, qtbot):
    s, sv = loaded.session, loaded.states
    loaded.docks["states"].raise_()
    s.show_result(small_result)
    settle(qtbot, loaded)
    vt, tl = sv.viterbi, loaded.timeline
    assert vt.following and vt.row_mode == "path"
    fps, dur = small_result.fps, small_result.duration
    for t in np.linspace(0.03, 0.97, 15) * dur:
        pg_click(qtbot, tl.glw, tl.plots["phones"], float(t), 0.5)  # a real click on the timeline: seek
        settle(qtbot, loaded)
        assert abs(s.time - t) < 0.05
        assert _path_out_of_view(vt, small_result.trace, fps) == [], f"at {t:.2f} s"
        lo, hi = vt.visible_rows()
        assert lo <= vt.row_of(int(small_result.trace.state_path[s.frame])) <= hi


def test_the_path_stays_in_view_while_playing(loaded, small_result, qtbot):
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    s, sv = loaded.session, loaded.states
    loaded.docks["states"].raise_()
    s.show_result(small_result)
    loaded.activateWindow()  # the user's window has the keyboard (shortcuts need an active window)
    qtbot.waitUntil(loaded.isActiveWindow, timeout=5000)
    settle(qtbot, loaded)
    vt = sv.viterbi
    out: list[int] = []
    seen: set[int] = set()

    def check(_t):
        seen.add(s.frame)
        out.extend(_path_out_of_view(vt, small_result.trace, small_result.fps))

    s.events.time.connect(check)
    faces = loaded.mesh_view.plotter
    QTest.mouseClick(faces, Qt.LeftButton, Qt.NoModifier, faces.rect().center())  # the user looks, then
    qtbot.keyClick(faces, Qt.Key_Space)  # plays (Space)
    assert s.playing
    qtbot.waitUntil(lambda: not s.playing or len(seen) > 0.8 * small_result.n_frames, timeout=30_000)
    if s.playing:
        qtbot.keyClick(faces, Qt.Key_Space)
    s.events.time.disconnect(check)
    assert len(seen) > 20 and out == []


def test_the_follow_window_keeps_full_rows_where_the_path_fits_and_the_whole_path_always():
    from app.views.viterbi_follow import SHORTEST_S, follow_window

    fps, n = 60.0, 200
    calm = np.repeat(np.arange(40), 6)  # down a diagonal: 40 rows over 4 s
    (a, b), (y0, y1) = follow_window(calm, fps, 2.0, n, fit=20, most=45)
    f0, f1 = int(a * fps), int(np.ceil(b * fps))
    assert y1 - y0 == 20  # one full row each
    assert y0 <= calm[f0:f1].min() - 0.5 and calm[f0:f1].max() + 0.5 <= y1 and b - a >= SHORTEST_S
    jumpy = calm.copy()
    jumpy[118:121] = 150  # the path jumps far down the matrix and back, at 2 s
    (a, b), (y0, y1) = follow_window(jumpy, fps, 2.0, n, fit=20, most=45)
    f0, f1 = int(a * fps), int(np.ceil(b * fps))
    assert a <= 119 / fps <= b  # the playhead's stretch ...
    assert y0 <= jumpy[f0:f1].min() - 0.5 and jumpy[f0:f1].max() + 0.5 <= y1  # ... with all of its path
