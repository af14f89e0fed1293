"""What differs between two syntheses of one utterance, and what a unit's ranking cost is made of.

:func:`result_change` compares a result with its re-synthesis (a unit swap): the frames whose state
path changed, how far the faces moved, the segments whose units changed, and -- when nothing changed
-- why.  :func:`cost_breakdown` splits the ranking cost of every candidate of a target phone into the
parts :func:`vsynth.synthesis.stages.rank_units` adds up (the DTW cost, the median it is divided by
and the phonetic-context cost), so a table and a caption show one cost definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CostBreakdown", "ResultChange", "cost_breakdown", "result_change"]


@dataclass(frozen=True)
class ResultChange:
    """How ``after`` differs from ``before`` (see :func:`result_change`).

    Attributes
    ----------
    path_changed : np.ndarray [shape=(L,)], bool
        Frames whose state differs (over the common length).
    max_move_mm, mean_move_mm : float
        Largest and mean vertex displacement between the two syntheses (mm, over all frames).
    segments : list of int
        Target phones whose used units differ.
    swaps : dict of int to int
        ``{segment: unit}`` forced in ``after`` and not (or not so) in ``before``.
    reason : str
        Why nothing changed, or why the faces moved while the state path did not (MLPG on the state
        posteriors); '' otherwise.
    """

    path_changed: np.ndarray
    max_move_mm: float
    mean_move_mm: float
    segments: list = field(default_factory=list)
    swaps: dict = field(default_factory=dict)
    reason: str = ""

    @property
    def frames_changed(self) -> int:
        return int(self.path_changed.sum())

    @property
    def identical(self) -> bool:
        return self.frames_changed == 0 and self.max_move_mm == 0.0

    def runs(self) -> list[tuple[int, int]]:
        """``[start, stop)`` frame runs of the changed path."""
        d = np.diff(np.concatenate([[0], self.path_changed.astype(np.int8), [0]]))
        return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _forced(result) -> dict[int, int]:
    return {int(k): int(v) for k, v in (result.meta.get("forced") or {}).items()}


def _same_path(after, k: int, u: int) -> str:
    sel = after.trace.selections[k]
    return (f"the state path is identical at every frame: during phone {k} ({sel.phone}, frames {sel.start}-"
            f"{sel.stop}) the states the path takes are reachable from unit {u}'s frames or from the neighbouring "
            "phones' units")


def result_change(before, after) -> ResultChange:
    """Compare two results of the same utterance (e.g. a result and its unit-swap re-synthesis)."""
    pa, pb = np.asarray(before.trace.state_path), np.asarray(after.trace.state_path)
    n = min(len(pa), len(pb))
    changed = pa[:n] != pb[:n]
    L = min(len(before.meshes), len(after.meshes))
    move = np.linalg.norm(np.asarray(before.meshes[:L], np.float32) - np.asarray(after.meshes[:L], np.float32),
                          axis=2) if L else np.zeros((0, 0))
    segments = [k for k, (a, b) in enumerate(zip(before.trace.selections, after.trace.selections))
                if set(np.asarray(a.used).tolist()) != set(np.asarray(b.used).tolist())]
    fb, fa = _forced(before), _forced(after)
    swaps = {k: u for k, u in fa.items() if fb.get(k) != u}
    max_move = float(move.max()) if move.size else 0.0
    reason = ""
    if not changed.any() and max_move == 0.0:
        if swaps and not segments:
            k, u = next(iter(swaps.items()))
            reason = f"unit {u} was already the only unit used for phone {k}"
        elif swaps:
            reason = _same_path(after, *next(iter(swaps.items()))) + ", so the path, and the faces, stay the same"
        else:
            reason = "the two results have the same units and the same state path"
    elif not changed.any() and swaps and segments:
        temperature = float((after.meta.get("config") or {}).get("posterior_temperature", 0.0))
        if temperature > 0:
            reason = (_same_path(after, *next(iter(swaps.items()))) + "; the faces moved because MLPG follows "
                      f"the state posteriors around the path (posterior_temperature {temperature:g}), and the new "
                      "unit's frames changed them")
    return ResultChange(changed, max_move, float(move.mean()) if move.size else 0.0, segments, swaps, reason)


@dataclass(frozen=True)
class CostBreakdown:
    """The ranking cost of every candidate of one target phone, in ranking order.

    ``total = dtw / median + context`` when the context cost is on, ``total = dtw`` otherwise
    (``selection='duration'``: ``total`` is the length difference in frames and ``dtw`` is None).
    """

    candidates: np.ndarray
    total: np.ndarray
    dtw: np.ndarray | None
    median: float | None
    context: np.ndarray

    def rank_of(self, unit: int) -> int:
        """0-based rank of ``unit`` (-1: not a candidate)."""
        hit = np.flatnonzero(self.candidates == unit)
        return int(hit[0]) if len(hit) else -1


def cost_breakdown(model, result, segment: int) -> CostBreakdown:
    """Split the ranking costs of ``result``'s target phone ``segment`` into their parts."""
    from vsynth.stages.ranking import dtw_costs

    sel = result.trace.selections[segment]
    cand, total = np.asarray(sel.candidates, np.int64), np.asarray(sel.costs, np.float64)
    cfg = result.meta.get("config") or {}
    if cfg.get("selection", "dtw") != "dtw" or not len(cand):
        return CostBreakdown(cand, total, None, None, np.zeros(len(cand)))
    x = np.asarray(result.trace.mfcc[sel.start:sel.stop], np.float64)
    units = model.units
    dtw = dtw_costs(x, np.asarray(model.mfcc, np.float64), units.start[cand], units.stop[cand])
    if float(cfg.get("context_weight", 0.0)) > 0:
        median = max(float(np.median(dtw)), 1e-12)
        return CostBreakdown(cand, total, dtw, median, total - dtw / median)
    return CostBreakdown(cand, total, dtw, None, np.zeros(len(cand)))
