"""The stages of one synthesis (method §4), each a public function that offline synthesis, live mode
and the studio share.

1. :func:`target_features` - the target's acoustic features with the model's own front end;
2. :func:`rank_units` - for each target phone's centre-to-centre segment, every stored unit of that
   phone (or of the closest phone class) ranked by DTW plus the phonetic-context cost (eq. 1);
3. :class:`StateDistances` - ``S^d`` from the relevant examples of the selected units (eq. 2), with
   the closure guard (:func:`closure_guard_frames`, :func:`guard_closed_states`, :func:`guard_labelled_rows`);
4. :func:`state_path` - accumulation ``S^D`` with the transitions and back-pointers (eq. 3) and the
   repair of breaks by next-ranked units;
5. :func:`trajectory` - MLPG over the state path (eq. 4) with the lip-contact term
   (:func:`contact_constraints`).
"""

from __future__ import annotations

import numpy as np

from vsynth.errors import AudioError, ModelError, ParameterError
from vsynth.io.labels import Segments
from vsynth.phones import fallback_phone
from vsynth.stages.contact import LABIODENTAL, contact_frames
from vsynth.stages.features import features
from vsynth.stages.mlpg import Contact, mlpg
from vsynth.stages.ranking import dtw_aligned_frames_of, dtw_costs_of
from vsynth.stages.units import context_mismatch, neighbours, unit_spans, visemes
from vsynth.stages.viterbi import (
    accumulate,
    backtrack,
    combine,
    first_break,
    range_state_distances_many,
    segment_state_distances,
    state_posteriors,
    windowed,
)
from vsynth.synthesis.config import SynthesisConfig
from vsynth.synthesis.prepare import Prepared
from vsynth.synthesis.result import Repair, Selection
from vsynth.threads import parallel_map

__all__ = ["target_features", "rank_units", "rank_units_beside", "phone_examples", "StateDistances",
           "closure_guard_frames", "guard_closed_states", "guard_labelled_rows", "state_path", "state_occupancy",
           "context_examples",
           "contact_constraints", "trajectory"]


def target_features(model, audio: np.ndarray, sr: int, n_frames: int, *, path=None) -> np.ndarray:
    """The target's normalised features [shape=(n_frames, d)] with the model's front end."""
    feats = model.normaliser(features(audio, sr=sr, fps=model.fps, n_frames=n_frames, config=model.config.features))
    if not np.isfinite(feats).all():
        raise AudioError("the audio's features are not finite (is the amplitude far outside -1..1?)", path=path)
    return feats


def _median(x: np.ndarray) -> float:
    """``np.median`` of a short 1-D array, without its per-call overhead (it runs once per phone)."""
    s = np.sort(x)
    n = len(s)
    return float(s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2]))


def _context_cost(prep: Prepared, segments: Segments, config: SynthesisConfig):
    """Per-distance context tables: (weight, unit neighbour codes, unit neighbour viseme codes, target
    neighbour codes, target neighbour viseme codes), the codes from :meth:`Prepared.context_codes` (equal
    codes are equal names, a name the corpus lacks is -1)."""
    ctx = []
    for d in range(1, config.context_width + 1):
        units, vocab = prep.context_codes(d)
        tl, tr = neighbours(segments.labels, distance=d)
        targets = tuple(np.array([vocab.get(str(p), -1) for p in a], np.int64)
                        for a in (tl, tr, visemes(tl), visemes(tr)))
        ctx.append((1.0 / d, units[:2], units[2:], targets[:2], targets[2:]))
    return ctx


def rank_units(model, prep: Prepared, feats: np.ndarray, segments: Segments, *, config: SynthesisConfig,
               forced: dict[int, int] | None = None) -> list[Selection]:
    """Every candidate unit of every target phone, ranked (eq. 1 plus the context cost), best first.

    Parameters
    ----------
    feats : np.ndarray [shape=(L, d)]
        :func:`target_features`.
    segments : Segments
        Target phones (gaps filled).
    forced : dict of int to int, optional
        ``{segment index: unit index}``: use exactly that unit for that segment.
    """
    return rank_units_beside(model, prep, feats, segments, None, config=config, forced=forced)[0]


