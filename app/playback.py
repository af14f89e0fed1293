"""The one clock of vsynth-studio, and audio output.

:class:`Clock` drives every view through ``session.time``.  It advances by *wall-clock* time
(``time.perf_counter`` since play was pressed, times the speed), not by counting timer ticks, so
when the views cannot keep up the picture skips frames instead of drifting from the audio.

:class:`AudioOutput` plays the utterance through sounddevice from the playhead, restarting at
every seek, loop and speed change, so sound and picture share one time origin.  The clock
starts the picture after the stream's output latency.  With no PortAudio library, no device, or
any PortAudio failure it says so once ("no audio device: playing silently") and stays silent.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from PySide6.QtCore import QObject, Qt, QTimer, Signal

__all__ = ["NO_AUDIO_MESSAGE", "AudioOutput", "Clock"]

NO_AUDIO_MESSAGE = "no audio device: playing silently"


class AudioOutput:
    """sounddevice playback that never raises.

    Parameters
    ----------
    notify : callable(str), optional
        Called once with :data:`NO_AUDIO_MESSAGE` the first time audio cannot play.
    enabled : bool
        False: always silent (tests, benchmarks), without a message.
    """

    def __init__(self, notify: Callable[[str], None] | None = None, *, enabled: bool = True):
        self.notify = notify
        self.enabled = enabled
        self.warned = False
        self.failed = False
        self.latency = 0.0
        self.playing = False
        self._sd = None

    def _module(self):
        if self._sd is None:
            import sounddevice  # raises OSError without libportaudio

            self._sd = sounddevice
        return self._sd

    def _fail(self, exc: BaseException | None = None) -> None:
        self.failed = True
        self.playing = False
        if not self.warned:
            self.warned = True
            if self.notify is not None:
                self.notify(NO_AUDIO_MESSAGE)

    @property
    def errors(self) -> tuple:
        errs: tuple = (OSError, ImportError)
        if self._sd is not None:
            errs = errs + (self._sd.PortAudioError,)
        return errs

    def play(self, y: np.ndarray, sr: int, start_s: float = 0.0, speed: float = 1.0) -> bool:
        """Play ``y`` from ``start_s`` at ``speed`` (tape-style resampling); returns False when silent."""
        self.stop()
        self.latency = 0.0
        if not self.enabled or self.failed:
            return False
        try:
            sd = self._module()
            a = int(max(start_s, 0.0) * sr)
            seg = np.asarray(y[a:], np.float32)
            if len(seg) < 2:
                return False
            if abs(speed - 1.0) > 1e-6:
                n = max(int(len(seg) / speed), 2)
                seg = np.interp(np.linspace(0, len(seg) - 1, n), np.arange(len(seg)), seg).astype(np.float32)
            sd.play(seg, int(sr))
            try:
                lat = sd.get_stream().latency
                self.latency = float(lat if np.isscalar(lat) else lat[-1])
            except Exception:
                self.latency = 0.0
            self.playing = True
            return True
        except self.errors as exc:
            self._fail(exc)
            return False
        except Exception as exc:  # any other PortAudio/driver trouble: stay silent, never crash playback
            self._fail(exc)
            return False

    def stop(self) -> None:
        if not self.playing or self._sd is None:
            self.playing = False
            return
        self.playing = False
        try:
            self._sd.stop()
        except Exception:
            pass

    def input_available(self) -> bool:
        """Whether a microphone (default input device) is present."""
        try:
            sd = self._module()
            dev = sd.query_devices(kind="input")
            return bool(dev) and dev.get("max_input_channels", 0) > 0
        except Exception:
            return False


class Clock(QObject):
    """Wall-clock playhead for ``session`` (see module doc).

    Attributes
    ----------
    speed : float
    loop : bool
    ticks : int
        Timer ticks since play (for benchmarks).
    """

    tick = Signal(float)  # emitted after session.time changed while playing

    def __init__(self, session, audio: AudioOutput | None = None, parent=None, *, interval_ms: int = 15):
        super().__init__(parent)
        self.session = session
        self.audio = audio if audio is not None else AudioOutput(enabled=False)
        self.speed = 1.0
        self.loop = False
        self.ticks = 0
        self._t0 = 0.0  # utterance time at the wall-clock origin
        self._w0 = 0.0  # wall-clock origin (perf_counter)
        self._internal = False
        self._active = False
        self.interval_ms = int(interval_ms)
        # one shot per tick, re-armed when the tick is done: a tick that overruns the interval (a
        # software-GL frame) is followed by a full turn of the event loop, never directly by the next
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.PreciseTimer)
        self._timer.setSingleShot(True)
        self._timer.setInterval(interval_ms)
        self._timer.timeout.connect(self._tick_and_rearm)
        session.events.playing.connect(self._on_playing)
        session.events.time.connect(self._on_time)
        session.events.utterance.connect(self._on_utterance)

    # ---- public API ------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._active

    def play(self) -> None:
        u = self.session.utterance
        if u is None:
            return
        if self.session.time >= u.duration - 1e-6:
            self._set_time(0.0)
        self.session.playing = True

    def pause(self) -> None:
        self.session.playing = False

    def toggle(self) -> None:
        if self.session.playing:
            self.pause()
        else:
            self.play()

    def set_speed(self, speed: float) -> None:
        self.speed = float(speed)
        if self.running:
            self._restart(self.session.time)

    def set_loop(self, loop: bool) -> None:
        self.loop = bool(loop)

    def step(self, frames: int) -> None:
        """Move the playhead by whole frames (pauses)."""
        u = self.session.utterance
        if u is None:
            return
        self.pause()
        f = min(max(self.session.frame + frames, 0), u.n_frames - 1)
        self.session.seek_frame(f)

    # ---- internals -------------------------------------------------------------------
    def _restart(self, t: float) -> None:
        u = self.session.utterance
        self.audio.play(u.audio, u.sr, t, self.speed) if u is not None else None
        self._t0 = t
        self._w0 = time.perf_counter() + (self.audio.latency if self.audio.playing else 0.0)

    def _on_playing(self, playing: bool) -> None:
        if playing and self.session.utterance is not None:
            self.ticks = 0
            self._restart(self.session.time)
            self._active = True
            self._timer.start(self.interval_ms)
        else:
            self._active = False
            self._timer.stop()
            self.audio.stop()

    def _on_time(self, t: float) -> None:
        if self._internal or not self.running:
            return
        self._restart(t)  # a seek while playing: restart sound and picture from there

    def _on_utterance(self, _u) -> None:
        if self.session.playing:
            self.session.playing = False
        self._active = False
        self._timer.stop()
        self.audio.stop()

    def _set_time(self, t: float) -> None:
        self._internal = True
        try:
            self.session.time = t
        finally:
            self._internal = False

    def _tick_and_rearm(self) -> None:
        began = time.perf_counter()
        self._on_tick()
        if self._active:
            spent_ms = 1000 * (time.perf_counter() - began)
            self._timer.start(max(1, round(self.interval_ms - spent_ms)))

    def _on_tick(self) -> None:
        u = self.session.utterance
        if u is None:
            self.pause()
            return
        self.ticks += 1
        t = self._t0 + max(time.perf_counter() - self._w0, 0.0) * self.speed
        if t >= u.duration:
            if self.loop:
                self._set_time(0.0)
                self._restart(0.0)
                self.tick.emit(0.0)
                return
            self._set_time(u.duration)
            self.pause()
            return
        self._set_time(t)
        self.tick.emit(t)
