"""Maximum-likelihood parameter generation (method §4, eq. 4; Tokuda et al. / Brand).

Given a state per frame with Gaussian ``[position, velocity]`` statistics, find the position
trajectory ``c`` maximising ``sum_t log N(o_t; mu_t, C_t)`` where ``o_t = [c_t, c_t - c_{t-1}]``
(velocity = frame difference, as in the model).  The normal equations ``(W' P W) c = W' P mu``
are block-tridiagonal, solved by one banded Cholesky (:func:`scipy.linalg.solveh_banded`).

The first ``coupled_dims`` shape dimensions keep their full joint covariance (all positions
and velocities coupled: band width 2 d); the remaining dimensions use their own 2 x 2
position/velocity marginals and are solved together as one tridiagonal system.  With
``coupled_dims`` equal to the number of components the solve is the full joint one.

Contact (beyond the paper): :func:`mlpg` can add a soft constraint at chosen frames that drives
affine functions of the position (the inner-lip gaps, ``gap = G c + g0``) to target values,
i.e. the penalty ``w ||G c_t + g0 - target_t||^2``.  It is projected onto the coupled dimensions:
the other dimensions are solved first, their share of the gaps is held fixed, and the coupled
dimensions (which carry nearly all of the lip opening) absorb the rest.  The penalty adds
``w G_c' G_c`` to the diagonal block of each constrained frame, so the system keeps its band and
its cost.

Soft occupancy (beyond the paper): with ``occupancy`` (each frame's posterior over the states,
:func:`vsynth.stages.viterbi.state_posteriors`) instead of one state per frame, MLPG maximises the *expected*
log-likelihood ``sum_t sum_j g_tj log N(o_t; mu_j, C_j)``.  Its normal equations have the occupancy-weighted
precisions ``sum_j g_tj P_j`` and right-hand sides ``sum_j g_tj P_j mu_j``: every per-state table below is
linear in ``P_j`` and ``P_j mu_j``, so the soft system is the occupancy matrix times the same tables (one
sparse product each) with the band and the solve unchanged.  A one-hot occupancy gives the hard path's system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded

from vsynth.threads import one_blas_thread

__all__ = ["mlpg", "StatePrecisions", "Contact", "expected_tables"]


@dataclass(frozen=True)
class Contact:
    """Soft constraints for :func:`mlpg`: at frame ``t = frames[i]`` the penalty
    ``sum_j weights[i, j] (rows[j] @ c_t + offset[j] - targets[i, j])^2``.

    Attributes
    ----------
    frames : np.ndarray [shape=(n,)], int
        Distinct frames.
    rows : np.ndarray [shape=(p, k)]
    offset : np.ndarray [shape=(p,)]
    targets : np.ndarray [shape=(n, p)]
    weights : np.ndarray [shape=(n, p)]
        Precision of each constraint (1 / variance, in the constrained quantity's units; 0 = free).
    """

    frames: np.ndarray
    rows: np.ndarray
    offset: np.ndarray
    targets: np.ndarray
    weights: np.ndarray


class StatePrecisions:
    """Per-state precision matrices for MLPG, computed once per model.

    Parameters
    ----------
    means : np.ndarray [shape=(N, 2k)]
    covariances : np.ndarray [shape=(N, 2k, 2k)]
    coupled_dims : int
        How many leading shape dimensions are solved jointly.
    """

    def __init__(self, means: np.ndarray, covariances: np.ndarray, coupled_dims: int):
        N, two_k = means.shape
        k = two_k // 2
        m = int(min(max(coupled_dims, 0), k))
        self.k, self.m = k, m
        self.mu_p = means[:, :k].astype(np.float64)
        self.mu_v = means[:, k:].astype(np.float64)
        # only the blocks used are taken to float64 (exact, so the same bits as converting the whole array,
        # without its (N, 2k, 2k) float64 copy: 64 MB of fresh memory on the default model, 0.2 s in a new process)
        self.N = N
        if m:
            idx = np.r_[0:m, k:k + m]
            Cc = covariances[:, idx][:, :, idx].astype(np.float64)
            self.P = np.linalg.inv(Cc)                                # (N, 2m, 2m)
            self.P0 = np.linalg.inv(Cc[:, :m, :m])                    # position only, first frame
            self._coupled_columns()
        rest = np.arange(m, k)
        if len(rest):
            a = covariances[:, rest, rest].astype(np.float64)         # var(position)
            b = covariances[:, rest, rest + k].astype(np.float64)     # cov(position, velocity)
            c = covariances[:, rest + k, rest + k].astype(np.float64)  # var(velocity)
            det = a * c - b * b
            self.r_pp, self.r_pv, self.r_vv = c / det, -b / det, a / det
            self.r0 = 1.0 / a
            mp, mv = self.mu_p[:, rest], self.mu_v[:, rest]
            self.ap = self.r_pp * mp + self.r_pv * mv                  # per-state right-hand sides
            self.av = self.r_pv * mp + self.r_vv * mv
            self.b0_rest = self.r0 * mp
        self.rest = rest

    def packed(self) -> tuple[np.ndarray, dict]:
        """Every per-frame table side by side [shape=(N, columns)] for soft occupancy's one product, and where
        each is: ``{name: (first column, end, mask)}`` (``mask`` [shape=table.shape[1:]]: the entries kept, those
        not zero for every state, for the banded blocks; None: all).  Built once."""
        if getattr(self, "_packed", None) is None:
            names = (("C1", "Cv", "a_p", "a_v") if self.m else ()) + \
                (("r_pp", "r_pv", "r_vv", "ap", "av") if len(self.rest) else ())
            parts, layout, col = [], {}, 0
            for name in names:
                t = getattr(self, name)
                mask = (t != 0).any(axis=0) if name in ("C1", "Cv") else None
                flat = t[:, mask] if mask is not None else t.reshape(len(t), -1)
                parts.append(flat)
                layout[name] = (col, col + flat.shape[1], mask)
                col += flat.shape[1]
            self._packed = (np.ascontiguousarray(np.concatenate(parts, axis=1)), layout)
        return self._packed

    def _coupled_columns(self) -> None:
        """Each state's share of the coupled system in banded storage, so that :func:`mlpg` only adds
        two per-state tables per frame (no per-frame block algebra).

        The system's column block ``t`` in upper banded storage (``ab[u + i - j, j] = A[i, j]``, ``u = 2m - 1``)
        is ``C1[s_t] + Cv[s_t+1]``: ``C1`` holds the state's diagonal block ``Ppp + Ppv + Pvp + Pvv`` and the
        coupling to frame ``t - 1``, ``-(Pvp + Pvv)``; ``Cv`` the next frame's ``Pvv``.  The first frame has
        ``C0`` (position only, no coupling) instead of ``C1``.  Stored transposed, [shape=(N, m, 2m)]: a frame's
        column block is one contiguous row block, and the stacked blocks are LAPACK's Fortran-order ``ab``.
        Sums are formed in the order of the dense formulation, so the matrix is the same to the bit.
        """
        m = self.m
        P = self.P
        Ppp, Ppv, Pvp, Pvv = P[:, :m, :m], P[:, :m, m:], P[:, m:, :m], P[:, m:, m:]
        u = 2 * m - 1
        p, q = np.triu_indices(m)
        pp, qq = (g.ravel() for g in np.meshgrid(np.arange(m), np.arange(m), indexing="ij"))
        N = len(P)
        self.C1 = np.zeros((N, m, 2 * m))
        self.Cv = np.zeros((N, m, 2 * m))
        self.C0 = np.zeros((N, m, 2 * m))
        self.C1[:, q, u + p - q] = (Ppp + Ppv + Pvp + Pvv)[:, p, q]
        self.C1[:, qq, u + pp - qq - m] = (-(Pvp + Pvv))[:, pp, qq]
        self.Cv[:, q, u + p - q] = Pvv[:, p, q]
        self.C0[:, q, u + p - q] = self.P0[:, p, q]
        self.band_index = (q, u + p - q, p)                        # where a diagonal block's (p, q) goes
        mu = np.concatenate([self.mu_p[:, :m], self.mu_v[:, :m]], axis=1)
        a = np.einsum("tij,tj->ti", P, mu)                         # P_s mu_s
        self.a_p, self.a_v = a[:, :m], a[:, m:]
        self.b0 = np.einsum("tij,tj->ti", self.P0, self.mu_p[:, :m])


class _Rows:
    """Per-state tables of :class:`StatePrecisions` read at each frame, by name: ``table[states]`` for a path;
    for soft occupancy the frames' rows of :func:`expected_tables` (every table at once), unpacked per table.
    :meth:`first` reads the first frame's tables (its occupancy's non-zero states only)."""

    def __init__(self, precisions: StatePrecisions, states: np.ndarray, occupancy, expected=None):
        self.pr, self.s, self.g = precisions, states, occupancy
        if occupancy is not None:
            self.layout = precisions.packed()[1]
            self.prod = expected_tables(precisions, occupancy) if expected is None else expected
            g0 = occupancy[0]
            g0 = np.asarray(g0.todense()).ravel() if hasattr(g0, "todense") else np.asarray(g0, np.float64)
            self.nz0 = np.flatnonzero(g0)
            self.w0 = g0[self.nz0]

    def __call__(self, name: str) -> np.ndarray:
        table = getattr(self.pr, name)
        if self.g is None:
            return table[self.s]
        a, z, mask = self.layout[name]
        if mask is None:
            return self.prod[:, a:z].reshape((len(self.prod),) + table.shape[1:])
        out = np.zeros((len(self.prod),) + table.shape[1:])
        out[:, mask] = self.prod[:, a:z]
        return out

    def first(self, name: str) -> np.ndarray:
        table = getattr(self.pr, name)
        if self.g is None:
            return table[self.s[0]]
        return (self.w0 @ table[self.nz0].reshape(len(self.nz0), -1)).reshape(table.shape[1:])


def _sparse_occupancy(occupancy, N: int):
    from scipy import sparse

    g = sparse.csr_matrix(occupancy, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != N:
        raise ValueError(f"occupancy has shape {g.shape}; expected (frames, {N})")
    return g


def expected_tables(precisions: StatePrecisions, occupancy) -> np.ndarray:
    """Each frame's occupancy-weighted per-state tables, side by side as :meth:`StatePrecisions.packed`: the soft
    system's per-frame sums, one sparse product for all frames.

    A frame's row depends on its own occupancy only, so a caller that solves overlapping windows (live mode's
    :class:`~vsynth.live.trajectory.IncrementalTrajectory`) computes each frame's row once and passes the
    window's rows to :func:`mlpg` as ``expected``.

    Parameters
    ----------
    precisions : StatePrecisions
    occupancy : np.ndarray or scipy sparse matrix [shape=(L, N)]

    Returns
    -------
    np.ndarray [shape=(L, columns)], float64
    """
    table = precisions.packed()[0]
    if not hasattr(occupancy, "todense") and np.ndim(occupancy) == 2 and len(occupancy) <= 4:
        # a few rows (live mode's new frames): the products over each row's non-zero states, without a sparse
        # matrix's construction
        g = np.asarray(occupancy, np.float64)
        if g.shape[1] != precisions.N:
            raise ValueError(f"occupancy has shape {g.shape}; expected (frames, {precisions.N})")
        out = np.empty((len(g), table.shape[1]))
        for i, row in enumerate(g):
            nz = np.flatnonzero(row)
            out[i] = row[nz] @ table[nz]
        return out
    return np.asarray(_sparse_occupancy(occupancy, precisions.N) @ table)


def _uncoupled(pr: StatePrecisions, s: np.ndarray, take: _Rows) -> np.ndarray:
    """The dimensions beyond the coupled ones [shape=(L, r)]: one tridiagonal system per dimension (its own 2 x 2
    position/velocity precisions), stacked dimension-major with zero coupling between them, solved at once."""
    L, r = len(s), len(pr.rest)
    rpp, rpv, rvv = take("r_pp"), take("r_pv"), take("r_vv")   # (L, r)
    ap, av = take("ap"), take("av")                              # each state's right-hand sides, per frame
    diag = rpp + 2 * rpv + rvv
    diag[0] = take.first("r0")
    diag[:-1] += rvv[1:]
    off = -(rpv[1:] + rvv[1:])                # A[t-1, t]
    b = ap + av
    b[0] = take.first("b0_rest")
    b[:-1] -= av[1:]
    ab = np.zeros((2, L * r))
    ab[1] = diag.T.ravel()
    up = np.zeros((r, L))
    up[:, 1:] = off.T
    ab[0] = up.ravel()
    with one_blas_thread():
        return solveh_banded(ab, b.T.ravel(), check_finite=False).reshape(r, L).T


def mlpg(states: np.ndarray, precisions: StatePrecisions, *, contact: Contact | None = None,
         occupancy=None, expected: np.ndarray | None = None) -> np.ndarray:
    """Smooth position trajectory for a state sequence.

    Parameters
    ----------
    states : np.ndarray [shape=(L,)], int
    precisions : StatePrecisions
    contact : Contact, optional
        Soft constraints on affine functions of the positions at some frames (needs at least
        one coupled dimension; ignored otherwise).
    occupancy : np.ndarray or scipy sparse matrix [shape=(L, N)], optional
        Each frame's posterior over the states (rows sum to 1): MLPG on the expected statistics (module
        notes); ``states`` then only gives the number of frames.
    expected : np.ndarray [shape=(L, columns)], optional
        :func:`expected_tables` of ``occupancy``, when the caller has them already (only the occupancy's first
        row is then read).

    Returns
    -------
    np.ndarray [shape=(L, k)], float32
        Shape PCA coefficients per frame.
    """
    s = np.asarray(states, np.int64)
    L = len(s)
    k, m = precisions.k, precisions.m
    g = occupancy
    if occupancy is not None:
        if expected is None:
            g = _sparse_occupancy(occupancy, precisions.N)
        elif np.shape(expected) != (L, precisions.packed()[0].shape[1]):
            raise ValueError(f"expected has shape {np.shape(expected)}; expected ({L}, "
                             f"{precisions.packed()[0].shape[1]})")
        if np.shape(g) != (L, precisions.N):
            raise ValueError(f"occupancy has shape {np.shape(g)} but there are {L} states of {precisions.N}")
    take = _Rows(precisions, s, g, expected)
    out = np.empty((L, k))
    rest = precisions.rest
    if len(rest):
        out[:, rest] = _uncoupled(precisions, s, take)
    if m:
        pr = precisions
        # the right-hand side: W' P mu, o_t = [c_t, c_t - c_{t-1}] for t >= 1, position only at t = 0
        av = take("a_v")
        b = take("a_p") + av
        b[0] = take.first("b0")
        b[:-1] -= av[1:]
        # the block-tridiagonal normal matrix, column block by column block, in banded storage
        blocks = take("C1")                         # (L, m, 2m)
        blocks[0] = take.first("C0")
        blocks[:-1] += take("Cv")[1:]
        if contact is not None and len(contact.frames):
            f = np.asarray(contact.frames, np.int64)
            Gc = contact.rows[:, :m]
            # targets less the share of the already solved other dimensions
            h = contact.targets - contact.offset[None, :]
            if len(rest):
                h = h - out[f][:, rest] @ contact.rows[:, rest].T
            w = contact.weights
            q, r, p = pr.band_index
            add = (Gc.T[None] * w[:, None, :]) @ Gc                # G_c' diag(w_i) G_c per frame
            blocks[f[:, None], q[None, :], r[None, :]] += add[:, p, q]
            b[f] += (w * h) @ Gc
        ab = blocks.reshape(L * m, 2 * m).T         # Fortran-ordered (2m, L m): no copy for LAPACK
        with one_blas_thread():
            out[:, :m] = solveh_banded(ab, b.ravel(), check_finite=False, overwrite_ab=True,
                                       overwrite_b=True).reshape(L, m)
    return out.astype(np.float32)
