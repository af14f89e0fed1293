"""One synthesis as a job: audio + phones -> lower-face motion, keeping every intermediate result.

:func:`synthesis_job` runs the stages of :mod:`vsynth.synthesis.stages` in order and times each;
:func:`synthesise` runs it to completion; :func:`synthesise_file` takes files and chooses the phones
with :func:`vsynth.synthesis.phones.phones_for`; :func:`resynthesis_job` forces a unit (the studio's
"use this unit").
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from vsynth.errors import ModelError, ParameterError
from vsynth.io.audio import check_audio, load_audio
from vsynth.io.labels import Segments
from vsynth.jobs import Progress, run
from vsynth.synthesis.basis import basis_extent, vertex_bound
from vsynth.synthesis.config import SynthesisConfig
from vsynth.synthesis.phones import PhoneChoice, phones_job, target_segments
from vsynth.synthesis.prepare import prepare
from vsynth.synthesis.prior import evidence
from vsynth.synthesis.result import Result, Trace
from vsynth.synthesis.stages import (
    StateDistances,
    closure_guard_frames,
    rank_units_beside,
    state_occupancy,
    state_path,
    target_features,
    trajectory,
)
from vsynth.threads import compute_threads, one_blas_thread, parallel_map

__all__ = ["synthesis_job", "synthesise", "resynthesis_job", "resynthesise", "synthesise_file", "file_job",
           "mesh_product", "meshes_and_trace"]


def _fit_truth(truth: np.ndarray, L: int) -> np.ndarray:
    """Ground truth cut or padded (last frame repeated) to ``L`` frames."""
    if len(truth) == L:
        return truth
    return truth[:L] if len(truth) > L else np.concatenate([truth, np.repeat(truth[-1:], L - len(truth), 0)])


def synthesis_job(model, audio: np.ndarray, sr: int, segments: Segments | PhoneChoice, *,
                  config: SynthesisConfig | None = None, forced: dict[int, int] | None = None,
                  truth: np.ndarray | None = None, meta: dict | None = None, meshes: bool = True):
    """Synthesise motion for ``audio`` with phone ``segments`` (a job returning a :class:`Result`).

    Parameters
    ----------
    model : Model
    audio : np.ndarray [shape=(n,)]
    sr : int
        Sample rate of ``audio`` (any; resampled for the features).
    segments : Segments or PhoneChoice
        Target phones in the project phone set, seconds (a :class:`PhoneChoice` also records where
        they came from; plain segments are recorded as ``given``).
    config : SynthesisConfig
    forced : dict of int to int, optional
        ``{segment index: unit index}``: use exactly that unit for that segment.
    truth : np.ndarray [shape=(L, V, 3)], optional
        Ground truth to keep with the result.
    meta : dict, optional
        Stored in ``Result.meta``.
    meshes : bool
        False: the mesh product is left out here (only what checks it is done); the result's meshes are its
        positions through the basis, computed on first use (``Result(meshes=None)``).  A batch whose rows
        share the basis stores the positions only, so its workers need not compute 8.6 MB of meshes a row.
    """
    config = config or SynthesisConfig()
    forced = dict(forced or {})
    meta = dict(meta or {})
    choice = segments if isinstance(segments, PhoneChoice) else PhoneChoice(segments, "given")
    meta.setdefault("phone_source", choice.record())
    timings: dict[str, float] = {}
    t = time.perf_counter()
    audio = check_audio(np.asarray(audio, np.float32), sr, min_duration=0.1)
    duration = len(audio) / sr
    segments = target_segments(choice.segments, duration)
    fps = model.fps
    L = max(int(round(duration * fps)), 2)
    with one_blas_thread():  # small per-frame linear algebra: threads only fight for shared cores
        feats = target_features(model, audio, sr, L, path=meta.get("audio"))
    timings["features"] = time.perf_counter() - t
    yield Progress("features", 0.1, f"{L} frames of acoustic features")

    t = time.perf_counter()
    with one_blas_thread():
        prep = prepare(model, config)
        selections, ev = _rank_and_weigh(model, prep, feats, segments, config, forced)
    timings["selection"] = time.perf_counter() - t
    yield Progress("selection", 0.35, f"ranked units for {len(selections)} phones")

    t = time.perf_counter()
    with one_blas_thread():
        guarded = closure_guard_frames(prep, segments, config=config, fps=fps, n_frames=L)
        distances = StateDistances(model, prep, feats, selections, config=config, guarded=guarded, evidence=ev)
        Sd = distances.matrix()
        timings["state_distances"] = time.perf_counter() - t
        t = time.perf_counter()
        path, Sd, SD, repairs = state_path(model, prep, distances, Sd, config=config)
        occupancy = state_occupancy(model, prep, Sd, path, repairs, config=config)
    timings["viterbi"] = time.perf_counter() - t
    yield Progress("viterbi", 0.6, f"state path ({len(repairs)} repairs)")

    positions, velocities, contact, mesh_array, manifold = _trajectory_and_meshes(
        model, prep, path, segments, config, meshes=meshes, timings=timings, occupancy=occupancy)
    yield Progress("trajectory", 0.85, "trajectory and meshes")

    meta.update({"model": model.meta.get("path"), "model_fingerprint": model.corpus_fingerprint,
                 "config": config.to_dict(), "forced": {str(k): int(v) for k, v in forced.items()}})
    trace = Trace(selections=selections, Sd=Sd.astype(np.float32), SD=SD.astype(np.float32), state_path=path,
                  repairs=repairs, positions=positions, velocities=velocities, manifold=manifold, mfcc=feats,
                  timings=timings, contact=contact, guarded=guarded, confidence=None if ev is None else ev.confidence,
                  posteriors=occupancy)  # (dense float32 in the trace; its certainty: its value at the path)
    result = Result(meshes=mesh_array, faces=np.asarray(model.faces), fps=fps, audio=audio, sr=int(sr),
                    segments=segments, trace=trace, basis_mean=model.pca.mean_, basis=model.pca.components_, meta=meta,
                    truth=None if truth is None else np.asarray(_fit_truth(truth, L), np.float32))
    yield Progress("done", 1.0, "synthesis done")
    return result


def _trajectory_and_meshes(model, prep, path, segments: Segments, config: SynthesisConfig, *, meshes: bool,
                           timings: dict, occupancy=None):
    """MLPG's trajectory along the state ``path``, then the meshes (None when ``meshes`` is False: only what
    checks them) with the manifold trace beside the mesh product; each stage's time in ``timings`` is what it
    adds to the wall time.  Returns positions, velocities, contact, meshes, manifold trace."""
    t = time.perf_counter()
    with one_blas_thread():
        positions, velocities, contact = trajectory(model, prep, path, segments, config=config,
                                                    occupancy=occupancy)
        timings["mlpg"] = time.perf_counter() - t
        t = time.perf_counter()
        product = meshes_and_trace if meshes else trace_and_check
        mesh_array, manifold, done = product(model, positions, velocities)
        timings["meshes"] = done["meshes"] - t
    timings["trace_manifold"] = max(done["manifold"] - done["meshes"], 0.0)
    return positions, velocities, contact, mesh_array, manifold


def _rank_and_weigh(model, prep, feats: np.ndarray, segments: Segments, config: SynthesisConfig, forced: dict):
    """:func:`rank_units` and the :func:`~vsynth.synthesis.prior.evidence` (it needs no units), the evidence as
    one more piece of the ranking's own parallel map (:func:`rank_units_beside`).  Called within a
    :func:`one_blas_thread` context, which every piece nests in and ends within (the map returns when all have
    ended): threadpoolctl lets only the thread that first set OpenBLAS's limit change it, so a piece must never be
    the one that sets or restores it."""
    def weigh():
        with one_blas_thread():
            return evidence(model, feats, segments, config=config)

    return rank_units_beside(model, prep, feats, segments, weigh, config=config, forced=forced)


def finite_meshes(model, positions: np.ndarray, meshes: np.ndarray | None = None) -> np.ndarray:
    """``model.meshes(positions)`` [shape=(L, V, 3)] (:func:`mesh_product`; ``meshes``: already computed),
    refused when not finite (checked here, so the model is blamed: its state Gaussians or shape PCA are
    degenerate)."""
    if meshes is None:
        with np.errstate(all="ignore"):
            meshes = mesh_product(model, positions)
    if not (np.isfinite(positions).all() and (_bounded(model, positions) or np.isfinite(meshes).all())):
        raise ModelError("the model gives non-finite meshes for this input (its state Gaussians or shape PCA are "
                         "degenerate); rebuild it", path=model.meta.get("path"))
    return meshes


MESH_ROWS = 24
"""Frames per granule of :func:`mesh_product`'s pieces: a multiple of every BLAS kernel's tile height
(OpenBLAS's Haswell ``sgemm`` works on our frames 12 at a time; its AVX-512 kernels on any split)."""
TRACE_SHARE = 0.25
"""The manifold trace's cost in frames of the mesh product, per frame (measured on the default model; it only
balances :func:`meshes_and_trace`'s pieces, the results do not depend on it)."""


def mesh_product(model, positions: np.ndarray) -> np.ndarray:
    """``model.meshes(positions)`` [shape=(L, V, 3)], float32, on one BLAS thread, the same to the bit, with the
    product ``positions @ basis + mean`` split by frames over :func:`~vsynth.threads.parallel_map`'s threads.

    BLAS's kernels compute a tile of frames at a time, and how a frame's dot products are accumulated may
    depend on where it falls in its tile (with OpenBLAS's Haswell kernel the first 6 frames of every 12 are
    summed differently from the rest, and its multi-threaded product differs again).  Pieces that start at
    multiples of :data:`MESH_ROWS` keep every frame where it was.  That this holds for the BLAS in use is
    checked once per process on a probe (:func:`_row_split_exact`); where it does not, one product.
    """
    return _pieces(model, positions, None)[0]


def meshes_and_trace(model, positions: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`finite_meshes` and ``model.to_manifold(positions, velocities, fast=True)`` (the trace's manifold
    coordinates), the latter on one of the threads beside the pieces of the mesh product; and when each was done
    (``time.perf_counter()``: ``{"meshes": ..., "manifold": ...}``)."""
    def trace() -> np.ndarray:
        return model.to_manifold(positions, velocities, fast=True)

    with np.errstate(all="ignore"):
        meshes, manifold, done = _pieces(model, positions, trace)
    return finite_meshes(model, positions, meshes), manifold, done


def trace_and_check(model, positions: np.ndarray, velocities: np.ndarray) -> tuple:
    """As :func:`meshes_and_trace` without the mesh product: None for the meshes when finite ``positions`` surely
    give finite meshes (:func:`_bounded`, the common case), else the meshes, computed to check them; the trace;
    when each was done."""
    t = time.perf_counter()
    mesh_array = None
    if not (np.isfinite(positions).all() and _bounded(model, positions)):
        mesh_array = finite_meshes(model, positions)
    done = {"meshes": t if mesh_array is None else time.perf_counter()}
    with one_blas_thread():
        manifold = model.to_manifold(positions, velocities, fast=True)
    done["manifold"] = time.perf_counter()
    return mesh_array, manifold, done


def _pieces(model, positions: np.ndarray, beside) -> tuple[np.ndarray, object, dict]:
    """The mesh product in pieces of frames and ``beside()`` (when given) over the compute threads: the meshes,
    what ``beside`` returned and when each was done."""
    z = np.asarray(positions, np.float32)
    L = len(z)
    n = min(compute_threads(), L // MESH_ROWS)
    done: dict[str, float] = {}
    if n <= 1 or not _row_split_exact(model):
        with one_blas_thread():
            meshes = model.meshes(positions)
            done["meshes"] = time.perf_counter()
            other = None if beside is None else beside()
        done["manifold"] = time.perf_counter()
        return meshes, other, done
    pca = model.pca
    out = np.empty((L, pca.components_.shape[1]), np.result_type(z, pca.components_))
    # n pieces of equal work, counting the task beside as TRACE_SHARE of a frame each in the last piece's thread,
    # cut at the nearest multiples of MESH_ROWS; no piece shorter than MESH_ROWS (a single frame would be a
    # matrix-vector product)
    work = L * (1.0 + (TRACE_SHARE if beside is not None else 0.0)) / n
    cuts = sorted({int(round(work * i / MESH_ROWS)) * MESH_ROWS for i in range(1, n)})
    cuts = [c for c in cuts if MESH_ROWS <= c <= L - MESH_ROWS]
    spans = list(zip([0, *cuts], [*cuts, L]))
    # the task beside goes before the last piece: the thread that finishes it takes that piece
    tasks = spans[:-1] + ([None] if beside is not None else []) + spans[-1:]
    ends: list[float] = []

    def run(task):
        if task is None:
            value = beside()
            done["manifold"] = time.perf_counter()
            return value
        rows = slice(*task)
        pca.inverse_transform(z[rows], out=out[rows])
        ends.append(time.perf_counter())
        return None

    with one_blas_thread():
        results = parallel_map(run, tasks)
    done["meshes"] = max(ends)
    done.setdefault("manifold", done["meshes"])
    other = results[len(spans) - 1] if beside is not None else None
    return out.reshape(L, -1, 3), other, done


_SPLIT_EXACT: dict = {}


def _row_split_exact(model) -> bool:
    """Whether a product split at :data:`MESH_ROWS` gives the unsplit product's bits with this BLAS (checked once
    per process and basis width, on random coefficients of the model's basis, every piece's start offset)."""
    k, D = model.pca.components_.shape
    if (k, D) not in _SPLIT_EXACT:
        basis = model.pca.components_
        rng = np.random.default_rng(0)
        z = rng.normal(size=(3 * MESH_ROWS + 7, k)).astype(basis.dtype)
        with one_blas_thread():
            whole = z @ basis
            parts = np.concatenate([z[:MESH_ROWS] @ basis, z[MESH_ROWS:3 * MESH_ROWS] @ basis,
                                    z[3 * MESH_ROWS:] @ basis])
        _SPLIT_EXACT[(k, D)] = bool(np.array_equal(whole, parts))
    return _SPLIT_EXACT[(k, D)]


def _bounded(model, positions: np.ndarray) -> bool:
    """Whether finite ``positions`` give finite meshes without looking at them: every vertex coordinate is at
    most ``max|mean| + k max|z| max|basis|`` in magnitude, and that bound is far from float32's range (the
    common case; a full check of the meshes otherwise)."""
    c = model.__dict__.setdefault("_synthesis_cache", {})
    if "basis_bound" not in c:
        c["basis_bound"] = basis_extent(model.pca.components_, model.pca.mean_)
    return bool(vertex_bound(positions, c["basis_bound"]) < 1e30)


def synthesise(model, audio, sr, segments, *, config: SynthesisConfig | None = None, forced=None, truth=None,
               meta=None, progress=None, cancelled=None, **params) -> Result:
    """Run :func:`synthesis_job` to completion.  ``**params`` override :class:`SynthesisConfig` fields."""
    config = config or SynthesisConfig()
    if params:
        config = replace(config, **params)
    return run(synthesis_job(model, audio, sr, segments, config=config, forced=forced, truth=truth, meta=meta),
               progress, cancelled)


def resynthesis_job(model, result: Result, *, segment: int, unit: int):
    """Re-synthesise ``result`` with ``unit`` forced for target ``segment`` (earlier forcings kept)."""
    if not 0 <= segment < len(result.trace.selections):
        raise ParameterError(f"segment={segment} is outside 0-{len(result.trace.selections) - 1}")
    cfg = SynthesisConfig.from_dict(result.meta.get("config", {}))
    forced = {int(k): int(v) for k, v in result.meta.get("forced", {}).items()}
    forced[int(segment)] = int(unit)
    meta = {k: v for k, v in result.meta.items() if k not in ("config", "forced", "model", "model_fingerprint")}
    return (yield from synthesis_job(model, result.audio, result.sr, result.segments, config=cfg, forced=forced,
                                     truth=result.truth, meta=meta))


def resynthesise(model, result: Result, *, segment: int, unit: int) -> Result:
    return run(resynthesis_job(model, result, segment=segment, unit=unit))


def file_job(model, audio, sr: int | None = None, *, segments: Segments | None = None, labels=None,
             text: str | None = None, config: SynthesisConfig | None = None, alphabet: str = "auto",
             phone_map=None, truth=None, meta: dict | None = None, meshes: bool = True):
    """Audio (a path, or samples with ``sr``) and its phones from one source (see
    :func:`~vsynth.synthesis.phones.phones_job`) -> a :class:`Result` (a job; ``meshes``: see
    :func:`synthesis_job`)."""
    meta = dict(meta or {})
    if sr is None:
        meta.setdefault("audio", str(audio))
        audio, sr = load_audio(audio, min_duration=0.1)
    choice = yield from phones_job(audio, sr, segments=segments, labels=labels, text=text, alphabet=alphabet,
                                   phone_map=phone_map)
    if text:
        meta.setdefault("text", text)
    return (yield from synthesis_job(model, audio, sr, choice, config=config, truth=truth, meta=meta,
                                     meshes=meshes))


def synthesise_file(model, audio_path, *, phones=None, text=None, config: SynthesisConfig | None = None,
                    alphabet: str = "auto", phone_map=None) -> Result:
    """Synthesise from files: audio plus a label file (``phones``) or a transcript (``text``).

    Without either, phones are recognised from the audio (pocketsphinx all-phone decoding).
    """
    return run(file_job(model, audio_path, labels=phones, text=text, config=config, alphabet=alphabet,
                        phone_map=phone_map))
