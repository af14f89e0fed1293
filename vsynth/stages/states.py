"""The state model (method §4): clusters on the manifold, transitions, per-state Gaussians.

``N`` states (200) come from k-means on the manifold coordinates ``Y`` (the paper), or - a lever
of the build, see :class:`ClusterSpace` - on the full state matrix ``M`` or on ``Y`` plus
lip-gap features.  The binary transition
matrix ``T`` records which state-to-state steps occur between consecutive frames of a sentence
(``0`` = observed, ``inf`` = never seen); every state may also stay where it is.  Each state
keeps the mean and full covariance of ``[position, velocity]`` (shape PCA coefficients and
their frame difference), shrunk towards the pooled covariance so it stays positive definite
even for states with fewer members than dimensions.
"""

from __future__ import annotations

import numpy as np

from vsynth.errors import ParameterError
from vsynth.jobs import checkpoint
from vsynth.stages.kmeans import kmeans_restarts  # the states step calls it by this module's name

__all__ = ["StateModel", "ClusterSpace", "CLUSTER_SPACES", "fit_cluster_space", "kmeans_restarts",
           "transition_probabilities"]


CLUSTER_SPACES = ("manifold", "state", "manifold+gap")


class ClusterSpace:
    """The space k-means clusters in, and the map of any frames into it.

    Parameters
    ----------
    space : {'manifold', 'state', 'manifold+gap'}
        ``manifold``: the manifold coordinates ``Y`` (the paper); ``state``: the full state
        matrix ``M`` (scaled positions and velocities); ``manifold+gap``: ``Y`` plus the mean
        vertical gap and depth difference across the central inner-lip contour
        (:mod:`vsynth.contact`), each standardised and scaled to the spread of ``Y``'s first
        coordinate times ``gap_weight``, so states separate closed from nearly closed lips.
    gap_weight : float

    Notes
    -----
    :meth:`fit` depends only on the corpus's own arrays, so a loaded model refits it exactly.
    """

    def __init__(self, space: str = "manifold", *, gap_weight: float = 1.0):
        if space not in CLUSTER_SPACES:
            raise ParameterError(f"cluster_space={space!r} is not one of {', '.join(CLUSTER_SPACES)}")
        if not 0 < gap_weight <= 100:
            raise ParameterError(f"gap_weight={gap_weight} is outside the allowed range 0-100")
        self.space, self.gap_weight = space, gap_weight

    def fit(self, Y: np.ndarray, positions: np.ndarray, rows=None) -> ClusterSpace:
        """``rows``: ``(pairs, G, g0)`` from :func:`vsynth.contact.central_rows` (``manifold+gap`` only)."""
        if self.space == "manifold+gap":
            if rows is None:
                raise ParameterError("cluster_space='manifold+gap' needs an inner_contour region in the corpus")
            _, G, g0 = rows
            p = len(G) // 2
            # mean gap and mean depth difference: two rows
            self.rows_ = np.vstack([G[:p].mean(0), G[p:].mean(0)])
            self.offset_ = np.array([g0[:p].mean(), g0[p:].mean()])
            f = np.asarray(positions, np.float64) @ self.rows_.T + self.offset_
            self.mean_, self.std_ = f.mean(0), np.maximum(f.std(0), 1e-9)
            self.scale_ = float(np.std(np.asarray(Y)[:, 0])) * self.gap_weight
        return self

    def transform(self, Y: np.ndarray | None, M: np.ndarray | None, positions: np.ndarray | None) -> np.ndarray:
        """Clustering features [shape=(n, d)] of frames given their ``Y``, ``M`` and positions."""
        if self.space == "state":
            return np.asarray(M, np.float64)
        if self.space == "manifold":
            return np.asarray(Y, np.float64)
        f = (np.asarray(positions, np.float64) @ self.rows_.T + self.offset_ - self.mean_) / self.std_
        return np.hstack([np.asarray(Y, np.float64), self.scale_ * f])


def fit_cluster_space(config, Y, positions, pca, regions) -> ClusterSpace:
    """The fitted :class:`ClusterSpace` of a build with ``config`` (a ``BuildConfig``); a loaded
    model's is refitted exactly from its own arrays (``Y_``, positions, PCA, regions).

    ``manifold+gap`` on a corpus without an inner-lip contour falls back to ``manifold`` with a
    :class:`~vsynth.errors.BuildWarning` (the returned space's ``space`` says which was used)."""
    from vsynth.stages.contact import central_rows

    rows = central_rows(pca.mean_, pca.components_, regions) if config.cluster_space == "manifold+gap" else None
    name = config.cluster_space
    if name == "manifold+gap" and rows is None:
        import warnings

        from vsynth.errors import BuildWarning

        warnings.warn("the corpus has no inner-lip contour (region 'inner_contour'), so the states are "
                      "clustered on the manifold alone (cluster_space='manifold')", BuildWarning, stacklevel=2)
        name = "manifold"
    return ClusterSpace(name, gap_weight=config.gap_weight).fit(Y, positions, rows)


