"""How many threads the numerical libraries use (one place for every thread-pool decision).

Two kinds of threads, two rules:

* BLAS's own pool (:func:`one_blas_thread`): one thread for the small per-frame algebra of synthesis.
  OpenBLAS threads spin while they wait, so on shared cores they thrash.
* Independent pieces of one synthesis (the units of each phone, the frames of the mesh product and the
  manifold trace beside them, the row slices of the distance matrix in a build) are spread over
  :func:`compute_threads` ordinary threads, the caller one of them (:func:`parallel_map`), and a piece that
  does not depend on what comes next runs beside the caller (:func:`submit`: the phonetic prior beside the
  unit ranking), when the work releases the GIL (compiled kernels, BLAS calls).  These block instead of
  spinning, so a busy core costs them its share and no more; the results do not depend on the number of
  threads.  ``$VSYNTH_THREADS`` sets the number (``1``: everything on the calling thread);
  Dask workers use one (:func:`set_compute_threads`).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager

__all__ = ["one_blas_thread", "compute_threads", "set_compute_threads", "parallel_map", "submit"]

_LIMITER = None
_LOCK = threading.Lock()
_DEPTH = 0
_ACTIVE = None


@contextmanager
def one_blas_thread():
    """A context in which BLAS/LAPACK runs single-threaded.

    OpenBLAS's threaded banded Cholesky (``pbtrf``) is pathologically slow for narrow bands on
    small machines (measured 357 ms threaded vs 2.3 ms single-threaded for a 4,710 x 4,710
    system of band 59), and small products only contend for the cores, so the per-frame
    linear algebra of synthesis runs on one thread.

    The limit is process-wide (BLAS has one thread pool), so the contexts of all threads are
    counted: the first one in sets it and the last one out restores it.  (Nested plain
    ``threadpool_limits`` contexts from several threads undo each other: a worker leaving its
    context put another thread's work back on every core mid-job, and the same corpus came out with
    different bytes.)
    """
    global _LIMITER, _DEPTH, _ACTIVE
    from threadpoolctl import ThreadpoolController

    with _LOCK:
        if _LIMITER is None:
            _LIMITER = ThreadpoolController()
        if _DEPTH == 0:
            _ACTIVE = _LIMITER.limit(limits=1, user_api="blas")
        _DEPTH += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH -= 1
            if _DEPTH == 0:
                _ACTIVE.restore_original_limits()
                _ACTIVE = None


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()
_THREADS: int | None = None
_IN_POOL = threading.local()


def compute_threads() -> int:
    """Threads :func:`parallel_map` uses: :func:`set_compute_threads`, else ``$VSYNTH_THREADS``, else the
    cores this process may run on (at most 4)."""
    if _THREADS is not None:
        return _THREADS
    env = os.environ.get("VSYNTH_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return min(int(env), 64)
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(cores, 4))


def set_compute_threads(n: int | None) -> None:
    """Fix the number of threads of :func:`parallel_map` (None: back to the default)."""
    global _THREADS
    _THREADS = None if n is None else max(int(n), 1)


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers != n:
            if _POOL is not None:
                _POOL.shutdown(wait=False)
            _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="vsynth-compute",
                                       initializer=_mark_pool_thread)
        return _POOL


def submit(fn, *args, **kwargs) -> Future:
    """``fn(*args, **kwargs)`` on one of :func:`parallel_map`'s threads, while the caller goes on (a piece of work
    that does not depend on what the caller does next); ``.result()`` waits for it.  With one thread, or from
    inside a pool thread, it runs on the calling thread before this returns (a finished future)."""
    n = compute_threads()
    if n <= 1 or getattr(_IN_POOL, "active", False):
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - raised again by f.result()
            f.set_exception(exc)
        return f
    return _pool(n).submit(fn, *args, **kwargs)


def parallel_map(fn, items) -> list:
    """``[fn(x) for x in items]``, the calls spread over :func:`compute_threads` threads (the calling thread is one
    of them), results in order.

    For pieces that spend their time outside the GIL.  The threads take the items in order, each the next one
    not taken yet.  A call from inside one of the pool's threads, or from inside ``fn`` on the calling thread
    (or with one thread, or one item) runs on the calling thread, so nesting never waits on itself; the first
    exception (in the order of the items) is raised after every call has ended."""
    items = list(items)
    n = min(compute_threads(), len(items))
    if n <= 1 or getattr(_IN_POOL, "active", False):
        return [fn(x) for x in items]
    out: list = [None] * len(items)
    errors: list = [None] * len(items)
    order = iter(range(len(items)))
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                i = next(order, None)
            if i is None:
                return
            try:
                out[i] = fn(items[i])
            except BaseException as exc:  # noqa: BLE001 - re-raised below, after the others have finished
                errors[i] = exc

    pool = _pool(compute_threads())
    helpers = [pool.submit(work) for _ in range(n - 1)]
    _IN_POOL.active = True  # nested calls from fn on this thread run inline
    try:
        work()
    finally:
        _IN_POOL.active = False
        for h in helpers:
            h.result()
    error = next((e for e in errors if e is not None), None)
    if error is not None:
        raise error
    return out


def _mark_pool_thread() -> None:
    _IN_POOL.active = True
