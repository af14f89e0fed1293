"""Compare articulatory front ends (weights files) on *training* texts only, offline and live, sentence by sentence.

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/compare_frontends.py A.npz B.npz [...] [--out FILE.json]

The validation of ``scripts/choose_frontend.py`` (the default virtual speaker's training sentences split by text,
every 6th text held back with all its takes; each held-back text synthesised from its own take, from the unseen
``flite:awb`` and from the diphone ``festival:ked``; the 22 held-out test sentences are never used), with the
synthesis defaults, for each front end given: one model per front end built on the same training sentences.
Besides the offline hybrid, every take is streamed through :class:`vsynth.live.LiveSynthesiser` (label-file
phones, ``--lag`` frames, ``--chunk-ms`` chunks, no shedding), so the live quality is measured too.  The
first front end is the reference: for every other one the script prints the paired difference of each metric
over the validation sentences with its standard error (a difference within about two standard errors is
within the noise of this validation set).  ``--live-lookahead`` also streams with a shorter feature-window
look-ahead (:class:`~vsynth.live.LiveSynthesiser`'s ``window_lookahead``) for every front end.  ``--also
EARLIER.json`` puts the front ends of an earlier run's ``--out`` (same split, lag and chunks: the validation is
deterministic) before the new ones, so a reference measured once serves later comparisons.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from choose_frontend import KEYS, SETS, validation_split  # noqa: E402  (the same validation as choose_frontend.py)


def live_vertices(model, y, sr, segments, *, lag: int, chunk_ms: float, window_lookahead=None,
                  config=None) -> np.ndarray:
    """The meshes [shape=(L, V, 3)] a stream of ``y`` in ``chunk_ms`` chunks gives (label-file phones; ``config``:
    the synthesis settings, the defaults when None)."""
    from vsynth.live import LiveSynthesiser, PhoneStream

    kw = {} if window_lookahead is None else {"window_lookahead": window_lookahead}
    if config is not None:
        kw["config"] = config
    live = LiveSynthesiser(model, sr=sr, phones=PhoneStream(segments), lag_frames=lag, keep_trace=False, **kw)
    step = max(int(round(chunk_ms / 1000 * sr)), 1)
    for s in range(0, len(y), step):
        live.push(y[s:s + step], final=s + step >= len(y))
    return model.meshes(np.asarray(live.positions, np.float32))


def per_sentence(model, takes, *, regions, fps, runs) -> dict:
    """``{run name: {metric: [value per take]}}`` for the offline hybrid and the live runs."""
    from vsynth.evaluation.baselines import predict
    from vsynth.evaluation.metrics import score

    out = {name: {k: [] for k in KEYS} for name in runs}
    for (y, sr), seg, truth in takes:
        for name, how in runs.items():
            p = predict("hybrid", model, y, sr, seg) if how is None else live_vertices(model, y, sr, seg, **how)
            n = min(len(p), len(truth))
            r = score(p[:n], truth[:n], regions=regions, fps=fps, segments=seg)
            for k in KEYS:
                out[name][k].append(float(r[k]))
    return out


def paired(a, b) -> tuple[float, float]:
    """Mean of ``b - a`` over the takes where both are defined, and its standard error."""
    d = np.asarray(b) - np.asarray(a)
    d = d[np.isfinite(d)]
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")


def main(argv=None) -> int:
    from vsynth.model import BuildConfig, build
    from vsynth.stages.features import FeatureConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frontends", nargs="*", help="weights files (.npz); the first is the reference")
    ap.add_argument("--also", type=Path, nargs="*", default=[],
                    help="earlier --out files whose front ends come first in the table (the first is the reference)")
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--lag", type=int, default=2)
    ap.add_argument("--chunk-ms", type=float, default=50.0)
    ap.add_argument("--live-lookahead", type=int, nargs="*", default=[],
                    help="also stream with these feature-window look-aheads (frames)")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    t0 = time.time()
    runs = {"offline": None, f"live lag {a.lag}": {"lag": a.lag, "chunk_ms": a.chunk_ms}}
    for k in a.live_lookahead:
        runs[f"live lag {a.lag}, window look-ahead {k}"] = {"lag": a.lag, "chunk_ms": a.chunk_ms, "window_lookahead": k}
    results = {}
    for earlier in a.also:
        d = json.loads(earlier.read_text())
        if (d["about"]["every"], d["about"]["lag"], d["about"]["chunk_ms"]) != (a.every, a.lag, a.chunk_ms):
            raise SystemExit(f"{earlier} was measured with other --every/--lag/--chunk-ms: {d['about']}")
        results.update({fe: {s: {name: r[s][name] for name in runs} for s in SETS}
                        for fe, r in d["per_sentence"].items()})
    if not results and not a.frontends:
        raise SystemExit("give weights files to compare (or --also an earlier run)")
    corpus, split, sub = validation_split(a.every) if a.frontends else (None, None, None)
    for path in a.frontends:
        t = time.time()
        model = build(sub, BuildConfig(features=FeatureConfig(kind="articulatory", frontend=str(Path(path).resolve()))))
        la = model.config.features.acoustic_model().lookahead_s
        print(f"built the model of {path} (look-ahead {1000 * la:.0f} ms) in {time.time() - t:.0f} s", flush=True)
        results[path] = {s: per_sentence(model, split.sets[s], regions=corpus.regions, fps=corpus.fps, runs=runs)
                         for s in SETS}
        for name in runs:
            print(f"  {name:>36}: LVE " + " / ".join(f"{np.nanmean(results[path][s][name]['lve_mm2']):.2f}"
                                                    for s in SETS)
                  + "  r " + " / ".join(f"{np.nanmean(results[path][s][name]['lip_open_r']):.3f}" for s in SETS)
                  + "  closure " + " / ".join(f"{100 * np.nanmean(results[path][s][name]['closure_rate']):.0f}"
                                              for s in SETS)
                  + "  false " + " / ".join(f"{100 * np.nanmean(results[path][s][name]['false_closure_rate']):.1f}"
                                            for s in SETS), flush=True)
    print(markdown(results, list(results), runs))
    if a.out:
        about = {"every": a.every, "lag": a.lag, "chunk_ms": a.chunk_ms, "seconds": round(time.time() - t0),
                 "also": [str(p) for p in a.also]}
        if split is not None:
            about |= {"train": len(split.train), "validation": len(split.validation)}
        a.out.write_text(json.dumps({"about": about, "per_sentence": results}, indent=1) + "\n")
    return 0


def markdown(results, frontends, runs) -> str:
    ref = frontends[0]
    lines = ["| front end | run | LVE mm², same / awb / ked | lip-opening r | closure % | false closures % |",
             "|---|---|---|---|---|---|"]
    for fe in frontends:
        for name in runs:
            r = results[fe]
            cell = []
            for k, scale, fmt in (("lve_mm2", 1, ".2f"), ("lip_open_r", 1, ".3f"), ("closure_rate", 100, ".0f"),
                                  ("false_closure_rate", 100, ".1f")):
                vals = []
                for s in SETS:
                    v = format(scale * np.nanmean(r[s][name][k]), fmt)
                    if fe != ref and k in ("lve_mm2", "lip_open_r"):
                        d, se = paired(results[ref][s][name][k], r[s][name][k])
                        v += f" ({scale * d:+{fmt}} ± {scale * se:{fmt}})"
                    vals.append(v)
                cell.append(" / ".join(vals))
            lines.append(f"| {Path(fe).name} | {name} | " + " | ".join(cell) + " |")
    lines.append(f"(in brackets: the paired difference from {Path(ref).name} over the validation sentences ± its "
                 "standard error)")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
