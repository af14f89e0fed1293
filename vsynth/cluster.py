"""Where work runs: in this process (the default), or on a Dask cluster.

One way to say it everywhere: ``--cluster local[:N]`` (a :class:`distributed.LocalCluster` of N worker
processes on this machine), ``--cluster tcp://HOST:PORT`` (an existing ``dask scheduler``), or the
``VSYNTH_CLUSTER`` environment variable; without either, everything stays in-process.

Jobs are written once against a :class:`Runner`: :meth:`Runner.map` and :meth:`Runner.imap` run a
function over items (in-process one after the other, or as Dask tasks), :meth:`Runner.put` ships a large
object (a model, a corpus path) to the workers once.  Dask reschedules the tasks of a worker that dies, so a
job survives losing one; the results come back to the caller, which writes the files itself (temporary
name, then rename), so nothing is left half-written.  (Two exceptions write on the workers: batch results, each
atomically, and a generated corpus's meshes, as rows of ``frames.npy`` in the corpus's temporary folder, which
must then be on storage the workers share.)  Every worker runs BLAS on one thread
(:func:`one_blas_thread_plugin`): small matrix products on many threads only fight for shared cores.
"""

from __future__ import annotations

import os
import re
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from vsynth.errors import ParameterError, VSynthError

__all__ = ["ENV", "ClusterError", "ClusterSpec", "parse_cluster", "cluster_spec", "connect", "Runner",
           "one_blas_thread_plugin", "reuse_freed_memory", "worker_peak_rss_gb", "subprocess_slots"]

ENV = "VSYNTH_CLUSTER"
_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|inproc)://[^\s/]+$")
_RETRIES = 2  # a task that raised is tried this many more times (a killed worker's tasks are always re-run)


class ClusterError(VSynthError):
    """The cluster could not be started or reached."""


@dataclass(frozen=True)
class ClusterSpec:
    """Parsed ``--cluster`` value: ``local`` with ``n_workers`` processes, or a scheduler ``address``."""

    n_workers: int | None = None
    address: str | None = None

    def __str__(self) -> str:
        return self.address if self.address else f"local:{self.n_workers}"


def parse_cluster(text: str | None) -> ClusterSpec | None:
    """``None``/``''``/``none`` -> None (in-process); ``local`` -> one worker per core; ``local:N``;
    ``tcp://HOST:PORT`` (or ``tls://``...) -> that scheduler."""
    text = (text or "").strip()
    if text.lower() in ("", "none", "off"):
        return None
    if text == "local" or text.startswith("local:"):
        n = text[6:] or str(os.cpu_count() or 1)
        if not n.isdigit() or not 1 <= int(n) <= 1024:
            raise ParameterError(f"--cluster {text!r}: the number of local workers must be a whole number 1-1024")
        return ClusterSpec(n_workers=int(n))
    if _ADDRESS.match(text):
        return ClusterSpec(address=text)
    raise ParameterError(f"--cluster {text!r} is not 'local', 'local:N' or a scheduler address like "
                         "tcp://HOST:8786")


def cluster_spec(value: str | None = None) -> ClusterSpec | None:
    """The cluster asked for: ``value`` (the ``--cluster`` option) or else ``$VSYNTH_CLUSTER``."""
    return parse_cluster(value if value is not None else os.environ.get(ENV))


def one_blas_thread_plugin():
    """A Dask worker plugin: BLAS/OpenMP pools of one thread in every worker (threadpoolctl), whatever
    started the worker (the nanny already sets ``OMP_NUM_THREADS=1``; a ``--no-nanny`` worker does not),
    one compute thread (:func:`vsynth.threads.set_compute_threads`), and freed memory kept for reuse
    (:func:`reuse_freed_memory`)."""
    from distributed import WorkerPlugin

    class OneBlasThread(WorkerPlugin):
        name = "vsynth-one-blas-thread"

        def setup(self, worker):
            from threadpoolctl import threadpool_limits

            from vsynth.threads import set_compute_threads

            self._limits = threadpool_limits(limits=1)
            set_compute_threads(1)  # a worker per core: synthesis spreads nothing over threads there
            reuse_freed_memory()

    return OneBlasThread()


