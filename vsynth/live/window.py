"""Live mode's feature window cut short (``LiveSynthesiser(window_lookahead=k)``).

The state distances of frame ``t`` compare the Gaussian window of frames ``t - 2 .. t + 2``
(:func:`vsynth.stages.viterbi.windowed`) with the corpus's example windows, so a frame waits for two
frames of audio after it.  With a look-ahead ``k`` below the window's half, the window's frames after
``t + k`` are left out of the target *and* of the examples, and the rest is scaled to the full window's
weight (the sum of the squared weights), so frame ``t`` waits ``k`` frames; the distances then differ
from the offline ones.
"""

from __future__ import annotations

import numpy as np

from vsynth.errors import ParameterError
from vsynth.stages.viterbi import gaussian_window

__all__ = ["WindowCut"]


class WindowCut:
    """The columns of windowed features [shape=(n, window * d)] a look-ahead of ``lookahead`` frames keeps
    (None: the window's half, every column), renormalised; calling it cuts an array."""

    def __init__(self, config, lookahead: int | None, n_features: int):
        half = config.window // 2
        lookahead = half if lookahead is None else lookahead
        if not 0 <= lookahead <= half:
            raise ParameterError(f"window_lookahead={lookahead} is outside the allowed range 0-{half} "
                                 f"(the half of the {config.window}-frame window)")
        self.ahead, self.cols, self.scale = int(lookahead), None, 1.0
        if self.ahead < half:
            alpha = gaussian_window(config.window, config.window_sigma).astype(np.float64)
            kept = half + 1 + self.ahead  # window blocks t - half .. t + ahead
            self.scale = float(np.sqrt((alpha ** 2).sum() / (alpha[:kept] ** 2).sum()))
            self.cols = kept * int(n_features)

    def __call__(self, W: np.ndarray) -> np.ndarray:
        if self.cols is None:
            return W
        return np.ascontiguousarray(W[:, :self.cols]) * np.float32(self.scale)