def rank_units_beside(model, prep: Prepared, feats: np.ndarray, segments: Segments, beside, *,
                      config: SynthesisConfig, forced: dict[int, int] | None = None) -> tuple[list[Selection], object]:
    """:func:`rank_units`, with ``beside()`` (a callable, or None) run as one more piece of the ranking's
    :func:`~vsynth.threads.parallel_map` (the first one taken); returns the selections and what ``beside``
    returned (None without it).

    For work that needs the features but no units (the phonetic prior's evidence): on the ranking's own threads it
    shares them with the phones, instead of a third thread competing with the ranking's two."""
    forced = forced or {}
    L = len(feats)
    first, stop = unit_spans(segments.starts, segments.ends, fps=model.fps, n_frames=L)
    units = model.units
    allowed = None  # every unit
    if config.exclude_sentences:
        allowed = ~np.isin(units.sentence, np.asarray(config.exclude_sentences, np.int64))
        available = frozenset(np.unique(units.phone[allowed]).tolist())
    else:
        available = prep.phones_available()
    ctx = _context_cost(prep, segments, config) if config.context_weight > 0 else []
    picks = []
    for ph, a, b in zip(segments.labels, first, stop):
        unit_phone, fb = ph, False
        if ph not in available:
            unit_phone, fb = fallback_phone(ph, available), True
        cand, frames = prep.candidates(unit_phone)
        picks.append((ph, int(a), int(b), unit_phone, fb, cand, frames))

    def select(i: int) -> Selection | ParameterError:
        ph, a, b, unit_phone, fb, cand, frames = picks[i]
        keep = None if allowed is None else allowed[cand]
        if config.selection == "dtw":  # every unit of the phone is scored (cheaper than gathering the allowed)
            costs = dtw_costs_of(feats[a:b], frames)
            if keep is not None:
                cand, costs = cand[keep], costs[keep]
        else:  # duration only: how far the unit's length is from the target's, in frames
            cand = cand if keep is None else cand[keep]
            costs = np.abs((units.stop[cand] - units.start[cand]) - (b - a)).astype(np.float64)
        if ctx and len(cand):
            costs = costs / max(_median(costs), 1e-12)
            for w, (ul, ur), (vl, vr), (tl, tr), (tvl, tvr) in ctx:
                costs = costs + w * config.context_weight * (
                    context_mismatch(tl[i], ul[cand], target_viseme=tvl[i], candidate_visemes=vl[cand])
                    + context_mismatch(tr[i], ur[cand], target_viseme=tvr[i], candidate_visemes=vr[cand]))
        order = np.argsort(costs, kind="stable")
        f = forced.get(i)
        if f is not None and f not in set(cand.tolist()):
            return ParameterError(f"unit {f} is not a candidate for segment {i} ({ph})")
        return Selection(phone=ph, unit_phone=unit_phone, fallback=fb, start=a, stop=b, candidates=cand[order],
                         costs=costs[order], n_used=min(config.n_units, len(cand)), forced=f)

    # the DTW kernels release the GIL, and one thread's Python runs while another's kernel does; the largest
    # phones first, so the threads finish together
    big = sorted(range(len(picks)), key=lambda i: -(picks[i][2] - picks[i][1]) * len(picks[i][6].Y))
    pieces = ([-1] if beside is not None else []) + big  # -1: beside(), the largest piece, first

    def piece(i: int):
        return beside() if i < 0 else select(i)

    done = parallel_map(piece, pieces)
    extra = done.pop(0) if beside is not None else None
    selections: list = [None] * len(picks)
    for i, sel in zip(big, done):
        selections[i] = sel
    error = next((e for e in selections if isinstance(e, ParameterError)), None)  # the first segment's
    if error is not None:
        raise error
    return selections, extra


