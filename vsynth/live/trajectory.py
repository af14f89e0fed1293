"""Live mode's incremental MLPG (:class:`IncrementalTrajectory`): decided states in, positions out.

Each decided frame's position is its row of :func:`vsynth.stages.mlpg.mlpg` over the ``window`` decided
states ending at it and the ``lookahead`` frames after it that have rows (the frames the Viterbi lag has not
decided yet, with their posteriors so far; without them the position would follow only the states before it:
+1.0 mm² of LVE in an offline simulation), with the offline contact term
(:func:`vsynth.synthesis.stages.contact_constraints`, from the phones known so far), so the output does
not depend on how the audio was chunked.  Under load (:mod:`vsynth.live.shed`, level >= 1) one solve per
push covers all its new frames instead.
"""

from __future__ import annotations

import numpy as np

from vsynth.stages.mlpg import Contact, expected_tables, mlpg
from vsynth.synthesis.stages import contact_constraints

__all__ = ["IncrementalTrajectory"]


class IncrementalTrajectory:
    """The decided states, their positions and contact kinds, extended push by push.

    Parameters
    ----------
    prep : Prepared
        :func:`vsynth.synthesis.prepare.prepare` of the model and config.
    config : SynthesisConfig
    fps : float
    n_components : int
        Shape PCA coefficients per frame.
    window : int
        Decided frames each solve covers, up to the frame solved for.
    lookahead : int
        Frames after it each solve also covers, when they have rows: decided ones, or the ``ahead`` of
        :meth:`extend` (live mode passes its Viterbi lag).
    """

    def __init__(self, prep, config, *, fps: float, n_components: int, window: int, lookahead: int = 0):
        self._prep, self.config, self.fps, self.window = prep, config, float(fps), int(window)
        self.lookahead = int(lookahead)
        self.states: list[int] = []
        self._pos: list[np.ndarray] = [np.zeros((0, n_components), np.float32)]
        self._contact: list[np.ndarray] = [np.zeros(0, np.int8)]
        self.solved = 0.0  # solves of the last :meth:`extend`, in windows (a longer one counts in proportion)
        # the decided frames' state posteriors, if given, and their rows of expected_tables (the last ones only:
        # each frame's row is computed once, when it is decided, and read by every window that covers it)
        self._occ = _Rows(np.float32)
        self._exp = _Rows(np.float64)
        self._ahead_states: list[int] = []  # the most likely states of the frames ahead (their rows staged)

    @property
    def positions(self) -> np.ndarray:
        """Shape PCA coefficients of the decided frames [shape=(n, k)]."""
        if len(self._pos) > 1:
            self._pos = [np.concatenate(self._pos)]
        return self._pos[0]

    @property
    def contact(self) -> np.ndarray:
        """Contact kind of each decided frame [shape=(n,)], int8 (as ``trace.contact``)."""
        if len(self._contact) > 1:
            self._contact = [np.concatenate(self._contact)]
        return self._contact[0]

    def extend(self, new: list[int], phones, received_s: float, *, per_push: bool = False,
               occupancy: np.ndarray | None = None, ahead: np.ndarray | None = None) -> np.ndarray:
        """Add the decided states ``new``; returns their positions [shape=(len(new), k)].

        ``phones`` (a :class:`~vsynth.live.stream.PhoneStream`) gives the contact term's phones known
        when ``received_s`` of audio had arrived; ``per_push``: one solve for all of ``new``.  ``occupancy``
        [shape=(len(new), N)]: their state posteriors (:class:`~vsynth.live.posteriors.FixedLagPosteriors`),
        which MLPG then blends instead of following the states (given for every push or for none).
        ``ahead`` [shape=(a, N)]: the posteriors of the frames after them that are not decided yet (the Viterbi
        lag's), given with ``occupancy``: each frame's solve then reaches up to ``lookahead`` frames past it, as
        an offline solve sees the frames that follow (without them a frame's position follows the states before
        it alone)."""
        n0 = len(self.states)
        self.states.extend(int(s) for s in new)
        end = len(self.states)
        span = max(self.window, len(new) + 1) if per_push else self.window
        first = max((end if per_push else n0 + 1) - span, 0)
        n_ahead = 0
        if occupancy is not None:
            keep = min(first, end - self.window)  # no later solve reaches before this frame
            self._occ.append(np.asarray(occupancy, np.float32), keep=keep)
            self._exp.append(expected_tables(self._prep.prec, self._occ.rows(n0, end)), keep=keep)
            if ahead is not None and len(ahead) and new:
                n_ahead = len(ahead)
                self._occ.stage(ahead)  # after the decided rows, until the next append
                self._exp.stage(expected_tables(self._prep.prec, self._occ.rows(end, end + n_ahead)))
                self._ahead_states = [int(s) for s in np.argmax(ahead, axis=1)]
        # every segment that reaches a frame of these windows has begun (the decided frames lag the
        # audio, and the frames ahead are the newest rows'), so the contact term does not depend on the chunking
        kinds, cons = contact_constraints(self._prep.contact, phones.known(received_s, since=first / self.fps - 1.0),
                                          config=self.config, fps=self.fps, n_frames=end + n_ahead)
        self._contact.append(kinds[n0:end])
        self.solved = max((end + n_ahead - first) / self.window, 1.0) if per_push else float(len(new))
        if per_push:
            pos = self._solve(first, end + n_ahead, cons)[n0 - first:end - first]
        else:
            # frame e - 1's solve: the window ending at it, and as many frames after it as have rows
            reach = self.lookahead
            pos = np.stack([self._solve(max(e - self.window, 0), min(e + reach, end + n_ahead), cons)
                            [e - 1 - max(e - self.window, 0)] for e in range(n0 + 1, end + 1)]) \
                if new else np.zeros((0, self._pos[0].shape[1]), np.float32)
        self._pos.append(pos.astype(np.float32))
        return pos

    def _solve(self, a: int, end: int, cons) -> np.ndarray:
        """MLPG over the decided states ``[a, end)`` with the contact constraints that fall in it."""
        sub = None
        if cons is not None:
            sel = (cons.frames >= a) & (cons.frames < end)
            if sel.any():
                sub = Contact(frames=cons.frames[sel] - a, rows=cons.rows, offset=cons.offset,
                              targets=cons.targets[sel], weights=cons.weights[sel])
        soft = self._occ.end > 0
        states = self.states[a:end] if end <= len(self.states) else \
            self.states[a:] + self._ahead_states[:end - len(self.states)]
        return mlpg(np.asarray(states, np.int64), self._prep.prec, contact=sub,
                    occupancy=self._occ.rows(a, end) if soft else None,
                    expected=self._exp.rows(a, end) if soft else None)


