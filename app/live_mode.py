"""Live mode: audio streams in, the synthetic face follows a few frames behind.

A :class:`LiveController` runs :class:`vsynth.live.LiveSynthesiser` in a Python thread fed by an
audio *source* (:class:`StreamSource`: an array delivered at the wall-clock rate, i.e. a file played
as if it were the microphone, or a test's fake stream; anything with ``sr`` and
``read() -> np.ndarray | None`` works, e.g. a microphone reader).  Decided frames go through a
queue; a 30 Hz timer on the GUI thread shows only the newest one (frames are dropped by the wall
clock, the synthesis never waits for the screen).  Phones come from a label file (known
segments), from a typed transcript aligned on the fly (:mod:`vsynth.live.align`) or, without
either, from incremental phone recognition on a worker thread (:mod:`vsynth.live.recognise`; poor
phones: the status bar says so).  :class:`MicrophoneSource` is the default input (sounddevice); the
window takes any factory with the same shape, so tests use a fake.

The synthesiser sheds work when it falls behind the audio (:mod:`vsynth.live.shed`): each read passes the
time its oldest sample arrived, frames it marks ``skipped`` are not shown, and the status line says what
was shed (while streaming, when it changes, and at the end).  A source may carry its own ``clock`` (the
time ``arrival_time`` and the synthesiser use; tests pass a simulated one).  When the run ends it becomes
the session's result (not shown: *Show the result* plays it back, and the Viterbi debugger marks the
frames where work was shed).
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

__all__ = ["LiveController", "MicrophoneSource", "StreamSource"]


class StreamSource:
    """``audio`` delivered at ``speed`` x real time in the chunks that have "arrived" so far."""

    def __init__(self, audio: np.ndarray, sr: int, *, speed: float = 1.0):
        self.audio = np.asarray(audio, np.float32)
        self.sr = int(sr)
        self.speed = float(speed)
        self._pos = 0
        self._t0 = None

    def read(self) -> np.ndarray | None:
        """The samples arrived since the last call (empty: none yet; None: the stream ended)."""
        if self._t0 is None:
            self._t0 = time.perf_counter()
        if self._pos >= len(self.audio):
            return None
        upto = min(int((time.perf_counter() - self._t0) * self.speed * self.sr), len(self.audio))
        out = self.audio[self._pos:upto]
        self._pos = max(self._pos, upto)
        return out

    def arrival_time(self, t: float) -> float:
        """Wall time (perf_counter) at which the audio at ``t`` seconds arrived."""
        return (self._t0 or time.perf_counter()) + t / self.speed


class MicrophoneSource:
    """The default audio input through sounddevice: the stream's callback pushes blocks into a queue,
    ``read()`` returns what arrived since the last call (empty: nothing yet; None: stopped)."""

    def __init__(self, sr: int = 16000, *, device=None):
        import sounddevice as sd

        self.sr = int(sr)
        self._q: queue.Queue = queue.Queue()
        self._stopped = False
        self._stream = sd.InputStream(samplerate=self.sr, channels=1, dtype="float32", device=device,
                                      callback=lambda data, *_: self._q.put(data[:, 0].copy()))
        self._stream.start()
        self._t0 = time.perf_counter()

    def read(self) -> np.ndarray | None:
        chunks = []
        while True:
            try:
                chunks.append(self._q.get_nowait())
            except queue.Empty:
                break
        if chunks:
            return np.concatenate(chunks)
        return None if self._stopped else np.zeros(0, np.float32)

    def stop(self) -> None:
        """Close the device; what already arrived is still read, then ``read()`` returns None."""
        if not self._stopped:
            self._stream.stop()
            self._stream.close()
            self._stopped = True

    def arrival_time(self, t: float) -> float:
        """Wall time at which the audio at ``t`` seconds was captured (from the stream's start)."""
        return self._t0 + t


class LiveController(QObject):
    """Live synthesis into ``mesh_view``'s synthetic face (see module doc)."""

    frame_shown = Signal(int)
    finished = Signal()

    def __init__(self, model, mesh_view, *, notify=None, lag_frames: int = 2, shed: bool = True, parent=None):
        super().__init__(parent)
        self.shed = bool(shed)
        self.model, self.mesh_view = model, mesh_view
        self.notify = notify or (lambda _m: None)
        self.lag_frames = int(lag_frames)
        self._queue: queue.Queue = queue.Queue()
        self._thread = None
        self._stop = threading.Event()
        self._timer = QTimer(self)
        self._timer.setInterval(33)  # 30 Hz: a software-GL render holds the GIL the synthesis thread needs
        self._timer.timeout.connect(self._show_newest)
        self.shown = 0
        self.latencies_s: list[float] = []  # shown frames: drawn minus their audio spoken (the source's clock)
        self.decided_latencies_s: list[float] = []  # every frame: decided minus its audio spoken
        self.error: str | None = None
        self.synth = None
        self.source = None
        self.clock = time.perf_counter

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, source, *, segments=None, transcript: str | None = None) -> None:
        """Stream ``source`` with known phone ``segments``, phones aligned to a typed ``transcript``, or
        (neither) recognised ones.  A transcript eSpeak NG cannot read raises VSynthError."""
        from vsynth.live import LiveSynthesiser, PhoneStream
        from vsynth.live.recognise import RecognisedPhoneStream
        from vsynth.live.shed import ShedPolicy

        self.stop()
        transcript = transcript.strip() if transcript else None
        self.clock = getattr(source, "clock", None) or time.perf_counter
        kw = dict(sr=source.sr, lag_frames=self.lag_frames, shed=ShedPolicy() if self.shed else None, clock=self.clock)
        self._recognise = segments is None and not transcript
        if transcript:
            synth = LiveSynthesiser(self.model, transcript=transcript, **kw)
        else:
            phones = RecognisedPhoneStream(source.sr, clock=self.clock) if self._recognise else PhoneStream(segments)
            synth = LiveSynthesiser(self.model, phones=phones, **kw)
        self.source, self.synth = source, synth
        self._t_start = self.clock()
        self._shed_told, self._told_at = None, -1.0
        self._stop.clear()
        self.shown = 0
        self.latencies_s = []
        self.decided_latencies_s = []
        self.error = None
        pair = self.mesh_view.pair
        first = self.model.meshes(np.zeros((1, self.model.pca.components_.shape[0]), np.float32))[0]
        pair.build(first, self.model.faces, self.model.regions)
        pair.set_points(0, first)
        pair.set_points(1, first)
        from .shown import LiveRun  # the captions follow what is shown (app.shown)

        self.mesh_view.session.live = LiveRun(self.lag_frames, "microphone" if hasattr(source, "stop") else "file")
        self._thread = threading.Thread(target=self._run, name="vsynth-live", daemon=True)
        self._thread.start()
        self._timer.start()
        how = ("; phones recognised on the fly (often wrong: a transcript or a label file is better)"
               if self._recognise else "; phones aligned to the transcript as it is spoken" if transcript else "")
        self.notify("live: streaming" + how)

    def finish(self) -> None:
        """End the input (a microphone stops recording): what arrived is still synthesised, then
        ``finished`` with the status line."""
        stop = getattr(self.source, "stop", None)
        if stop is not None:
            stop()

    def _arrival(self, t: float) -> float:
        """When the audio at ``t`` seconds was spoken, on the source's clock."""
        at = getattr(self.source, "arrival_time", None)
        return at(t) if at is not None else self._t_start + t

    def stop(self) -> None:
        """Stop streaming (idempotent)."""
        self.finish()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self._thread = None

    def _run(self) -> None:
        synth = self.synth
        try:
            while not self._stop.is_set():
                before = synth.received_s
                chunk = self.source.read()
                final = chunk is None
                chunk = np.zeros(0, np.float32) if final else chunk
                arrived = self._arrival(before) if len(chunk) else None  # when its oldest sample was spoken
                frames = synth.push(chunk, final=final, arrived_at=arrived)
                for f in frames:
                    self.decided_latencies_s.append(f.ready_at - self._arrival((f.index + 0.5) / synth.fps))
                    if not f.skipped:
                        self._queue.put(f)
                if final:
                    break
                time.sleep(0.005)
        except Exception as e:  # shown on the GUI thread by _show_newest
            self.error = f"live synthesis stopped: {e}"
        finally:
            synth.close()  # the recogniser's worker, if any
        self._queue.put(None)

    def shed_summary(self) -> str:
        """What the synthesiser shed so far (``"nothing shed"``, or the counts of each step)."""
        sh = self.synth.shedding if self.synth is not None else None
        return sh.summary() if sh is not None else "nothing shed"

    def result(self):
        """The run so far as a :class:`vsynth.synthesis.result.Result` (None before any frame)."""
        from vsynth.live.result import live_result

        if self.synth is None or self.synth.n_frames == 0:
            return None
        return live_result(self.synth, meta={"text": "live run"})

    def _show_newest(self) -> None:
        newest, ended = None, False
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is None:
                ended = True
                break
            newest = item
        if newest is not None:
            pair = self.mesh_view.pair
            pair.set_points(1, newest.vertices)
            pair.render()
            self.shown += 1
            self.latencies_s.append(self.clock() - self._arrival((newest.index + 0.5) / self.synth.fps))
            self.frame_shown.emit(newest.index)
            summary = self.shed_summary()
            if summary != (self._shed_told or "nothing shed") and not ended and time.monotonic() >= self._told_at + 0.5:
                self._shed_told, self._told_at = summary, time.monotonic()  # at most twice a second
                self.notify(f"live: streaming; {summary}")
        if ended:
            self._timer.stop()
            if self.error:
                self.notify(self.error)
            elif self.latencies_s:
                self.notify(f"live: {self.synth.n_frames} frames, median latency audio -> face "
                            f"{1000 * float(np.median(self.latencies_s)):.0f} ms; {self.shed_summary()}")
            self.finished.emit()
