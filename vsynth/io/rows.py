"""Reading the rows of a memory-mapped array (a corpus's frames) without fresh memory for every block.

:func:`vsynth.io.files.read_rows` returns a new array per block; a scan of a corpus's 1.5 GB of frames in
86 MB blocks then touches 1.5 GB of new memory, which on this project's virtual machines costs 0.3-1 s a GB
besides the copy (docs/benchmarks.md).  :func:`row_blocks` reads the blocks into two buffers it reuses, the
next block on a compute thread while the caller works on the current one; :func:`gather_rows` reads chosen
rows (the shape PCA's sample) straight into their place, a few large vector reads (``preadv``) instead of a
block read and a copy.  Arrays in memory are not copied: their blocks are views, their rows a ``take``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from vsynth.io.files import mapped_file, read_rows
from vsynth.jobs import checkpoint

__all__ = ["row_blocks", "gather_rows", "evenly_spread"]


def row_blocks(X: np.ndarray, step: int, *, prefetch: bool = True, memory=None) -> Iterator[tuple[int, np.ndarray]]:
    """``(a, X[a:a + step])`` for ``a = 0, step, 2 step, ...``, a :func:`~vsynth.jobs.checkpoint` before each.

    For a memory-mapped ``X`` each block is read into one of two reused buffers and is valid until the
    iteration after it (``prefetch``: the next block is read on a compute thread meanwhile,
    :func:`vsynth.threads.submit`); otherwise the blocks are views of ``X``.  ``memory``: a
    :class:`vsynth.memory.Arena` to take the buffers from, if it has room (from its start: nothing else of it
    may be in use)."""
    from vsynth.threads import submit

    n = len(X)
    if mapped_file(X) is None:
        for a in range(0, n, step):
            checkpoint()
            yield a, np.asarray(X[a:a + step])
        return
    rows = min(step, n)
    shapes = [((rows,) + X.shape[1:], X.dtype)] * (2 if prefetch and n > step else 1)
    if memory is not None and memory.fits(*shapes):
        memory.reset()
        bufs = [memory.array(*shape) for shape in shapes]
    else:
        bufs = [np.empty(*shape) for shape in shapes]
    pending = None
    try:
        for i, a in enumerate(range(0, n, step)):
            checkpoint()
            if pending is not None:
                block, pending = pending.result(), None
            else:
                block = read_rows(X, a, a + step, out=bufs[i % len(bufs)])
            nxt = a + step
            if len(bufs) > 1 and nxt < n:
                pending = submit(read_rows, X, nxt, nxt + step, out=bufs[(i + 1) % 2])
            yield a, block
    finally:
        if pending is not None:  # the reader must be done with its buffer before anyone else may use it
            pending.exception()


_IOV = 1024  # vectors a preadv call takes at most (IOV_MAX on Linux)


def evenly_spread(n: int, at_most: int) -> np.ndarray | None:
    """Indices of ``at_most`` of ``n`` rows evenly spread from the first to the last [shape=(at_most,)], int64 (a
    sample for a fit that need not see every row); None when ``n <= at_most``: every row."""
    if n <= at_most:
        return None
    return np.linspace(0, n - 1, at_most).round().astype(np.int64)


def gather_rows(X: np.ndarray, idx: np.ndarray, out: np.ndarray | None = None, *, chunk_bytes: int = 64 << 20,
                max_skip: int = 8) -> np.ndarray:
    """``X[idx]`` for increasing row numbers ``idx`` [shape=(m,)], into ``out`` [shape=(m, ...)] (new if None).

    For a memory-mapped ``X``, a run of the file's rows goes into one ``preadv`` call: chosen rows straight into
    their rows of ``out``, gaps of at most ``max_skip`` rows into a scratch buffer (one read beats many small
    ones), longer gaps skipped; at most ``chunk_bytes`` a call, a :func:`~vsynth.jobs.checkpoint` between calls."""
    idx = np.asarray(idx, np.int64)
    if out is None:
        out = np.empty((len(idx),) + X.shape[1:], X.dtype)
    elif out.shape != (len(idx),) + X.shape[1:] or out.dtype != X.dtype or not out.flags.c_contiguous:
        raise ValueError(f"out {out.shape} {out.dtype} cannot hold {len(idx)} rows of {X.shape} {X.dtype}")
    if len(idx) and (np.any(np.diff(idx) <= 0) or idx[0] < 0 or idx[-1] >= len(X)):
        raise ValueError("gather_rows needs increasing row numbers within the array")
    where = mapped_file(X)
    if not len(idx):
        return out
    if where is None or not hasattr(os, "preadv"):
        step = max(1, chunk_bytes // max(out[:1].nbytes, 1))
        for a in range(0, len(idx), step):
            checkpoint()
            sel = idx[a:a + step]
            src = read_rows(X, int(sel[0]), int(sel[-1]) + 1)
            np.take(src, sel - sel[0], axis=0, out=out[a:a + step], mode="clip")  # clip: no buffered `out`
        return out
    name, offset, row = where
    flat = memoryview(out).cast("B")
    scratch = memoryview(np.empty(max_skip * row, np.uint8)).cast("B")
    per_call = max(1, chunk_bytes // max(row, 1))
    fd = os.open(name, os.O_RDONLY)
    try:
        k, m = 0, len(idx)
        while k < m:
            checkpoint()
            start = int(idx[k])
            vecs, rows = [], 0
            while k < m and len(vecs) < _IOV - 1 and rows < per_call:
                r = int(idx[k])
                gap = r - (start + rows)
                if gap > max_skip:
                    break
                if gap:
                    vecs.append(scratch[:gap * row])
                j = k + 1  # the run of consecutive rows from r: one vector
                while j < m and idx[j] == idx[j - 1] + 1 and rows + (j - k) < per_call:
                    j += 1
                vecs.append(flat[k * row:j * row])
                rows += gap + (j - k)
                k = j
            _preadv_all(fd, vecs, offset + start * row, name)
    finally:
        os.close(fd)
    return out


def _preadv_all(fd: int, vecs: list, pos: int, name: str) -> None:
    """``os.preadv`` until every vector is filled (a read may return less than asked)."""
    while vecs:
        got = os.preadv(fd, vecs, pos)
        if got <= 0:
            raise EOFError(f"{name} is shorter than its array")
        pos += got
        while vecs and got >= len(vecs[0]):
            got -= len(vecs[0])
            vecs = vecs[1:]
        if vecs and got:
            vecs = [vecs[0][got:]] + vecs[1:]
