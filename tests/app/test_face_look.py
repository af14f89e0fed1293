"""Opening a corpus prepares the faces' per-topology arrays in the worker that reads it, so the
GUI thread only looks them up (issue 24, bench_ui's "open corpus": ~100 ms of colours, outline
edges and normals were computed in one turn of the event loop)."""

from __future__ import annotations

import threading

import numpy as np
from _apphelpers import settle


def test_opening_a_corpus_computes_the_face_look_off_the_gui_thread(make_window, small_corpus_path, qtbot,
                                                                    monkeypatch):
    import app.face_look as fl

    monkeypatch.setattr(fl, "_LOOKS", {})  # nothing remembered from another test
    computed: list[str] = []
    real = fl.face_colours

    def colours(*a, **k):
        computed.append(threading.current_thread().name)
        return real(*a, **k)

    monkeypatch.setattr(fl, "face_colours", colours)
    w = make_window()
    w.open_corpus(small_corpus_path, build=False)
    qtbot.waitUntil(lambda: w.session.corpus is not None, timeout=60_000)
    settle(qtbot, w)
    assert computed and threading.main_thread().name not in computed  # in the worker, once
    assert len(computed) == 1
    pair = w.mesh_view.pair
    c = w.session.corpus
    look = fl.face_look(c.n_vertices, c.faces, c.regions)
    np.testing.assert_array_equal(pair.meshes[0].point_data["rgb"], look.colours)  # the faces wear it
    assert len(computed) == 1
