"""``vsynth build``: a corpus -> a model file."""

from __future__ import annotations

from vsynth.cli import signals
from vsynth.cli.common import add_cluster, add_quiet, cluster_runner, load_corpus_arg, run_job

__all__ = ["register"]


def cmd_build(a) -> int:
    from vsynth.io.files import check_output_path
    from vsynth.io.paths import output_file
    from vsynth.model import BuildConfig, build_job
    from vsynth.stages.features import FeatureConfig

    out = output_file(a.output, suffix=".npz", what="model", force=a.force)
    check_output_path(out)
    signals.final_output(out)
    corpus = load_corpus_arg(a.corpus)
    levers = {k: v for k, v in {"n_states": a.states, "shrinkage": a.shrinkage, "cluster_space": a.cluster_space,
                                "velocity_scale": a.velocity_scale}.items() if v is not None}
    base = BuildConfig.PAPER if a.paper else {}
    kind = a.frontend or ("mfcc" if a.paper else FeatureConfig().kind)
    config = BuildConfig(n_components=a.components, pca_solver=a.solver, n_dims=a.dims, manifold_mode=a.mode,
                         n_landmarks=a.landmarks, random_state=a.seed,
                         features=FeatureConfig(n_mfcc=a.mfcc, deltas=a.deltas, cmvn=a.cmvn, drop_c0=a.c0 == "drop",
                                                lifter=a.lifter, kind=kind,
                                                frontend=a.frontend_weights or FeatureConfig().frontend),
                         **{**base, **levers})
    with cluster_runner(a) as runner:
        model = run_job(build_job(corpus, config, runner=runner), a.quiet)
    model.save(out, force=a.force)
    print(model.summary())
    print(f"\nwrote {out}")
    return 0


def register(sub) -> None:
    from vsynth.stages.features import KINDS, FeatureConfig
    from vsynth.stages.states import CLUSTER_SPACES

    feature_defaults = FeatureConfig().to_dict()
    b = sub.add_parser("build", help="build a model from a corpus ('demo' = the virtual speaker)")
    b.add_argument("corpus", help="corpus folder, or 'demo' for the virtual speaker's cached corpus")
    b.add_argument("-o", "--output", required=True, help="model file (.npz appended when missing)")
    b.add_argument("--states", type=int, default=None, help="number of states N (default: see BuildConfig)")
    b.add_argument("--shrinkage", type=float, default=None, help="covariance shrinkage kappa")
    b.add_argument("--cluster-space", choices=list(CLUSTER_SPACES), default=None,
                   help="where k-means finds the states (default: state, the state vectors; the paper: manifold)")
    b.add_argument("--velocity-scale", type=float, default=None, help="multiplies beta, the velocity scale")
    b.add_argument("--paper", action="store_true", help="the paper's configuration (levers as in the original)")
    b.add_argument("--components", type=int, default=100, help="shape PCA components (100)")
    b.add_argument("--solver", choices=["randomized", "em", "full"], default="randomized")
    b.add_argument("--dims", type=int, default=10, help="manifold dimensions (10)")
    b.add_argument("--mode", choices=["auto", "exact", "landmark"], default="auto")
    b.add_argument("--landmarks", type=int, default=2000)
    b.add_argument("--frontend", choices=list(KINDS), default=None,
                   help="acoustic front end: the speaker-independent articulatory one (the default) or the "
                        "paper's MFCCs (the default with --paper)")
    b.add_argument("--frontend-weights", default=None, metavar="NPZ",
                   help="weights of the articulatory front end: a .npz file or a bundled one's name "
                        "(articulatory_g4, the default: 17 ms of look-ahead, trained on generator-4 articulation; "
                        "articulatory_1f: 17 ms, generator 3, the default before; articulatory: 50 ms)")
    b.add_argument("--mfcc", type=int, default=13)
    b.add_argument("--deltas", action="store_true")
    b.add_argument("--cmvn", choices=["none", "mean", "meanvar"], default=feature_defaults["cmvn"],
                   help="per-utterance cepstral mean (and variance) normalisation (%(default)s)")
    b.add_argument("--c0", choices=["keep", "drop"], default="drop" if feature_defaults["drop_c0"] else "keep",
                   help="keep or drop c0, the level (%(default)s)")
    b.add_argument("--lifter", type=int, default=feature_defaults["lifter"], help="cepstral liftering (%(default)s)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--force", action="store_true")
    add_cluster(b)
    add_quiet(b)
    b.set_defaults(func=cmd_build)