class StateModel:
    """Clusters on the manifold with their dynamics.

    Parameters
    ----------
    n_states : int
        N (200 in the original work).
    shrinkage : float
        Pseudo-count of the pooled covariance mixed into each state's covariance.
    min_members : int
        States with fewer members are reported as sparse.
    random_state : int

    Attributes
    ----------
    labels_ : np.ndarray [shape=(n,)], int32
        State of every corpus frame.
    centroids_ : np.ndarray [shape=(N, n_dims)]
    counts_ : np.ndarray [shape=(N,)]
    transitions_ : np.ndarray [shape=(N, N)], bool
        ``transitions_[k, j]``: a step from state k to state j was observed (diagonal always True).
    means_ : np.ndarray [shape=(N, 2k)]
        Mean ``[position, velocity]`` per state.
    covariances_ : np.ndarray [shape=(N, 2k, 2k)]
    """

    def __init__(self, n_states: int = 200, *, shrinkage: float = 20.0, min_members: int = 10,
                 random_state: int | None = 0):
        self.n_states = n_states
        self.shrinkage = shrinkage
        self.min_members = min_members
        self.random_state = random_state

    def fit(self, Y: np.ndarray, positions: np.ndarray, velocities: np.ndarray, offsets: np.ndarray, *,
            moments=None) -> StateModel:
        """Cluster the features ``Y`` [shape=(n, d)] (see :class:`ClusterSpace`) into states.

        ``moments`` (optional): ``moments(labels, n_states) -> (counts, sums, second)``, the per-state count,
        sum and sum of outer products of ``[position, velocity]`` computed elsewhere (map-reduced on a
        cluster, :func:`vsynth.model.distributed.state_moments`) instead of from the arrays here."""

        n = len(Y)
        if not 2 <= self.n_states <= n:
            raise ParameterError(f"n_states={self.n_states} is outside the allowed range 2-{n} (frames)")
        # three restarts for paper-scale corpora; one for hours of speech (the result barely changes)
        km = kmeans_restarts(np.asarray(Y, np.float64), self.n_states, n_init=3 if n <= 60_000 else 1,
                             random_state=self.random_state)
        labels = km.labels_
        # order states by their first manifold coordinate, so state numbers mean something
        order = np.argsort(km.cluster_centers_[:, 0])
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        self.labels_ = rank[labels].astype(np.int32)
        self.centroids_ = km.cluster_centers_[order].astype(np.float32)
        N = self.n_states
        self.counts_ = np.bincount(self.labels_, minlength=N)
        self.transitions_ = self._transitions(self.labels_, offsets, N)
        if moments is None:
            self._gaussians(np.hstack([positions, velocities]).astype(np.float64))
        else:
            self._gaussians_from_moments(*moments(self.labels_, N))
        return self

    @staticmethod
    def _transitions(labels: np.ndarray, offsets: np.ndarray, N: int) -> np.ndarray:
        T = np.zeros((N, N), bool)
        T[sentence_steps(labels, offsets)] = True
        T[np.arange(N), np.arange(N)] = True
        return T

    def _gaussians(self, Z: np.ndarray) -> None:
        N, d = self.n_states, Z.shape[1]
        means = np.zeros((N, d))
        np.add.at(means, self.labels_, Z)
        means /= np.maximum(self.counts_, 1)[:, None]
        covs = np.zeros((N, d, d))
        for j in range(N):
            checkpoint()
            X = Z[self.labels_ == j] - means[j]
            covs[j] = X.T @ X
        self._shrink(means, covs, len(Z))

    def _gaussians_from_moments(self, counts: np.ndarray, sums: np.ndarray, second: np.ndarray) -> None:
        means = sums / np.maximum(counts, 1)[:, None]
        covs = second - counts[:, None, None] * np.einsum("ji,jk->jik", means, means)
        self._shrink(means, covs, int(counts.sum()))

    def _shrink(self, means: np.ndarray, covs: np.ndarray, n: int) -> None:
        """Scatter matrices -> covariances shrunk to the pooled one (kappa = ``shrinkage``)."""
        N, d = covs.shape[0], covs.shape[1]
        pooled = covs.sum(0) / max(n - N, 1)
        k = self.shrinkage
        eps = 1e-6 * np.trace(pooled) / d
        for j in range(N):
            covs[j] = (covs[j] + k * pooled) / (self.counts_[j] + k) + eps * np.eye(d)
        self.means_ = means.astype(np.float32)
        self.covariances_ = covs.astype(np.float32)
        self.pooled_covariance_ = pooled.astype(np.float32)

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Nearest state [shape=(n,)], int32, of frames given in the clustering space."""
        from scipy.spatial import cKDTree

        _, idx = cKDTree(np.asarray(self.centroids_, np.float64)).query(np.asarray(features, np.float64))
        return idx.astype(np.int32)

    def transition_costs(self) -> np.ndarray:
        """``T`` as in the paper: 0 where a transition was observed, ``inf`` elsewhere [shape=(N, N)]."""
        return np.where(self.transitions_, 0.0, np.inf)

    def report(self) -> dict:
        """Sparse states, unreachable states (no incoming step from another state), dead ends."""
        off = self.transitions_ & ~np.eye(self.n_states, dtype=bool)
        return {
            "n_states": int(self.n_states),
            "members_min": int(self.counts_.min()), "members_median": float(np.median(self.counts_)),
            "members_max": int(self.counts_.max()),
            "sparse_states": [int(i) for i in np.flatnonzero(self.counts_ < self.min_members)],
            "unreachable_states": [int(i) for i in np.flatnonzero(~off.any(0))],
            "dead_end_states": [int(i) for i in np.flatnonzero(~off.any(1))],
            "transitions": int(off.sum()),
            "transition_density": float(off.sum() / max(self.n_states * (self.n_states - 1), 1)),
            "mean_out_degree": float(off.sum(1).mean()),
        }


def sentence_steps(labels: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The corpus's steps between consecutive frames of one sentence: the state each leaves and the state it enters
    [shape=(steps,)] each (``offsets``: the sentences' first frames and the end; no step across a boundary)."""
    labels = np.asarray(labels, np.int64)
    within = np.ones(max(len(labels) - 1, 0), bool)
    ends = np.asarray(offsets, np.int64)[1:-1] - 1
    within[ends[(ends >= 0) & (ends < len(within))]] = False
    return labels[:-1][within], labels[1:][within]


