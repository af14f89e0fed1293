"""The clock advances by wall-clock time (dropping frames, never drifting); audio fails soft."""

from __future__ import annotations

import time

import pytest

from app.playback import NO_AUDIO_MESSAGE, AudioOutput, Clock
from app.session import Session


@pytest.fixture
def session(small_corpus):
    s = Session(corpus=small_corpus)
    s.show_sentence(1)
    return s


def test_clock_follows_wall_time_and_drops_frames(qtbot, session):
    clock = Clock(session)
    clock.play()
    qtbot.wait(100)
    time.sleep(0.25)  # the GUI thread is stuck: no ticks, but wall time goes on
    qtbot.wait(30)
    t = session.time
    clock.pause()
    assert 0.3 <= t <= 0.6, t  # not ~0.13 s (what counting ticks would give)
    assert not session.playing


def test_a_slow_frame_never_runs_back_to_back_with_the_next(qtbot, session):
    """Frames that take longer than the clock's interval (a software-GL render): between any two
    ticks the event loop runs everything else that is due (input, other timers, paints)."""
    from PySide6.QtCore import QTimer

    clock = Clock(session)
    order: list[str] = []
    clock.tick.connect(lambda _t: (order.append("frame"), time.sleep(0.025)))  # each frame 25 ms > 15 ms
    other = QTimer()
    other.setInterval(2)
    other.timeout.connect(lambda: order.append("other"))
    other.start()
    clock.play()
    qtbot.waitUntil(lambda: order.count("frame") >= 12, timeout=5000)
    clock.pause()
    other.stop()
    frames = [i for i, x in enumerate(order) if x == "frame"]
    assert all(b - a >= 2 for a, b in zip(frames, frames[1:])), order  # something else ran in between
    assert session.time > 0.2  # and the picture still follows the wall clock


def test_clock_stops_or_loops_at_the_end(qtbot, session):
    clock = Clock(session)
    d = session.utterance.duration
    session.seek(d - 0.05)
    clock.play()
    qtbot.waitUntil(lambda: not session.playing, timeout=2000)
    assert session.time == pytest.approx(d)
    clock.set_loop(True)
    session.seek(d - 0.05)
    clock.play()
    qtbot.waitUntil(lambda: session.time < 0.2, timeout=2000)
    assert session.playing
    clock.pause()


def test_speed_and_step(qtbot, session):
    clock = Clock(session)
    clock.set_speed(2.0)
    clock.play()
    qtbot.wait(250)
    clock.pause()
    assert session.time > 0.38
    f = session.frame
    clock.step(1)
    assert session.frame == f + 1
    clock.step(-5)
    assert session.frame == f - 4


def test_no_audio_device_says_so_once_and_plays_silently(qtbot, session, monkeypatch):
    import sounddevice as sd

    calls = []

    def fail(*a, **k):
        calls.append(1)
        raise sd.PortAudioError("Error querying device -1")

    monkeypatch.setattr(sd, "play", fail)
    messages = []
    audio = AudioOutput(notify=messages.append)
    clock = Clock(session, audio)
    clock.play()
    qtbot.wait(60)
    clock.pause()
    clock.play()
    qtbot.wait(60)
    clock.pause()
    assert messages == [NO_AUDIO_MESSAGE]
    assert session.time > 0.05  # the picture played anyway
    assert len(calls) == 1  # after the first failure it does not keep trying


def test_missing_portaudio_library_is_caught(monkeypatch):
    audio = AudioOutput(notify=lambda m: None)

    def broken():
        raise OSError("PortAudio library not found")

    monkeypatch.setattr(audio, "_module", broken)
    import numpy as np

    assert audio.play(np.zeros(1000, np.float32), 16000) is False
    assert audio.failed and audio.warned
