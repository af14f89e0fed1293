"""The Viterbi debugger's rows: which states are rows and in which order, the heatmaps' colours, and
the state-id axis that labels as many rows as fit (no Qt widgets; pyqtgraph for the axis and the
colour map)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

__all__ = ["INF_COLOUR", "RowAxis", "heatmap_lut", "log_image", "near_rows", "path_order"]

INF_COLOUR = (58, 62, 70, 255)  # darker than any finite colour's surround: the finite cells stand out
_LABEL_PX = 12  # the least height a row label needs
_LEVELS = 254


def heatmap_lut() -> np.ndarray:
    """254 viridis colours for finite values + the ``inf`` colour at index 254."""
    lut = pg.colormap.get("viridis").getLookupTable(0.0, 1.0, _LEVELS, alpha=True)
    return np.vstack([lut, np.array([INF_COLOUR], np.uint8)]).astype(np.uint8)


def _nearest(Sd: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    S = np.where(np.isfinite(Sd), Sd, np.inf)
    best = np.argsort(S, axis=1, kind="stable")[:, :k]
    return best, np.take_along_axis(np.isfinite(S), best, axis=1)


def near_rows(Sd: np.ndarray, path: np.ndarray, *, k: int = 3) -> np.ndarray:
    """States on ``path`` plus, per frame, the ``k`` with the smallest finite S^d (sorted ids)."""
    best, ok = _nearest(Sd, k)
    return np.union1d(np.asarray(path, np.int64), best[ok])


def path_order(Sd: np.ndarray, path: np.ndarray, rows: np.ndarray, *, k: int = 3) -> np.ndarray:
    """``rows`` ordered by the first frame each state is on ``path`` (a state off the path: the first
    frame it is among the ``k`` nearest; ties: on the path first, then by id), so the path runs down
    a diagonal."""
    L, N = Sd.shape
    first = np.full(N, L, np.int64)
    on_path = np.full(N, L, np.int64)
    path = np.asarray(path, np.int64)
    np.minimum.at(on_path, path, np.arange(len(path)))
    best, ok = _nearest(Sd, k)
    frames = np.broadcast_to(np.arange(L)[:, None], best.shape)
    np.minimum.at(first, best[ok], frames[ok])
    first = np.where(on_path < L, on_path, first)
    rows = np.asarray(rows, np.int64)
    return rows[np.lexsort((rows, on_path[rows] != first[rows], first[rows]))]


def log_image(S: np.ndarray) -> tuple[np.ndarray, float, float]:
    """uint8 index image of ``S`` on a log10 scale (``inf`` -> 254) and its (lo, hi) in log10 units."""
    S = np.asarray(S, np.float64)
    fin = np.isfinite(S) & (S > 0)
    out = np.full(S.shape, _LEVELS, np.uint8)
    if not fin.any():
        return out, 0.0, 1.0
    v = np.log10(S[fin])
    lo, hi = float(v.min()), float(v.max())
    hi = hi if hi > lo else lo + 1.0
    out[fin] = np.clip(np.round((v - lo) / (hi - lo) * (_LEVELS - 1)), 0, _LEVELS - 1).astype(np.uint8)
    out[np.isfinite(S) & (S <= 0)] = 0
    return out, lo, hi


class RowAxis(pg.AxisItem):
    """The state-id axis: as many row labels as fit (every row while the view follows the path), never
    piled up."""

    def __init__(self):
        super().__init__("left")
        self.names: list[str] = []
        self.setWidth(34)
        self.setStyle(tickFont=pg.QtGui.QFont("", 8), tickTextOffset=2, autoExpandTextSpace=False)

    def row_step(self, lo: float, hi: float, size: float) -> int:
        """Every how many rows a label goes, for the rows ``lo``..``hi`` over ``size`` pixels."""
        px = size / max(hi - lo, 1e-9)
        return max(1, int(np.ceil(_LABEL_PX / max(px, 1e-9))))

    def tickValues(self, minVal, maxVal, size):  # noqa: N802, N803 - pyqtgraph's names
        n = len(self.names)
        if not n or size <= 0:
            return []
        step = self.row_step(minVal, maxVal, size)
        first = max(0, int(np.ceil(minVal)))
        first += (-first) % step
        last = min(n - 1, int(np.floor(maxVal)))
        return [(float(step), [float(v) for v in range(first, last + 1, step)])]

    def tickStrings(self, values, scale, spacing):  # noqa: N802 - pyqtgraph's name
        return [self.names[int(round(v))] if 0 <= int(round(v)) < len(self.names) else "" for v in values]

    def labels_shown(self) -> list[str]:
        """The row labels the axis shows now (what a user reads)."""
        vb = self.linkedView()
        if vb is None:
            return []
        lo, hi = vb.viewRange()[1]
        ticks = self.tickValues(lo, hi, vb.height())
        return self.tickStrings(ticks[0][1], 1.0, 1.0) if ticks else []
