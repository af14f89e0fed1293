"""Choose the acoustic front end and the weight of the phonetic prior on *training* texts only.

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/choose_frontend.py [--every 6] [--out FILE.json]
        [--frontend NAME_OR_FILE] [--no-mfcc]

The default virtual speaker's training sentences are split by text
(:func:`vsynth.evaluation.validation.split_by_text`: every 6th text held back with all its takes); one model
per front end (the articulatory one, ``vsynth.stages.frontend``, and the paper's MFCCs) is built on the rest
with the default build settings, and every held-back text is synthesised from three voices: its own take (a
training voice), the synthetic ``flite:awb`` and the diphone ``festival:ked`` (neither in any training corpus
nor in the front end's training; each from its own timing, so the truth is exact).  The 22 held-out test
sentences and the real recordings are never used.

The grid: the front end, and ``prior_weight`` in {0, 0.5, 1, 2, 4} for the articulatory one (the MFCCs give
no confidence, so no prior term), everything else at the synthesis defaults.  A configuration is
*admissible* when, on every set, bilabial closure >= 95 % and false closures <= 2.5 %; the admissible one
with the lowest mean hybrid LVE (mm²) over the three sets wins.  Prints a Markdown table and writes every row
and the choice as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEYS = ("lve_mm2", "vel_rmse_mm_s", "closure_rate", "false_closure_rate", "lip_open_r")
SETS = ("same", "unseen", "diphone")
PRIOR_WEIGHTS = (0.0, 0.5, 1.0, 2.0, 4.0)
DIPHONE_VOICE = "festival:ked"


def admissible(r: dict) -> bool:
    return all(r[s]["closure_rate"] >= 0.95 and r[s]["false_closure_rate"] <= 0.025 for s in SETS)


def mean_lve(r: dict) -> float:
    return sum(r[s]["lve_mm2"] for s in SETS) / len(SETS)


def validation_split(every: int):
    """The default virtual speaker, its training texts split by text (every ``every``-th held back), and the
    held-back texts' three sets (:data:`SETS`: their own take, the unseen voice, :data:`DIPHONE_VOICE`);
    returns ``(corpus, split, training subset)``."""
    from vsynth.corpus import load_corpus
    from vsynth.evaluation.validation import split_by_text, spoken_takes
    from vsynth.jobs import run
    from vsynth.speaker.generate import demo_corpus

    corpus = load_corpus(run(demo_corpus()))
    split = split_by_text(corpus, every=every)
    split.sets["diphone"] = spoken_takes(corpus, split.validation, voice=DIPHONE_VOICE, stream=4343)
    sub = corpus.subset(split.train)
    print(f"{len(split.train)} training / {len(split.validation)} validation sentences; sets {', '.join(SETS)}")
    return corpus, split, sub


def main(argv=None) -> int:

    from vsynth.evaluation.validation import mean_scores
    from vsynth.model import BuildConfig, build
    from vsynth.stages.features import FeatureConfig
    from vsynth.synthesis import SynthesisConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--out", default=str(ROOT / "docs" / "evaluation" / "validation_frontend.json"))
    ap.add_argument("--frontend", help="the articulatory arm's network: a bundled name or a weights file "
                                       "(default: the default)")
    ap.add_argument("--no-mfcc", action="store_true", help="leave the MFCC arm out (choose the prior weight only)")
    a = ap.parse_args(argv)
    t0 = time.time()
    corpus, split, sub = validation_split(a.every)
    rows = []

    def row(frontend, method, prior_weight, model):
        cfg = SynthesisConfig(prior_weight=prior_weight)
        r = {"frontend": frontend, "method": method, "prior_weight": prior_weight,
             **{name: mean_scores(model, split.sets[name], keys=KEYS, method=method, config=cfg,
                                  regions=corpus.regions, fps=corpus.fps) for name in SETS}}
        rows.append(r)
        print(f"  {frontend:>12} {method:>13} prior {prior_weight:<4} LVE " +
              " / ".join(f"{r[s]['lve_mm2']:.2f}" for s in SETS) +
              "  r " + " / ".join(f"{r[s]['lip_open_r']:.2f}" for s in SETS), flush=True)

    for frontend in ("articulatory",) if a.no_mfcc else ("articulatory", "mfcc"):
        cfg = BuildConfig(features=FeatureConfig(kind=frontend) if frontend == "mfcc" or a.frontend is None else
                          FeatureConfig(frontend=str(a.frontend)))
        t = time.time()
        model = build(sub, cfg)
        print(f"built the {frontend} model in {time.time() - t:.0f} s", flush=True)
        if frontend == "mfcc":
            row(frontend, "interpolation", 0.0, model)
        for w in (PRIOR_WEIGHTS if frontend == "articulatory" else (0.0,)):
            row(frontend, "hybrid", w, model)
    hybrids = [r for r in rows if r["method"] == "hybrid"]
    ok = [r for r in hybrids if admissible(r)] or hybrids
    best = min(ok, key=mean_lve)
    about = {"every": a.every, "frontend": a.frontend or FeatureConfig().frontend,
             "train": len(split.train), "validation": len(split.validation), "sets": list(SETS),
             "diphone_voice": DIPHONE_VOICE, "seconds": round(time.time() - t0)}
    out = {"about": about, "rows": rows, "chosen": best}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(markdown(rows, best))
    print(f"chosen: {best['frontend']} front end, prior_weight {best['prior_weight']}; wrote {a.out}")
    return 0


def markdown(rows, best) -> str:
    lines = ["| front end | method | prior weight | LVE mm², same / awb / ked | lip-opening r | closure | "
             "false closures |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        star = "**" if r is best else ""
        lines.append(f"| {r['frontend']} | {r['method']} | {r['prior_weight'] if r['method'] == 'hybrid' else ''} | "
                     f"{star}{' / '.join(format(r[s]['lve_mm2'], '.2f') for s in SETS)}{star} | "
                     + " / ".join(f"{r[s]['lip_open_r']:.2f}" for s in SETS) + " | "
                     + " / ".join(f"{100 * r[s]['closure_rate']:.0f}" for s in SETS) + " % | "
                     + " / ".join(f"{100 * r[s]['false_closure_rate']:.1f}" for s in SETS) + " % |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
