"""A shared check of what a viewer sees first: lips shut at p, b, m and open on open vowels."""

from __future__ import annotations

import numpy as np

OPEN_VOWELS = ("aa", "ae", "ah", "ay", "aw")


def gaps_by_class(gap: np.ndarray, segments, *, fps: float) -> tuple[list, list, list]:
    """Lip gaps [mm] at the centres of the bilabial, open-vowel and other (non-silent) segments."""
    closed, open_gap, other = [], [], []
    for a, b, lab in segments:
        c = min(int(round((a + b) / 2 * fps)), len(gap) - 1)
        if lab in ("p", "b", "m"):
            closed.append(gap[c])
        elif lab in OPEN_VOWELS:
            open_gap.append(gap[c])
        elif lab != "sil":
            other.append(gap[c])
    return closed, open_gap, other


def assert_opens_and_closes(closed, open_gap, other) -> None:
    """Lips come close together at bilabials (relative to open vowels and to other phones) and open
    widest on open vowels."""
    assert len(closed) >= 5 and len(open_gap) >= 3
    assert np.median(closed) < 0.4 * np.median(open_gap)
    assert np.median(closed) < 0.6 * np.median(other)
    assert np.median(open_gap) > np.median(other)
