"""Every parameter of a build (:class:`BuildConfig`), stored in the model."""

from __future__ import annotations

from dataclasses import dataclass, field

from vsynth.errors import ParameterError
from vsynth.stages.features import FeatureConfig
from vsynth.stages.manifold import MANIFOLD_MODES
from vsynth.stages.states import CLUSTER_SPACES

__all__ = ["BuildConfig"]


@dataclass(frozen=True)
class BuildConfig:
    """Every parameter of a build (stored in the model).

    Attributes
    ----------
    n_components : int
        Shape PCA components (100).
    pca_solver : {'randomized', 'em', 'full'}
    pca_max_fit_frames : int
        Fit the shape PCA on at most this many frames, evenly spread (consecutive frames at 60 fps
        are nearly identical, so a sample of every other frame loses nothing); all are projected.
    n_dims : int
        Manifold dimensions (10).
    manifold_mode : {'auto', 'exact', 'landmark'}
    n_landmarks : int
    n_states : int
        N (200).
    shrinkage : float
        Covariance shrinkage pseudo-count (kappa): each state's covariance is pulled towards the
        pooled within-state covariance with this weight (20 in the paper's configuration; 1000 by
        default, chosen on validation: the state covariances are then mostly the pooled one).
    cluster_space : {'manifold', 'state', 'manifold+gap'}
        Where k-means finds the states (:class:`~vsynth.states.ClusterSpace`; the paper: manifold).
    gap_weight : float
        Weight of the lip-gap features in ``manifold+gap``.
    velocity_scale : float
        Multiplies beta, the velocity part's scale in the state matrix (the paper: 1).
    features : FeatureConfig
    random_state : int

    Notes
    -----
    :meth:`paper` is the original method's configuration.  The defaults of ``n_states``,
    ``shrinkage``, ``cluster_space`` and ``velocity_scale`` were chosen by validation on
    held-back training sentences, never the test sentences (``scripts/choose_defaults.py`` on the
    first generator, ``scripts/choose_synthesis.py`` on the current one, docs/evaluation.md).  Since
    s13 the states are clustered on the whole scaled state vectors (``cluster_space='state'``): with
    MLPG on the HMM's state posteriors that beat the paper's manifold by 3.5 % of LVE over three build
    seeds, and the states keep more of the lip width.
    """

    n_components: int = 100
    pca_solver: str = "randomized"
    pca_max_fit_frames: int = 16_000
    n_dims: int = 10
    manifold_mode: str = "auto"
    n_landmarks: int = 2000
    n_states: int = 200
    shrinkage: float = 1000.0
    cluster_space: str = "state"
    gap_weight: float = 1.0
    velocity_scale: float = 1.0
    features: FeatureConfig = field(default_factory=FeatureConfig)
    random_state: int = 0

    #: the original method's settings of the levers (models saved before the levers existed had them)
    PAPER = {"n_states": 200, "shrinkage": 20.0, "cluster_space": "manifold", "gap_weight": 1.0,
             "velocity_scale": 1.0}

    def __post_init__(self):
        from vsynth.checks.validate import bounded_float, bounded_int

        for name, lo, hi in (("n_components", 1, 10_000), ("pca_max_fit_frames", 1, 10 ** 9), ("n_dims", 1, 10_000),
                             ("n_landmarks", 1, 10 ** 7), ("n_states", 1, 10 ** 6), ("random_state", 0, 2 ** 32 - 1)):
            bounded_int(getattr(self, name), name, lo=lo, hi=hi)
        for name in ("shrinkage", "gap_weight", "velocity_scale"):
            bounded_float(getattr(self, name), name, lo=-1e300, hi=1e300)
        if self.manifold_mode not in MANIFOLD_MODES:
            raise ParameterError(f"manifold_mode={self.manifold_mode!r} is not one of {', '.join(MANIFOLD_MODES)}")
        if not isinstance(self.features, FeatureConfig):
            raise ParameterError(f"features must be a FeatureConfig, got {type(self.features).__name__}")
        if self.cluster_space not in CLUSTER_SPACES:
            raise ParameterError(f"cluster_space={self.cluster_space!r} is not one of {', '.join(CLUSTER_SPACES)}")
        if not 0 < self.velocity_scale <= 100:
            raise ParameterError(f"velocity_scale={self.velocity_scale} is outside the allowed range 0-100")
        if not 0 < self.gap_weight <= 100:
            raise ParameterError(f"gap_weight={self.gap_weight} is outside the allowed range 0-100")
        if not 0 <= self.shrinkage <= 1e6:
            raise ParameterError(f"shrinkage={self.shrinkage} is outside the allowed range 0-1e6")

    @classmethod
    def paper(cls, **params) -> BuildConfig:
        """The paper's configuration (its MFCC front end too); ``params`` override fields."""
        return cls(**{**cls.PAPER, "features": FeatureConfig.paper(), **params})

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "features"}
        d["features"] = self.features.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BuildConfig:
        d = {**{k: v for k, v in cls.PAPER.items() if k not in ("n_states", "shrinkage")}, **dict(d)}
        feats = d.pop("features", {})
        if not isinstance(feats, dict):
            raise ParameterError(f"features must be an object of front-end settings, got {type(feats).__name__}")
        return cls(features=FeatureConfig.from_dict(feats), **d)
