"""The fitted model (:class:`Model`): the stages' fitted objects and arrays, saved as one ``.npz`` of
plain arrays plus a JSON header (no pickle), versioned, recording every parameter and the corpus
fingerprint."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsynth.checks.model_file import MODEL_INTS, MODEL_SCHEMA, check_model_arrays, check_model_headers
from vsynth.errors import ModelError
from vsynth.io.npfiles import load_npz, save_npz
from vsynth.io.paths import input_file, output_file
from vsynth.model.config import BuildConfig
from vsynth.stages.features import Normaliser
from vsynth.stages.manifold import Manifold, StateScaling
from vsynth.stages.pca import ShapePCA
from vsynth.stages.states import StateModel
from vsynth.stages.units import UnitDatabase
from vsynth.version import __version__

__all__ = ["MODEL_FORMAT", "MODEL_FORMAT_VERSION", "Model", "load_model"]

MODEL_FORMAT = "vsynth-model"
MODEL_FORMAT_VERSION = 1


class Model:
    """A built model.  Attributes are plain numpy arrays and the fitted stage objects."""

    def __init__(self, *, config: BuildConfig, meta: dict, pca: ShapePCA, normaliser: Normaliser, mfcc: np.ndarray,
                 positions: np.ndarray, velocities: np.ndarray, scaling: StateScaling, manifold: Manifold,
                 states: StateModel, units: UnitDatabase, offsets: np.ndarray, frame_phone: np.ndarray,
                 faces: np.ndarray, regions: dict[str, np.ndarray], jaw: tuple[np.ndarray, np.ndarray] | None):
        self.config = config
        self.meta = meta
        self.pca = pca
        self.normaliser = normaliser
        self.mfcc = mfcc
        self.positions = positions
        self.velocities = velocities
        self.scaling = scaling
        self.manifold = manifold
        self.states = states
        self.units = units
        self.offsets = offsets
        self.frame_phone = frame_phone
        self.faces = faces
        self.regions = regions
        self.jaw = jaw

    # ---- facts
    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def n_frames(self) -> int:
        return len(self.positions)

    @property
    def n_vertices(self) -> int:
        return int(self.meta["n_vertices"])

    @property
    def corpus_fingerprint(self) -> str:
        return str(self.meta["corpus"]["fingerprint"])

    @property
    def phones(self) -> list[str]:
        return sorted(self.units.counts())

    def state_matrix(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        return self.scaling.transform(positions, velocities)

    def to_manifold(self, positions: np.ndarray, velocities: np.ndarray, *, fast: bool = False) -> np.ndarray:
        """Manifold coordinates [shape=(n, n_dims)] of arbitrary position/velocity pairs
        (``fast``: the landmark approximation, see :meth:`Manifold.transform_fast`)."""
        M = self.state_matrix(positions, velocities)
        return self.manifold.transform_fast(M) if fast else self.manifold.transform(M)

    def manifold_means(self) -> np.ndarray:
        """Where each state sits on the speech manifold [shape=(N, n_dims)], float32: the mean manifold
        coordinates of its corpus frames (once per model).  States clustered on the manifold (the paper) have
        this as their centroid; states clustered elsewhere (``cluster_space='state'``, the default) have
        centroids in another space, so views of the manifold place the states with this."""
        if "_manifold_means" not in self.__dict__:
            st = self.states
            sums = np.zeros((st.n_states, self.manifold.Y_.shape[1]))
            np.add.at(sums, st.labels_, self.manifold.Y_)  # as the state Gaussians' means (StateModel._gaussians)
            self._manifold_means = (sums / np.maximum(st.counts_, 1)[:, None]).astype(np.float32)
        return self._manifold_means

    def meshes(self, positions: np.ndarray) -> np.ndarray:
        """Shape PCA coefficients [shape=(n, k)] -> vertices [shape=(n, V, 3)], float32."""
        return self.pca.inverse_transform(positions).reshape(len(positions), -1, 3)

    def summary(self) -> str:
        from vsynth.model.report import model_summary

        return model_summary(self)

    # ---- persistence
    def save(self, path, *, force: bool = True) -> Path:
        """Write the model to ``path`` (``.npz``) atomically (``force=False``: never replace a file
        that appeared there meanwhile)."""
        path = output_file(path, suffix=".npz", what="model")  # appends .npz when missing (vsynth.io.paths)
        header = {"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "vsynth_version": __version__,
                  "config": self.config.to_dict(), "meta": self.meta}
        arrays = {
            "pca_mean": self.pca.mean_, "pca_components": self.pca.components_,
            "pca_explained_variance": self.pca.explained_variance_,
            "pca_explained_variance_ratio": self.pca.explained_variance_ratio_,
            "pca_total_variance": np.array(self.pca.total_variance_),
            "mfcc_mean": self.normaliser.mean, "mfcc_std": self.normaliser.std, "mfcc": self.mfcc,
            "positions": self.positions, "velocities": self.velocities,
            "scale_mu": self.scaling.mu_, "scale_mu_v": self.scaling.mu_v_,
            "scale_gamma_beta": np.array([self.scaling.gamma_, self.scaling.beta_]),
            "manifold_Y": self.manifold.Y_, "manifold_components": self.manifold.components_,
            "manifold_col_mean": self.manifold.col_mean_, "manifold_landmarks": self.manifold.landmarks_,
            "manifold_landmark_states": self.manifold.landmark_states_,
            "manifold_evr": self.manifold.explained_variance_ratio_,
            "manifold_singular_values": self.manifold.singular_values_,
            **({"manifold_fast_states": self.manifold.fast_states_, "manifold_fast_mean": self.manifold.fast_mean_,
                "manifold_fast_W": self.manifold.fast_W_}
               if getattr(self.manifold, "fast_W_", None) is not None else {}),
            "state_labels": self.states.labels_, "state_centroids": self.states.centroids_,
            "state_counts": self.states.counts_, "state_transitions": self.states.transitions_,
            "state_means": self.states.means_, "state_covariances": self.states.covariances_,
            "offsets": self.offsets, "frame_phone": self.frame_phone, "faces": self.faces,
            **self.units.to_arrays(),
            **{f"region_{k}": v for k, v in self.regions.items()},
        }
        if self.jaw is not None:
            arrays["jaw_closed"], arrays["jaw_open"] = self.jaw
        # validated as load_model validates, before anything is written: a model that is written loads
        arrays = {k: np.asarray(v) for k, v in arrays.items()}
        dims = check_model_headers({k: (v.shape, v.dtype) for k, v in arrays.items()}, header, path,
                                   expect=_expect(self.config))
        check_model_arrays(arrays, dims, path)
        return save_npz(path, header, arrays, force=force)


def load_model(path, *, corpus=None) -> Model:
    """Load a model saved by :meth:`Model.save`.

    Parameters
    ----------
    path : path-like
    corpus : Corpus, optional
        If given, the model must have been built from this corpus (same fingerprint).

    Raises
    ------
    ModelError
        Missing or unreadable file, another format or version, or another corpus.
    """
    path = input_file(path, suffix=".npz")  # "mymodel" finds mymodel.npz (the rule of vsynth._paths)
    dims, parsed = {}, {}

    def check(headers, h):
        parsed["config"] = _parse_config(h, path)
        dims.update(check_model_headers(headers, h, path, expect=_expect(parsed["config"])))

    z, header = load_npz(path, fmt=MODEL_FORMAT, version=MODEL_FORMAT_VERSION, what="model", error=ModelError,
                         hint=": rebuild it with 'vsynth build'", check=check, keep=_is_model_member)
    check_model_arrays(z, dims, path)
    for name in MODEL_INTS:  # checked in range: one integer type from here on (uint64 mixes into floats)
        if name in z:
            z[name] = np.asarray(z[name], np.int64)
    config = parsed["config"]
    try:
        meta = header["meta"]
        pca = ShapePCA(config.n_components, solver=config.pca_solver)
        pca.mean_, pca.components_ = z["pca_mean"], z["pca_components"]
        pca.explained_variance_ = z["pca_explained_variance"]
        pca.explained_variance_ratio_ = z["pca_explained_variance_ratio"]
        pca.total_variance_ = float(z["pca_total_variance"])
        scaling = StateScaling()
        scaling.mu_, scaling.mu_v_ = z["scale_mu"], z["scale_mu_v"]
        scaling.gamma_, scaling.beta_ = (float(x) for x in z["scale_gamma_beta"])
        man = Manifold(config.n_dims, mode=config.manifold_mode, n_landmarks=config.n_landmarks)
        man.Y_, man.components_, man.col_mean_ = z["manifold_Y"], z["manifold_components"], z["manifold_col_mean"]
        man.landmarks_, man.landmark_states_ = z["manifold_landmarks"], z["manifold_landmark_states"]
        man.explained_variance_ratio_, man.singular_values_ = z["manifold_evr"], z["manifold_singular_values"]
        man.mode_ = meta.get("manifold_mode", config.manifold_mode)
        if "manifold_fast_W" in z.files:
            man.fast_states_, man.fast_mean_, man.fast_W_ = (z["manifold_fast_states"], z["manifold_fast_mean"],
                                                             z["manifold_fast_W"])
        else:
            man.fast_states_ = man.fast_mean_ = man.fast_W_ = None
        st = StateModel(config.n_states, shrinkage=config.shrinkage)
        st.labels_, st.centroids_, st.counts_ = z["state_labels"], z["state_centroids"], z["state_counts"]
        st.transitions_, st.means_, st.covariances_ = z["state_transitions"], z["state_means"], z["state_covariances"]
        regions = {k[len("region_"):]: z[k] for k in z.files if k.startswith("region_")}
        jaw = (z["jaw_closed"], z["jaw_open"]) if "jaw_closed" in z.files else None
        model = Model(config=config, meta=meta, pca=pca, normaliser=Normaliser(z["mfcc_mean"], z["mfcc_std"]),
                      mfcc=z["mfcc"], positions=z["positions"], velocities=z["velocities"], scaling=scaling,
                      manifold=man, states=st, units=UnitDatabase.from_arrays(z), offsets=z["offsets"],
                      frame_phone=z["frame_phone"], faces=z["faces"], regions=regions, jaw=jaw)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"the model file is incomplete or damaged ({exc})", path=path) from None
    _check_usable(model, path)
    _check_frontend(model, path)
    if corpus is not None and corpus.fingerprint != model.corpus_fingerprint:
        raise ModelError(f"this model was built from another corpus ({meta['corpus'].get('name')!r}, "
                         f"fingerprint {model.corpus_fingerprint[:12]}), not {corpus.name!r} "
                         f"({corpus.fingerprint[:12]})", path=path)
    model.meta["path"] = str(path)
    _resolve_corpus_path(model.meta, path)
    return model


def _is_model_member(name: str) -> bool:
    return name in MODEL_SCHEMA or name.startswith("region_")


def _parse_config(header: dict, path) -> BuildConfig:
    """The header's build config, or one :class:`ModelError` line saying what is wrong with it."""
    cfg = header.get("config")
    if not isinstance(cfg, dict):
        raise ModelError("the model header has no 'config' object", path=path)
    try:
        return BuildConfig.from_dict(cfg)
    except (TypeError, ValueError, AttributeError) as exc:  # ParameterError is a ValueError
        raise ModelError(f"the model header's config is not valid ({str(exc)[:200]})", path=path) from None


