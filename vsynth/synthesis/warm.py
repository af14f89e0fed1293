"""A process made ready for synthesis before its first utterance.

A fresh process pays about 0.8 s on its first synthesis that no later one pays (measured on the default model:
0.79-0.88 s for the first 3 s row, 0.03 s for each later one): numba's first use of the compiled kernels
(its typing registries, then each kernel's machine code from the on-disk cache, 0.6 s) and the libraries
synthesis imports on first use (``scipy.fft``, ``scipy.interpolate``, soxr, soundfile: 0.3 s).
:func:`warm_up` pays that up front.

A standing Dask cluster that will serve many synthesis jobs can have its workers run it as a *preload*, before
they join, so that every job's first rows cost what its later ones do::

    dask worker tcp://HOST:8786 --nthreads 1 --preload vsynth.synthesis.warm

(or ``client.register_plugin(vsynth.cluster.warm_plugin(("vsynth.synthesis.warm",)))`` on a running one).
``--cluster local:N`` does not warm its workers: for a cluster started for one command it is the same work its
first tasks do, paid earlier (``benchmarks/bench_cluster.py --batch-warm`` measures both).
"""

from __future__ import annotations

import importlib
import time

#: modules a synthesis imports on first use (not at ``import vsynth.synthesis``)
FIRST_USE_MODULES = ("scipy.fft", "scipy.interpolate", "scipy.sparse", "soundfile", "soxr", "threadpoolctl",
                     "encodings.utf_8_sig", "vsynth.synthesis.batch", "vsynth.io.audio", "vsynth.io.labels")


def kernel_signatures():
    """``(dispatcher, argument types)`` of each numba kernel a synthesis runs, as synthesis calls it."""
    from numba import types as nt

    from vsynth.stages import manifold, ranking, viterbi

    f4, f8, i8 = nt.float32[:, ::1], nt.float64[:, ::1], nt.int64[::1]
    f4v, f8v, i8m, b1 = nt.float32[::1], nt.float64[::1], nt.int64[:, ::1], nt.boolean[::1]
    return [
        (ranking._dtw_costs_of_lanes, (f8, f8, f8, f8v, f8v, i8, i8, i8, i8)),
        (ranking._aligned_ranges_pairs, (f8, i8m, f8, i8, i8, nt.int64)),
        (viterbi._range_state_minima_many, (f4, f4, i8, i8m, i8, i8, i8, i8, f4, i8)),
        (viterbi._accumulate, (f8, i8, i8, b1)),
        (viterbi._forward_backward, (f8, i8, i8, f8v, b1)),
        (manifold._finish_distances, (f4, f4v, f4v)),
    ]


def warm_up() -> float:
    """Import what synthesis imports on first use and load its compiled kernels; returns the seconds taken.

    Nothing is computed and nothing is compiled that a synthesis would not compile: each kernel is loaded
    for the argument types synthesis passes (from numba's cache when the cache holds it)."""
    t = time.perf_counter()
    for name in FIRST_USE_MODULES:
        importlib.import_module(name)
    for dispatcher, argtypes in kernel_signatures():
        dispatcher.compile(argtypes)
    return time.perf_counter() - t


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook
    """Dask's preload entry point: :func:`warm_up` in the worker before it takes tasks."""
    warm_up()
