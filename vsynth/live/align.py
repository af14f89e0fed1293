"""Align a typed transcript to streaming audio (live mode's phones when the user types the sentence).

Beyond the paper (which takes phone labels as given).  The transcript's phones (eSpeak NG through
:func:`vsynth.speech.align.text_phones`, or a phone list) are aligned to the incoming feature frames by a
left-to-right Viterbi over the phone sequence, extended frame by frame:

* **Acoustic templates.**  One diagonal Gaussian per phone over the model's own corpus features
  (``model.mfcc`` rows grouped by ``model.frame_phone``), computed once per model and cached on it.
  The frames pushed are live mode's causal features (:class:`vsynth.live.LiveSynthesiser`), which
  are in the same normalised space.  Phones the corpus lacks use :func:`vsynth.phones.fallback_phone`.
* **Topology.**  ``sil`` + the phones + ``sil``; every phone has ``min_frames`` chained sub-states
  (a minimum duration), the last one loops; the leading and trailing silence and a short pause
  between words are optional (skip transitions).
* **Prefix alignment.**  After each frame the best partial path (the best state at that frame,
  backtracked) gives the segments so far.  A segment is *committed* once the best partial path has
  left it at least ``stable_frames`` frames ago; the Viterbi then restarts at the frame after it,
  from the next phone, so committed segments never change.  Everything is decided per frame, so
  the result does not depend on how the features were chunked.

Limits: a speaker who departs from the transcript (skips, repeats or adds words) is forced
through it anyway; no transition or duration probabilities beyond the minimum duration; the
Gaussians are speaker-specific (the model's corpus voice).
"""

from __future__ import annotations

import numpy as np

from vsynth.errors import LabelError, ParameterError
from vsynth.io.labels import Segments
from vsynth.live.stream import PhoneStream
from vsynth.phones import fallback_phone
from vsynth.speech.align import text_phones

__all__ = ["BEAM_ARTICULATORY", "BEAM_PER_DIM", "VAR_FLOOR", "VAR_FLOOR_MFCC", "AlignedPhoneStream",
           "TranscriptAligner", "aligned_phone_stream", "phone_templates", "transcript_phones"]

VAR_FLOOR = 0.1
"""The floor of the phone templates' variances for the articulatory front end's features, a fraction of each
feature's corpus-wide variance (the model's features are normalised to unit variance; MFCC models keep
:data:`VAR_FLOOR_MFCC`).  Chosen on validation data (``scripts/choose_beam.py --small 24
--floors ...``: the 66 validation takes of ``docs/benchmarks.md``'s split, with the whole-corpus model and a model
of 24 training sentences; ``docs/evaluation.md``, "The front end retrained on generator 4"): with 1e-3, used
before, 13 % of the generator-4 network's template variances sat on the floor (its posteriors are sharp), a frame's
cost spread across the templates doubled, and the 24-sentence model lost the last phones of 3 of 66 takes (the
generator-3 network: 5) at the beam of 300; 0.03 and above align all 66 with both models, and 0.1 places the phone
starts best (95th percentile 6 / 7 frames against 8 / 27 with 1e-3) with the commits trailing least among the
floors that do (14 frames median)."""
VAR_FLOOR_MFCC = 1e-3
"""The templates' variance floor for MFCC models (as before; not re-chosen)."""


BEAM_PER_DIM = 80.0 / 13
"""The transcript aligner's default beam per feature dimension for MFCC models (tuned on the paper's 13)."""

BEAM_ARTICULATORY = 300.0
"""The transcript aligner's default beam for the articulatory front end's features.  Chosen on validation
data (the default speaker's training texts split by text, 22 held back, each from its own take, ``flite:awb``
and ``festival:ked``; ``docs/benchmarks.md``, "Issue 26 on 2026-12-24 afternoon"): the smallest beam tried that
aligned the whole transcript of all 66 takes with the one-frame front end (200: 2 lost their last phones; the
80 / 13 per dimension used before, 117 for 19 features: 4, and 6 of 66 with the three-frame front end).  On a model
of 24 sentences a larger beam did not help (the first generator-4 network at 400 / 600 / 1000: 8 / 9 / 6 of 66 takes
lost phones, the default one 4 / 1 / 1); the templates' :data:`VAR_FLOOR` did."""


