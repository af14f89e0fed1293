"""``vsynth``: the command line.  Thin wrappers over the engine's functions.

Every user error is one line on stderr (``vsynth: error: FILE, row N: what is wrong``) and
exit code 2; nothing is left half-written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__
from .errors import Cancelled, VSynthError

__all__ = ["main"]


class ProgressBar:
    """A one-line progress bar on stderr for :class:`~vsynth.jobs.Progress` reports."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self._last = ""

    def __call__(self, p) -> None:
        n = int(round(self.width * max(0.0, min(1.0, p.fraction))))
        line = f"[{'#' * n}{'.' * (self.width - n)}] {100 * p.fraction:5.1f}% {time.perf_counter() - self.t0:6.1f}s {p.message[:60]}"
        if self.tty:
            self.stream.write("\r" + line.ljust(len(self._last)))
        elif p.step != self._last:
            self.stream.write(line + "\n")
        self._last = line if self.tty else p.step
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _run(job, quiet=False):
    from .jobs import run

    bar = None if quiet else ProgressBar()
    try:
        return run(job, bar)
    finally:
        if bar:
            bar.done()


# ----------------------------------------------------------------------------- commands
def cmd_corpus_demo(a) -> int:
    from .corpus import load_corpus
    from .report import corpus_summary
    from .speaker.generate import demo_corpus, generate_corpus

    if a.output:
        path = _run(generate_corpus(a.output, seed=a.seed, n_sentences=a.sentences, minutes=a.minutes,
                                    force=a.force, voices=a.voices), a.quiet)
    else:
        path = _run(demo_corpus(seed=a.seed, n_sentences=a.sentences, minutes=a.minutes, refresh=a.force,
                                voices=a.voices), a.quiet)
    corpus = load_corpus(path)
    print(corpus_summary(corpus, pca=not a.no_pca))
    return 0


def cmd_corpus_info(a) -> int:
    from .corpus import load_corpus
    from .report import corpus_summary

    print(corpus_summary(load_corpus(a.corpus), pca=not a.no_pca))
    return 0


def cmd_corpus_import(a) -> int:
    from .corpus.importers import import_corpus

    path = _run(import_corpus(a.kind, a.source, a.output, force=a.force, fps=a.fps, licence=a.licence,
                              trust_pickle=a.trust_pickle, labels=a.labels, channel_map=a.channel_map,
                              lip_index=a.lip_index, subject=a.subject, landmarks=a.landmarks,
                              trim_audio=a.trim_audio, phone_map=a.phone_map), a.quiet)
    from .corpus import load_corpus
    from .report import corpus_summary

    print(corpus_summary(load_corpus(path), pca=False))
    return 0


def _load_corpus_arg(value: str):
    from .corpus import load_corpus

    if value == "demo":
        from .jobs import run
        from .speaker.generate import demo_corpus

        return load_corpus(run(demo_corpus()))
    return load_corpus(value)


def cmd_build(a) -> int:
    from .model import BuildConfig, build_job
    from .features import FeatureConfig

    out = Path(a.output)
    if out.suffix != ".npz":
        out = out.with_name(out.name + ".npz")
    if out.exists() and not a.force:
        raise VSynthError("already exists; pass --force to overwrite it", path=out)
    corpus = _load_corpus_arg(a.corpus)
    config = BuildConfig(n_components=a.components, pca_solver=a.solver, n_dims=a.dims, manifold_mode=a.mode,
                         n_landmarks=a.landmarks, n_states=a.states, random_state=a.seed,
                         features=FeatureConfig(n_mfcc=a.mfcc, deltas=a.deltas, cmvn=a.cmvn, drop_c0=a.c0 == "drop",
                                                lifter=a.lifter))
    model = _run(build_job(corpus, config), a.quiet)
    model.save(out)
    print(model.summary())
    print(f"\nwrote {out}")
    return 0


def cmd_synth(a) -> int:
    from .model import load_model
    from .synthesis import SynthesisConfig, synthesise_file

    out = Path(a.output)
    if out.suffix != ".npz":
        out = out.with_name(out.name + ".npz")
    if out.exists() and not a.force:
        raise VSynthError("already exists; pass --force to overwrite it", path=out)
    model = load_model(a.model)
    cfg = SynthesisConfig(**({"n_units": a.units} if a.units else {}), repair=not a.no_repair)
    result = synthesise_file(model, a.audio, phones=a.phones, text=a.text, config=cfg, alphabet=a.alphabet,
                             phone_map=a.phone_map)
    result.save(out)
    if a.obj:
        from .animation.export import export_obj_sequence

        export_obj_sequence(result.meshes, model.faces, a.obj, force=a.force)
    print(result.summary())
    print(f"\nwrote {out}" + (f" and OBJ frames in {a.obj}" if a.obj else ""))
    return 0


