"""Writing a corpus directory (the format is in :mod:`vsynth.corpus.format`)."""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.corpus.format import FORMAT, FORMAT_VERSION, PHONE_SET, Sentence, load_corpus
from vsynth.errors import CorpusError, VSynthError
from vsynth.io.audio import write_wav
from vsynth.io.files import atomic_directory, os_error, stale_temporaries
from vsynth.io.labels import Segments
from vsynth.io.npfiles import NpyStreamWriter, write_npy_rows
from vsynth.io.paths import safe_name
from vsynth.phones import PHONES

__all__ = ["CorpusWriter", "FrameTarget", "frames_digest"]


def frames_digest(frames: np.ndarray) -> bytes:
    """BLAKE2b-128 of one sentence's frames as stored (float32, C order); the corpus fingerprint hashes these
    digests in sentence order, so whoever writes a sentence's frames can compute its part."""
    return hashlib.blake2b(memoryview(np.ascontiguousarray(frames, np.float32)).cast("B"), digest_size=16).digest()


@dataclass(frozen=True)
class FrameTarget:
    """Where the frames of reserved sentences go (:meth:`CorpusWriter.reserve_sentence`): the ``frames.npy``
    being written, in the corpus's temporary folder, and the mark that identifies this writer's file.
    Small and picklable: a Dask task receives it and writes its sentences' rows itself (:meth:`write`)."""

    path: str
    mark: bytes
    n_vertices: int

    def write(self, start: int, frames: np.ndarray, *, where: str = "", audio: tuple | None = None) -> bytes:
        """Check ``frames`` as :meth:`CorpusWriter.add_sentence` does, write them as rows ``start...``;
        returns their :func:`frames_digest` (give it to :meth:`CorpusWriter.fill_sentence`).

        ``audio`` (``(name, samples, sr)``): also the sentence's audio file, for a sentence reserved with
        ``audio=None`` (``name`` is its ``Sentence.audio``), written atomically after the frames (whose write
        checks that the folder is still this writer's)."""
        frames = _checked_frames(frames, self.n_vertices, where)
        write_npy_rows(self.path, start, frames, mark=self.mark, error=CorpusError)
        if audio is not None:
            name, samples, sr = audio
            write_wav(Path(self.path).parent / name, samples, sr)
        return frames_digest(frames)


def _checked_frames(frames, n_vertices: int, where: str) -> np.ndarray:
    frames = np.asarray(frames, dtype=np.float32)
    if frames.ndim != 3 or frames.shape[1:] != (n_vertices, 3):
        raise CorpusError(f"{where}: frames of shape {frames.shape}, expected (T, {n_vertices}, 3)")
    if not np.all(np.isfinite(frames)):
        bad = int(np.flatnonzero(~np.isfinite(frames).all(axis=(1, 2)))[0])
        raise CorpusError(f"{where}: frame {bad} holds NaN or infinite vertices")
    return frames


def _os_guard(method):
    """A disk-full, read-only or permission failure while writing aborts the corpus (nothing is
    left) and becomes one CorpusError line naming the output."""
    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except (OSError, VSynthError) as exc:
            if isinstance(exc, VSynthError) and getattr(exc, "errno", None) is None:
                raise
            self.abort()
            raise os_error(exc if isinstance(exc, OSError) else OSError(exc.errno, str(exc)), self.path,
                           error=CorpusError) from None

    return guarded


