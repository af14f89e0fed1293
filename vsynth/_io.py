"""Atomic file and directory writes, and a streaming ``.npy`` writer.

Nothing vsynth writes is ever left half-written: files go to a temporary name in the same
directory and are renamed into place; directories are built beside their target and renamed
when complete.  An existing target is replaced only when the caller says ``force``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from .errors import VSynthError

__all__ = ["read_rows", "atomic_file", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_save_npy", "atomic_directory", "NpyStreamWriter",
           "save_npz", "load_npz"]


def read_rows(X: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Rows ``X[start:stop]`` (a new array for memory-mapped files, a view otherwise).

    For a whole-file ``np.memmap`` (or a reshape of one) the rows are read with ordinary file
    reads instead of through the mapping, so scanning a corpus of hours does not leave gigabytes
    of mapped pages resident in the process (they stay in the OS page cache instead).
    """
    mm = X
    while isinstance(mm, np.memmap) and isinstance(mm.base, np.memmap):
        mm = mm.base
    plain = (isinstance(X, np.memmap) and isinstance(mm, np.memmap) and getattr(mm, "filename", None)
             and X.flags.c_contiguous and mm.flags.c_contiguous and X.size == mm.size
             and X.__array_interface__["data"][0] == mm.__array_interface__["data"][0])
    if not plain:
        return np.asarray(X[start:stop])  # in memory already: a view, callers only read
    stop = min(stop, X.shape[0])
    row = X.dtype.itemsize * int(np.prod(X.shape[1:], dtype=np.int64))
    out = np.empty((max(stop - start, 0),) + X.shape[1:], X.dtype)
    with open(mm.filename, "rb") as f:
        f.seek(int(mm.offset) + start * row)
        f.readinto(memoryview(out).cast("B"))
    return out


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextlib.contextmanager
def atomic_file(path, *, suffix: str = ""):
    """Yield a temporary path beside ``path``; rename it over ``path`` when the block succeeds,
    remove it whatever happens.  ``suffix`` keeps writers that go by the extension happy."""
    path = Path(path)
    tmp = _tmp_name(path)
    tmp = tmp.with_name(tmp.name + suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, ensure_ascii=False) + "\n")


def atomic_save_npy(path, array: np.ndarray) -> None:
    with atomic_file(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array, allow_pickle=False)


@contextlib.contextmanager
def atomic_directory(target, *, force: bool = False, error=VSynthError):
    """Build a directory beside ``target`` and move it into place only if the block succeeds.

    Yields the temporary directory to write into.  On any exception (including
    ``KeyboardInterrupt`` and cancellation) it is removed and ``target`` is untouched.
    """
    target = Path(target)
    if target.exists() and not force:
        raise error("already exists; pass force=True (--force) to overwrite it", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.partial-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        os.replace(target, old)
    os.replace(tmp, target)
    if old is not None:
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()


class NpyStreamWriter:
    """Append rows to a ``.npy`` file whose first dimension is not known in advance.

    A fixed-size header is reserved and rewritten with the final shape on :meth:`close`, so
    the file is a plain ``.npy`` that ``np.load(..., mmap_mode="r")`` maps without copying.

    Parameters
    ----------
    path : path-like
    row_shape : tuple of int
        Shape of one row (e.g. ``(n_vertices, 3)``).
    dtype : numpy dtype
    """

    HEADER = 256

    def __init__(self, path, row_shape, dtype=np.float32):
        self.path = Path(path)
        self.row_shape = tuple(int(s) for s in row_shape)
        self.dtype = np.dtype(dtype)
        self.n_rows = 0
        self._f = open(self.path, "wb")
        self._f.write(b"\0" * self.HEADER)

    def append(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.row_shape:
            raise VSynthError(f"rows of shape {rows.shape[1:]} do not match {self.row_shape}", path=self.path)
        self._f.write(rows.tobytes())
        self.n_rows += len(rows)

    def close(self) -> None:
        if self._f.closed:
            return
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False,
                  "shape": (self.n_rows,) + self.row_shape}
        text = repr(header).encode("latin1")
        pad = self.HEADER - 10 - len(text) - 1
        if pad < 0:  # pragma: no cover - only for absurd shapes
            raise VSynthError("npy header too long", path=self.path)
        blob = b"\x93NUMPY\x01\x00" + int(self.HEADER - 10).to_bytes(2, "little") + text + b" " * pad + b"\n"
        self._f.seek(0)
        self._f.write(blob)
        self._f.close()

    def abort(self) -> None:
        self._f.close()
        self.path.unlink(missing_ok=True)


def save_npz(path, header: dict, arrays: dict) -> Path:
    """Write ``arrays`` plus a JSON ``header`` (stored as a 0-d string array) to ``.npz`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, header=np.array(json.dumps(header)), **arrays)
    return path


def load_npz(path, *, fmt: str, version: int, what: str, error=VSynthError, hint: str = ""):
    """Open an ``.npz`` written by :func:`save_npz`; check its format name and version.

    Returns ``(arrays, header)``; never unpickles (``allow_pickle=False``).
    """
    from . import __version__

    path = Path(path)
    if not path.exists():
        raise error(f"no such {what} file", path=path)
    try:
        z = np.load(path, allow_pickle=False)
        header = json.loads(str(z["header"][()]))
    except Exception as exc:
        raise error(f"not a vsynth {what} ({type(exc).__name__}: {exc})", path=path) from None
    if not isinstance(header, dict) or header.get("format") != fmt:
        raise error(f"not a vsynth {what} (format={header.get('format') if isinstance(header, dict) else None!r})",
                    path=path)
    if header.get("format_version") != version:
        raise error(f"{what} format version {header.get('format_version')!r} (written by vsynth "
                    f"{header.get('vsynth_version')}); this vsynth {__version__} reads version {version}{hint}",
                    path=path)
    return z, header
