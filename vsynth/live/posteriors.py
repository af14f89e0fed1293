"""Live mode's state posteriors (:class:`FixedLagPosteriors`): fixed-lag smoothing beside the fixed-lag Viterbi.

Offline, MLPG blends each frame's state posteriors from forward-backward over the whole utterance
(:func:`vsynth.stages.viterbi.state_posteriors`).  Live mode decides frame ``t`` when frame ``t + lag`` has
arrived, so it has the forward pass up to ``t`` and ``lag`` frames of the backward pass:
``p(state at t | frames up to t + lag)``, the fixed-lag smoother.  The same reading of ``S^d`` as a negative
log-likelihood at ``temperature`` times the median finite ``S^d``; live mode does not know the utterance's
median, so it takes the median of the rows' medians so far (each row is read once, when it arrives, so the
posteriors do not depend on how the audio was chunked).  The same floor as offline keeps a few states per frame.
"""

from __future__ import annotations

import heapq

import numpy as np

from vsynth.stages.viterbi import POSTERIOR_FLOOR, state_likelihoods

__all__ = ["FixedLagPosteriors"]


class FixedLagPosteriors:
    """The forward pass row by row, and each decided frame's posterior from it and the rows after it.

    Parameters
    ----------
    transitions : np.ndarray [shape=(N, N)]
        The weight of the step from state ``i`` to state ``j``, as offline: the transition probabilities
        (:func:`vsynth.stages.states.transition_probabilities`), or ``T`` itself (bool: every allowed step 1).
    temperature : float
        In units of the median finite ``S^d`` (> 0).
    floor : float
        Posteriors below ``floor`` times their frame's largest are dropped (as offline).
    """

    def __init__(self, transitions: np.ndarray, *, temperature: float, floor: float = POSTERIOR_FLOOR):
        if not temperature > 0:
            raise ValueError(f"temperature={temperature} must be positive")
        self._T = np.asarray(transitions, np.float64)
        self.temperature, self.floor = float(temperature), float(floor)
        self.N = len(self._T)
        self._median = RunningMedian()
        self._E: list[np.ndarray] = []      # each row's likelihoods (its best state: 1), rows from self.first on
        self._alpha: list[np.ndarray] = []  # the forward pass, normalised
        self._free: list[bool] = []         # rows where any state may follow any (a repaired break)
        self._prev: np.ndarray | None = None  # the newest row's forward pass (kept when every row is dropped)
        self.first = 0
        self.n_rows = 0

    def advance(self, row: np.ndarray, *, free: bool = False) -> None:
        """Add the state distances ``row`` [shape=(N,)] of the next frame."""
        row = np.asarray(row, np.float64)
        finite = np.isfinite(row)
        if finite.any():
            self._median.add(float(np.median(row[finite])))
            E = state_likelihoods(row, scale=max(self._median.value, 1e-12) * self.temperature)
        else:  # no state has evidence: every state equally likely
            E = np.ones(self.N)
        prev = self._prev
        if prev is None:
            a = E.copy()
        elif free:
            a = prev.sum() * E
        else:
            a = (prev @ self._T) * E
        total = a.sum()
        if not total > 0:  # nothing reachable has evidence: start again from this row
            a, total = E.copy(), E.sum()
        self._prev = a / total
        self._alpha.append(self._prev)
        self._E.append(E)
        self._free.append(bool(free))
        self.n_rows += 1

    def posterior(self, t: int, end: int) -> np.ndarray:
        """Frame ``t``'s posterior [shape=(N,)] given the rows up to ``end`` (``t <= end < n_rows``), float32."""
        if not self.first <= t <= end < self.n_rows:
            raise IndexError(f"frame {t} given rows up to {end}: rows {self.first}-{self.n_rows - 1} are kept")
        beta = np.ones(self.N)
        for u in range(end, t, -1):
            i = u - self.first
            w = beta * self._E[i]
            beta = np.full(self.N, w.sum()) if self._free[i] else self._T @ w
            top = beta.max()
            if not top > 0:  # the rows after t rule every state out: the forward pass alone
                beta = np.ones(self.N)
                break
            beta /= top
        g = self._alpha[t - self.first] * beta
        if not g.sum() > 0:
            g = self._alpha[t - self.first].copy()
        g[g < self.floor * g.max()] = 0.0
        return (g / g.sum()).astype(np.float32)

    def drop(self, before: int) -> None:
        """Forget the rows before ``before`` (decided frames are never read again)."""
        k = before - self.first
        if k > 0:
            del self._E[:k], self._alpha[:k], self._free[:k]
            self.first = before


class RunningMedian:
    """The median of the numbers added so far (``value``; nan before any), in O(log n) per number (two heaps), so
    a long stream's rows cost no more than its first ones."""

    def __init__(self):
        self._low: list[float] = []   # the smaller half, negated (a max-heap)
        self._high: list[float] = []  # the larger half

    def add(self, x: float) -> None:
        if self._low and x > -self._low[0]:
            heapq.heappush(self._high, x)
        else:
            heapq.heappush(self._low, -x)
        if len(self._low) > len(self._high) + 1:
            heapq.heappush(self._high, -heapq.heappop(self._low))
        elif len(self._high) > len(self._low):
            heapq.heappush(self._low, -heapq.heappop(self._high))

    @property
    def value(self) -> float:
        if not self._low:
            return float("nan")
        if len(self._low) > len(self._high):
            return -self._low[0]
        return 0.5 * (-self._low[0] + self._high[0])
