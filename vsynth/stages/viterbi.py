"""State-distance Viterbi (method §4, eq. 2-3) with break repair.

* :func:`windowed` builds the 5-frame Gaussian-weighted feature windows ``u`` / ``v`` of eq. 2.
* :func:`segment_state_distances` and :func:`combine` fill ``S^d`` (L x N): for each target frame and state, the minimum
  window distance to the state's *contextually relevant* examples - the frames of the units
  selected for the target phones whose centre-to-centre span covers that frame (two overlapping
  units per frame, its own phone's and a neighbour's); ``inf`` where a state has none.
* :func:`accumulate` is eq. 3, ``S^D[i, j] = min_k(S^D[i-1, k] + T[k, j]) + S^d[i, j]`` with the
  binary transition matrix (0 observed / inf not), keeping back-pointers; :func:`backtrack`
  traces the best path; :func:`first_break` finds the first row of all-infinite S^D, where the
  caller adds the next-ranked units (see :mod:`vsynth.synthesis`).
* :func:`state_posteriors` (beyond the paper) is the soft counterpart of eq. 3: forward-backward over the same
  ``S^d`` and the steps ``T`` allows, weighed by the corpus's step frequencies (an HMM), each state's posterior
  occupancy per frame at a temperature, for MLPG's expected statistics.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["gaussian_window", "windowed", "segment_state_distances", "range_state_distances",
           "range_state_distances_many", "combine", "accumulate",
           "backtrack", "first_break", "state_likelihoods", "state_posteriors", "step_weights"]


def gaussian_window(width: int = 5, sigma: float = 1.0) -> np.ndarray:
    """Weights alpha(-w/2 .. w/2) [shape=(width,)], alpha(0) = 1."""
    half = width // 2
    k = np.arange(-half, half + 1)
    return np.exp(-0.5 * (k / sigma) ** 2)


def windowed(features: np.ndarray, offsets: np.ndarray, *, width: int = 5, sigma: float = 1.0) -> np.ndarray:
    """Stack each frame with its neighbours, weighted by a Gaussian [shape=(n, width * d)].

    Neighbours are clamped at sentence boundaries (``offsets``), so a window never mixes
    two sentences.
    """
    n, d = features.shape
    alpha = gaussian_window(width, sigma).astype(np.float32)
    half = width // 2
    sent = np.searchsorted(offsets, np.arange(n), side="right") - 1
    lo, hi = offsets[sent], offsets[sent + 1] - 1
    out = np.empty((n, width * d), np.float32)
    idx = np.arange(n)
    for w, k in enumerate(range(-half, half + 1)):
        src = np.clip(idx + k, lo, hi)
        out[:, w * d:(w + 1) * d] = alpha[w] * features[src]
    return out


def segment_state_distances(U: np.ndarray, V: np.ndarray, labels: np.ndarray, n_states: int,
                            mask: np.ndarray | None = None) -> np.ndarray:
    """Per-state minimum distances between target windows and example windows.

    Parameters
    ----------
    U : np.ndarray [shape=(n, w)]
        Target windows.
    V : np.ndarray [shape=(m, w)]
        Example windows.
    labels : np.ndarray [shape=(m,)], int
        State of each example.
    n_states : int
    mask : np.ndarray [shape=(n, m)], bool, optional
        Which examples are relevant to which target row (default: all to all).

    Returns
    -------
    np.ndarray [shape=(n, n_states)], inf where a state has no example.
    """
    from vsynth.stages.manifold import pairwise_distances

    D = pairwise_distances(U, V)
    if mask is not None:
        D[~mask] = np.inf
    out = np.full((len(U), n_states), np.inf, np.float32)
    if len(V):
        order = np.argsort(labels, kind="stable")
        lab = labels[order]
        starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
        out[:, lab[starts]] = np.minimum.reduceat(D[:, order], starts, axis=1)
    return out


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _range_state_minima(U, V, labels, lo, hi, out):  # pragma: no cover - compiled
    # out[r, labels[e]] = min ||U[r] - V[e]|| over e in lo[k, r]..hi[k, r] (inclusive) for every k;
    # "reassoc" lets the sum over the window's dimensions use the vector units (no flag assumes finite values)
    w = U.shape[1]
    for k in range(lo.shape[0]):
        for r in range(U.shape[0]):
            for e in range(lo[k, r], hi[k, r] + 1):
                s = 0.0
                for c in range(w):
                    t = np.float64(U[r, c]) - np.float64(V[e, c])
                    s += t * t
                d = np.float32(np.sqrt(s))
                j = labels[e]
                if d < out[r, j]:
                    out[r, j] = d
    return out


def range_state_distances(U: np.ndarray, V: np.ndarray, labels: np.ndarray, n_states: int, lo: np.ndarray,
                          hi: np.ndarray) -> np.ndarray:
    """:func:`segment_state_distances` when each target row's relevant examples are runs of frames.

    Parameters
    ----------
    U : np.ndarray [shape=(n, w)]
        Target windows.
    V : np.ndarray [shape=(F, w)], float32
        Every example window (the corpus's).
    labels : np.ndarray [shape=(F,)], int
        State of each example.
    lo, hi : np.ndarray [shape=(K, n)], int
        Row ``r``'s relevant examples are ``V[lo[k, r]:hi[k, r] + 1]`` for each ``k`` (empty where
        ``hi < lo``).

    Returns
    -------
    np.ndarray [shape=(n, n_states)], float32, inf where a state has no relevant example.  The distances
    are summed in float64 from the differences: within float32 rounding of
    :func:`segment_state_distances` (which expands ``|u|^2 + |v|^2 - 2 u.v`` in float32).
    """
    out = np.full((len(U), n_states), np.inf, np.float32)
    lo = np.ascontiguousarray(lo, np.int64).reshape(-1, len(U))
    hi = np.ascontiguousarray(hi, np.int64).reshape(-1, len(U))
    if lo.size and (lo.min() < 0 or hi.max() >= len(V)):
        raise ValueError(f"example ranges reach outside the {len(V)} examples")
    return _range_state_minima(np.ascontiguousarray(U, np.float32), np.ascontiguousarray(V, np.float32),
                               np.ascontiguousarray(labels), lo, hi, out)


@numba.njit(cache=True, nogil=True)
def _range_state_minima_many(U, V, labels, rows, runs, lo, hi, optr, out, rptr):  # pragma: no cover - compiled
    # block s: _range_state_minima of target rows rows[s, 0]:rows[s, 1] with runs[s] runs per row (flattened in
    # lo/hi from optr[s]) into out[rptr[s]:rptr[s + 1]]
    for s in range(rows.shape[0]):
        n = rows[s, 1] - rows[s, 0]
        _range_state_minima(U[rows[s, 0]:rows[s, 1]], V, labels, lo[optr[s]:optr[s + 1]].reshape((runs[s], n)),
                            hi[optr[s]:optr[s + 1]].reshape((runs[s], n)), out[rptr[s]:rptr[s + 1]])
    return out


def range_state_distances_many(U: np.ndarray, V: np.ndarray, labels: np.ndarray, n_states: int,
                               blocks: list[tuple[int, int, np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """:func:`range_state_distances` of several blocks of target rows in one compiled call: block ``(a, b, lo,
    hi)`` is ``range_state_distances(U[a:b], V, labels, n_states, lo, hi)`` (the same values to the bit)."""
    rows = np.array([(a, b) for a, b, _, _ in blocks], np.int64).reshape(-1, 2)
    los = [np.asarray(lo, np.int64).reshape(-1, b - a) for a, b, lo, _ in blocks]
    his = [np.asarray(hi, np.int64).reshape(-1, b - a) for a, b, _, hi in blocks]
    runs = np.array([len(x) for x in los], np.int64)
    sizes = np.array([x.size for x in los], np.int64)
    optr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    rptr = np.concatenate([[0], np.cumsum(rows[:, 1] - rows[:, 0])]).astype(np.int64)
    lo = np.concatenate([x.ravel() for x in los]) if blocks else np.zeros(0, np.int64)
    hi = np.concatenate([x.ravel() for x in his]) if blocks else np.zeros(0, np.int64)
    if lo.size and (lo.min() < 0 or hi.max() >= len(V)):
        raise ValueError(f"example ranges reach outside the {len(V)} examples")
    if len(rows) and (rows.min() < 0 or rows.max() > len(U) or (rows[:, 1] < rows[:, 0]).any()):
        raise ValueError(f"target rows reach outside the {len(U)} rows")
    out = np.full((int(rptr[-1]), n_states), np.inf, np.float32)
    _range_state_minima_many(np.ascontiguousarray(U, np.float32), np.ascontiguousarray(V, np.float32),
                             np.ascontiguousarray(labels), rows, runs, lo, hi, optr, out, rptr)
    return [out[a:b] for a, b in zip(rptr[:-1], rptr[1:])]


def combine(L: int, n_states: int, spans, blocks) -> np.ndarray:
    """Re-assemble ``S^d`` from per-segment blocks."""
    Sd = np.full((L, n_states), np.inf, np.float32)
    for (a, b), blk in zip(spans, blocks):
        np.minimum(Sd[a:b], blk, out=Sd[a:b])
    return Sd


@numba.njit(cache=True, nogil=True)
def _accumulate(Sd, pred_ptr, pred_idx, free_rows):  # pragma: no cover - compiled
    L, N = Sd.shape
    SD = np.full((L, N), np.inf)
    bp = np.full((L, N), -1, np.int32)
    for j in range(N):
        SD[0, j] = Sd[0, j]
    for i in range(1, L):
        if free_rows[i]:
            # a repaired break: any state may follow any state here
            k_best = 0
            v_best = np.inf
            for k in range(N):
                if SD[i - 1, k] < v_best:
                    v_best = SD[i - 1, k]
                    k_best = k
            for j in range(N):
                if Sd[i, j] < np.inf and v_best < np.inf:
                    SD[i, j] = v_best + Sd[i, j]
                    bp[i, j] = k_best
            continue
        for j in range(N):
            if not Sd[i, j] < np.inf:
                continue
            best = np.inf
            arg = -1
            for p in range(pred_ptr[j], pred_ptr[j + 1]):
                k = pred_idx[p]
                v = SD[i - 1, k]
                if v < best:
                    best = v
                    arg = k
            if arg >= 0:
                SD[i, j] = best + Sd[i, j]
                bp[i, j] = arg
    return SD, bp


def predecessors(transitions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists of the states ``k`` with ``T[k, j]`` finite, for each ``j``."""
    Tt = np.asarray(transitions, bool).T
    counts = Tt.sum(1)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    idx = np.nonzero(Tt)[1].astype(np.int64)
    return ptr, idx


