"""A live run as a :class:`~vsynth.synthesis.result.Result` (:func:`live_result`), so the studio can play it
back and its Viterbi debugger can show the state distances, the path and where work was shed."""

from __future__ import annotations

import numpy as np

from vsynth.errors import VSynthError
from vsynth.synthesis.result import Result, Trace

__all__ = ["live_result"]


def live_result(synth, *, meta: dict | None = None) -> Result:
    """The frames ``synth`` (a :class:`~vsynth.live.synthesiser.LiveSynthesiser` made with ``keep_trace``)
    decided, with their trace: ``Sd``/``SD`` rows as the fixed-lag search saw them, the state path, the
    trajectory, the contact kinds, each frame's shed level (``trace.shed``) and, when live mode blended them, its
    fixed-lag state posteriors (``trace.posteriors``); no unit selections (live mode chooses each frame's units by
    phonetic context, :func:`vsynth.synthesis.stages.context_examples`, not by a ranking of the whole phone)."""
    model, L = synth.model, synth.n_frames
    if L == 0:
        raise VSynthError("the live run decided no frames yet")
    if not synth.keep_trace or len(synth.SD_rows) < L:
        raise VSynthError("the live synthesiser kept no trace (keep_trace=False)")
    positions = synth.positions[:L]
    velocities = np.zeros_like(positions)
    velocities[1:] = positions[1:] - positions[:-1]
    if L > 1:
        velocities[0] = velocities[1]
    feats = synth.features[:L]
    trace = Trace(selections=[], Sd=np.stack(synth.Sd_rows[:L]).astype(np.float32),
                  SD=np.stack(synth.SD_rows[:L]).astype(np.float32), state_path=np.asarray(synth.states, np.int64),
                  repairs=[], positions=positions, velocities=velocities,
                  manifold=model.to_manifold(positions, velocities, fast=True), mfcc=np.asarray(feats, np.float32),
                  timings=dict(synth.timings), contact=synth.contact[:L],
                  shed=np.asarray(synth.frame_shed[:L], np.int8),
                  posteriors=np.stack(synth.posterior_rows[:L]) if synth.posterior_rows else None)
    segments = _clipped(synth.phones.known(synth.received_s), L / synth.fps)
    n = int(round(L / synth.fps * synth.sr))
    audio = np.asarray(synth.audio[:n], np.float32)
    return Result(meshes=model.meshes(positions), faces=np.asarray(model.faces), fps=synth.fps, audio=audio,
                  sr=synth.sr, segments=segments, trace=trace, basis_mean=model.pca.mean_, basis=model.pca.components_,
                  meta={"live": True, "shed": synth.shed_counts, "model": model.meta.get("path"), **(meta or {})})


def _clipped(seg, end_s: float):
    """``seg`` cut to ``[0, end_s]`` (a recogniser's first phone can start in its lead-in pad), gaps = sil."""
    from vsynth.io.labels import Segments

    rows = [(max(float(a), 0.0), min(float(b), end_s), lab) for a, b, lab in zip(seg.starts, seg.ends, seg.labels)]
    rows = [r for r in rows if r[1] - r[0] > 1e-6]
    out = Segments([r[0] for r in rows], [r[1] for r in rows], tuple(r[2] for r in rows))
    return out.fill_gaps(start=0.0, end=end_s)
