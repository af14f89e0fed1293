"""The numpy files vsynth writes and reads: a ``.npy`` streamed row by row (or filled by several writers at
their rows), and ``.npz`` archives with a JSON header, written atomically (:func:`vsynth.io.files.atomic_file`)
and read with their format, version and every array checked.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from vsynth.errors import VSynthError
from vsynth.io.files import atomic_file

__all__ = ["NpyStreamWriter", "write_npy_rows", "save_npz", "load_npz"]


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

    def __init__(self, path, row_shape, dtype=np.float32, *, mark: bytes = b""):
        self.path = Path(path)
        self.row_shape = tuple(int(s) for s in row_shape)
        self.dtype = np.dtype(dtype)
        self.row_bytes = int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize
        self.n_rows = 0
        if len(mark) > self.HEADER:
            raise VSynthError(f"a mark of {len(mark)} bytes does not fit the {self.HEADER}-byte header", path=path)
        self._f = open(self.path, "wb")
        self._f.write(mark + b"\0" * (self.HEADER - len(mark)))
        self._f.flush()  # the mark is on disk before anyone is told to write rows (see :meth:`reserve`)

    def append(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.row_shape:
            raise VSynthError(f"rows of shape {rows.shape[1:]} do not match {self.row_shape}", path=self.path)
        self._f.write(memoryview(rows).cast("B"))
        self.n_rows += len(rows)

    def reserve(self, n: int) -> int:
        """Leave room for ``n`` rows that another process writes (:func:`write_npy_rows`); returns the first
        row's index.  Later :meth:`append` calls go after them."""
        start = self.n_rows
        self.n_rows += int(n)
        self._f.seek(self.HEADER + self.n_rows * self.row_bytes)
        return start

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
        self._f.truncate(self.HEADER + self.n_rows * self.row_bytes)  # reserved rows at the end: exact length
        self._f.close()

    def abort(self) -> None:
        self._f.close()
        self.path.unlink(missing_ok=True)


def write_npy_rows(path, start: int, rows: np.ndarray, *, mark: bytes, header: int = NpyStreamWriter.HEADER,
                   error=VSynthError) -> None:
    """Write ``rows`` as rows ``start...`` of the ``.npy`` file an :class:`NpyStreamWriter` reserved them in
    (possibly in another process, on another machine sharing the folder).

    The file must exist and begin with ``mark`` (the writer's, unique to one job), checked on the open file
    before anything is written: a task of a job that was cancelled, whose folder is gone or was recreated
    by a later job, writes nothing.  Raises ``error`` when the file is missing or not the one marked."""
    rows = np.ascontiguousarray(rows)
    try:
        f = open(path, "r+b")
    except FileNotFoundError:
        raise error("not found here: the folder being written must be on storage this process shares "
                    "with the one writing it", path=path) from None
    with f:
        if f.read(len(mark)) != mark:
            raise error("is not the file this task was asked to write (its job ended)", path=path)
        f.seek(header + int(start) * (rows.nbytes // max(len(rows), 1)))
        f.write(memoryview(rows).cast("B"))


def save_npz(path, header: dict, arrays: dict, *, force: bool = True) -> Path:
    """Write ``arrays`` plus a JSON ``header`` (stored as a 0-d string array) to ``.npz`` atomically.

    With ``force=False`` a file that appeared at ``path`` meanwhile is never replaced.
    """
    path = Path(path)
    with atomic_file(path, force=force, parents=True) as tmp, open(tmp, "wb") as f:
        _savez(f, {"header": np.array(json.dumps(header)), **arrays})
    return path


def _savez(f, arrays: dict) -> None:
    """``np.savez(f, **arrays)`` (the same members, each a ``.npy`` stored uncompressed, zip64), writing each
    contiguous array's memory straight into the archive: numpy copies it into a bytes object first, and a
    synthesis result (16 MB: meshes, basis) spent a third of its writing time in that copy."""
    import zipfile

    with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zipf:
        for key, val in arrays.items():
            val = np.asanyarray(val)
            with zipf.open(key + ".npy", "w", force_zip64=True) as fid:
                if val.dtype.hasobject or not val.flags.c_contiguous or val.size == 0 or type(val) is not np.ndarray:
                    np.lib.format.write_array(fid, val, allow_pickle=False)
                    continue
                head = io.BytesIO()
                try:
                    np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(val))
                except ValueError:  # too long for a version 1.0 header (huge structured dtypes): numpy's way
                    np.lib.format.write_array(fid, val, allow_pickle=False)
                    continue
                fid.write(head.getvalue())
                fid.write(memoryview(val.reshape(-1).view(np.uint8)))


def load_npz(path, *, fmt: str, version: int | tuple, what: str, error=VSynthError, hint: str = "", check=None,
             keep=None):
    """Open an ``.npz`` written by :func:`save_npz`; check its format name and version.

    Parameters
    ----------
    version : int or tuple of int
        The format version(s) this vsynth reads.
    check : callable, optional
        ``check(headers, header)`` is called with every member's declared ``(shape, dtype)``
        and the JSON header *before* any array data is read (so shapes that disagree with the
        header are refused without allocating them).
    keep : callable, optional
        A predicate on member names: the members it refuses are never read (nor counted in the
        archive's decompressed budget).

    Returns ``(arrays, header)``: the arrays read into memory after their headers were checked
    (:mod:`vsynth.io.read`: a regular file within the bound of its kind, sizes capped, no object
    dtypes, CRC errors one line); never unpickles (``allow_pickle=False``).
    """
    from vsynth.io.read import loads_json, npz_headers, read_npz
    from vsynth.version import __version__

    path = Path(path)
    kind = what if what in ("model", "result") else "archive"
    if not os.path.lexists(path):
        raise error(f"no such {what} file", path=path)
    if path.is_dir():
        raise error(f"expected a {what} file, got a directory", path=path)
    headers = npz_headers(path, kind=kind, error=error, what=what,
                          keep=None if keep is None else (lambda name: name == "header" or keep(name)))
    h = headers.get("header")
    if h is None or h[0] != () or h[1].kind != "U" or h[1].itemsize > 4 * 16 * 1024 ** 2:
        raise error(f"not a vsynth {what} (no JSON header)", path=path)
    header = loads_json(str(read_npz(path, kind=kind, error=error, names=("header",), headers=headers)["header"][()]),
                        path=path, what=f"the {what} header", error=error)
    if header.get("format") != fmt:
        raise error(f"not a vsynth {what} (format={_short(header.get('format'))})", path=path)
    versions = (version,) if isinstance(version, int) else tuple(version)
    if header.get("format_version") not in versions or isinstance(header.get("format_version"), bool):
        reads = f"version {versions[0]}" if len(versions) == 1 else "versions " + ", ".join(map(str, versions))
        raise error(f"{what} format version {_short(header.get('format_version'))} (written by vsynth "
                    f"{_short(header.get('vsynth_version'))}); this vsynth {__version__} reads {reads}{hint}",
                    path=path)
    if check is not None:
        check(headers, header)
    return read_npz(path, kind=kind, error=error, headers=headers), header


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
