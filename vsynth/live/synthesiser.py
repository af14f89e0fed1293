"""Live (streaming) synthesis: audio arrives in chunks, lower-face frames come out a few frames later.

The offline pipeline (:func:`vsynth.synthesis.job.synthesis_job`) sees the whole utterance; here every
step is made causal with a small, fixed look-ahead:

1. **Chunked features.**  MFCC frame ``i`` is centred on sample ``i / fps``; it is computed (with
   the model's :class:`~vsynth.stages.features.FeatureConfig`, the same resampling, mel spectrogram, DCT,
   lifter and c0 handling as :func:`vsynth.stages.features.mfcc`) once the audio has reached half an
   analysis window past its centre (the FFT frame's samples beyond it are weighted by zero), from a
   snippet with enough left context that the result does not depend on how the stream was chunked.  The
   two utterance-wide steps of the offline front end - the log-mel floor 80 dB below the utterance's peak
   and the per-utterance cepstral mean (variance) normalisation - use running estimates over the frames
   so far (:class:`vsynth.live.frontend.CausalFrontEnd`).
2. **State distances** for frame ``t`` need the Gaussian window of frames ``t - 2 .. t + 2``
   (:func:`vsynth.stages.viterbi.windowed`; ``window_lookahead`` below 2 waits for fewer, :mod:`vsynth.live.window`).
   The relevant examples are every frame of the ``live_units`` units of the frame's phone whose phonetic context
   (the neighbours known so far) and duration match best (:func:`vsynth.synthesis.stages.context_examples`; offline
   ranks by DTW over the *whole* phone, which a stream cannot wait for).
3. **Fixed-lag Viterbi.**  The accumulated distances advance one row per frame with
   :func:`vsynth.stages.viterbi.accumulate` (seeded with the previous row); the state of frame ``t - lag``
   is decided by backtracking from the best state at ``t``.  A row with no finite entry lifts the
   transition constraint for that row (the offline "all-states" repair).
4. **Incremental MLPG** (:class:`vsynth.live.trajectory.IncrementalTrajectory`) over the last ``mlpg_window``
   decided frames and the ``lag`` undecided ones after them, with the offline contact term; each new frame is
   its own row.  It blends the fixed-lag state posteriors (:class:`vsynth.live.posteriors.FixedLagPosteriors`)
   with the articulation gain, as offline blends the full ones.

**Staying live.**  Given a :class:`~vsynth.live.shed.ShedPolicy`, the synthesiser measures with its
injectable ``clock`` how long each push's audio waited before its frames were decided, and when that
exceeds the budget it sheds work in the order of :data:`~vsynth.live.shed.SHED_STEPS` (frames not
rendered, a coarse search, the lag advanced without the search), so the latency stays bounded instead
of queueing.  Without a policy every frame gets the full work (the output then does not depend on
the machine's load or the chunking).

Phones come from a :class:`PhoneStream` (known segments revealed as time passes, e.g. a label
file) or from a typed ``transcript`` aligned to the stream as it arrives
(:class:`vsynth.live.align.TranscriptAligner`: every new feature frame extends its Viterbi; frames
use its best partial path's phone); frames with no phone yet use ``sil``.  :class:`LiveSynthesiser` is
engine-only (no Qt, no audio device); the app feeds it from the microphone.
"""

from __future__ import annotations

import time

import numpy as np

from vsynth.errors import ParameterError
from vsynth.live.align import aligned_phone_stream
from vsynth.live.frame import LiveFrame
from vsynth.live.frontend import CausalFrontEnd
from vsynth.live.posteriors import FixedLagPosteriors
from vsynth.live.shed import ShedController, ShedPolicy, reachable
from vsynth.live.stream import PhoneStream, unit_contexts
from vsynth.live.trajectory import IncrementalTrajectory
from vsynth.live.window import WindowCut
from vsynth.stages.viterbi import accumulate, segment_state_distances, windowed
from vsynth.synthesis.config import SynthesisConfig
from vsynth.synthesis.prepare import prepare
from vsynth.synthesis.stages import context_examples, guard_labelled_rows, phone_examples