class CorpusWriter:
    """Write a corpus sentence by sentence, streaming frames to disk.

    The corpus is built in a temporary directory beside ``path`` and renamed into place by
    :meth:`close` (or on leaving the ``with`` block without an exception); a failure or a
    cancellation leaves nothing behind.  An existing ``path`` is replaced only with ``force``.

    A sentence is added whole (:meth:`add_sentence`), or in two steps so that other processes write the
    meshes: :meth:`reserve_sentence` (its audio, labels and length: the rows are set aside in
    ``frames.npy``), then :meth:`FrameTarget.write` of :meth:`frame_target` anywhere that sees the
    temporary folder, then :meth:`fill_sentence` here with the digest it returned, in the order reserved.
    Either way the files are the same, byte for byte.

    Parameters
    ----------
    path : path-like
    fps : float
        Mesh frame rate.
    faces : np.ndarray [shape=(n_faces, 3)], int
    n_vertices : int
    speaker, provenance : dict
        Free-form descriptions stored in the manifest.
    licence : str
        Licence or usage note for the data.
    name : str, optional
    force : bool
    """

    def __init__(self, path, *, fps: float, n_vertices: int, faces: np.ndarray | None = None,
                 speaker: dict | None = None, provenance: dict | None = None, licence: str = "",
                 name: str | None = None, force: bool = False):
        if not (fps > 0 and np.isfinite(fps)):
            raise CorpusError(f"fps={fps} must be a positive number", path=path)
        if int(n_vertices) < 1:
            raise CorpusError(f"the meshes have {int(n_vertices)} vertices; a corpus needs at least 1", path=path)
        self.path = Path(path)
        self.fps = float(fps)
        self.n_vertices = int(n_vertices)
        self.faces = np.zeros((0, 3), np.int32) if faces is None else np.asarray(faces, np.int32)
        self.meta = {"speaker": speaker or {}, "provenance": provenance or {}, "licence": licence,
                     "name": name or self.path.name}
        self._ctx = atomic_directory(self.path, force=force, error=CorpusError)
        self.tmp: Path = self._ctx.__enter__()
        (self.tmp / "audio").mkdir()
        self._mark = b"vsynth frames being written " + os.urandom(16).hex().encode()
        self._frames = NpyStreamWriter(self.tmp / "frames.npy", (self.n_vertices, 3), mark=self._mark)
        self._extras: dict[str, NpyStreamWriter] = {}
        self._hash = hashlib.blake2b(digest_size=16)
        self._filled = 0  # sentences whose frames are written (the rest were reserved)
        self.sentences: list[Sentence] = []
        self.segments: list[Segments] = []
        self._closed = False

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort(exc_type, exc, tb)
        return False

    @_os_guard
    def add_sentence(self, sentence_id: str, text: str, frames: np.ndarray, audio: np.ndarray, sr: int,
                     segments: Segments, *, split: str = "train", extras: dict[str, np.ndarray] | None = None) -> None:
        """Append one sentence.

        Parameters
        ----------
        frames : np.ndarray [shape=(T, n_vertices, 3)]
        audio : np.ndarray [shape=(n,)], float
        sr : int
        segments : Segments
            Phone segments in seconds, in the project phone set.
        extras : dict of str to np.ndarray [shape=(T, ...)], optional
        """
        where = f"sentence {sentence_id}"
        frames = _checked_frames(frames, self.n_vertices, where)
        if self._filled < len(self.sentences):
            raise CorpusError(f"{where}: added before the frames of the sentences reserved earlier were filled")
        self._sentence(sentence_id, text, len(frames), audio, sr, segments, split)
        self._frames.append(frames)
        self._fill(frames_digest(frames), extras)

    @_os_guard
    def reserve_sentence(self, sentence_id: str, text: str, n_frames: int, audio: np.ndarray | None, sr: int,
                         segments: Segments, *, split: str = "train") -> int:
        """Append one sentence whose ``n_frames`` frames another process writes; returns the first row
        (for :meth:`FrameTarget.write`).  Its extras come with :meth:`fill_sentence`.  ``audio`` None: that
        process writes the audio file too (``FrameTarget.write(..., audio=(f"audio/{id}.wav", samples, sr))``)."""
        n_frames = int(n_frames)
        if n_frames < 1:
            raise CorpusError(f"sentence {sentence_id}: {n_frames} frames; a sentence needs at least 1")
        self._sentence(sentence_id, text, n_frames, audio, sr, segments, split)
        return self._frames.reserve(n_frames)

    def frame_target(self) -> FrameTarget:
        """Where :meth:`reserve_sentence`'s rows are written, for the processes that write them."""
        return FrameTarget(str(self._frames.path), self._mark, self.n_vertices)

    @_os_guard
    def fill_sentence(self, digest: bytes, extras: dict[str, np.ndarray] | None = None) -> None:
        """The frames of the first reserved sentence not yet filled are written: their digest
        (:meth:`FrameTarget.write`) and the sentence's extras (``(n_frames, ...)`` arrays)."""
        if self._filled >= len(self.sentences):
            raise CorpusError("fill_sentence: no reserved sentence is waiting for its frames", path=self.path)
        self._fill(bytes(digest), extras)

    def _sentence(self, sentence_id, text, n_frames, audio, sr, segments, split) -> None:
        where = f"sentence {sentence_id}"
        safe_name(sentence_id, what="sentence id", error=CorpusError)  # it names audio/<id>.wav
        if any(s.id == sentence_id for s in self.sentences):
            raise CorpusError(f"{where}: duplicate sentence id")
        audio_name = f"audio/{sentence_id}.wav"
        if audio is not None:  # else written with the frames (reserve_sentence)
            write_wav(self.tmp / audio_name, audio, sr)
        self.sentences.append(Sentence(sentence_id, text, self._frames.n_rows, n_frames, audio_name, split))
        self.segments.append(segments)

    def _fill(self, digest: bytes, extras) -> None:
        s = self.sentences[self._filled]
        where = f"sentence {s.id}"
        for key, arr in (extras or {}).items():
            arr = np.asarray(arr, dtype=np.float32)
            if len(arr) != s.n_frames:
                raise CorpusError(f"{where}: extra {key!r} has {len(arr)} rows for {s.n_frames} frames")
            if key not in self._extras:
                if s.frame_start:
                    raise CorpusError(f"{where}: extra {key!r} missing from earlier sentences")
                (self.tmp / "extra").mkdir(exist_ok=True)
                self._extras[key] = NpyStreamWriter(self.tmp / "extra" / f"{key}.npy", arr.shape[1:])
            self._extras[key].append(arr)
        self._hash.update(digest)
        self._filled += 1

    @_os_guard
    def set_regions(self, regions: dict[str, np.ndarray]) -> None:
        clean = {k: [int(i) for i in np.asarray(v).ravel()] for k, v in regions.items()}
        (self.tmp / "regions.json").write_text(json.dumps(clean) + "\n")

    @_os_guard
    def set_jaw_extremes(self, closed: np.ndarray, opened: np.ndarray) -> None:
        for name, a in (("closed", closed), ("open", opened)):
            a = np.asarray(a)
            if a.shape != (self.n_vertices, 3) or a.dtype.kind not in "fiu" or not np.isfinite(a).all():
                raise CorpusError(f"the jaw-{name} extreme must be finite vertices of shape ({self.n_vertices}, 3); "
                                  f"got {a.dtype} {a.shape}", path=self.path)
        np.save(self.tmp / "jaw_closed.npy", np.asarray(closed, np.float32), allow_pickle=False)
        np.save(self.tmp / "jaw_open.npy", np.asarray(opened, np.float32), allow_pickle=False)

    def abort(self, *exc_info) -> None:
        if self._closed:
            return
        self._closed = True
        self._frames.abort()
        for w in self._extras.values():
            w.abort()
        exc_info = exc_info if exc_info and exc_info[0] else (CorpusError, CorpusError("aborted"), None)
        try:
            self._ctx.__exit__(*exc_info)
        except BaseException:
            pass

    @_os_guard
    def close(self) -> Path:
        """Finish the corpus and move it into place; returns its path."""
        if self._closed:
            return self.path
        if not self.sentences:
            self.abort()
            raise CorpusError("no sentences were written", path=self.path)
        if self._filled < len(self.sentences):
            self.abort()
            raise CorpusError(f"the frames of sentence {self.sentences[self._filled].id} were never written",
                              path=self.path)
        self._frames.close()
        for w in self._extras.values():
            w.close()
        # a frame writer killed while it wrote a sentence's audio left its temporary file (the retry wrote it)
        for p in stale_temporaries(self.tmp / "audio", [Path(s.audio).name for s in self.sentences]):
            p.unlink(missing_ok=True)
        np.save(self.tmp / "faces.npy", self.faces, allow_pickle=False)
        _write_csv(self.tmp / "sentences.csv", ["id", "split", "frame_start", "n_frames", "audio", "text"],
                   [[s.id, s.split, s.frame_start, s.n_frames, s.audio, s.text] for s in self.sentences])
        rows = [[s.id, f"{a:.6f}", f"{b:.6f}", lab]
                for s, seg in zip(self.sentences, self.segments) for a, b, lab in zip(seg.starts, seg.ends, seg.labels)]
        _write_csv(self.tmp / "segments.csv", ["sentence", "start", "end", "label"], rows)
        self._hash.update(json.dumps(rows).encode())
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "name": self.meta["name"],
            "fps": self.fps, "n_frames": self._frames.n_rows, "n_vertices": self.n_vertices,
            "n_sentences": len(self.sentences), "phone_set": PHONE_SET, "phones": list(PHONES),
            "speaker": self.meta["speaker"], "provenance": self.meta["provenance"], "licence": self.meta["licence"],
            "extras": sorted(self._extras), "fingerprint": self._hash.hexdigest(),
        }
        (self.tmp / "manifest.json").write_text(json.dumps(manifest, indent=2, ensure_ascii=False) + "\n")
        try:  # a corpus that is written must load: check it before it is moved into place
            load_corpus(self.tmp, check_values=False)
        except CorpusError as exc:
            self.abort()
            raise CorpusError(f"the corpus written would not load ({exc.message})", path=self.path) from None
        self._closed = True
        self._ctx.__exit__(None, None, None)
        return self.path


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    path.write_text(buf.getvalue(), encoding="utf-8")