def transition_probabilities(labels: np.ndarray, offsets: np.ndarray, transitions: np.ndarray, *,
                             smoothing: float) -> np.ndarray:
    """How likely each allowed step is: ``P[k, j]`` [shape=(N, N)], float64, the probability that state ``j``
    follows state ``k`` (beyond the paper, whose ``T`` is binary).

    The corpus's steps between consecutive frames of one sentence are counted (staying in a state is a step too),
    ``smoothing`` pseudo-steps are added to every step ``transitions`` allows, and each row is normalised; a step
    ``T`` forbids has probability 0.  Read as an HMM's transition matrix by the state posteriors
    (:func:`vsynth.stages.viterbi.state_posteriors`, live mode's fixed-lag smoother): every state passes on exactly
    its own probability mass, where with ``T``'s steps weighing 1 each a state that many states may step into
    gathered the mass of all of them, whatever the audio said.

    Parameters
    ----------
    labels : np.ndarray [shape=(n_frames,)], int
        Each corpus frame's state (``StateModel.labels_``).
    offsets : np.ndarray [shape=(n_sentences + 1,)], int
        The sentences' first frames and the end (no step is counted across a boundary).
    transitions : np.ndarray [shape=(N, N)], bool
        ``T`` (``StateModel.transitions_``; its diagonal is allowed).
    smoothing : float
        Pseudo-steps per allowed step (>= 0): large values make every allowed step of a state equally likely.
    """
    T = np.asarray(transitions, bool)
    N = len(T)
    if not smoothing >= 0:
        raise ValueError(f"smoothing={smoothing} must be at least 0")
    counts = np.zeros((N, N))
    np.add.at(counts, sentence_steps(labels, offsets), 1.0)
    P = np.where(T, counts + float(smoothing), 0.0)
    total = P.sum(1, keepdims=True)
    empty = total[:, 0] <= 0  # a state never left in the corpus and no smoothing: it stays
    P[empty, np.flatnonzero(empty)] = 1.0
    return P / np.where(empty[:, None], 1.0, total)