def warm_plugin(modules: tuple[str, ...]):
    """A Dask worker plugin: ``warm_up()`` of each module named (e.g. ``"vsynth.synthesis.warm"``; named, not
    imported: this layer sits below synthesis) in every worker, and in any worker that joins later.

    For a cluster that will serve many jobs (``client.register_plugin(warm_plugin(...))``, or the workers'
    ``--preload vsynth.synthesis.warm``): its jobs' first tasks then cost what the later ones do.  ``connect``
    does not register it: on a cluster started for one command the warm-up is the same work the first tasks
    would do, paid earlier (measured in ``benchmarks/bench_cluster.py --batch-warm``)."""
    from distributed import WorkerPlugin

    class Warm(WorkerPlugin):
        name = "vsynth-warm"

        def setup(self, worker):
            import importlib

            for module in modules:
                importlib.import_module(module).warm_up()

    return Warm()


def subprocess_slots(default: int) -> int:
    """How many subprocesses (eSpeak NG, flite, Festival) the calling code may run at once: ``default`` in a
    process of its own, **1 inside a Dask worker's task**.

    A Dask worker runs one task per thread and is given one core per thread (``--nthreads``, ``LocalCluster``'s
    ``threads_per_worker=1``); a task that started four subprocesses while its thread waited would use four
    cores, over-subscribing a node whose other cores run other workers (and making a 1-worker run borrow the
    cores of the others).  One at a time per task, a worker never runs more subprocesses than it has threads.
    Outside a worker (``distributed`` not imported, or not called from a task) nothing changes."""
    import sys

    if "distributed" not in sys.modules:  # no cluster in this process: never import Dask for this
        return default
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):  # ValueError: not inside a task of a worker
        return default
    return 1


MALLOC_TUNED = False  # set in a worker by reuse_freed_memory


def reuse_freed_memory() -> bool:
    """Let glibc's malloc keep freed blocks of up to 32 MB for reuse, as it does by default; True if it did.

    A Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536``, which also switches off glibc's
    adaptive mmap threshold: every numpy temporary above 128 KB is then a fresh mapping, page-faulted in
    and returned at once, and vsynth's tasks (meshes of a few MB per sentence, ranking and MLPG arrays)
    ran about 1.5x slower on a worker than in-process (a corpus's meshes: 1.46 s in-process, 2.27-2.50 s
    under that setting, 1.46-1.65 s with this; same machine, one run).  The limits set here are glibc's
    own defaults' ceiling (mmap threshold 32 MB, trim threshold 64 MB).  A no-op elsewhere."""
    global MALLOC_TUNED
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and other C libraries: nothing to undo
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    MALLOC_TUNED = bool(mallopt(m_mmap_threshold, 32 * 2 ** 20)) and bool(mallopt(m_trim_threshold, 64 * 2 ** 20))
    return MALLOC_TUNED


def worker_peak_rss_gb() -> float:
    """Peak resident memory of this process in GB: called inside a task, the worker's.

    On Linux this is ``VmHWM`` of ``/proc/self/status``, the peak of this program's own address space.
    ``ru_maxrss`` is not: it survives ``execve``, so a worker process forked from a large client and
    exec'd (Dask's spawn) reports the client's peak at the fork.  Elsewhere ``ru_maxrss`` is all there is.
    """
    import resource
    import sys

    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024 ** 2  # kB
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 ** 3 if sys.platform == "darwin" else 1024 ** 2)


