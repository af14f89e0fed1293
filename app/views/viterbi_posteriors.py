"""What the Viterbi debugger's lower heatmap shows: S^D (accumulated, log10) or the state posteriors.

Where MLPG follows the state posteriors (``SynthesisConfig.posterior_temperature``), ``trace.posteriors``
[shape=(L, N)] holds each frame's posterior over the states, the ones MLPG blends.  Shown in place of S^D, on
the same rows and time axis as S^d, on a *linear* 0-1 scale (0 the colour map's first colour, 1 its last; no
``inf``), so a frame where MLPG blends two states shows two mid-coloured cells and a certain one a single
bright cell on the magenta path.  A trace without them (the best path alone, live mode, older results) leaves
the choice disabled, saying why.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QComboBox

__all__ = ["LOWER_MODES", "MIN_WIDTH", "NO_POSTERIORS", "POSTERIOR_TITLE", "SHOWN_ABOVE", "lower_box",
           "posterior_image", "posterior_summary", "posteriors_of", "set_available"]

LOWER_MODES = {"SD": "S^D accumulated", "posteriors": "state posteriors"}
POSTERIOR_TITLE = "state posteriors  (the states MLPG blends, 0-1)"
SHOWN_ABOVE = 0.1  # the info line counts the states above this posterior per frame
_TIP = ("What the lower heatmap shows: S^D, the accumulated distance (log10), or each frame's state "
        "posteriors, the states MLPG blends (linear, 0-1)")
NO_POSTERIORS = ("This result has no state posteriors: MLPG followed the best path alone "
                 "(posterior_temperature 0, --paper, a live run or an older result)")
MIN_WIDTH = 60  # px (a few characters and the arrow: the least, in a narrow panel)
_TOP = 253  # the last finite colour of app.views.viterbi_rows.heatmap_lut (254 is inf's)


def lower_box() -> QComboBox:
    """The choice of the lower heatmap (S^D first)."""
    box = QComboBox()
    for key, label in LOWER_MODES.items():
        box.addItem(label, key)
    box.setSizeAdjustPolicy(QComboBox.AdjustToContents)
    box.setMinimumWidth(MIN_WIDTH)  # a narrow panel elides its text rather than widen the panel's minimum
    box.setToolTip(_TIP)
    return box


def posteriors_of(trace) -> np.ndarray | None:
    """``trace.posteriors`` [shape=(L, N)] when it has them and they match its S^d, else None."""
    P = getattr(trace, "posteriors", None)
    if P is None:
        return None
    P = np.asarray(P)
    return P if P.shape == np.shape(trace.Sd) else None


def set_available(box: QComboBox, available: bool) -> None:
    """Enable the choice when the trace has posteriors; else disable it, back on S^D, with the reason."""
    box.setEnabled(available)
    box.setToolTip(_TIP if available else NO_POSTERIORS)
    if not available and box.currentData() != "SD":
        box.blockSignals(True)
        box.setCurrentIndex(box.findData("SD"))
        box.blockSignals(False)


def posterior_image(P: np.ndarray) -> np.ndarray:
    """uint8 colour indices of posteriors ``P`` on the linear 0-1 scale (0 -> 0, 1 -> 253)."""
    return np.round(np.clip(np.asarray(P, np.float64), 0.0, 1.0) * _TOP).astype(np.uint8)


def posterior_summary(P: np.ndarray, rows: np.ndarray) -> tuple[str, str]:
    """The info line's words on the posteriors ``P`` [L, N] with ``rows`` shown: a few, and the rest (its tooltip)."""
    P = np.asarray(P, np.float64)
    blend = float((P > SHOWN_ABOVE).sum(axis=1).mean()) if len(P) else 0.0
    share = 100 * float(P[:, rows].sum()) / max(float(P.sum()), 1e-12)
    return (f"{blend:.1f} states > {SHOWN_ABOVE:g} a frame",
            f"the posteriors: on average {blend:.1f} states above {SHOWN_ABOVE:g} per frame; {share:.0f} % of their "
            "mass in the rows shown")
