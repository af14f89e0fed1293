"""Live mode with a fake input stream: audio arrives in real time, the synthetic face follows."""

from __future__ import annotations

import time

import numpy as np


def test_live_stream_drives_the_synthetic_face(loaded, small_corpus, small_model, qtbot):
    y, sr = small_corpus.audio(6)
    y = y[: int(1.5 * sr)]
    gaps, last = [], [time.perf_counter()]

    def tick():
        now = time.perf_counter()
        gaps.append(now - last[0])
        last[0] = now

    from PySide6.QtCore import QTimer

    timer = QTimer()
    timer.setInterval(5)
    timer.timeout.connect(tick)
    timer.start()
    live = loaded.start_live(y, sr, segments=small_corpus.segments[6], speed=1.0)
    assert loaded.act["live_stop"].isEnabled()
    with qtbot.waitSignal(live.finished, timeout=90_000):  # generous: a loaded 2-core test machine
        pass
    timer.stop()
    assert live.synth.n_frames == int(round(1.5 * small_model.fps))
    assert 0 < live.shown <= live.synth.n_frames  # newest frame only: drops by the wall clock
    last_vertices = small_model.meshes(live.synth.positions[-1:])[0]
    np.testing.assert_allclose(loaded.mesh_view.pair.meshes[1].points, last_vertices, atol=1e-3)
    assert loaded.mesh_view.pair.labels[1].startswith("live synthesis")
    assert loaded.messages[-1].startswith(f"live: {live.synth.n_frames} frames, median latency")
    assert np.median(live.latencies_s) < 1.0  # generous on a loaded test machine; see bench_live for the number
    assert not loaded.act["live_stop"].isEnabled()


def test_live_can_be_stopped(loaded, small_corpus, qtbot):
    y, sr = small_corpus.audio(1)
    live = loaded.start_live(y, sr, segments=small_corpus.segments[1])
    qtbot.wait(300)
    loaded.act["live_stop"].trigger()
    assert not live.running and loaded.messages[-1] == "live synthesis stopped"
    assert live.synth.n_frames < small_corpus.sentences[1].n_frames