def _add_common(p):
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def make_parser() -> argparse.ArgumentParser:
    from .features import FeatureConfig

    FEATURE_DEFAULTS = FeatureConfig().to_dict()
    p = argparse.ArgumentParser(prog="vsynth", description="Visual speech synthesis: hybrid unit selection / state model.")
    p.add_argument("--version", action="version", version=f"vsynth {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    pc = sub.add_parser("corpus", help="create, import and inspect corpora")
    csub = pc.add_subparsers(dest="corpus_command", required=True, metavar="SUBCOMMAND")
    d = csub.add_parser("demo", help="generate the virtual-speaker corpus (cached)")
    d.add_argument("-o", "--output", help="write here instead of the cache")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--sentences", type=int, help="only the first N training sentences (small corpora)")
    d.add_argument("--minutes", type=float, help="this many minutes of speech (sentences recur)")
    d.add_argument("--force", action="store_true", help="overwrite / regenerate")
    d.add_argument("--no-pca", action="store_true", help="skip the PCA variance line of the summary")
    d.add_argument("--voices", default="espeak:en,flite:slt,flite:rms",
                   help="voice mix, one drawn per sentence (default %(default)s; flite:awb is kept for evaluation)")
    _add_common(d)
    d.set_defaults(func=cmd_corpus_demo)
    i = csub.add_parser("info", help="summarise a corpus")
    i.add_argument("corpus")
    i.add_argument("--no-pca", action="store_true")
    i.set_defaults(func=cmd_corpus_info)
    im = csub.add_parser("import", help="import a real capture (meshes, vocaset, ema)")
    im.add_argument("kind", choices=["meshes", "vocaset", "ema"])
    im.add_argument("source")
    im.add_argument("-o", "--output", required=True)
    im.add_argument("--fps", type=float, default=None, help="frame rate of frame sequences without timing")
    im.add_argument("--labels", help="folder of phone label files (default: beside the data)")
    im.add_argument("--licence", default="", help="licence / usage note stored in the manifest")
    im.add_argument("--trust-pickle", action="store_true", help="allow loading pickled files (runs their code!)")
    im.add_argument("--channel-map", help="EMA: JSON file or 'name=col,col,col;...' mapping coils to columns")
    im.add_argument("--lip-index", help="file of lip vertex indices (and optional upper/lower regions, JSON)")
    im.add_argument("--landmarks", help="comma-separated landmark vertex indices to derive the lip region from")
    im.add_argument("--subject", help="VOCASET subject name")
    im.add_argument("--trim-audio", action="store_true",
                    help="EMA: cut audio and labels to a shorter track (recorded in the manifest)")
    im.add_argument("--phone-map", help="two-column file: label -> project phone, overriding the label mapping")
    im.add_argument("--force", action="store_true")
    _add_common(im)
    im.set_defaults(func=cmd_corpus_import)

    b = sub.add_parser("build", help="build a model from a corpus ('demo' = the virtual speaker)")
    b.add_argument("corpus")
    b.add_argument("-o", "--output", required=True, help="model file (.npz)")
    b.add_argument("--states", type=int, default=200, help="number of states N (200)")
    b.add_argument("--components", type=int, default=100, help="shape PCA components (100)")
    b.add_argument("--solver", choices=["randomized", "em", "full"], default="randomized")
    b.add_argument("--dims", type=int, default=10, help="manifold dimensions (10)")
    b.add_argument("--mode", choices=["auto", "exact", "landmark"], default="auto")
    b.add_argument("--landmarks", type=int, default=2000)
    b.add_argument("--mfcc", type=int, default=13)
    b.add_argument("--deltas", action="store_true")
    b.add_argument("--cmvn", choices=["none", "mean", "meanvar"], default=FEATURE_DEFAULTS["cmvn"],
                   help="per-utterance cepstral mean (and variance) normalisation (%(default)s)")
    b.add_argument("--c0", choices=["keep", "drop"], default="drop" if FEATURE_DEFAULTS["drop_c0"] else "keep",
                   help="keep or drop c0, the level (%(default)s)")
    b.add_argument("--lifter", type=int, default=FEATURE_DEFAULTS["lifter"], help="cepstral liftering (%(default)s)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--force", action="store_true")
    _add_common(b)
    b.set_defaults(func=cmd_build)

    s = sub.add_parser("synth", help="synthesise lower-face motion for speech")
    s.add_argument("model")
    s.add_argument("audio")
    g = s.add_mutually_exclusive_group(required=False)
    g.add_argument("--phones", help="phone label file (TextGrid, .lab, MOCHA, CSV, JSON)")
    g.add_argument("--text", help="transcript: phones by eSpeak NG, aligned to the audio")
    s.add_argument("--alphabet", default="auto", help="phone alphabet of --phones (auto)")
    s.add_argument("--phone-map", help="two-column file: label -> project phone, overriding the label mapping")
    s.add_argument("-o", "--output", required=True, help="result file (.npz)")
    s.add_argument("--obj", help="also write an OBJ sequence to this folder")
    s.add_argument("--units", type=int, default=None, help="units selected per phone (K)")
    s.add_argument("--no-repair", action="store_true")
    s.add_argument("--force", action="store_true")
    _add_common(s)
    s.set_defaults(func=cmd_synth)

    from vsynth.evaluation import cli as cli_evaluate
    from vsynth.animation import cli as cli_export

    cli_evaluate.register(sub)
    cli_export.register(sub)
    return p


def _one_line_warnings() -> None:
    """vsynth's own warnings (a mapped label slip...) as one line on stderr."""
    import warnings

    from .phones import LabelWarning

    default = warnings.showwarning
    if getattr(default, "_vsynth", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, LabelWarning):
            print(f"vsynth: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    show._vsynth = True
    warnings.showwarning = show


def main(argv=None) -> int:
    parser = make_parser()
    a = parser.parse_args(argv)
    _one_line_warnings()
    try:
        return int(a.func(a) or 0)
    except Cancelled:
        print("vsynth: cancelled", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nvsynth: interrupted", file=sys.stderr)
        return 130
    except VSynthError as exc:
        print(f"vsynth: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("vsynth: error: out of memory (try --mode landmark or a smaller corpus)", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