@contextmanager
def connect(spec: ClusterSpec | str | None, *, timeout_s: float = 10.0, announce=None):
    """A :class:`Runner` for ``spec`` (in-process when None), the cluster closed on exit.

    ``announce`` (callable, optional) is given one line with the dashboard link."""
    if isinstance(spec, str):
        spec = parse_cluster(spec)
    if spec is None:
        yield Runner(None)
        return
    import logging

    from distributed import Client, LocalCluster

    cluster = None
    try:
        if spec.address:
            _probe(spec.address, timeout_s)
            try:
                client = Client(spec.address, timeout=timeout_s, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ClusterError(f"cannot reach the Dask scheduler at {spec.address}: {reason[:200]}") from None
        else:
            cluster = LocalCluster(n_workers=spec.n_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(cluster, set_as_default=False)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        client.register_plugin(one_blas_thread_plugin())
        if announce is not None:
            n = len(client.scheduler_info().get("workers", {}))
            announce(f"vsynth: Dask cluster {spec} ({n} workers), dashboard {client.dashboard_link}")
        yield Runner(client, direct=cluster is not None, expected_workers=None if cluster is None else spec.n_workers)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _probe(address: str, timeout_s: float) -> None:
    """A :class:`ClusterError` at once when nothing listens at ``address`` (refused, or a host that does not
    resolve): Dask's client would retry for the whole ``timeout_s``.  Anything that accepts the connection, or
    does not answer within ``timeout_s``, is left to the client to judge."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme == "inproc":
        return
    try:
        host, port = parse_host_port(location)
        socket.create_connection((host, port), timeout=timeout_s).close()
    except (ConnectionRefusedError, socket.gaierror, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {reason[:200]}") from None
    except OSError:  # a timeout, an unreachable network: the client tries and reports it
        return


_PUT_DIRECT = 8  # workers that Runner.put sends an object to itself


class Runner:
    """Runs a function over items, in-process (``client`` None) or as tasks on a Dask ``client``."""

    def __init__(self, client=None, *, direct: bool = False, expected_workers: int | None = None):
        self.client = client
        self.direct = direct  # put() sends straight to the workers (a cluster this process started)
        self.expected_workers = expected_workers  # a cluster this process started: its size (put() waits for it)

    @property
    def distributed(self) -> bool:
        return self.client is not None

    @property
    def n_workers(self) -> int:
        if self.client is None:
            return 1
        return max(len(self.client.scheduler_info().get("workers", {})), 1)

    def put(self, obj):
        """Ship ``obj`` to every worker once; pass what this returns to :meth:`map` as an argument.

        Every worker first imports the module of ``obj``'s class, all at once.  Then the object is sent to
        every worker at once, under one key (a scatter per worker, each on its own thread): Dask's
        ``broadcast=True`` sends it to one worker and then copies it worker to worker, one after another, and
        a worker that must re-serialise a 91 MB model for the next one held the second worker back by 0.45 s
        (a 200-row batch: the second worker's first task began at +0.7 s against +0.25 s for one worker).
        Sent to each at once, 2 workers had it in 0.11-0.26 s against 0.32-0.55 s (up to 8 workers are sent it
        so; Dask copies it from them to any others).  On a cluster this
        process started (``local:N``) the object goes straight to the workers, not through the scheduler; a
        remote cluster's workers may not be reachable from here, so there it goes the way Dask's
        configuration says (``distributed.client`` ``direct-to-workers``)."""
        if self.client is None:
            return obj
        import uuid
        from concurrent.futures import ThreadPoolExecutor

        if self.expected_workers:  # a worker that was killed and is being restarted: wait, so that it gets a copy
            try:                   # (with the only copy on one worker, killing that one lost the object)
                self.client.wait_for_workers(self.expected_workers, timeout=30)
            except (OSError, TimeoutError):
                pass
        self.client.run(_import_module, type(obj).__module__)
        workers = list(self.client.scheduler_info().get("workers", {}))
        key = f"vsynth-put-{type(obj).__name__}-{uuid.uuid4().hex}"
        direct = self.direct or None

        def send(worker):
            return self.client.scatter({key: obj}, workers=[worker], hash=False, direct=direct)[key]

        if len(workers) <= 1:
            return self.client.scatter(obj, broadcast=True, hash=False, direct=direct)
        first = workers[:_PUT_DIRECT]  # beyond these, Dask's replication copies from them, several at a time
        try:
            with ThreadPoolExecutor(len(first)) as pool:
                ref = list(pool.map(send, first))[0]  # one future of the key is enough to hold every copy
        except (OSError, TimeoutError):  # a worker left meanwhile: the scheduler picks among those still there
            return self.client.scatter(obj, broadcast=True, hash=False, direct=direct)
        held = len(self.client.who_has([ref]).get(ref.key, ()))
        if len(workers) > len(first) or held < len(first):  # beyond the first, or a copy that did not register
            self.client.replicate([ref])
        return ref

    def submit(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` as one task; returns its future (``.result()``, ``.done()``).  In-process
        it runs now (an exception is raised here)."""
        if self.client is None:
            return _Done(fn(*args, **kwargs))
        import warnings

        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Sending large graph", UserWarning)
            return self.client.submit(fn, *args, retries=_RETRIES, pure=False, **kwargs)

    def cancel(self, futures) -> None:
        """Cancel the tasks of ``futures`` (from :meth:`submit`) that have not finished."""
        if self.client is not None:
            self.client.cancel([f for f in futures if not f.done()])

    def map(self, fn, items, *args, message: str = "tasks", step: str = "tasks", sizes=None, **kwargs):
        """``[fn(item, *args, **kwargs) for item in items]`` (a job: yields Progress as tasks finish,
        returns the results in order).  A task that raises stops the job with its exception.  ``sizes``
        (optional, one number per item): what the progress counts, e.g. the rows in each item."""
        from vsynth.jobs import Progress

        items = list(items)
        sizes = [1] * len(items) if sizes is None else [int(x) for x in sizes]
        total = sum(sizes)
        n = max(total, 1)
        done = 0
        if self.client is None:
            out = []
            for i, item in enumerate(items):
                out.append(fn(item, *args, **kwargs))
                done += sizes[i]
                yield Progress(step, done / n, f"{message}: {done}/{total}")
            return out
        import warnings

        from distributed import as_completed

        with warnings.catch_warnings():  # items carry their data (audio, frames): large graphs are expected
            warnings.filterwarnings("ignore", "Sending large graph", UserWarning)
            futures = [self.client.submit(fn, item, *args, retries=_RETRIES, pure=False, **kwargs) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                i = index[fut.key]
                out[i] = fut.result()
                done += sizes[i]
                yield Progress(step, done / n, f"{message}: {done}/{total} on {self.n_workers} workers")
        finally:
            self.client.cancel([f for f in futures if not f.done()])
        return out

    def imap(self, fn, items, *args, window: int | None = None, **kwargs):
        """Results of ``fn(item, *args, **kwargs)`` in the order of ``items`` (an iterator, possibly endless),
        with at most ``window`` tasks in flight (default: two per worker).  Closing the iterator cancels
        the tasks not yet needed."""
        if self.client is None:
            for item in items:
                yield fn(item, *args, **kwargs)
            return
        window = window or 2 * self.n_workers
        pending = deque()
        items = iter(items)
        try:
            while True:
                while len(pending) < window:
                    try:
                        item = next(items)
                    except StopIteration:
                        break
                    pending.append(self.client.submit(fn, item, *args, retries=_RETRIES, pure=False, **kwargs))
                if not pending:
                    return
                yield pending.popleft().result()
        finally:
            if pending:
                self.client.cancel(list(pending))


def _import_module(name: str) -> None:
    """Import ``name`` here (run on every worker by :meth:`Runner.put`)."""
    import importlib

    importlib.import_module(name)


class _Done:
    """The future of a task that ran in-process."""

    def __init__(self, value):
        self._value = value

    def done(self) -> bool:
        return True

    def result(self):
        return self._value
