"""Guards of a build, so that a model that builds also synthesises.

* :func:`check_variance` refuses a corpus whose meshes never move (all-zero or constant
  captures): there is no shape space to learn, and every covariance would be singular.
* :func:`adapt_states` lowers ``n_states`` (with a :class:`BuildWarning`) when the corpus has
  fewer distinct manifold points than states, which would leave states without members.
* :func:`floor_covariances` makes every state covariance safely positive definite (a floor
  relative to the data's own scale), and :func:`check_usable` builds the MLPG precisions once,
  so a singular model is refused at build time with the reason instead of at synthesis.
"""

from __future__ import annotations

import warnings

import numpy as np

from vsynth.errors import BuildWarning, ModelError, ParameterError
from vsynth.jobs import checkpoint

__all__ = ["BuildWarning", "check_variance", "adapt_states", "floor_covariances", "check_usable"]


def check_variance(total_variance: float, n_frames: int, *, path=None) -> None:
    """Refuse a corpus whose meshes do not move."""
    if n_frames < 2:
        raise ParameterError(f"the corpus has {n_frames} frame(s); a model needs at least 2")
    if not np.isfinite(total_variance) or total_variance <= 1e-20:
        raise ModelError("the corpus's meshes never move (shape variance 0): there is no motion to learn",
                         path=path)


def adapt_states(Y: np.ndarray, n_states: int) -> int:
    """``n_states``, or fewer if the manifold has fewer distinct points (with a warning)."""
    scale = float(np.abs(Y).max()) or 1.0
    distinct = len(np.unique(np.round(np.asarray(Y, np.float64) / scale, 6), axis=0))
    if distinct < n_states:
        warnings.warn(f"n_states={n_states} exceeds the corpus's {distinct} distinct frames; building "
                      f"{distinct} states instead", BuildWarning, stacklevel=3)
        return max(distinct, 1)
    return n_states


def floor_covariances(covariances: np.ndarray, *, rel: float = 1e-9) -> np.ndarray:
    """Covariances with eigenvalues at least ``rel`` x the largest mean variance (float32)."""
    C = np.asarray(covariances, np.float64)
    d = C.shape[-1]
    scale = float(np.trace(C, axis1=1, axis2=2).mean() / d) if len(C) else 0.0
    floor = rel * scale if scale > 0 else 1e-12
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    if len(C) and _above(C, floor):  # the usual case, decided by Cholesky factors (a tenth of the eigenvalues' work)
        return np.asarray(covariances, np.float32)
    w, V = np.empty(C.shape[:2]), np.empty_like(C)
    for a in range(0, len(C), 16):  # 16 eigendecompositions at a time, a cancel check between them
        checkpoint()
        w[a:a + 16], V[a:a + 16] = np.linalg.eigh(C[a:a + 16])
    if not len(C) or w.min() >= floor:
        return np.asarray(covariances, np.float32)
    w = np.maximum(w, floor)
    return ((V * w[:, None, :]) @ np.swapaxes(V, 1, 2)).astype(np.float32)


def _above(C: np.ndarray, floor: float) -> bool:
    """Whether every matrix of ``C`` [shape=(N, d, d)], symmetric, has all its eigenvalues above ``floor``: the
    Cholesky factorisation of ``C - floor I`` exists (False also when rounding leaves it undecided: the caller
    then computes the eigenvalues)."""
    shifted = C - floor * np.eye(C.shape[-1])
    for a in range(0, len(C), 64):
        checkpoint()
        try:
            np.linalg.cholesky(shifted[a:a + 64])
        except np.linalg.LinAlgError:
            return False
    return True


def check_usable(states, coupled_dims: int = 30) -> None:
    """Build the MLPG precisions once; a singular or non-finite model is refused here."""
    from vsynth.stages.mlpg import StatePrecisions

    if not (np.isfinite(states.means_).all() and np.isfinite(states.covariances_).all()):
        raise ModelError("the state Gaussians are not finite: the corpus is degenerate")
    try:
        StatePrecisions(states.means_, states.covariances_, coupled_dims)
    except np.linalg.LinAlgError as exc:
        raise ModelError(f"the state covariances are singular ({exc}); the corpus is too small or "
                         "does not move enough for this many states") from None
