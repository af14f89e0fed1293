"""Record a session: webcam video and microphone audio, one take per prompt sentence, saved as
``<id>.mp4`` + ``<id>.wav`` + ``texts.csv`` in a folder that ``vsynth corpus import video``
(File > Import corpus, kind video) reads as it is.

The devices are injectable (``camera_factory``, ``microphone_factory``) so the dialog can be
tested with fakes.  The defaults are OpenCV ``VideoCapture`` (shipped with mediapipe, the
``vsynth[video]`` extra) and a sounddevice input stream.  Without a camera the Record button
is disabled and the dialog says why; :func:`camera_status` gives the menu action the same
answer.

Frames are captured on a thread into a raw temporary file beside the output (memory stays flat
however long the take); when the take stops they are encoded to H.264 at the *measured* frame
rate (frames / audio seconds), so the video lasts exactly as long as its WAV.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import (
    QDialog,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QMessageBox,
    QPushButton,
    QVBoxLayout,
)

from .recording_take import Preview, Take, write_take, write_texts

__all__ = ["OpenCVCamera", "RecordDialog", "SoundDeviceMicrophone", "camera_status", "parse_prompts"]

SAMPLE_RATE = 16000


# ----------------------------------------------------------------------------- devices
class OpenCVCamera:
    """A webcam through OpenCV: ``read()`` -> RGB uint8 frame or None; ``fps``; ``close()``."""

    def __init__(self, index: int = 0):
        import cv2

        self._cv2 = cv2
        self._cap = cv2.VideoCapture(index)
        if not self._cap.isOpened():
            self._cap.release()
            raise OSError(f"no camera at index {index}")
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0) or 30.0

    def read(self):
        ok, frame = self._cap.read()
        return self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2RGB) if ok else None

    def close(self) -> None:
        self._cap.release()


class SoundDeviceMicrophone:
    """The default input through sounddevice: ``start()``, ``stop() -> (audio float32, sr)``."""

    def __init__(self, sr: int = SAMPLE_RATE):
        import sounddevice as sd

        self.sr = sr
        self._chunks: list[np.ndarray] = []
        self._stream = sd.InputStream(samplerate=sr, channels=1, dtype="float32",
                                      callback=lambda data, *_: self._chunks.append(data[:, 0].copy()))

    def start(self) -> None:
        self._chunks = []
        self._stream.start()

    def stop(self):
        self._stream.stop()
        return (np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.float32)), self.sr

    def close(self) -> None:
        self._stream.close()


def _open_camera(factory):
    try:
        return factory(), ""
    except ImportError:
        return None, "No camera support: install the video extra (pip install 'vsynth[video]', it brings OpenCV)."
    except Exception as exc:  # any device failure means: no camera
        return None, f"No camera found ({exc}). Connect a webcam and reopen this dialog."


def camera_status(camera_factory=OpenCVCamera) -> tuple[bool, str]:
    """(available, message) for the "Record a session" action: it is disabled, with the
    message as its tooltip, when no camera opens."""
    cam, why = _open_camera(camera_factory)
    if cam is None:
        return False, why
    cam.close()
    return True, "Record video takes of prompt sentences for the video importer"


def parse_prompts(text: str) -> list[tuple[str, str]]:
    """Prompt sentences, one per line: ``id<TAB>text``, ``id text`` when the first word holds a
    digit (``s01 Open wide``), or just the text (ids ``take_001``...).  ``#`` lines are skipped."""
    out, seen = [], set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if "\t" in line:
            sid, _, sentence = line.partition("\t")
        else:
            first, _, rest = line.partition(" ")
            sid, sentence = (first, rest) if rest and any(c.isdigit() for c in first) else ("", line)
        sid = sid.strip() or f"take_{len(out) + 1:03d}"
        if sid in seen:
            sid = f"{sid}_{len(out) + 1}"
        seen.add(sid)
        out.append((sid, sentence.strip()))
    return out


