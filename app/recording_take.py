"""One take of a recording session, away from the dialog: the camera preview between takes, the
capture of a take (frames on a thread into a raw temporary file, so memory stays flat however long
the take; audio from the microphone), and writing it out as ``<id>.mp4`` at the *measured* frame
rate (frames / audio seconds, so the video lasts exactly as long as its WAV) + ``<id>.wav``, and the
folder's ``texts.csv``.  No Qt: :class:`app.recording.RecordDialog` drives it."""

from __future__ import annotations

import csv
import io
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["Preview", "Take", "write_take", "write_texts"]


class Preview:
    """Reads the camera on a thread between takes, so the speaker can frame the face."""

    def __init__(self, camera):
        self.camera = camera
        self.latest = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.camera.read()
            except Exception:  # the take reports camera failures
                return
            if frame is not None:
                self.latest = frame

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


class Take:
    """Frames from the camera (on a thread, to a raw file) and audio from the microphone."""

    def __init__(self, camera, microphone, raw: Path):
        self.camera, self.microphone, self.raw = camera, microphone, raw
        self.n_frames = 0
        self.shape = None
        self.latest = None
        self.error = None
        self._stop = threading.Event()
        self._file = open(raw, "wb")
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self.microphone.start()
        self.t0 = time.perf_counter()
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.camera.read()
                if frame is None:
                    continue
                frame = np.ascontiguousarray(frame[..., :3], np.uint8)
                if self.shape is None:
                    self.shape = frame.shape
                if frame.shape == self.shape:
                    self._file.write(frame.tobytes())
                    self.n_frames += 1
                    self.latest = frame
        except Exception as exc:  # reported by stop()
            self.error = exc

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=5)
        self._file.close()
        audio, sr = self.microphone.stop()
        return audio, sr

    def frames(self):
        h, w, _ = self.shape
        data = np.memmap(self.raw, np.uint8, "r", shape=(self.n_frames, h, w, 3))
        for i in range(self.n_frames):
            yield np.array(data[i])


def write_take(take: Take, audio: np.ndarray, sr: int, folder: Path, sid: str) -> float:
    from vsynth.animation.video import write_mp4_job
    from vsynth.io.audio import write_wav
    from vsynth.jobs import run

    seconds = len(audio) / sr
    if take.n_frames < 2 or seconds < 0.2:
        raise OSError(f"the take is too short ({take.n_frames} frames, {seconds:.2f} s of audio)")
    fps = take.n_frames / seconds
    write_wav(folder / f"{sid}.wav", audio, sr)
    run(write_mp4_job(take.frames(), take.n_frames, folder / f"{sid}.mp4", fps=fps, force=True, crf=18,
                      step="record", message="frame"))
    return fps


def write_texts(folder: Path, texts: dict[str, str]) -> None:
    from vsynth.io.files import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["id", "text"])
    for sid, text in texts.items():
        w.writerow([sid, text])
    atomic_write_text(folder / "texts.csv", buf.getvalue())
