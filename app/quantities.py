"""Numbers the views show about an utterance, computed once (Qt-free, so a worker can do it).

Per-frame tracks for the timeline (mean vertex error against the truth, lip aperture of the
recording and of the synthesis) and the per-result scores for the Summary (LVE, MVE, velocity
RMSE, closure), all from :mod:`vsynth.evaluation.metrics` so the app's numbers are the
evaluation's numbers.
"""

from __future__ import annotations

import numpy as np

from vsynth.evaluation.metrics import opening, score

__all__ = ["aperture_mm", "error_scale_mm", "frame_error_mm", "result_scores", "scores_line", "swap_report"]


def frame_error_mm(real, synth) -> np.ndarray | None:
    """Mean vertex distance per frame [shape=(L,)], float32 (None without both)."""
    if real is None or synth is None:
        return None
    d = np.asarray(real, np.float32) - np.asarray(synth, np.float32)
    return np.sqrt(np.einsum("tvi,tvi->tv", d, d)).mean(axis=1).astype(np.float32)


def aperture_mm(frames, regions: dict | None) -> np.ndarray | None:
    """Lip aperture per frame (vertical gap of the mid-lip landmarks, mm); None without landmarks."""
    if frames is None or not regions:
        return None
    up, lo = regions.get("landmark_upper_lip"), regions.get("landmark_lower_lip")
    if up is None or lo is None or not np.size(up) or not np.size(lo):
        return None
    a, b = int(np.ravel(up)[0]), int(np.ravel(lo)[0])
    return opening(np.asarray(frames)[:, [a, b]], 0, 1, vertical=True).astype(np.float32)


def error_scale_mm(real, synth) -> float:
    """A round colour-scale maximum (mm) for the per-vertex error of ``synth`` against ``real``:
    the 98th percentile over a dozen frames, rounded up to 0.5 mm."""
    if real is None or synth is None:
        return 3.0
    n = len(real)
    idx = np.linspace(0, n - 1, min(n, 12)).astype(int)
    d = np.linalg.norm(np.asarray(real[idx], np.float32) - np.asarray(synth[idx], np.float32), axis=2)
    return float(max(np.ceil(np.percentile(d, 98) * 2) / 2, 0.5))


def result_scores(result, regions: dict | None) -> dict | None:
    """The evaluation metrics of ``result`` against its truth (None without a truth)."""
    if result is None or result.truth is None:
        return None
    return score(result.meshes, result.truth, regions=regions or {}, fps=result.fps, segments=result.segments)


def scores_line(sc: dict | None) -> str:
    """One line: ``LVE 1.23 mm², MVE 0.45 mm, velocity RMSE 12.3 mm/s, closure 80 %``."""
    if sc is None:
        return "no ground truth: no error numbers"

    def f(key, fmt):
        v = sc.get(key, np.nan)
        return "n/a" if v is None or not np.isfinite(v) else fmt.format(v)

    return (f"LVE {f('lve_mm2', '{:.2f}')} mm², MVE {f('mve_mm', '{:.2f}')} mm, "
            f"velocity RMSE {f('vel_rmse_mm_s', '{:.1f}')} mm/s, closure {f('closure_rate', '{:.0%}')}")


def _lve(sc) -> float | None:
    v = None if sc is None else sc.get("lve_mm2")
    return None if v is None or not np.isfinite(v) else float(v)


def swap_report(change, *, fps: float, segment: int, unit: int, phone: str, rank: int, n_candidates: int,
                before_scores=None, after_scores=None) -> str:
    """What a unit swap changed, for people: the frames whose state path changed, how far the faces
    moved, the LVE before and after -- or, when nothing changed, why (``change`` is a
    :class:`vsynth.synthesis.compare.ResultChange`)."""
    head = f"Unit {unit} (rank {rank} of {n_candidates}) forced for phone {segment} ({phone}): "
    a, b = _lve(before_scores), _lve(after_scores)
    if change.identical:
        lve = f" LVE {a:.2f} mm² in both." if a is not None else ""
        return head + f"nothing changed. Why: {change.reason}.{lve}"
    runs = change.runs()
    spans = ", ".join(f"{s / fps:.2f}-{e / fps:.2f} s" for s, e in runs[:4]) + (", …" if len(runs) > 4 else "")
    n = len(change.path_changed)
    text = head + (f"the state path changed at {change.frames_changed} of {n} frames ({spans}); "
                   if change.frames_changed else "the state path is the same; ")
    text += f"the faces moved by up to {change.max_move_mm:.2f} mm (mean {change.mean_move_mm:.3f} mm)"
    if change.reason:
        text += f". Why: {change.reason}"
    if a is not None and b is not None:
        text += f"; LVE {a:.2f} → {b:.2f} mm² ({b - a:+.2f})"
    return text + ". A (before) and B (after) are side by side: Ctrl+B toggles."