def accumulate(Sd: np.ndarray, transitions: np.ndarray, *, free_rows: np.ndarray | None = None,
               preds=None) -> tuple[np.ndarray, np.ndarray]:
    """Accumulated distance ``S^D`` and back-pointers (eq. 3).

    Parameters
    ----------
    Sd : np.ndarray [shape=(L, N)]
    transitions : np.ndarray [shape=(N, N)], bool
        ``T[k, j]`` True where the step k -> j was observed (cost 0), False = inf.
    free_rows : np.ndarray [shape=(L,)], bool, optional
        Rows where the transition constraint is lifted (last-resort repair).

    Returns
    -------
    SD : np.ndarray [shape=(L, N)]
    backpointers : np.ndarray [shape=(L, N)], int32 (-1 where SD is inf)
    """
    from vsynth.errors import ModelError

    Sd = np.asarray(Sd, np.float64)
    if Sd.ndim != 2 or len(Sd) == 0:
        raise ModelError(f"the state distance matrix has shape {Sd.shape}; expected (frames, states)")
    if np.isnan(Sd).any() or (Sd == -np.inf).any():
        raise ModelError("the state distances are not finite (NaN): non-finite features or model data")
    N = Sd.shape[1]
    if transitions is not None and np.shape(transitions) != (N, N):
        raise ModelError(f"the transition matrix has shape {np.shape(transitions)} but there are {N} states")
    ptr, idx = preds if preds is not None else predecessors(transitions)
    ptr, idx = np.asarray(ptr, np.int64), np.asarray(idx, np.int64)
    if ptr.shape != (N + 1,) or ptr[0] != 0 or ptr[-1] != len(idx) or (np.diff(ptr) < 0).any() \
            or (idx.size and (idx.min() < 0 or idx.max() >= N)):
        raise ModelError(f"the predecessor lists do not match the {N} states")
    free = np.zeros(len(Sd), np.bool_) if free_rows is None else np.asarray(free_rows, np.bool_)
    if free.shape != (len(Sd),):
        raise ValueError(f"free_rows has shape {free.shape}; expected ({len(Sd)},)")
    return _accumulate(np.ascontiguousarray(Sd), ptr, idx, free)


