"""The one table of file kinds: which suffixes vsynth reads as what, and what kind a path is.

Every reader, importer, command and dialog takes its suffixes from here.  Suffixes are compared in
lower case; :func:`find_by_stem` finds files whatever the case of their suffix.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

__all__ = ["AUDIO_SUFFIXES", "LABEL_SUFFIXES", "LABEL_READ_FORMATS", "LABEL_WRITE_FORMATS", "TEXT_SUFFIXES",
           "MESH_SUFFIXES", "VIDEO_SUFFIXES", "NPZ_FORMATS", "classify_path", "find_by_stem",
           "by_stem", "pick_suffix", "name_filter"]

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3", ".aiff", ".aif", ".m4a")
"""Audio that :func:`vsynth.io.audio.load_audio` reads (libsndfile, else audioread)."""

LABEL_READ_FORMATS = {".textgrid": "textgrid", ".lab": None, ".phn": "timit", ".csv": "csv", ".tsv": "csv",
                      ".json": "json"}
"""Phone label files :func:`vsynth.io.labels.read_labels` reads, and the format each suffix means
(None: told from the content - HTK/MFA 100 ns units or MOCHA seconds)."""

LABEL_SUFFIXES = tuple(LABEL_READ_FORMATS)

LABEL_WRITE_FORMATS = {".textgrid": "textgrid", ".lab": "htk", ".txt": "mocha", ".csv": "csv", ".json": "json"}
"""The format :func:`vsynth.io.labels.write_labels` writes for each suffix (``format="auto"``)."""

TEXT_SUFFIXES = (".txt",)
"""Transcripts."""

MESH_SUFFIXES = (".obj", ".ply")
"""Mesh frames (the mesh importer, ``vsynth score``)."""

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".avi", ".webm")
"""Talking-face video (the video importer)."""

NPZ_FORMATS = {"vsynth-model": "model", "vsynth-result": "result"}
"""The ``format`` in a vsynth ``.npz`` header, and the kind it makes the file."""


def name_filter(title: str, suffixes: Iterable[str]) -> str:
    """A file-dialog filter, e.g. ``"Audio (*.wav *.flac)"``."""
    return f"{title} (" + " ".join(f"*{s}" for s in suffixes) + ")"


def find_by_stem(stem: str, dirs: Iterable[Path | None], suffixes: Iterable[str]) -> Path | None:
    """The first ``dir/stem+suffix`` that exists, trying dirs in order, then suffixes in order
    (a suffix matches whatever its case: ``a.TextGrid``, ``a.WAV``).  Anything of that name counts, a
    folder or a FIFO too, so the reader refuses it by name instead of it being skipped."""
    suffixes = tuple(s.lower() for s in suffixes)
    if not stem or "\0" in stem or Path(stem).is_absolute() or ".." in Path(stem).parts:
        return None  # a name from a file's content that would look outside the folders
    for d in dirs:
        if d is None or not d.is_dir():
            continue
        found = {}
        for p in d.glob(f"{_glob_escape(stem)}.*"):
            if p.stem == stem:
                found.setdefault(p.suffix.lower(), p)
        hit = pick_suffix(found, suffixes)
        if hit is not None:
            return hit
    return None


def by_stem(paths: Iterable[Path]) -> dict[str, dict[str, Path]]:
    """``{stem: {suffix in lower case: path}}`` of ``paths`` (the first of each suffix), e.g. of one listing of
    a folder, for many :func:`pick_suffix` look-ups where :func:`find_by_stem` would list it once per stem."""
    index: dict[str, dict[str, Path]] = {}
    for p in paths:
        index.setdefault(p.stem, {}).setdefault(p.suffix.lower(), p)
    return index


def pick_suffix(found: dict[str, Path], suffixes: Iterable[str]) -> Path | None:
    """The path of the first of ``suffixes`` (whatever its case) in ``found``, one stem's files by lower-case
    suffix (as :func:`find_by_stem` and :func:`by_stem` gather them)."""
    return next((found[s.lower()] for s in suffixes if s.lower() in found), None)


def _glob_escape(text: str) -> str:
    return "".join(f"[{c}]" if c in "*?[]" else c for c in text)


def classify_path(path) -> str:
    """``corpus``, ``model``, ``result``, ``audio``, ``labels``, ``text``, ``damaged`` (an ``.npz`` that
    cannot be read, e.g. a truncated model) or ``unknown``."""
    p = Path(path)
    if p.is_dir():
        return "corpus" if (p / "manifest.json").exists() else "unknown"
    suf = p.suffix.lower()
    if suf == ".npz":
        from vsynth.io.read import read_npz

        try:
            fmt = json.loads(str(read_npz(p, kind="archive", names=("header",))["header"][()])).get("format")
        except Exception:
            return "damaged"
        return NPZ_FORMATS.get(fmt, "unknown")
    if p.name == "manifest.json":
        return "corpus"
    if suf in AUDIO_SUFFIXES:
        return "audio"
    if suf in LABEL_SUFFIXES:
        return "labels"
    if suf in TEXT_SUFFIXES:
        return "text"
    return "unknown"