def _expect(config: BuildConfig) -> dict:
    return {"n_features": config.features.n_features, "n_states": config.n_states,
            "n_components": config.n_components, "n_dims": config.n_dims}


def _check_frontend(model: Model, path) -> None:
    """The articulatory front end installed now is the one the model's corpus features were computed with
    (``meta.frontend_digest``; a model that recorded none was built with
    :data:`vsynth.stages.frontend.BUILT_WITH` of its front end's name)."""
    from vsynth.stages.frontend import BUILT_WITH

    f = model.config.features
    if f.kind != "articulatory":
        return
    built = model.meta.get("frontend_digest") or BUILT_WITH.get(f.frontend)
    try:
        now = f.acoustic_model().digest
    except ModelError:  # a weights file of the user's that is gone: synthesis says so when it needs it
        return
    if built is not None and built != now:
        raise ModelError(f"this model was built with other weights of the front end {f.frontend or 'articulatory'!r} "
                         f"(digest {built}; installed: {now}), so its corpus features do not match what synthesis "
                         "would compute: rebuild it with 'vsynth build'", path=path)


def _check_usable(model: Model, path) -> None:
    """The MLPG precisions of the states exist and are finite, and the frame rate frames MFCCs."""
    from vsynth.errors import ParameterError
    from vsynth.stages.features import feature_rate
    from vsynth.stages.mlpg import StatePrecisions

    try:
        feature_rate(model.fps)
    except ParameterError as exc:
        raise ModelError(f"the model header's meta.fps: {exc}", path=path) from None
    try:
        with np.errstate(all="ignore"):
            prec = StatePrecisions(model.states.means_, model.states.covariances_, 30)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"the state covariances (member 'state_covariances') are singular ({exc})",
                         path=path) from None
    if not all(np.isfinite(np.asarray(a)).all() for a in vars(prec).values() if isinstance(a, np.ndarray)):
        raise ModelError("the state covariances (member 'state_covariances') have non-finite precisions", path=path)


def _resolve_corpus_path(meta: dict, model_path: Path) -> None:
    """A relative corpus path is relative to the model file's folder (else to the working directory)."""
    cpath = meta.get("corpus", {}).get("path")
    if isinstance(cpath, str) and cpath and not Path(cpath).is_absolute():
        beside = Path(model_path).resolve().parent / cpath
        meta["corpus"]["path"] = str(beside if beside.exists() else Path(cpath).resolve())
