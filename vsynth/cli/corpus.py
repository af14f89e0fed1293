"""``vsynth corpus demo|info|import``: create, inspect and import corpora.

(Like every command module, it imports the engine inside the commands, so ``vsynth --help`` and a signal
at start-up do not wait for numba and librosa to load.)"""

from __future__ import annotations

from vsynth.cli import signals
from vsynth.cli.common import add_cluster, add_quiet, cluster_runner, run_job
from vsynth.corpus.importers import KINDS
from vsynth.speech.voices import DEFAULT_VOICES

__all__ = ["register"]


def cmd_corpus_demo(a) -> int:
    from vsynth.corpus import load_corpus
    from vsynth.errors import ParameterError
    from vsynth.model.report import corpus_summary
    from vsynth.speaker.generate import demo_corpus, generate_corpus

    minutes = a.minutes
    if a.hours is not None:
        if minutes is not None:
            raise ParameterError("give --hours or --minutes, not both")
        minutes = 60.0 * a.hours
    with cluster_runner(a) as runner:
        if a.output:
            signals.final_output(a.output)
            path = run_job(generate_corpus(a.output, seed=a.seed, n_sentences=a.sentences, minutes=minutes,
                                           force=a.force, voices=a.voices, runner=runner), a.quiet)
        else:
            path = run_job(demo_corpus(seed=a.seed, n_sentences=a.sentences, minutes=minutes, refresh=a.force,
                                       voices=a.voices, runner=runner), a.quiet)
    print(corpus_summary(load_corpus(path), pca=not a.no_pca))
    return 0


def cmd_corpus_info(a) -> int:
    from vsynth.corpus import load_corpus
    from vsynth.model.report import corpus_summary

    print(corpus_summary(load_corpus(a.corpus), pca=not a.no_pca))
    return 0


def cmd_corpus_import(a) -> int:
    from vsynth.corpus import load_corpus
    from vsynth.corpus.importers import import_corpus
    from vsynth.model.report import corpus_summary

    signals.final_output(a.output)
    own = {o.name: getattr(a, o.name, None) for kind in KINDS.values() for o in kind.options}
    path = run_job(import_corpus(a.kind, a.source, a.output, force=a.force, fps=a.fps, licence=a.licence,
                                 labels=a.labels, lip_index=a.lip_index, phone_map=a.phone_map, **own), a.quiet)
    print(corpus_summary(load_corpus(path), pca=False))
    return 0


def _import_kind(isub, kind: str) -> None:
    """The ``corpus import KIND`` parser: the options every kind shares, then the kind's own."""
    k = KINDS[kind]
    p = isub.add_parser(kind, help=k.summary, description=f"Import {k.summary} as a vsynth corpus (docs/importing.md).")
    p.add_argument("source", help=k.source)
    p.add_argument("-o", "--output", required=True, help="the corpus folder to write (must not exist unless --force)")
    p.add_argument("--fps", type=float, default=None, help=k.fps)
    p.add_argument("--labels", help="folder of phone label files (default: beside the data)")
    p.add_argument("--licence", default="", help="licence / usage note stored in the manifest")
    p.add_argument("--lip-index", help="file of lip vertex indices (and optional upper/lower regions, JSON)")
    p.add_argument("--phone-map", help="two-column file: label -> project phone, overriding the label mapping")
    p.add_argument("--force", action="store_true", help="replace an existing corpus (once the import succeeded)")
    for o in k.options:
        if o.type is bool:
            p.add_argument(o.flag, dest=o.name, action="store_true", help=o.help)
        else:
            p.add_argument(o.flag, dest=o.name, type=o.type, metavar=o.metavar, help=o.help)
    add_quiet(p)
    p.set_defaults(func=cmd_corpus_import, kind=kind)


def register(sub) -> None:
    pc = sub.add_parser("corpus", help="create, import and inspect corpora")
    csub = pc.add_subparsers(dest="corpus_command", required=True, metavar="SUBCOMMAND")
    d = csub.add_parser("demo", help="generate the virtual-speaker corpus (cached)")
    d.add_argument("-o", "--output", help="write here instead of the cache")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--sentences", type=int, help="only the first N training sentences (small corpora)")
    d.add_argument("--minutes", type=float, help="this many minutes of speech (sentences recur)")
    d.add_argument("--hours", type=float, help="this many hours of speech (sentences recur; see --cluster)")
    d.add_argument("--force", action="store_true", help="overwrite / regenerate")
    d.add_argument("--no-pca", action="store_true", help="skip the PCA variance line of the summary")
    d.add_argument("--voices", default=",".join(DEFAULT_VOICES),
                   help="voice mix, one drawn per sentence (default %(default)s; flite:awb is kept for evaluation)")
    add_cluster(d)
    add_quiet(d)
    d.set_defaults(func=cmd_corpus_demo)
    i = csub.add_parser("info", help="summarise a corpus")
    i.add_argument("corpus", help="corpus folder (from 'corpus demo' or 'corpus import')")
    i.add_argument("--no-pca", action="store_true")
    i.set_defaults(func=cmd_corpus_info)
    im = csub.add_parser("import", help=f"import a real capture ({', '.join(KINDS)})",
                         description="Import a real capture as a vsynth corpus.  Each kind has its own options: "
                                     "'vsynth corpus import KIND --help'.")
    isub = im.add_subparsers(dest="kind", required=True, metavar="KIND")
    for kind in KINDS:
        _import_kind(isub, kind)
