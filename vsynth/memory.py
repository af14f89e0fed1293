"""Memory touched ahead for the large arrays of a build (:class:`Arena`).

A new array's pages cost their first touch: the kernel zeroes each page and, on this project's virtual
machines, the host backs it too (0.3-1 s a GB idle, several seconds a GB on a busy host; memory freed
and taken again within a second costs a tenth of that: docs/benchmarks.md).  A build's two largest arrays
live one after the other - the shape PCA's sample of frames (830 MB for the default corpus), then the
distance matrix's tiles (1.7 GB) - so one arena holds both, and its pages are touched on a compute thread
while the build does something else (the audio features), not on the critical path.
"""

from __future__ import annotations

import numpy as np

from vsynth.jobs import checkpoint

__all__ = ["Arena", "PAGE"]

PAGE = 4096
_ALIGN = 64  # every array starts on a cache line, as numpy's own large arrays do at least


class Arena:
    """One block of ``nbytes`` bytes handed out as arrays, front to back (:meth:`array`); :meth:`reset` hands the
    same memory out again (the arrays handed out before must no longer be used).

    The arrays are uninitialised, as ``np.empty``'s.  :meth:`touch` writes one byte a page, so the pages are
    in memory before an array is first written."""

    def __init__(self, nbytes: int):
        self.nbytes = int(max(nbytes, 0))
        self._buf = np.empty(self.nbytes + _ALIGN, np.uint8)
        self._start = (-self._buf.ctypes.data) % _ALIGN
        self._next = 0

    def head(self, nbytes: int) -> Arena:
        """An arena of the first ``nbytes`` bytes of this one (the same memory)."""
        part = Arena.__new__(Arena)
        part.nbytes, part._buf, part._start, part._next = min(int(nbytes), self.nbytes), self._buf, self._start, 0
        return part

    def array(self, shape, dtype) -> np.ndarray:
        """The next ``np.empty(shape, dtype)``-like array (C order) of the arena; ``MemoryError`` past its end."""
        dtype = np.dtype(dtype)
        shape = (shape,) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)
        size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        a = self._next + (-self._next) % _ALIGN
        if a + size > self.nbytes:
            raise MemoryError(f"arena of {self.nbytes} bytes has no room for {shape} {dtype} at byte {a}")
        self._next = a + size
        lo = self._start + a
        return self._buf[lo:lo + size].view(dtype).reshape(shape)

    @staticmethod
    def size_of(*arrays) -> int:
        """Bytes that arrays of these ``(shape, dtype)`` pairs take one after the other from an arena's start."""
        used = 0
        for shape, dtype in arrays:
            used += (-used) % _ALIGN
            used += int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        return used

    def fits(self, *arrays) -> bool:
        """Whether arrays of these ``(shape, dtype)`` pairs fit one after the other from the start."""
        return self.size_of(*arrays) <= self.nbytes

    def reset(self) -> None:
        self._next = 0

    def release(self) -> None:
        """Let the memory go (once no array handed out is left); the arena has no room after this."""
        self._buf, self.nbytes, self._next = np.empty(_ALIGN, np.uint8), 0, 0
        self._start = (-self._buf.ctypes.data) % _ALIGN

    def touch(self, start: int = 0, stop: int | None = None, *, chunk: int = 16 << 20, until=None) -> int:
        """Bring the pages of bytes ``start:stop`` into memory (one write a page; their contents are undefined
        anyway), a :func:`~vsynth.jobs.checkpoint` every ``chunk`` bytes; ``until`` (a ``threading.Event``):
        stop early once it is set.  Returns the end of the bytes touched."""
        stop = self.nbytes if stop is None else min(stop, self.nbytes)
        view = self._buf[self._start:self._start + self.nbytes]
        a = max(start, 0)
        while a < stop and not (until is not None and until.is_set()):
            checkpoint()
            view[a:min(a + chunk, stop):PAGE] = 0
            a = min(a + chunk, stop)
        return max(a, start)