def first_break(SD: np.ndarray) -> int | None:
    """First row where every accumulated distance is infinite, or None."""
    dead = ~np.isfinite(SD).any(axis=1)
    return int(np.argmax(dead)) if dead.any() else None


def backtrack(SD: np.ndarray, bp: np.ndarray) -> np.ndarray:
    """The minimum-distance state path [shape=(L,)], ending in ``argmin SD[-1]``."""
    L = len(SD)
    path = np.empty(L, np.int64)
    path[-1] = int(np.argmin(SD[-1]))
    for i in range(L - 1, 0, -1):
        path[i - 1] = bp[i, path[i]]
    return path


@numba.njit(cache=True, nogil=True)
def _forward_backward(E, pred_ptr, pred_idx, pred_w, free_rows):  # pragma: no cover - compiled
    # scaled forward-backward over the predecessor lists, step p weighing pred_w[p]; returns the unnormalised
    # posteriors and whether no row lost all its mass
    L, N = E.shape
    alpha = np.zeros((L, N))
    s = 0.0
    for j in range(N):
        s += E[0, j]
    if not s > 0:
        return alpha, False
    for j in range(N):
        alpha[0, j] = E[0, j] / s
    for i in range(1, L):
        if free_rows[i]:
            tot = 0.0
            for k in range(N):
                tot += alpha[i - 1, k]
            for j in range(N):
                alpha[i, j] = tot * E[i, j]
        else:
            for j in range(N):
                if E[i, j] > 0:
                    acc = 0.0
                    for p in range(pred_ptr[j], pred_ptr[j + 1]):
                        acc += alpha[i - 1, pred_idx[p]] * pred_w[p]
                    alpha[i, j] = acc * E[i, j]
        s = 0.0
        for j in range(N):
            s += alpha[i, j]
        if not s > 0:
            return alpha, False
        for j in range(N):
            alpha[i, j] /= s
    gamma = np.empty((L, N))
    beta = np.ones(N)
    nxt = np.empty(N)
    m = np.empty(N)
    for j in range(N):
        gamma[L - 1, j] = alpha[L - 1, j]
    for i in range(L - 1, 0, -1):
        for j in range(N):
            m[j] = beta[j] * E[i, j]
        if free_rows[i]:
            tot = 0.0
            for j in range(N):
                tot += m[j]
            for k in range(N):
                nxt[k] = tot
        else:
            for k in range(N):
                nxt[k] = 0.0
            for j in range(N):
                if m[j] > 0:
                    for p in range(pred_ptr[j], pred_ptr[j + 1]):
                        nxt[pred_idx[p]] += m[j] * pred_w[p]
        top = 0.0
        for k in range(N):
            if nxt[k] > top:
                top = nxt[k]
        if not top > 0:
            return gamma, False
        for k in range(N):
            beta[k] = nxt[k] / top
            gamma[i - 1, k] = alpha[i - 1, k] * beta[k]
    return gamma, True


