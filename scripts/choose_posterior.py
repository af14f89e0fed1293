"""Choose MLPG's targets on *training* texts only: the state-posterior temperature, the prior's weight, the
articulation gain and K (``SynthesisConfig.posterior_temperature``, ``prior_weight``, ``articulation_gain``,
``n_units``).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/choose_posterior.py [--every 6] [--out FILE.json]
        [--temperatures 0.15,0.2,0.25] [--prior-weights 0.1,0.25,0.5] [--gains 1.2,1.3] [--units 3,4,5,6]
        [--cache DIR]

The split and the three validation sets are :mod:`choose_frontend`'s (the default speaker's training texts split
by text, every 6th held back; each held-back text from its own take, spoken by ``flite:awb`` and by
``festival:ked``, each from its own timing).  One model with the default build settings on the rest; every
held-back take synthesised with the synthesis defaults and each combination of the three (temperature 0: MLPG on
the single best state path, the paper's; gain 1: the state means themselves; the prior's weight had been chosen
with the best path, so it is chosen again).  The 22 test sentences, the real recordings and the syllable stimuli
are never used.

Rule (the front end's): admissible when bilabial closure >= 95 % and false closures <= 2.5 % on every set; the
lowest mean hybrid LVE (mm²) over the three sets wins (the behaviour tests then act as a gate on the choice,
docs/evaluation.md).  Live mode runs the same temperature and gain on its fixed-lag posteriors
(:class:`vsynth.live.posteriors.FixedLagPosteriors`; checked on validation, docs/evaluation.md), and it uses no
prior.  ``--cache DIR`` keeps the model and the spoken takes
(plain arrays) between runs.  Prints a Markdown table and writes every row and the choice as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

KEYS = ("lve_mm2", "vel_rmse_mm_s", "closure_rate", "false_closure_rate", "lip_open_r")


def save_takes(path: Path, sets: dict) -> None:
    arrays = {}
    for name, takes in sets.items():
        for i, ((y, sr), seg, truth) in enumerate(takes):
            key = f"{name}/{i}"
            arrays[key + "/audio"] = np.asarray(y, np.float32)
            arrays[key + "/sr"] = np.array(sr)
            arrays[key + "/starts"] = np.asarray(seg.starts)
            arrays[key + "/ends"] = np.asarray(seg.ends)
            arrays[key + "/labels"] = np.array(seg.labels, dtype="U8")
            arrays[key + "/truth"] = np.asarray(truth, np.float32)
    np.savez(path, **arrays)


def load_takes(path: Path) -> dict:
    from vsynth.io.labels import Segments

    z = np.load(path, allow_pickle=False)
    sets: dict = {}
    keys = {k.rsplit("/", 1)[0] for k in z.files}
    for key in sorted(keys, key=lambda k: (k.split("/")[0], int(k.split("/")[1]))):
        name = key.split("/")[0]
        seg = Segments(starts=z[key + "/starts"], ends=z[key + "/ends"],
                       labels=tuple(str(x) for x in z[key + "/labels"]))
        sets.setdefault(name, []).append(((z[key + "/audio"], int(z[key + "/sr"])), seg, z[key + "/truth"]))
    return sets


def main(argv=None) -> int:
    from choose_frontend import SETS, admissible, mean_lve, validation_split

    from vsynth.evaluation.validation import mean_scores
    from vsynth.model import BuildConfig, build, load_model
    from vsynth.synthesis import SynthesisConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--temperatures", default="0.15,0.2,0.25")
    ap.add_argument("--prior-weights", default="0.1,0.25,0.5")
    ap.add_argument("--gains", default="1.2,1.3")
    ap.add_argument("--units", default="3,4,5,6", help="K, the units per phone (SynthesisConfig.n_units)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "evaluation" / "validation_posterior_units.json"))
    ap.add_argument("--cache", help="a folder for the model and the spoken takes between runs")
    a = ap.parse_args(argv)
    temps = [float(x) for x in a.temperatures.split(",")]
    weights = [float(x) for x in a.prior_weights.split(",")]
    gains = [float(x) for x in a.gains.split(",")]
    units = [int(x) for x in a.units.split(",")]
    t0 = time.time()
    cache = Path(a.cache) if a.cache else None
    if cache and all((cache / f).exists() for f in ("model.npz", "takes.npz", "split.json")):
        from vsynth.corpus import load_corpus
        from vsynth.jobs import run
        from vsynth.speaker.generate import demo_corpus

        corpus = load_corpus(run(demo_corpus()))
        model, sets = load_model(cache / "model.npz"), load_takes(cache / "takes.npz")
        n_train, n_val = json.loads((cache / "split.json").read_text())["train"], len(sets["same"])
    else:
        corpus, split, sub = validation_split(a.every)
        t = time.time()
        model = build(sub, BuildConfig())
        print(f"built the model in {time.time() - t:.0f} s", flush=True)
        sets, n_train, n_val = split.sets, len(split.train), len(split.validation)
        if cache:
            cache.mkdir(parents=True, exist_ok=True)
            model.save(cache / "model.npz")
            save_takes(cache / "takes.npz", sets)
            (cache / "split.json").write_text(json.dumps({"train": n_train, "validation": n_val}))
    rows = []
    for K, temp, weight, gain in ((k, t, w, g) for k in units for g in gains for w in weights for t in temps):
        cfg = SynthesisConfig(posterior_temperature=temp, prior_weight=weight, articulation_gain=gain, n_units=K)
        t = time.time()
        r = {"n_units": K, "posterior_temperature": temp, "prior_weight": weight, "articulation_gain": gain,
             **{name: mean_scores(model, sets[name], keys=KEYS, method="hybrid", config=cfg,
                                  regions=corpus.regions, fps=corpus.fps) for name in SETS}}
        rows.append(r)
        print(f"  K {K:<2} temperature {temp:<5} prior {weight:<4} gain {gain:<4} LVE " +
              " / ".join(f"{r[s]['lve_mm2']:.2f}" for s in SETS) +
              f" (mean {mean_lve(r):.2f})  r " + " / ".join(f"{r[s]['lip_open_r']:.3f}" for s in SETS) +
              "  false closures " + " / ".join(f"{100 * r[s]['false_closure_rate']:.1f}" for s in SETS) +
              f"  ({time.time() - t:.0f} s)", flush=True)
    ok = [r for r in rows if admissible(r)] or rows
    best = min(ok, key=mean_lve)
    about = {"every": a.every, "train": n_train, "validation": n_val, "sets": list(SETS),
             "seconds": round(time.time() - t0)}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"about": about, "rows": rows, "chosen": best}, indent=1) + "\n")
    print("| K | temperature | prior weight | gain | LVE mm², same / awb / ked (mean) | lip-opening r | closure | "
          "false closures |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        mark = "**" if r is best else ""
        print(f"| {r['n_units']} | {mark}{r['posterior_temperature']:g}{mark} | {r['prior_weight']:g} | "
              f"{r['articulation_gain']:g} | " +
              " / ".join(f"{r[s]['lve_mm2']:.2f}" for s in SETS) +
              f" ({mean_lve(r):.2f}) | " + " / ".join(f"{r[s]['lip_open_r']:.3f}" for s in SETS) + " | " +
              " / ".join(f"{100 * r[s]['closure_rate']:.0f}" for s in SETS) + " % | " +
              " / ".join(f"{100 * r[s]['false_closure_rate']:.1f}" for s in SETS) + " % |")
    print(f"chosen: n_units {best['n_units']}, posterior_temperature {best['posterior_temperature']:g}, "
          f"prior_weight {best['prior_weight']:g}, articulation_gain {best['articulation_gain']:g}; wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
