"""One block of memory for the large arrays of a build that live one after the other (:class:`Arena`).

A new array's pages cost their first touch: the kernel zeroes each page and, on this project's virtual
machines, the host backs it too (0.3-1 s a GB idle, several seconds a GB on a busy host; memory freed
and taken again within a second costs a tenth of that: docs/benchmarks.md).  A build's largest arrays
live one after the other - the shape PCA's sample of frames (830 MB for the default corpus), the
projection's two read buffers, then the distance matrix's tiles (1.7 GB) - so one arena holds them in turn
and its first 830 MB are touched once, not three times.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Arena"]

_ALIGN = 64  # every array starts on a cache line, as numpy's own large arrays do at least


class Arena:
    """One block of ``nbytes`` bytes handed out as arrays, front to back (:meth:`array`); :meth:`reset` hands the
    same memory out again (the arrays handed out before must no longer be used).

    The arrays are uninitialised, as ``np.empty``'s."""

    def __init__(self, nbytes: int):
        self.nbytes = int(max(nbytes, 0))
        self._buf = np.empty(self.nbytes + _ALIGN, np.uint8)
        self._start = (-self._buf.ctypes.data) % _ALIGN
        self._next = 0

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

    def reset(self) -> Arena:
        self._next = 0
        return self

    def release(self) -> None:
        """Let the memory go (once no array handed out is left); the arena has no room after this."""
        self._buf, self.nbytes, self._next = np.empty(_ALIGN, np.uint8), 0, 0
        self._start = (-self._buf.ctypes.data) % _ALIGN