def step_weights(ptr: np.ndarray, idx: np.ndarray, probabilities: np.ndarray | None) -> np.ndarray:
    """The weight of each step of the predecessor lists ``(ptr, idx)`` [shape=(len(idx),)], float64:
    ``probabilities[k, j]`` for the step from ``idx[p] = k`` into ``j``; all 1 when ``probabilities`` is None."""
    if probabilities is None:
        return np.ones(len(idx))
    j = np.repeat(np.arange(len(ptr) - 1), np.diff(ptr))
    return np.ascontiguousarray(np.asarray(probabilities, np.float64)[idx, j])


POSTERIOR_FLOOR = 0.1
""":func:`state_posteriors` drops the states whose posterior is below this share of their frame's largest (chosen on
validation, ``scripts/choose_posterior.py``: 0.01, 0.03 and 0.1 within 0.03 mm² of each other; 0.1 sums fewest
states)."""


def state_likelihoods(Sd: np.ndarray, *, scale: float) -> np.ndarray:
    """``S^d`` [shape=(L, N)] (or one row [shape=(N,)]) read as a negative log-likelihood: ``exp(-(S^d - its row's
    least) / scale)``, so each row's best state is 1 and an infinite distance 0 (a row without a finite entry: all
    0), float64; what :func:`state_posteriors` and live mode's fixed-lag posteriors weigh the states by."""
    Sd = np.asarray(Sd, np.float64)
    finite = np.isfinite(Sd)
    lo = np.where(finite, Sd, np.inf).min(axis=-1, keepdims=True)
    lo = np.where(np.isfinite(lo), lo, 0.0)
    return np.where(finite, np.exp(-(np.where(finite, Sd, 0.0) - lo) / scale), 0.0)


