"""The studio's startup warm-up: a job that loads, once per process, what the first build or synthesis
would otherwise load in the middle of interactive work (the audio front end, the model-building
libraries, the synthesis kernels (:mod:`vsynth.synthesis.warm`) and the Units view's DTW, the Summary's modules,
the audio library)."""

from __future__ import annotations

from vsynth.jobs import Progress

__all__ = ["warm_up"]


def warm_up():
    """A job that loads, once per process, what the first build or synthesis needs (librosa and the
    numba-compiled kernels' caches).  Loading holds the GIL in bursts of ~0.1 s; doing it at startup,
    behind the first progress dialog, keeps those bursts out of later interactive work."""
    import numpy as np

    yield Progress("warm-up", 0.0, "loading the audio front end")
    from vsynth.stages.features import mfcc

    y = np.random.default_rng(0).normal(scale=0.1, size=4410).astype(np.float32)
    mfcc(y, sr=22050, fps=60.0)  # includes the resampler
    yield Progress("warm-up", 0.5, "loading the model-building libraries")
    import scipy.ndimage  # noqa: F401
    import sklearn.cluster
    import sklearn.decomposition  # noqa: F401

    yield Progress("warm-up", 0.7, "loading the synthesis kernels")
    from vsynth.stages.ranking import dtw_path
    from vsynth.synthesis.warm import warm_up as warm_synthesis

    warm_synthesis()  # what a first synthesis loads (its kernels, its libraries)
    a = np.zeros((3, 13))
    dtw_path(a, a)  # the Units view's alignment of a target and a unit
    yield Progress("warm-up", 0.9, "loading the summaries and metrics")
    import vsynth.evaluation.metrics  # noqa: F401  (the Summary tab's numbers: imported on first use)
    import vsynth.model.report  # noqa: F401

    # the Summary's numbers and the synthesis / export dialogs' module (~20 ms the first time)
    from app import dialogs, quantities  # noqa: F401

    try:  # the audio library the microphone probe and playback load (~25 ms, once)
        import sounddevice  # noqa: F401
    except Exception:  # no PortAudio: the probe says so when it is asked
        pass
    yield Progress("warm-up", 1.0, "ready")