def phone_templates(model, *, var_floor: float = VAR_FLOOR) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Per-phone diagonal Gaussians of the model's corpus features: ``(phones, means, variances)``, the
    variances floored at ``var_floor`` (cached on the model)."""
    c = model.__dict__.setdefault("_live_align_cache", {})
    if "templates" not in c:
        X = np.asarray(model.mfcc, np.float64)
        lab = np.asarray(model.frame_phone).astype(str)
        phones = sorted(set(lab.tolist()) - {""})
        mu = np.stack([X[lab == p].mean(0) for p in phones])
        var = np.stack([X[lab == p].var(0) if (lab == p).sum() > 1 else X.var(0) for p in phones])
        c["templates"] = (phones, mu, var)
    phones, mu, var = c["templates"]
    return phones, mu, np.maximum(var, float(var_floor))


def transcript_phones(text: str, *, voice: str | None = None) -> list[list[str]]:
    """Words of ``text`` as lists of project phones (eSpeak NG)."""
    return [list(ph) for _, ph in text_phones(text, voice=voice)]


class TranscriptAligner:
    """Incremental alignment of a known phone sequence (see module doc).

    Parameters
    ----------
    model : Model
    phones : str or sequence
        A transcript (text, through eSpeak NG), a list of phones, or a list of words (lists of
        phones); a pause is optional between words.  ``sil`` entries in a flat phone list are optional.
    fps : float
        Frame rate of the pushed features (the model's).
    min_frames : int
        Minimum phone duration in frames.
    stable_frames : int
        How long the best partial path must have left a segment before it is committed.
    beam : float, optional
        Hypotheses more than ``beam`` (negative log-likelihood) behind the best are pruned.  Default:
        :data:`BEAM_ARTICULATORY` for the articulatory front end, :data:`BEAM_PER_DIM` per feature dimension
        for MFCCs.  A segment is committed when every surviving hypothesis agrees on it, so a beam that
        prunes the right path leaves wrong commits behind and the transcript's last phones unaligned.
    var_floor : float, optional
        The templates' variance floor.  Default: :data:`VAR_FLOOR` for the articulatory front end,
        :data:`VAR_FLOOR_MFCC` for MFCCs.
    """

    def __init__(self, model, phones, *, fps: float, min_frames: int = 2, stable_frames: int = 2,
                 beam: float | None = None, var_floor: float | None = None):
        if min_frames < 1 or stable_frames < 0:
            raise ParameterError(f"min_frames={min_frames} and stable_frames={stable_frames} must be >= 1 and >= 0")
        articulatory = model.config.features.kind == "articulatory"
        if var_floor is None:
            var_floor = VAR_FLOOR if articulatory else VAR_FLOOR_MFCC
        if not 0 < var_floor <= 1:
            raise ParameterError(f"var_floor={var_floor} is outside the allowed range (0, 1]")
        if isinstance(phones, str):
            words = transcript_phones(phones)
        elif phones and all(isinstance(p, str) for p in phones):
            words = [[p] if p != "sil" else [] for p in phones]  # a sil entry becomes an optional pause
        else:
            words = [list(w) for w in phones]
        words = [w for w in words if w]
        if not words:
            raise LabelError("the transcript has no phones")
        names, mu, var = phone_templates(model, var_floor=var_floor)
        self.fps, self.stable = float(fps), int(stable_frames)
        if beam is None:
            beam = BEAM_ARTICULATORY if articulatory else BEAM_PER_DIM * mu.shape[1]
        self.beam = float(beam)
        avail = set(names)
        # elements: (label, optional, n sub-states)
        elems = [("sil", True, 1)]
        for k, w in enumerate(words):
            if k:
                elems.append(("sil", True, 1))
            elems += [(p, False, int(min_frames)) for p in w]
        elems.append(("sil", True, 1))
        self.elements = [e[0] for e in elems]
        self.phones = [p for w in words for p in w]
        sizes = np.array([e[2] for e in elems])
        self._first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self._last = self._first + sizes - 1
        S = int(sizes.sum())
        self._elem_of = np.repeat(np.arange(len(elems)), sizes)
        self._loops = np.zeros(S, bool)
        self._loops[self._last] = True
        # a skip into the first state of the element after an optional one (from the one before it)
        self._skip_to = np.array([self._first[k + 1] for k in range(1, len(elems) - 1) if elems[k][1]], np.int64)
        self._skip_from = self._skip_to - 2
        opt = np.array([e[1] for e in elems])
        self._optional = opt
        idx = {p: i for i, p in enumerate(names)}
        tmpl = [idx[p if p in avail else fallback_phone(p, avail)] for p in self.elements]
        self._tmpl_of_state = np.asarray(tmpl)[self._elem_of]
        self._mu, self._ivar = mu, 1.0 / var
        self._logdet = np.log(var).sum(1)
        self.S = S
        self._costs = np.zeros((0, len(names)))  # per frame, per template: negative log-likelihood
        self.n_frames = 0
        self.committed: list[tuple[int, int, str]] = []  # (first frame, stop frame, label)
        self._provisional: list[tuple[int, int, str]] = []
        self._restart(0, [0, self._first[1]])  # the leading silence is optional
        self.finished = False

    # ---- Viterbi --------------------------------------------------------------------------
    def _restart(self, frame: int, states) -> None:
        """Start the search at ``frame`` in one of ``states`` (re-running it over the frames so far)."""
        self._f0 = frame
        self._init = list(states)
        self._delta = None
        self._bp: list[np.ndarray] = []
        for t in range(frame, self.n_frames):
            self._step(t)

    def _step(self, t: int) -> None:
        cost = self._costs[t, self._tmpl_of_state]
        if self._delta is None:
            d = np.full(self.S, np.inf)
            d[self._init] = cost[self._init]
            self._delta = d
            self._bp.append(np.zeros(self.S, np.int8))
            return
        prev = self._delta
        stay = np.where(self._loops, prev, np.inf)
        move = np.concatenate([[np.inf], prev[:-1]])
        skip = np.full(self.S, np.inf)
        skip[self._skip_to] = prev[self._skip_from]
        choice = np.argmin(np.stack([stay, move, skip]), axis=0).astype(np.int8)
        best = np.minimum(np.minimum(stay, move), skip)
        d = best + cost
        fin = np.isfinite(d)
        if fin.any():
            d = d - d[fin].min()  # only differences matter
            d[d > self.beam] = np.inf  # pruned: no later path goes through these
        self._delta = d
        self._bp.append(choice)

    def _paths(self, end_states) -> np.ndarray:
        """State per frame ``f0 .. newest`` [shape=(frames, len(end_states))] of the best paths ending
        in ``end_states``."""
        s = np.asarray(end_states, np.int64).copy()
        out = np.empty((len(self._bp), len(s)), np.int64)
        for i in range(len(self._bp) - 1, -1, -1):
            out[i] = s
            if i:
                s -= self._bp[i][s]
        return out

    def _path(self, end_state: int) -> np.ndarray:
        """Element per frame ``f0 .. newest`` of the best path ending in ``end_state``."""
        return self._elem_of[self._paths([end_state])[:, 0]]

    @staticmethod
    def _runs(elems: np.ndarray, f0: int) -> list[tuple[int, int, int]]:
        cut = np.flatnonzero(np.diff(elems)) + 1
        a = np.concatenate([[0], cut])
        b = np.concatenate([cut, [len(elems)]])
        return [(f0 + int(x), f0 + int(y), int(elems[x])) for x, y in zip(a, b)]

    def _check(self) -> None:
        """Commit the segments every surviving hypothesis agrees on (partial traceback), once the best
        partial path left them ``stable`` frames ago."""
        t = self.n_frames - 1
        if self._delta is None or not np.isfinite(self._delta).any():
            return
        alive = np.flatnonzero(np.isfinite(self._delta))
        P = self._paths(alive)  # frames x alive states
        agree = (P == P[:, :1]).all(1)
        n_agree = len(agree) if agree.all() else int(np.argmin(agree))  # frames f0 .. f0 + n_agree - 1 shared
        best = int(np.argmin(self._delta[alive]))
        runs = self._runs(self._elem_of[P[:, best]], self._f0)
        # a run is final when the frame after it is shared too (the boundary is agreed)
        done = [r for r in runs[:-1] if r[1] - self._f0 < n_agree and r[1] <= t + 1 - self.stable]
        if done:
            self.committed += [(a, b, self.elements[e]) for a, b, e in done]
            stop = done[-1][1]
            self._restart(stop, [int(P[stop - self._f0, 0])])
            runs = runs[len(done):]
        self._provisional = [(a, b, self.elements[e]) for a, b, e in runs]

    # ---- input --------------------------------------------------------------------------
    def push(self, features: np.ndarray, *, final: bool = False) -> Segments:
        """Add feature frames [shape=(n, d)]; returns the committed segments so far (all of them once
        ``final``)."""
        F = np.asarray(features, np.float64).reshape(-1, self._mu.shape[1])
        if len(F):
            diff = F[:, None, :] - self._mu[None]
            nll = 0.5 * ((diff * diff * self._ivar[None]).sum(2) + self._logdet[None])
            self._costs = np.concatenate([self._costs, nll])
        for _ in range(len(F)):
            self._step(self.n_frames)
            self.n_frames += 1
            self._check()
        if final and not self.finished and self.n_frames:
            self.finished = True
            ends = [self._last[-2], self._last[-1]]  # the last phone or the trailing silence
            if not np.isfinite(self._delta[ends]).any():  # pruned on the way: search the last stretch again, unpruned
                beam, self.beam = self.beam, np.inf
                self._restart(self._f0, self._init)
                self.beam = beam
            d = self._delta
            end = min(ends, key=lambda s: d[s]) if np.isfinite(d[ends]).any() else int(np.argmin(d))
            self.committed += [(a, b, self.elements[e]) for a, b, e in self._runs(self._path(end), self._f0)]
            self._provisional = []
        return self.segments()

    def _as_segments(self, rows) -> Segments:
        return Segments([a / self.fps for a, _, _ in rows], [b / self.fps for _, b, _ in rows],
                        tuple(lab for _, _, lab in rows))

    def segments(self) -> Segments:
        """The committed (stable) segments."""
        return self._as_segments(self.committed)

    def segments_so_far(self) -> Segments:
        """The committed segments plus the best partial path's (provisional) ones up to the newest frame."""
        return self._as_segments(self.committed + self._provisional)


class AlignedPhoneStream(PhoneStream):
    """A :class:`~vsynth.live.stream.PhoneStream` fed by a :class:`TranscriptAligner`: the live
    synthesiser passes each new feature frame to :meth:`observe`; the phones known are the
    committed segments plus the best partial path's up to the newest frame."""

    def __init__(self, aligner: TranscriptAligner):
        super().__init__()
        self.aligner = aligner

    def observe(self, features: np.ndarray, *, final: bool = False, **_audio) -> None:
        """New feature frames [shape=(n, d)] (the synthesiser also passes its ``audio`` and ``sr``)."""
        self.aligner.push(features, final=final)
        self.replace(self.aligner.segments_so_far())

    @property
    def committed(self) -> Segments:
        """The stable segments (they never change)."""
        return self.aligner.segments()


def aligned_phone_stream(model, transcript, *, fps: float, **kw) -> AlignedPhoneStream:
    """A phone stream aligned on the fly to ``transcript`` (text, phones or words of phones)."""
    return AlignedPhoneStream(TranscriptAligner(model, transcript, fps=fps, **kw))
