"""The build (method steps 2-5): a corpus -> a :class:`~vsynth.model.model.Model`.

:func:`build_job` is the build as a job (a generator yielding :class:`~vsynth.jobs.Progress`);
:func:`build` runs it; :func:`cached_build_job` reuses a model cached for the corpus and config.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace

import numpy as np

from vsynth.corpus import load_corpus
from vsynth.errors import ModelError, ParameterError
from vsynth.io.files import file_lock
from vsynth.io.paths import cache_dir
from vsynth.jobs import Progress, checkpoint, run, stage
from vsynth.model.config import BuildConfig
from vsynth.model.guards import adapt_states, check_usable, check_variance, floor_covariances
from vsynth.model.model import MODEL_FORMAT_VERSION, Model, load_model
from vsynth.phones import PHONES
from vsynth.stages import kmeans
from vsynth.stages.features import FeatureConfig, Normaliser, features
from vsynth.stages.manifold import Manifold, StateScaling, velocities
from vsynth.stages.pca import ShapePCA
from vsynth.stages.states import StateModel
from vsynth.stages.states import fit_cluster_space as cluster_space
from vsynth.stages.units import UnitDatabase

__all__ = ["build", "build_job", "cached_build_job", "corpus_features"]


def corpus_features(corpus, config: FeatureConfig):
    """The front end's features of every corpus sentence at the mesh rate (a job returning
    [n_frames, n_features])."""
    out = np.empty((corpus.n_frames, config.n_features), np.float32)
    for i, s in enumerate(corpus.sentences):
        checkpoint()
        y, sr = corpus.audio(i)
        out[s.frame_start:s.frame_stop] = features(y, sr=sr, fps=corpus.fps, n_frames=s.n_frames, config=config)
        if i % 8 == 0:
            yield Progress("features", (i + 1) / corpus.n_sentences,
                           f"features of sentence {i + 1}/{corpus.n_sentences}")
    return out


def build_job(corpus, config: BuildConfig | None = None, *, runner=None):
    """Build a model from ``corpus`` (a job: yields Progress, returns a :class:`Model`).

    Stages and their share of the progress bar: features, shape PCA, state matrix, manifold,
    states, units.  Wall-clock seconds per stage end up in ``model.meta['timings']``.  With a
    distributed ``runner`` (:class:`vsynth.cluster.Runner`) the passes over every frame run as Dask
    tasks (:mod:`vsynth.model.distributed`); the model equals the in-process one to float32 rounding.
    """
    from vsynth.model import distributed as dist

    on_cluster = runner is not None and runner.distributed
    config = config or BuildConfig()
    if config.n_states > corpus.n_frames:
        raise ParameterError(f"n_states={config.n_states} exceeds the corpus's {corpus.n_frames} frames")
    timings = {}
    t = time.perf_counter()
    yield Progress("features", 0.0, "audio features")
    feats = yield from stage(dist.corpus_features(corpus, config.features, runner) if on_cluster
                             else corpus_features(corpus, config.features), 0.0, 0.08)
    normaliser = Normaliser.fit(feats)
    feats = normaliser(feats)
    timings["features"] = time.perf_counter() - t

    t = time.perf_counter()
    yield Progress("pca", 0.08, f"shape PCA ({config.pca_solver}, {config.n_components} components)")
    pca = shape_pca(corpus, config)
    manifold = Manifold(config.n_dims, mode=config.manifold_mode, n_landmarks=config.n_landmarks,
                        random_state=config.random_state)
    # one block of memory for the PCA's sample, then the projection's read buffers, then the distance tiles
    memory = None if on_cluster else build_arena(corpus, pca, manifold)
    kmeans.preload()  # scikit-learn's import (1.2-1.9 s) beside the sample's read, not before the first k-means
    pca.fit(corpus.frames, sample=sample_in(memory, pca, corpus))
    check_variance(pca.total_variance_, corpus.n_frames, path=corpus.path)
    yield Progress("pca", 0.40, "projecting frames")
    positions = ((yield from stage(dist.project(corpus, pca, runner), 0.40, 0.45)) if on_cluster
                 else pca.transform(corpus.frames, memory=memory))
    timings["pca"] = time.perf_counter() - t

    t = time.perf_counter()
    vel = velocities(positions, corpus.offsets)
    scaling = StateScaling().fit(positions, vel)
    scaling.beta_ *= config.velocity_scale
    M = scaling.transform(positions, vel)
    timings["state_matrix"] = time.perf_counter() - t

    t = time.perf_counter()
    yield Progress("manifold", 0.45, f"distance matrix and its PCA ({corpus.n_frames} states)")
    manifold.fit(M, transform=(lambda X: dist.manifold_coordinates(X, manifold, runner)) if on_cluster else None,
                 memory=memory)
    memory = None  # released by the manifold once its tiles were gone
    timings["manifold"] = time.perf_counter() - t

    t = time.perf_counter()
    yield Progress("states", 0.85, f"{config.n_states} states, transitions and Gaussians")
    moments = ((lambda labels, n: dist.state_moments(labels, positions, vel, n, runner)) if on_cluster else None)
    states, config = fit_states(corpus, config, manifold, M, positions, vel, pca, moments=moments)
    del M
    timings["states"] = time.perf_counter() - t

    t = time.perf_counter()
    yield Progress("units", 0.97, "unit database")
    units = UnitDatabase.from_corpus(corpus)
    frame_phone = frame_phones(corpus)
    timings["units"] = time.perf_counter() - t
    meta = {
        "fps": corpus.fps, "n_vertices": corpus.n_vertices, "manifold_mode": manifold.mode_,
        "corpus": {"fingerprint": corpus.fingerprint, "name": corpus.name, "path": str(corpus.path),
                   "n_sentences": corpus.n_sentences, "n_frames": corpus.n_frames,
                   "sentence_ids": [s.id for s in corpus.sentences]},
        "timings": timings, "state_report": states.report(), "built": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    if config.features.kind == "articulatory":  # the corpus features are this network's: load_model checks it
        meta["frontend_digest"] = config.features.acoustic_model().digest
    model = Model(config=config, meta=meta, pca=pca, normaliser=normaliser, mfcc=feats, positions=positions,
                  velocities=vel, scaling=scaling, manifold=manifold, states=states, units=units,
                  offsets=corpus.offsets, frame_phone=frame_phone, faces=np.asarray(corpus.faces),
                  regions=dict(corpus.regions), jaw=corpus.jaw_extremes())
    yield Progress("done", 1.0, "model built")
    return model


def shape_pca(corpus, config: BuildConfig) -> ShapePCA:
    """The (unfitted) shape PCA of a build of ``corpus``."""
    k = min(config.n_components, corpus.n_frames - 1, corpus.n_vertices * 3)
    return ShapePCA(k, solver=config.pca_solver, max_fit_frames=config.pca_max_fit_frames,
                    random_state=config.random_state)


def fit_shape_pca(corpus, config: BuildConfig) -> ShapePCA:
    """The shape PCA of the corpus frames (method §3), refused when the meshes never move."""
    pca = shape_pca(corpus, config).fit(corpus.frames)
    check_variance(pca.total_variance_, corpus.n_frames, path=corpus.path)
    return pca


def sample_in(memory, pca: ShapePCA, corpus) -> np.ndarray | None:
    """The frames ``pca`` fits on, read into the arena ``memory`` when it takes a sample (else None: it reads them
    itself)."""
    idx = pca.sample_index(corpus.n_frames)
    if idx is None or memory is None:
        return None
    return pca.fit_frames(corpus.frames, out=memory.array((len(idx), corpus.n_vertices * 3), np.float32))


def build_arena(corpus, pca: ShapePCA, manifold: Manifold):
    """An :class:`~vsynth.memory.Arena` with room for the shape PCA's sample of ``corpus`` and, later in the same
    memory, the distance matrix's tiles (:class:`~vsynth.stages.manifold.SymmetricDistances`): the build's two
    largest arrays, which live one after the other.  Memory a process has touched once costs no first touch
    again (a fresh page costs 0.3-1 s a GB on this project's virtual machines, docs/benchmarks.md)."""
    from vsynth.memory import Arena
    from vsynth.stages.manifold import SymmetricDistances

    idx = pca.sample_index(corpus.n_frames)
    tiles = [(shape, np.float32) for shape in SymmetricDistances.panel_shapes(manifold.fitted_states(corpus.n_frames))]
    return Arena(max(0 if idx is None else len(idx) * corpus.n_vertices * 3 * 4, Arena.size_of(*tiles)))


def fit_states(corpus, config: BuildConfig, manifold: Manifold, M: np.ndarray, positions: np.ndarray,
               vel: np.ndarray, pca: ShapePCA, *, moments=None) -> tuple[StateModel, BuildConfig]:
    """N states, their transitions and Gaussians (method §4), and the config as actually used
    (fewer states than asked when the manifold has fewer distinct points; the manifold space when
    the lip-gap features cannot be had)."""
    n_states = adapt_states(manifold.Y_, config.n_states)
    if n_states != config.n_states:
        config = replace(config, n_states=n_states)
    space = cluster_space(config, manifold.Y_, positions, pca, dict(corpus.regions))
    if space.space != config.cluster_space:  # fell back (no inner-lip contour): the model records what it used
        config = replace(config, cluster_space=space.space)
    X = space.transform(manifold.Y_, M, positions)
    states = StateModel(config.n_states, shrinkage=config.shrinkage, random_state=config.random_state).fit(
        X, positions, vel, corpus.offsets, moments=moments)
    states.covariances_ = floor_covariances(states.covariances_)
    check_usable(states)
    return states, config


def frame_phones(corpus) -> np.ndarray:
    """The phone of every corpus frame [shape=(n_frames,)], str."""
    out = np.empty(corpus.n_frames, dtype="U8")
    for s, seg in zip(corpus.sentences, corpus.segments):
        out[s.frame_start:s.frame_stop] = np.asarray(PHONES)[seg.to_frames(corpus.fps, s.n_frames)]
    return out


def build(corpus, config: BuildConfig | None = None, *, progress=None, cancelled=None, runner=None,
          **params) -> Model:
    """Build a model (see :func:`build_job`).

    Parameters
    ----------
    corpus : Corpus or path-like
    config : BuildConfig, optional
    progress : callable, optional
        Called with each :class:`~vsynth.jobs.Progress`.
    cancelled : callable, optional
        Polled between stages; returning True raises :class:`~vsynth.errors.Cancelled`.
    runner : vsynth.cluster.Runner, optional
        Run the passes over the frames on a Dask cluster (see :func:`build_job`).
    **params
        Overrides of :class:`BuildConfig` fields (``n_states=100``, ...).
    """
    if not hasattr(corpus, "frames"):
        corpus = load_corpus(corpus)
    config = config or BuildConfig()
    if params:
        unknown = set(params) - set(BuildConfig.__dataclass_fields__)
        if unknown:
            raise ParameterError(f"unknown build parameter(s): {', '.join(sorted(unknown))}")
        config = replace(config, **params)
    return run(build_job(corpus, config, runner=runner), progress, cancelled)


def cached_build_job(corpus, config: BuildConfig | None = None, *, runner=None, cluster: bool = False):
    """Like :func:`build_job`, but reuse a model cached for this corpus fingerprint and config.

    Models live in ``<cache_dir>/models/<fingerprint>-<config hash>.npz`` (see
    :func:`vsynth.io.paths.cache_dir`).  Returns the :class:`Model`.  ``runner``: where the build runs (see
    :func:`build_job`); ``cluster=True``: on the cluster ``$VSYNTH_CLUSTER`` names, if any (the studio's
    builds), the cluster closed when the job ends or is cancelled.
    """
    if cluster and runner is None:
        from vsynth.cluster import cluster_spec, connect

        spec = cluster_spec()
        if spec is not None:
            with connect(spec) as runner:
                yield Progress("cluster", 0.0, f"building on the Dask cluster {spec}, dashboard "
                               f"{runner.client.dashboard_link}")
                return (yield from cached_build_job(corpus, config, runner=runner))
    config = config or BuildConfig()
    keyed = config.to_dict()
    if config.features.kind == "articulatory":  # retrained weights are another front end
        keyed["frontend_digest"] = config.features.acoustic_model().digest
    key = hashlib.blake2b(json.dumps(keyed, sort_keys=True).encode(), digest_size=6).hexdigest()
    path = cache_dir() / "models" / f"{corpus.fingerprint[:16]}-{key}-v{MODEL_FORMAT_VERSION}.npz"
    with file_lock(path.with_name(f".{path.name}.lock")):  # one builder per cache key; others wait, then load
        if path.exists():
            try:
                model = load_model(path, corpus=corpus)
                yield Progress("cached", 1.0, f"using cached model {path.name}")
                return model
            except ModelError:
                pass
        model = yield from build_job(corpus, config, runner=runner)
        model.save(path)
    return model
