"""Choose the live transcript aligner's beam for the articulatory front end on *training* texts only.

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/choose_beam.py [--beams 300 400 600 inf]
        [--frontend NAME_OR_FILE] [--small 24] [--floors 0.001 0.01 0.1]

The validation split of ``scripts/choose_frontend.py`` (the default speaker's training texts, every 6th held
back: each from its own take, ``flite:awb`` and ``festival:ked``; never the 22 test sentences): every take's
causal features (:class:`vsynth.live.frontend.CausalFrontEnd`, the default model of the whole default corpus,
as in issue 26) are aligned to its typed text (:class:`vsynth.live.align.TranscriptAligner`) at each beam.  A
take is *incomplete* when the stream ends before every phone of the transcript is committed (a pruned right
path); the script prints, per beam, the incomplete takes, how far the commits trail the newest frame (median /
p95, frames) and the time per frame, and how far each aligned phone starts from its true start when the transcript
is the take's true phone list (median / p95, frames; *lost*: takes whose phones did not all come out).  The
smallest beam that aligns every take is the rule of issue 26.  ``--floors`` repeats it for other variance floors
of the aligner's phone templates (:data:`vsynth.live.align.VAR_FLOOR`).
``--small N`` repeats it on a model of only the first ``N`` training sentences (a user's small corpus, like the
test suite's 24-sentence model): its phone templates are fitted to fewer frames, and the rule then asks for a
beam that aligns every take with both models.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from choose_frontend import SETS, validation_split  # noqa: E402


def main(argv=None) -> int:
    from vsynth.live.align import VAR_FLOOR
    from vsynth.model import BuildConfig, build
    from vsynth.stages.features import FeatureConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--beams", type=float, nargs="+", default=[300.0, 400.0, 600.0, float("inf")])
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--frontend", help="a bundled front end's name or a weights file (default: the default)")
    ap.add_argument("--small", type=int, default=0, help="also a model of the first N training sentences")
    ap.add_argument("--floors", type=float, nargs="+", default=[VAR_FLOOR],
                    help="variance floors of the phone templates (a fraction of the features' variance)")
    a = ap.parse_args(argv)
    corpus, split, _ = validation_split(a.every)
    cfg = BuildConfig(features=FeatureConfig() if a.frontend is None else FeatureConfig(frontend=str(a.frontend)))
    texts = [corpus.sentences[int(i)].text for i in split.validation]
    models = [("the whole corpus", build(corpus, cfg))]
    if a.small:
        models.append((f"{a.small} training sentences", build(corpus.subset(split.train[:a.small]), cfg)))
    for name, model in models:
        print(f"model of {name}")
        table(model, split, texts, a.beams, a.floors)
    return 0


def _boundary_errors(al, truth, fps) -> np.ndarray:
    """Frames between each aligned phone's start and the true one (the transcript is the true phone list)."""
    got = [(round(a * fps), lab) for a, lab in zip(al.segments().starts, al.segments().labels) if lab != "sil"]
    want = [(round(a * fps), lab) for a, lab in zip(truth.starts, truth.labels) if lab != "sil"]
    if [g[1] for g in got] != [w[1] for w in want]:
        return np.array([np.nan])
    return np.abs(np.array([g[0] for g in got]) - np.array([w[0] for w in want]))


def table(model, split, texts, beams, floors) -> None:
    from vsynth.live.align import TranscriptAligner
    from vsynth.live.frontend import CausalFrontEnd

    feats = []
    for s in SETS:
        for ((y, sr), seg, _), text in zip(split.sets[s], texts):
            fe = CausalFrontEnd(model, sr=sr)
            parts = [fe.push(y[k:k + sr // 20]) for k in range(0, len(y), sr // 20)] + [fe.push(y[:0], final=True)]
            feats.append((s, text, seg, np.concatenate(parts)))
    print(f"{len(feats)} takes; front end {model.config.features.frontend}")
    print("| variance floor | beam | incomplete takes (same / awb / ked) | commits trail, median / p95 (frames) | "
          "phone starts from the true phone list: median / p95 error (frames), lost | ms per frame |")
    print("|---|---|---|---|---|---|")
    for floor in floors:
        for beam in beams:
            bad = dict.fromkeys(SETS, 0)
            trail, frames, t0, errors = [], 0, time.perf_counter(), []
            for s, text, _seg, f in feats:
                al = TranscriptAligner(model, text, fps=model.fps, beam=beam, var_floor=floor)
                for k in range(len(f)):
                    al.push(f[k:k + 1], final=k == len(f) - 1)
                    c = al.segments()
                    trail.append(k + 1 - (c.ends[-1] * model.fps if len(c.labels) else 0.0))
                frames += len(f)
                got = [lab for lab in al.segments().labels if lab != "sil"]
                bad[s] += got != al.phones
            ms = 1000 * (time.perf_counter() - t0) / frames
            for _s, _text, seg, f in feats:
                al = TranscriptAligner(model, list(seg.labels), fps=model.fps, beam=beam, var_floor=floor)
                for k in range(0, len(f), 3):
                    al.push(f[k:k + 3], final=k + 3 >= len(f))
                errors.append(_boundary_errors(al, seg, model.fps))
            e = np.concatenate(errors)
            lost = int(np.isnan(e).sum())
            e = e[~np.isnan(e)]
            print(f"| {floor:g} | {beam:g} | {sum(bad.values())} ({' / '.join(str(bad[s]) for s in SETS)}) | "
                  f"{np.median(trail):.0f} / {np.percentile(trail, 95):.0f} | {np.median(e):.0f} / "
                  f"{np.percentile(e, 95):.0f}, {lost} | {ms:.2f} |", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