class _Rows:
    """Rows per decided frame, the latest ones only, in one growing array (so a window's rows are a view)."""

    def __init__(self, dtype):
        self._a = None
        self.start = self.end = 0  # the frames held: [start, end)
        self.staged = 0  # rows after end, readable until the next append (:meth:`stage`)
        self._dtype = dtype

    def append(self, rows: np.ndarray, *, keep: int) -> None:
        """Add the rows of the next frames and forget those before frame ``keep``."""
        rows = np.asarray(rows, self._dtype)
        if self._a is None:
            self._a = np.empty((max(64, 2 * len(rows)),) + rows.shape[1:], self._dtype)
        keep = min(max(keep, self.start), self.end)
        held = self.end - keep
        if (self.end - self.start) + len(rows) > len(self._a):
            # no room at the end: move the kept rows to the front (and grow when they would not fit)
            kept = self._a[keep - self.start:self.end - self.start].copy()
            if held + len(rows) > len(self._a):
                self._a = np.empty((2 * (held + len(rows)),) + rows.shape[1:], self._dtype)
            self._a[:held] = kept
            self.start = keep
        i = self.end - self.start
        self._a[i:i + len(rows)] = rows
        self.end += len(rows)
        self.staged = 0

    def stage(self, rows: np.ndarray) -> None:
        """Rows for the frames after the held ones, readable by :meth:`rows` until the next :meth:`append`."""
        rows = np.asarray(rows, self._dtype)
        self.append(rows, keep=self.start)  # room for them, then take them back
        self.end -= len(rows)
        self.staged = len(rows)

    def rows(self, a: int, b: int) -> np.ndarray:
        """The rows of frames ``[a, b)`` (a view)."""
        if not self.start <= a <= b <= self.end + self.staged:
            raise IndexError(f"frames {a}-{b} asked; frames {self.start}-{self.end + self.staged} are held")
        return self._a[a - self.start:b - self.start]