def state_posteriors(Sd: np.ndarray, transitions: np.ndarray, *, temperature: float,
                     free_rows: np.ndarray | None = None, path: np.ndarray | None = None,
                     floor: float = POSTERIOR_FLOOR, preds=None, probabilities: np.ndarray | None = None) -> np.ndarray:
    """Each state's posterior occupancy per frame [shape=(L, N)], float64, rows summing to 1 (beyond the paper).

    Eq. 3 keeps the single best path; this is its soft counterpart: ``S^d`` read as a negative log-likelihood at
    ``temperature`` (in units of the median finite ``S^d``, so it means the same for every front end and prior
    weight), ``p(frame | state) = exp(-S^d / (temperature * median))``, the steps ``T`` allows weighed by
    ``probabilities`` (an HMM's transition matrix, :func:`vsynth.stages.states.transition_probabilities`; None:
    every allowed step weighs 1), and forward-backward gives ``p(state at frame | all frames)``.  Rows in
    ``free_rows`` (a repaired break, where eq. 3 lets any state follow any) allow every step.  Occupancies below
    ``floor`` times their row's largest are dropped and each row renormalised, so MLPG's expected statistics sum a
    few states per frame.

    Where the scaled forward pass loses every state of a row (an underflow at a very small temperature), the
    rows fall back to ``path`` (one-hot; the best path of eq. 3), which is required then.  ``preds``: the
    transitions' predecessor lists (:func:`predecessors`), when the caller has them.
    """
    if temperature <= 0:
        raise ValueError(f"temperature={temperature} must be positive")
    Sd = np.asarray(Sd, np.float64)
    L, N = Sd.shape
    finite = np.isfinite(Sd)
    scale = float(np.median(Sd[finite])) if finite.any() else 1.0
    scale = max(scale, 1e-12) * float(temperature)
    E = state_likelihoods(Sd, scale=scale)
    ptr, idx = preds if preds is not None else predecessors(transitions)
    ptr, idx = np.asarray(ptr, np.int64), np.asarray(idx, np.int64)
    free = np.zeros(L, np.bool_) if free_rows is None else np.asarray(free_rows, np.bool_)
    gamma, ok = _forward_backward(np.ascontiguousarray(E), ptr, idx, step_weights(ptr, idx, probabilities),
                                  np.ascontiguousarray(free))
    if not ok:
        if path is None:
            raise ValueError("the state posteriors underflow at this temperature and no best path was given")
        gamma = np.zeros((L, N))
        gamma[np.arange(L), np.asarray(path, np.int64)] = 1.0
        return gamma
    gamma[gamma < floor * gamma.max(axis=1, keepdims=True)] = 0.0
    gamma /= gamma.sum(axis=1, keepdims=True)
    return gamma