def phone_examples(model, prep: Prepared, phone: str, *, unit_stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Every corpus frame of the units of ``phone`` (or its closest phone class) as example windows
    [shape=(m, window * d)] and their states [shape=(m,)] - the relevant examples when the target
    phone's whole extent is not known yet (live mode).  ``unit_stride`` keeps every n-th unit only
    (live mode's coarse search under load)."""
    return _unit_examples(model, prep, _phone_units(model, prep, phone, unit_stride))


def _phone_units(model, prep: Prepared, phone: str, unit_stride: int) -> np.ndarray:
    """The units of ``phone`` (or its closest phone class), every ``unit_stride``-th."""
    available = prep.phones_available()
    p = phone if phone in available else fallback_phone(phone, available)
    return model.units.of_phone(p)[::max(int(unit_stride), 1)]


def _unit_examples(model, prep: Prepared, units_used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every corpus frame of ``units_used`` as example windows and their states."""
    units = model.units
    ex = np.concatenate([np.arange(units.start[u], units.stop[u]) for u in units_used]) if len(units_used) else \
        np.zeros(0, np.int64)
    return prep.V[ex], np.asarray(model.states.labels_)[ex]


def context_examples(model, prep: Prepared, phone: str, *, left: str, right: str | None, n_frames: int,
                     n_units: int, unit_stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The relevant examples of a target phone whose neighbours are known but whose audio is not (live mode): every
    frame of the ``n_units`` units of ``phone`` (or its closest phone class) whose phonetic context best matches,
    as :func:`phone_examples` gives them.

    The units are ranked by the context cost of :func:`rank_units` (:func:`~vsynth.stages.units.context_mismatch`
    of each neighbour: 0 the same phone, 0.5 the same viseme, 1 otherwise), the left neighbour ``left`` and the
    right one ``right`` (None: not known yet, not compared), and among equal contexts by how close the unit's own
    phone segment is to ``n_frames`` frames.  On validation this ranking, without the audio, is as good as the DTW
    ranking offline (docs/evaluation.md, *What the unit ranking is worth*).  ``unit_stride`` keeps every n-th of
    the phone's units before ranking (the coarse search under load)."""
    units = model.units
    cand = _phone_units(model, prep, phone, unit_stride)
    if len(cand):
        (ul, ur, vl, vr), vocab = prep.context_codes(1)
        cost = np.zeros(len(cand))
        for target, codes, vis in ((left, ul, vl), (right, ur, vr)):
            if target is not None:
                cost += context_mismatch(vocab.get(str(target), -1), codes[cand],
                                         target_viseme=vocab.get(str(visemes([target])[0]), -1),
                                         candidate_visemes=vis[cand])
        length = np.abs((units.seg_stop[cand] - units.seg_start[cand]) - int(n_frames))
        cand = cand[np.lexsort((length, cost))[:max(int(n_units), 1)]]
    return _unit_examples(model, prep, cand)


def guard_closed_states(Sd: np.ndarray, frames: np.ndarray, closed: np.ndarray) -> None:
    """Set ``Sd`` [shape=(L, N)] to infinity for the ``closed`` states [shape=(N,)], bool, at ``frames``
    [shape=(L,)], bool, wherever the row keeps a finite open state (in place)."""
    rows = np.flatnonzero(frames)
    keep = np.isfinite(Sd[np.ix_(rows, np.flatnonzero(~closed))]).any(1)
    rows = rows[keep]
    if len(rows):
        Sd[np.ix_(rows, np.flatnonzero(closed))] = np.inf


def closure_guard_frames(prep: Prepared, segments: Segments, *, config: SynthesisConfig, fps: float,
                         n_frames: int) -> np.ndarray:
    """Frames [shape=(n_frames,)], bool, where the closure guard keeps the path out of closed-lip
    states: farther than ``closure_margin`` frames from every closing phone (all False when the guard
    is off or the model has no inner-lip contour or no closed state)."""
    guarded = np.zeros(n_frames, bool)
    if config.closure_guard and prep.contact.available:
        guarded = prep.contact.open_frames(segments, fps=fps, n_frames=n_frames, margin=config.closure_margin)
        guarded &= prep.closed_states.any()
    return guarded


def guard_labelled_rows(Sd: np.ndarray, around: list[str], first: int, *, prep: Prepared,
                        config: SynthesisConfig) -> None:
    """The closure guard on rows ``Sd`` [shape=(L, N)] whose phones are known frame by frame (live
    synthesis): no closed-lip state farther than ``closure_margin`` frames from a closing phone of
    ``around`` (the frame labels from ``closure_margin`` frames before the rows to as many after;
    ``first``: the index in it of the first row).  In place."""
    cm, closed = prep.contact, prep.closed_states
    if not (config.closure_guard and cm.available and closed.any()):
        return
    m = config.closure_margin
    shut = np.isin(around, cm.closing_phones).astype(np.int64)
    # a closing phone within m frames either side ("full", then centred: right for any length)
    near = np.convolve(shut, np.ones(2 * m + 1, np.int64))[m + first:m + first + len(Sd)] > 0
    guard_closed_states(Sd, ~near, closed)


class StateDistances:
    """``S^d`` (eq. 2) of one utterance from the relevant examples of its selected units.

    Parameters
    ----------
    feats : np.ndarray [shape=(L, d)]
    selections : list of Selection
        From :func:`rank_units`; :meth:`widen` adds next-ranked units to them.
    guarded : np.ndarray [shape=(L,)], bool
        :func:`closure_guard_frames`.
    evidence : Evidence, optional
        The phonetic prior and the confidence in the audio (:func:`vsynth.synthesis.prior.evidence`).
    """

    def __init__(self, model, prep: Prepared, feats: np.ndarray, selections: list[Selection], *,
                 config: SynthesisConfig, guarded: np.ndarray, evidence=None):
        self.model, self.prep, self.feats, self.selections, self.config = model, prep, feats, selections, config
        self.guarded, self.evidence = guarded, evidence
        L = len(feats)
        self.U = windowed(feats, np.array([0, L]), width=config.window, sigma=config.window_sigma)
        self.spans = [(s.start, s.stop) for s in selections]
        self._bands: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._feats64 = np.ascontiguousarray(feats, np.float64)
        self.blocks = None if config.relevance == "all" else self._blocks(range(len(selections)))

    def _ranges(self, segments: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
        """The relevant example frames of each target row of each of ``segments``: per used unit, a run of
        frames (first and last, inclusive, [shape=(len(used), rows)]).  With ``relevance='aligned'`` the unit's
        frames its DTW alignment maps to the row, widened by ``align_tolerance`` (the alignments not made yet
        in one compiled call); with ``'units'``, all of them."""
        units = self.model.units
        used = [self.selections[i].used for i in segments]
        if self.config.relevance != "aligned":
            out = []
            for i, u in zip(segments, used):
                n = self.spans[i][1] - self.spans[i][0]
                out.append((np.repeat(units.start[u][:, None], n, 1), np.repeat(units.stop[u][:, None] - 1, n, 1)))
            return out
        new = [(i, int(u)) for i, us in zip(segments, used) for u in us if (i, int(u)) not in self._bands]
        if new:
            idx = np.array([u for _, u in new], np.int64)
            rows = np.array([self.spans[i] for i, _ in new], np.int64)
            bands = dtw_aligned_frames_of(self._feats64, rows, self.prep.mfcc64, units.start[idx], units.stop[idx],
                                          self.config.align_tolerance)
            self._bands.update(zip(new, bands))
        out = []
        for i, us in zip(segments, used):
            parts = [self._bands[(i, int(u))] for u in us]
            n = self.spans[i][1] - self.spans[i][0]
            out.append((np.array([p[0] for p in parts], np.int64).reshape(-1, n),
                        np.array([p[1] for p in parts], np.int64).reshape(-1, n)))
        return out

    def _blocks(self, segments) -> list[np.ndarray]:
        """S^d rows of each of ``segments`` from its relevant examples (one compiled call)."""
        segments = list(segments)
        ranges = self._ranges(segments)
        return range_state_distances_many(self.U, self.prep.V, self.model.states.labels_, self.model.states.n_states,
                                          [(*self.spans[i], lo, hi) for i, (lo, hi) in zip(segments, ranges)])

    def matrix(self) -> np.ndarray:
        """``S^d`` [shape=(L, N)], float32, inf where a state has no relevant example (prior weighed in,
        guard applied)."""
        L, N = len(self.feats), self.model.states.n_states
        if self.blocks is None:
            Sd = segment_state_distances(self.U, self.prep.V, self.model.states.labels_, N)
        else:
            Sd = combine(L, N, self.spans, self.blocks)
        if self.evidence is not None:
            Sd = self.evidence.weigh(Sd)
        if self.guarded.any():
            guard_closed_states(Sd, self.guarded, self.prep.closed_states)
        return Sd

    def widen(self, segments: list[int]) -> int:
        """Add the next-ranked unit to each of ``segments`` that has one left (and is not forced);
        returns how many were added."""
        added = []
        if self.blocks is None:
            return 0
        for i in segments:
            sel = self.selections[i]
            if sel.forced is None and sel.n_used < len(sel.candidates):
                sel.n_used += 1
                added.append(i)
        for i, block in zip(added, self._blocks(added) if added else []):
            self.blocks[i] = block
        return len(added)


def state_path(model, prep: Prepared, distances: StateDistances, Sd: np.ndarray, *, config: SynthesisConfig):
    """The best state path through ``Sd`` (eq. 3), repairing breaks.

    At a break (a row of all-infinite ``S^D``) the segments around it get their next-ranked units
    (the paper's repair, at most ``max_repairs`` rounds); where none is left, or ``repair`` is off,
    the transition constraint is lifted at that frame.

    Returns
    -------
    path : np.ndarray [shape=(L,)], int
    Sd, SD : np.ndarray [shape=(L, N)]
        The final state distances and accumulated distances.
    repairs : list of Repair
    """
    L = len(Sd)
    free = np.zeros(L, bool)
    T = model.states.transitions_
    SD, bp = accumulate(Sd, T, preds=prep.preds)
    repairs: list[Repair] = []
    rounds = 0
    # bounded by construction: at most max_repairs rounds add units, and every other round lifts
    # the constraint at a new frame (a frame already lifted that still breaks is an error)
    for _ in range(max(config.max_repairs, 0) + L + 1):
        b = first_break(SD)
        if b is None:
            break
        rounds += 1
        touched = [i for i, (a, z) in enumerate(distances.spans) if a <= b < z or a <= b - 1 < z]
        added = distances.widen(touched) if config.repair and rounds <= config.max_repairs else 0
        method = "units"
        if added == 0:
            if free[b]:
                raise ModelError(f"no state of the model has an example for frame {b}: the state path "
                                 "cannot be repaired", path=model.meta.get("path"))
            free[b] = True
            method = "all-states" if config.repair else "relaxed"
        if repairs and repairs[-1].frame == b and repairs[-1].method == method:
            repairs[-1].added += added
        else:
            repairs.append(Repair(frame=int(b), segments=touched, added=added, method=method))
        if added:
            Sd = distances.matrix()
        SD, bp = accumulate(Sd, T, free_rows=free, preds=prep.preds)
    else:
        raise ModelError(f"the state path still breaks after {rounds} repair rounds", path=model.meta.get("path"))
    return backtrack(SD, bp), Sd, SD, repairs


def state_occupancy(model, prep: Prepared, Sd: np.ndarray, path: np.ndarray, repairs, *, config: SynthesisConfig):
    """Each frame's state posteriors [shape=(L, N)] at ``config.posterior_temperature`` over the final ``Sd`` and
    the model's transitions, the breaks that :func:`state_path` lifted kept lifted; None at temperature 0 (the best
    ``path`` alone, the paper's)."""
    if config.posterior_temperature <= 0:
        return None
    free = np.zeros(len(Sd), bool)
    for r in repairs:
        if r.method != "units":
            free[r.frame] = True
    return state_posteriors(Sd, model.states.transitions_, temperature=config.posterior_temperature,
                            free_rows=free, path=path, preds=prep.preds,
                            probabilities=prep.transition_weights(config))


def contact_constraints(cm, segments: Segments, *, config: SynthesisConfig, fps: float, n_frames: int):
    """Frames that need contact [shape=(L,)], int8, and the :class:`~vsynth.stages.mlpg.Contact` for MLPG
    (None when contact is off or the model has no inner-lip contour)."""
    kinds = np.zeros(n_frames, np.int8)
    if not config.contact or not cm.available:
        return kinds, None
    kinds = contact_frames(segments, fps=fps, n_frames=n_frames, fraction=config.contact_fraction)
    if not config.contact_labiodental:
        kinds[kinds == LABIODENTAL] = 0
    kinds[~np.isin(kinds, list(cm.targets))] = 0
    f = np.flatnonzero(kinds)
    if not len(f):
        return kinds, None
    targets = np.stack([cm.targets[int(k)] for k in kinds[f]])
    # the mean squared deviation over the constrained pairs has standard deviation contact_sd_mm
    weights = np.stack([cm.masks[int(k)] for k in kinds[f]]) / (config.contact_sd_mm ** 2 * len(cm.pairs))
    return kinds, Contact(frames=f, rows=cm.G, offset=cm.g0, targets=targets, weights=weights)


def trajectory(model, prep: Prepared, path: np.ndarray, segments: Segments, *, config: SynthesisConfig,
               occupancy=None):
    """MLPG over the state path (eq. 4) with the contact term; with ``occupancy`` [shape=(L, N)] (the state
    posteriors, :func:`state_occupancy`) over their expected statistics instead.

    Returns
    -------
    positions, velocities : np.ndarray [shape=(L, k)]
        Shape PCA coefficients and their frame difference.
    contact : np.ndarray [shape=(L,)], int8
        The frames the contact term acted on (:func:`contact_constraints`).
    """
    L = len(path)
    contact, constraint = contact_constraints(prep.contact, segments, config=config, fps=model.fps, n_frames=L)
    try:
        positions = mlpg(path, prep.prec, contact=constraint, occupancy=occupancy)
    except np.linalg.LinAlgError as exc:
        raise ModelError(f"the trajectory cannot be solved: the state Gaussians are degenerate ({exc})",
                         path=model.meta.get("path")) from None
    velocities = np.empty_like(positions)
    velocities[1:] = positions[1:] - positions[:-1]
    velocities[0] = velocities[1] if L > 1 else 0.0
    return positions, velocities, contact