# ----------------------------------------------------------------------------- the dialog
class RecordDialog(QDialog):
    """Record one take per prompt (see the module docstring).

    Parameters
    ----------
    prompts : list of (id, text), optional
        The sentences to record; "Load prompts..." reads a text file (:func:`parse_prompts`).
    folder : path-like, optional
        Where the takes go (chosen with "Folder..." otherwise).
    camera_factory, microphone_factory : callables
        Make the devices (defaults: :class:`OpenCVCamera`, :class:`SoundDeviceMicrophone`).
    """

    take_saved = Signal(str)  # the sentence id

    def __init__(self, parent=None, *, prompts=None, folder=None, camera_factory=OpenCVCamera,
                 microphone_factory=SoundDeviceMicrophone):
        super().__init__(parent)
        self.setWindowTitle("Record a session")
        self._mic_factory = microphone_factory
        self.camera, why = _open_camera(camera_factory)
        self.prompts: list[tuple[str, str]] = list(prompts or [])
        self.folder = Path(folder) if folder else None
        self.take: Take | None = None
        self.saved: dict[str, str] = {}
        v = QVBoxLayout(self)
        self.preview = QLabel("camera preview")
        self.preview.setAlignment(Qt.AlignCenter)
        self.preview.setMinimumSize(320, 240)
        v.addWidget(self.preview)
        self.prompt_label = QLabel()
        self.prompt_label.setWordWrap(True)
        self.prompt_label.setStyleSheet("font-size: 16pt")
        v.addWidget(self.prompt_label)
        self.list = QListWidget()
        v.addWidget(self.list)
        row = QHBoxLayout()
        self.folder_edit = QLineEdit(str(self.folder) if self.folder else "")
        self.folder_edit.setPlaceholderText("folder for the takes")
        row.addWidget(self.folder_edit, 1)
        b = QPushButton("Folder…")
        b.clicked.connect(self._choose_folder)
        row.addWidget(b)
        b = QPushButton("Load prompts…")
        b.clicked.connect(self._load_prompts)
        row.addWidget(b)
        v.addLayout(row)
        row = QHBoxLayout()
        self.record_button = QPushButton("Record")
        self.record_button.clicked.connect(self.start_take)
        self.stop_button = QPushButton("Stop and save")
        self.stop_button.clicked.connect(self.stop_take)
        self.stop_button.setEnabled(False)
        row.addWidget(self.record_button)
        row.addWidget(self.stop_button)
        v.addLayout(row)
        self.status = QLabel(why or "Frame the face from chin to forehead, light it evenly, and read each prompt.")
        self.status.setWordWrap(True)
        v.addWidget(self.status)
        self.record_button.setEnabled(self.camera is not None)
        self._timer = QTimer(self)
        self._timer.timeout.connect(self._show_latest)
        self._preview = Preview(self.camera) if self.camera is not None else None
        if self._preview is not None:
            self._timer.start(40)
        self._fill_list()

    # ---------------------------------------------------------------- prompts and folder
    def _fill_list(self) -> None:
        self.list.clear()
        for sid, text in self.prompts:
            mark = "✓ " if sid in self.saved else ""
            self.list.addItem(f"{mark}{sid}: {text}")
        nxt = next((k for k, (sid, _) in enumerate(self.prompts) if sid not in self.saved), None)
        if nxt is not None:
            self.list.setCurrentRow(nxt)
        self.prompt_label.setText(self.current()[1] if self.current() else "No prompts: load a prompt file.")

    def current(self):
        k = self.list.currentRow()
        return self.prompts[k] if 0 <= k < len(self.prompts) else None

    def _load_prompts(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Prompt sentences", "", "Text (*.txt *.tsv);;All files (*)")
        if path:
            self.load_prompts(path)

    def load_prompts(self, path) -> None:
        try:
            self.prompts = parse_prompts(Path(path).read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError) as exc:
            QMessageBox.warning(self, "Record a session", f"{path}: cannot read the prompts ({exc})")
            return
        self._fill_list()

    def _choose_folder(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Folder for the takes")
        if d:
            self.folder_edit.setText(d)

    # ---------------------------------------------------------------- recording
    def start_take(self) -> None:
        if self.camera is None or self.take is not None:
            return
        folder = Path(self.folder_edit.text().strip()) if self.folder_edit.text().strip() else None
        if folder is None or self.current() is None:
            self.status.setText("Choose a folder for the takes and a prompt first.")
            return
        try:
            folder.mkdir(parents=True, exist_ok=True)
            mic = self._mic_factory()
        except Exception as exc:
            self.status.setText(f"Cannot start recording: {exc}")
            return
        self.folder = folder
        if self._preview is not None:
            self._preview.stop()
            self._preview = None
        self.take = Take(self.camera, mic, folder / f".{self.current()[0]}.frames.tmp")
        self.take.start()
        self.record_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        self.status.setText(f"Recording {self.current()[0]}… read the sentence, then press Stop and save.")

    def stop_take(self) -> None:
        take, self.take = self.take, None
        if take is None:
            return
        sid, text = self.current()
        try:
            audio, sr = take.stop()
            if take.error is not None:
                raise OSError(f"the camera failed: {take.error}")
            fps = write_take(take, audio, sr, self.folder, sid)
        except Exception as exc:
            self.status.setText(f"{sid}: not saved: {exc}")
        else:
            self.saved[sid] = text
            write_texts(self.folder, {**self._texts_on_disk(), **self.saved})
            self.status.setText(f"Saved {sid}.mp4 ({take.n_frames} frames, {fps:.1f} fps) and {sid}.wav in "
                                f"{self.folder}.  Import the folder with: vsynth corpus import video "
                                f"{self.folder} -o CORPUS")
            self.take_saved.emit(sid)
        finally:
            take.raw.unlink(missing_ok=True)
            if hasattr(take.microphone, "close"):
                take.microphone.close()
            self.record_button.setEnabled(self.camera is not None)
            self.stop_button.setEnabled(False)
            if self.camera is not None:
                self._preview = Preview(self.camera)
            self._fill_list()

    def _texts_on_disk(self) -> dict[str, str]:
        p = self.folder / "texts.csv"
        if not p.is_file():
            return {}
        with open(p, newline="", encoding="utf-8") as f:
            return {r["id"]: r["text"] for r in csv.DictReader(f) if r.get("id")}

    def _show_latest(self) -> None:
        source = self.take if self.take is not None else self._preview
        frame = source.latest if source is not None else None
        if frame is None:
            return
        h, w, _ = frame.shape
        img = QImage(frame.data, w, h, 3 * w, QImage.Format_RGB888).copy()
        self.preview.setPixmap(QPixmap.fromImage(img).scaled(self.preview.size(), Qt.KeepAspectRatio))

    def done(self, result: int) -> None:  # noqa: D401 - Qt override: close the devices
        if self.take is not None:
            self.stop_take()
        self._timer.stop()
        if self._preview is not None:
            self._preview.stop()
            self._preview = None
        if self.camera is not None:
            self.camera.close()
            self.camera = None
        super().done(result)
