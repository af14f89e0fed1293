"""The phones a live synthesiser knows so far (:class:`PhoneStream`)."""

from __future__ import annotations

import numpy as np

from vsynth.io.labels import Segments

__all__ = ["PhoneStream", "unit_contexts"]


class PhoneStream:
    """Phone labels known so far: ``segments`` revealed up to the audio received (plus ``lead_s``).

    The segments are held as one tuple that is replaced whole (:meth:`replace`, :meth:`extend`), so a
    recogniser on another thread can update them while the synthesiser reads.

    Parameters
    ----------
    segments : Segments, optional
        The whole utterance's phones (a label file, or a test's oracle).  Later segments can be
        appended with :meth:`extend` (a live aligner or recogniser).
    lead_s : float
        How far past the received audio a label is already known (0: only phones that have begun).
    """

    def __init__(self, segments: Segments | None = None, *, lead_s: float = 0.0):
        self._segs: tuple[tuple, tuple, tuple] = ((), (), ())
        if segments is not None:
            self.replace(segments)
        self.lead_s = float(lead_s)

    @property
    def starts(self) -> tuple:
        return self._segs[0]

    @property
    def ends(self) -> tuple:
        return self._segs[1]

    @property
    def labels(self) -> tuple:
        return self._segs[2]

    def replace(self, segments: Segments) -> None:
        """Make ``segments`` the phones known (all of them, in one step)."""
        self._segs = (tuple(float(x) for x in segments.starts), tuple(float(x) for x in segments.ends),
                      tuple(str(x) for x in segments.labels))

    def extend(self, segments: Segments) -> None:
        """Append (or replace from their start on) phone segments."""
        if not len(segments):
            return
        t0 = float(segments.starts[0])
        starts, ends, labels = self._segs
        keep = [i for i, s in enumerate(starts) if s < t0]
        self.replace(Segments([starts[i] for i in keep] + [float(x) for x in segments.starts],
                              [ends[i] for i in keep] + [float(x) for x in segments.ends],
                              tuple(labels[i] for i in keep) + tuple(str(x) for x in segments.labels)))

    def known(self, received_s: float, *, since: float = -np.inf) -> Segments:
        """The segments already known when ``received_s`` of audio arrived (ending after ``since``)."""
        starts, ends, labels = self._segs
        keep = [i for i, (a, b) in enumerate(zip(starts, ends)) if a <= received_s + self.lead_s and b > since]
        return Segments([starts[i] for i in keep], [ends[i] for i in keep], tuple(labels[i] for i in keep))

    def label_at(self, t: float, received_s: float) -> str:
        """The phone at time ``t`` seconds if already known when ``received_s`` of audio arrived."""
        starts, ends, labels = self._segs
        if not starts or t > received_s + self.lead_s:
            return "sil"
        i = int(np.searchsorted(ends, t, side="right"))
        if i >= len(starts) or starts[i] > t:
            return "sil"
        return labels[i]


def unit_contexts(phones, a: int, b: int, labels, *, fps: float, horizons) -> list:
    """What each frame of ``[a, b)`` (its phone ``labels[i]``) ranks its phone's units by in live mode
    (:func:`vsynth.synthesis.stages.context_examples`): ``(phone, left, right, frames)`` of its segment among those
    ``phones`` knew when ``horizons[i]`` seconds of audio had arrived (``right`` None until the next segment is
    known; ``sil`` for a neighbour across a gap), or the label itself where no known segment holds the frame or it
    is a silence (every unit of the phone).  A frame's horizon is what its row waited for, not what a push happened
    to bring, so the examples do not depend on the chunking."""
    out, known = [], {}
    for i, lab, h in zip(range(a, b), labels, horizons):
        if h not in known:
            seg = phones.known(h, since=a / fps - 1.0)
            known[h] = (np.asarray(seg.starts, np.float64), np.asarray(seg.ends, np.float64), list(seg.labels))
        starts, ends, names = known[h]
        t = (i + 0.5) / fps
        j = int(np.searchsorted(ends, t, side="right"))
        if j >= len(names) or starts[j] > t or names[j] != lab or lab == "sil":
            out.append(lab)
            continue
        left = names[j - 1] if j > 0 and abs(ends[j - 1] - starts[j]) < 1e-6 else "sil"
        right = (names[j + 1] if abs(starts[j + 1] - ends[j]) < 1e-6 else "sil") if j + 1 < len(names) else None
        out.append((lab, left, right, int(round((ends[j] - starts[j]) * fps))))
    return out