__all__ = ["LiveFrame", "LiveSynthesiser"]


class LiveSynthesiser:
    """Streaming synthesis with a fixed lag (see module doc).

    Parameters
    ----------
    model : Model
    sr : int
        Sample rate of the pushed audio.
    phones : PhoneStream, optional
    lag_frames : int
        Frames the Viterbi decision waits (a few: 2-8; 2 is as good as 4 on validation, docs/benchmarks.md).
    mlpg_window : int
        Decided frames each incremental MLPG solve covers.
    config : SynthesisConfig, optional
        Window width/sigma and coupled MLPG dims (unit selection settings do not apply).
    transcript : str or sequence, optional
        What will be said (text, through eSpeak NG, or a phone list), aligned on the fly instead of
        ``phones``; the aligned segments are ``phones.committed`` (stable) once pushed.
    shed : ShedPolicy, optional
        Shed work when the decisions fall behind the audio (None: never; :mod:`vsynth.live.shed`).
    clock : callable, optional
        Seconds, monotonic (default ``time.perf_counter``); tests pass a simulated one.
    keep_trace : bool
        Keep every frame's state distances and accumulated row (``Sd``, ``SD``, for the debugger);
        a long-running server passes False.
    window_lookahead : int, optional
        Frames after ``t`` frame ``t``'s distances use (default the window's half, as offline; see the notes).
    """

    def __init__(self, model, *, sr: int, phones: PhoneStream | None = None, lag_frames: int = 2,
                 mlpg_window: int = 30, config: SynthesisConfig | None = None, transcript=None,
                 shed: ShedPolicy | None = None, clock=None, keep_trace: bool = True,
                 window_lookahead: int | None = None):
        if not 0 <= lag_frames <= 60:
            raise ParameterError(f"lag_frames={lag_frames} is outside the allowed range 0-60")
        if mlpg_window < 2:
            raise ParameterError(f"mlpg_window={mlpg_window} must be at least 2 frames")
        self.model, self.sr = model, int(sr)
        if transcript is not None:
            if phones is not None:
                raise ParameterError("pass phones or a transcript, not both")
            phones = aligned_phone_stream(model, transcript, fps=float(model.fps))
        self.phones = phones or PhoneStream()
        self.lag = int(lag_frames)
        self.config = config or SynthesisConfig()
        self.fps = float(model.fps)
        self._prep = prepare(model, self.config)
        self.N = int(model.states.n_states)
        self._T = np.asarray(model.states.transitions_, bool)
        self.frontend = CausalFrontEnd(model, sr=self.sr)
        self._half = self.config.window // 2
        self._cut = WindowCut(self.config, window_lookahead, model.mfcc.shape[1])
        self._ahead = self._cut.ahead
        self.clock = clock or time.perf_counter
        self.shedding = ShedController(shed) if shed is not None else None
        self.keep_trace = bool(keep_trace)
        self._SD_last = None  # accumulated distances of the last advanced frame
        self._received = 0.0  # the audio the phones are asked about (s): all received, or a frame's horizon
        self._bp: list[np.ndarray] = []  # back-pointers of the frames from self._bp0 on
        self._SD_recent: list[np.ndarray] = []  # their accumulated distances (a decision backtracks from t + lag)
        self._bp0 = 0
        self.n_rows = 0  # frames advanced (distances known)
        self.Sd_rows: list[np.ndarray] = []  # with keep_trace: state distances per frame
        self.SD_rows: list[np.ndarray] = []  # with keep_trace: accumulated distances per frame
        self.posterior_rows: list[np.ndarray] = []  # with keep_trace and posteriors: each decided frame's
        self.frame_phones: list[str] = []  # the phone each advanced frame's distances used
        self.frame_shed: list[int] = []  # the shed level each decided frame was decided at
        self.trajectory = IncrementalTrajectory(self._prep, self.config, fps=self.fps,
                                                n_components=model.pca.components_.shape[0], window=mlpg_window,
                                                lookahead=self.lag)
        self._examples: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}
        self._share = {2: 1.0, 3: 1.0}  # share of the coarse examples the beam kept, per level (last seen)
        self.free_rows = 0  # rows where the transition constraint had to be lifted
        tau, weights = self.config.live_posterior_temperature, self._prep.transition_weights(self.config)
        self.posteriors = FixedLagPosteriors(weights, temperature=tau) if tau > 0 else None
        self._occupancy: list[np.ndarray] = []  # the posteriors of frames decided but not yet solved for
        self._undecided = None  # the posteriors of the frames after the last decided one that have rows
        self.timings = {"features": 0.0, "distances": 0.0, "viterbi": 0.0, "mlpg": 0.0}

    # ---- input ----------------------------------------------------------------------------
    @property
    def received_s(self) -> float:
        return self.frontend.received_s

    @property
    def audio(self) -> np.ndarray:
        """The audio received so far [shape=(n,)], float32."""
        return self.frontend.audio

    @property
    def features(self) -> np.ndarray:
        """The causal features of the frames so far [shape=(n, d)]."""
        return self.frontend.features

    @property
    def states(self) -> list[int]:
        """The decided states."""
        return self.trajectory.states

    @property
    def positions(self) -> np.ndarray:
        """Shape PCA coefficients of the decided frames [shape=(n, k)]."""
        return self.trajectory.positions

    @property
    def contact(self) -> np.ndarray:
        """Contact kind of each decided frame (as ``trace.contact``)."""
        return self.trajectory.contact

    def _lap(self, stage: str, t: float, *, work: float = 0, kind: str | None = None) -> float:
        """Add the time since ``t`` to ``timings[stage]`` (and teach the shedding what ``work`` units of
        ``kind``, default ``stage``, cost); returns the clock."""
        now = self.clock()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - t
        if self.shedding is not None and work:
            self.shedding.learn(kind or stage, now - t, work)
        return now

    def push(self, chunk: np.ndarray, *, final: bool = False, arrived_at: float | None = None) -> list[LiveFrame]:
        """Add audio ``chunk`` (mono, ``sr``); returns the frames decided meanwhile.

        ``final``: the stream ended, decide every remaining frame.  ``arrived_at``: the clock time the
        oldest audio of ``chunk`` arrived (default: now); a caller that queued several chunks passes
        the first one's, so the shedding sees how long they waited.

        Without shedding the new feature frames go on one at a time, each as if the audio had just reached it:
        a phone source that revises its phones as audio comes (a transcript's best partial path) then gives
        every frame the phones of any chunking, so the output does not depend on the chunking or batching."""
        t = self.clock()
        arrived = t if arrived_at is None else float(arrived_at)
        audio = np.asarray(chunk, np.float32).ravel()
        n0 = len(self.frontend.features)
        new_feats = self.frontend.push(audio, final=final)
        t = self._lap("features", t)
        if self.shedding is not None or not len(new_feats):
            return self._push_features(new_feats, audio, len(self.frontend.features), final=final, arrived=arrived,
                                       t=t, horizon_s=None)
        frames = []
        for j in range(len(new_feats)):
            last = final and j == len(new_feats) - 1
            frames += self._push_features(new_feats[j:j + 1], audio if j == 0 else audio[:0], n0 + j + 1,
                                          final=last, arrived=arrived, t=t,
                                          horizon_s=None if last else self.frontend.ready_s(n0 + j))
            t = self.clock()
        return frames

    def _push_features(self, new_feats: np.ndarray, audio: np.ndarray, n_feats: int, *, final: bool, arrived: float,
                       t: float, horizon_s: float | None) -> list[LiveFrame]:
        """The rest of :meth:`push` for the feature frames ``new_feats`` (the front end's frames up to
        ``n_feats``), as if ``horizon_s`` of audio had arrived (None: all of it)."""
        self._received = self.received_s if horizon_s is None else horizon_s
        observe = getattr(self.phones, "observe", None)
        if observe is not None:  # a live aligner or recogniser: it sees every frame once, in order
            observe(new_feats, final=final, audio=audio, sr=self.sr)
            t = self._lap("align", t)
        a, b = self.n_rows, max(n_feats if final else n_feats - self._ahead, self.n_rows)
        around, labels = self._labels(a, b)
        keys = self._contexts(a, b, labels)  # what each frame's examples are chosen by
        level = self._choose(arrived, keys, final=final) if self.shedding is not None else 0
        stride = self.shedding.policy.unit_stride if level >= 2 else 1
        if level >= 3:  # advance the lag: decide what waited for it, then go on greedily from there
            pending = self._decide(self.n_rows)
            last = pending[-1] if pending else (self.states[-1] if self.states else None)
            new = pending + self._greedy(a, b, around, keys, last, stride=stride)  # times itself
            t = self.clock()
        else:
            allowed = self._beam(b - a) if level == 2 else None
            rows, used, offered = self._distances(a, b, around, keys, stride=stride, allowed=allowed)
            t = self._lap("distances", t, work=used)
            if level == 2 and offered:
                self._share[2] = used / offered
            for r in rows:
                self._advance(r)
            new = self._decide(self.n_rows if final else max(self.n_rows - self.lag, 0))
            t = self._lap("viterbi", t, work=len(rows))
        self.trajectory.solved = 0.0
        frames = self._frames(new, level)
        self._lap("mlpg", t, work=self.trajectory.solved)
        if self.shedding is not None:
            self.shedding.after(self.clock() - arrived)
            self.shedding.count(level, frames=len(new), skipped=sum(f.skipped for f in frames))
        return frames

    def _choose(self, arrived: float, keys: list, *, final: bool = False) -> int:
        """The shed level of this push: each level's work predicted from the learnt costs per unit
        (:class:`~vsynth.live.shed.ShedController`).  The push decides about as many frames as it advances,
        and at the end of the stream also every frame still waiting for the lag."""
        sh = self.shedding
        c, stride, n = sh.cost, sh.policy.unit_stride, len(keys)
        full = coarse = 0
        for ph in set(keys):
            k = keys.count(ph)
            full += k * len(self._relevant(ph, 1)[1])
            coarse += k * len(self._relevant(ph, stride)[1])
        w = self.trajectory.window
        waiting = self.n_rows - len(self.states)  # advanced frames waiting for the lag
        decided = n + waiting if final else n
        per_push = c["mlpg"] * max((decided + 1) / w, 1.0) if decided else 0.0
        search = c["distances"] * full + c["viterbi"] * n
        predicted = (search + c["mlpg"] * decided, search + per_push,
                     c["distances"] * coarse * self._share[2] + c["viterbi"] * n + per_push,
                     c["distances"] * coarse * self._share[3] + c["greedy"] * n
                     + c["mlpg"] * max((n + waiting + 1) / w, 1.0))
        return sh.choose(self.clock() - arrived, predicted)

    # ---- 2. state distances ------------------------------------------------------------------
    def _relevant(self, phone, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """The examples of ``phone``: a label (every unit of it) or a key of :meth:`_contexts` (the units ranked
        by context), cached (at most 4096: a long stream meets many contexts)."""
        key = (phone, stride)
        if key not in self._examples:
            if len(self._examples) >= 4096:
                self._examples.pop(next(iter(self._examples)))
            V, lab = context_examples(self.model, self._prep, phone[0], left=phone[1], right=phone[2],
                                      n_frames=phone[3], n_units=self.config.live_units, unit_stride=stride) \
                if isinstance(phone, tuple) else phone_examples(self.model, self._prep, phone, unit_stride=stride)
            self._examples[key] = self._cut(V), lab
        return self._examples[key]

    def _contexts(self, a: int, b: int, labels: list[str]) -> list:
        """What each frame of ``[a, b)`` ranks its phone's units by (:func:`~vsynth.live.stream.unit_contexts`,
        at the audio each row waited for; the labels, every unit of the phone, with ``live_units`` 0)."""
        due = self.frontend.due_s
        return list(labels) if self.config.live_units <= 0 else unit_contexts(
            self.phones, a, b, labels, fps=self.fps, horizons=[due(i + self._ahead) for i in range(a, b)])

    def _window(self, a: int, b: int) -> np.ndarray:
        """Gaussian-windowed features of frames ``[a, b)`` (clamped to the frames so far), as the offline
        :func:`~vsynth.stages.viterbi.windowed` gives them (with a shorter ``window_lookahead``, only the
        window's columns up to it, renormalised)."""
        F = self.frontend.features
        lo = max(a - self._half, 0)  # no clamping at lo unless lo is the first frame
        hi = min(b + self._half, len(F))  # ... nor at hi unless it is the last one so far
        W = windowed(F[lo:hi], np.array([0, hi - lo]), width=self.config.window, sigma=self.config.window_sigma)
        return self._cut(W[a - lo:b - lo])

    def _labels(self, a: int, b: int) -> tuple[list[str], list[str]]:
        """The phones known for frames ``[a - m, b + m)`` (``m`` the closure guard's margin) and for
        ``[a, b)``."""
        m = self.config.closure_margin
        lo = max(a - m, 0)
        around = [self.phones.label_at((i + 0.5) / self.fps, self._received) for i in range(lo, b + m)]
        return around, around[a - lo:b - lo]

    def _distances(self, a: int, b: int, around: list[str], keys: list, *, stride: int = 1,
                   allowed: np.ndarray | None = None, first: int | None = None,
                   record: bool = True) -> tuple[list[np.ndarray], int, int]:
        """State distance rows of frames ``[a, b)`` from the examples of their ``keys`` (:meth:`_contexts`; every
        ``stride``-th unit; ``around``: the phones round them, :meth:`_labels`, row ``a`` at ``first``), only for
        the ``allowed`` states [shape=(N,)], bool (default all).  Also returns the distances computed (rows x
        examples) and those offered before ``allowed`` was applied; ``record``: note the rows' phones in
        :attr:`frame_phones`."""
        if b <= a:
            return [], 0, 0
        U = self._window(a, b)
        if record:
            self.frame_phones.extend(k if isinstance(k, str) else k[0] for k in keys)
        out = np.full((b - a, self.N), np.inf, np.float32)
        used = offered = 0
        for ph in set(keys):
            rows = np.array([i for i, k in enumerate(keys) if k == ph])
            V, lab = self._relevant(ph, stride)
            offered += len(rows) * len(V)
            if allowed is not None:
                keep = allowed[lab]
                V, lab = V[keep], lab[keep]
            if len(V):
                used += len(rows) * len(V)
                out[rows] = segment_state_distances(U[rows], V, lab, self.N)
        guard_labelled_rows(out, around, a - max(a - self.config.closure_margin, 0) if first is None else first,
                            prep=self._prep, config=self.config)
        return list(out), used, offered

    # ---- coarse search (shed level 2 and 3) ---------------------------------------------------
    def _beam(self, steps: int) -> np.ndarray | None:
        """Level 2's narrower beam: the best ``beam_fraction`` of the states of the last accumulated row
        (the others are pruned from it) and the states they reach within ``steps`` frames."""
        if self._SD_last is None:
            return None
        n_keep = max(1, int(np.ceil(self.shedding.policy.beam_fraction * self.N)))
        keep = np.zeros(self.N, bool)
        keep[np.argsort(self._SD_last, kind="stable")[:n_keep]] = True
        keep &= np.isfinite(self._SD_last)
        if not keep.any():
            return None
        self._SD_last = np.where(keep, self._SD_last, np.inf)
        return reachable(self._T, keep, steps)

    def _greedy(self, a: int, b: int, around: list[str], keys: list, last: int | None, *,
                stride: int) -> list[int]:
        """Level 3: each frame of ``[a, b)`` takes the successor of the previous state with the smallest
        distance (distances only for the successors; any state when none has an example); the Viterbi
        goes on from the last one."""
        new, used, offered, dist_s, t0 = [], 0, 0, 0.0, self.clock()
        first = a - max(a - self.config.closure_margin, 0)
        for i in range(b - a):
            t = self.clock()
            allowed = None if last is None else self._T[last]
            rows, u, o = self._distances(a + i, a + i + 1, around, keys[i:i + 1], stride=stride, allowed=allowed,
                                         first=first + i)
            row, free = rows[0], False
            if not np.isfinite(row).any():  # no successor has an example of this phone: lift the constraint
                row = self._distances(a + i, a + i + 1, around, keys[i:i + 1], stride=stride, first=first + i,
                                      record=False)[0][0]
                self.free_rows += 1
                free = True  # for the posteriors' forward pass too, as a Viterbi break
            used, offered, dist_s = used + u, offered + o, dist_s + self.clock() - t
            last = int(np.argmin(row)) if np.isfinite(row).any() else (last or 0)
            new.append(last)
            self._record(row, np.where(np.arange(self.N) == last, 0.0, np.inf), np.full(self.N, last, np.int32),
                         free=free)
        # the distances and the rest, each with its own cost per unit
        self._lap("distances", self.clock() - dist_s, work=used)
        self._lap("viterbi", t0 + dist_s, work=b - a, kind="greedy")
        if offered:
            self._share[3] = used / offered
        return new

    # ---- 3. fixed-lag Viterbi -------------------------------------------------------------------
    def _record(self, row: np.ndarray, SD: np.ndarray, bp: np.ndarray, *, free: bool = False) -> None:
        if self.posteriors is not None:
            self.posteriors.advance(row, free=free)
        fin = np.isfinite(SD)
        self._SD_last = SD - SD[fin].min()  # only differences matter: keep the numbers small
        self._bp.append(bp.astype(np.int32))
        self._SD_recent.append(self._SD_last)
        self.n_rows += 1
        if self.keep_trace:
            self.Sd_rows.append(np.asarray(row, np.float32))
            self.SD_rows.append(self._SD_last)

    def _advance(self, row: np.ndarray) -> None:
        row = np.asarray(row, np.float64)
        free = False
        if self._SD_last is None:
            SD, bp = row.copy(), np.full(self.N, -1, np.int32)
            if not np.isfinite(SD).any():
                SD[:] = 0.0
                self.free_rows += 1
        else:
            pair = np.vstack([self._SD_last, row])
            SDm, bpm = accumulate(pair, self._T, preds=self._prep.preds)
            if not np.isfinite(SDm[1]).any():  # a break: lift the constraint (and distances) for this row
                fill = np.where(np.isfinite(row), row, np.nanmax(np.where(np.isfinite(row), row, np.nan))
                                if np.isfinite(row).any() else 0.0)
                SDm, bpm = accumulate(np.vstack([self._SD_last, fill]), self._T,
                                      free_rows=np.array([False, True]), preds=self._prep.preds)
                self.free_rows += 1
                free = True
            SD, bp = SDm[1], bpm[1]
        self._record(row, SD, bp, free=free)

    def _decide(self, n_decide: int) -> list[int]:
        """The states of frames up to ``n_decide`` (exclusive) not decided yet (they are added to
        :attr:`states` with their positions by :meth:`_frames`): frame ``t`` by backtracking from frame
        ``t + lag`` (or the newest frame, at the end of the stream or when shedding decides early),
        whatever else has arrived, so the decisions do not depend on how the audio was chunked."""
        d0 = len(self.states)
        if n_decide <= d0:
            return []
        newest = self.n_rows - 1
        new = []
        for t in range(d0, n_decide):
            end = min(t + self.lag, newest)
            s = int(np.argmin(self._SD_recent[end - self._bp0]))
            for i in range(end, t, -1):
                s = int(self._bp[i - self._bp0][s])
            new.append(s)
            if self.posteriors is not None:
                self._occupancy.append(self.posteriors.posterior(t, end))
        drop = n_decide - self._bp0  # back-pointers and rows of decided frames are never read again
        if drop > 0:
            del self._bp[:drop]
            del self._SD_recent[:drop]
            self._bp0 = n_decide
        if self.posteriors is not None:
            self.posteriors.drop(n_decide)
            # the frames with rows but no decision yet: their posteriors so far, for MLPG's look-ahead
            self._undecided = np.stack([self.posteriors.posterior(u, newest) for u in range(n_decide, newest + 1)]) \
                if newest >= n_decide else None
        return new

    # ---- 4. incremental MLPG --------------------------------------------------------------------
    def _frames(self, new: list[int], level: int) -> list[LiveFrame]:
        """The positions of the decided states ``new`` (one MLPG solve each, or one per push from shed
        level 1 on, when only the newest frame is rendered) as frames."""
        if not new:
            return []
        n0 = len(self.states)
        occupancy = None
        if self.posteriors is not None:  # frames decided greedily (shed level 3) have their state alone
            occupancy = np.zeros((len(new), self.N), np.float32)
            occupancy[np.arange(len(new)), new] = 1.0
            if self._occupancy:
                occupancy[:len(self._occupancy)] = self._occupancy
            self._occupancy = []
            if self.keep_trace:
                self.posterior_rows.extend(occupancy)
        pos = self.trajectory.extend(new, self.phones, self._received, per_push=level >= 1, occupancy=occupancy,
                                     ahead=self._undecided if occupancy is not None else None)
        self.frame_shed.extend([level] * len(new))
        ready = self.clock()
        pca = self.model.pca
        return [LiveFrame(index=n0 + i, state=int(s), position=pos[i], phone=self.frame_phones[n0 + i],
                          ready_at=ready, shed=level, skipped=level >= 1 and i < len(new) - 1, pca=pca)
                for i, s in enumerate(new)]

    # ---- facts --------------------------------------------------------------------------------
    @property
    def algorithmic_latency_s(self) -> float:
        """How long after a frame's centre its audio-side inputs are complete: half an analysis window
        plus the front end's and the feature window's look-ahead plus the Viterbi lag."""
        return self.frontend.half_window_s + self.frontend.lookahead_s + (self._ahead + self.lag) / self.fps

    @property
    def lookahead_s(self) -> float:
        """The part of :attr:`algorithmic_latency_s` no shedding removes: half an analysis window plus the front
        end's and the feature window's look-ahead (shed level 3 decides frames without waiting for the lag)."""
        return self.frontend.half_window_s + self.frontend.lookahead_s + self._ahead / self.fps

    @property
    def n_frames(self) -> int:
        return len(self.states)

    def close(self) -> None:
        """Stop the phone source's worker, if it has one (a recogniser); idempotent."""
        close = getattr(self.phones, "close", None)
        if close is not None:
            close()

    @property
    def shed_counts(self) -> dict:
        """Frames per shed step (:data:`~vsynth.live.shed.SHED_STEPS`; all 0 without a policy)."""
        from vsynth.live.shed import SHED_STEPS

        return dict(self.shedding.counts) if self.shedding is not None else {s.name: 0 for s in SHED_STEPS}
