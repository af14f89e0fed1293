"""Where a real recording's lip-opening correlation is won or lost: the hybrid against viseme interpolation, frame
by frame and phone by phone (diagnosis only: nothing here chooses a default).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/diagnose_real_voice.py [alsa] [--frontend NAME_OR_FILE]

Builds (or reads from the cache) the default model of the default virtual speaker, synthesises the recording
(:data:`vsynth.evaluation.real_voices.RECORDINGS`) with the hybrid and with interpolation, and prints:

* the lip-opening r of each over the whole recording and per word (the ALSA recording is six words joined by
  pauses, so a word is the span between silences);
* the share of each method's squared opening error (about its mean, which is what r weighs) by the phone the
  frame belongs to, and the phones where the hybrid loses most against interpolation;
* the frames where the hybrid's opening is furthest from the truth's, with interpolation's beside it, the
  front end's confidence and the phone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _r(a, b) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 and a.std() > 0 and b.std() > 0 else float("nan")


def main(argv=None) -> int:
    from vsynth.corpus import load_corpus
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.metrics import opening
    from vsynth.evaluation.real_voices import RECORDINGS, real_takes
    from vsynth.jobs import run
    from vsynth.model import BuildConfig, build
    from vsynth.speaker.generate import demo_corpus
    from vsynth.stages.features import FeatureConfig
    from vsynth.synthesis import synthesise

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording", nargs="?", default="alsa", choices=[r.name for r in RECORDINGS])
    ap.add_argument("--frontend", help="a bundled front end's name or a weights file (default: the default)")
    ap.add_argument("--worst", type=int, default=12, help="how many of the worst frames to list")
    a = ap.parse_args(argv)
    corpus = load_corpus(run(demo_corpus()))
    features = FeatureConfig() if a.frontend is None else FeatureConfig(frontend=a.frontend)
    model = build(corpus, BuildConfig(features=features))
    rec = next(r for r in RECORDINGS if r.name == a.recording)
    (_, sp), = real_takes(recordings=(rec,))
    hyb = synthesise(model, sp.audio, sp.sr, sp.segments)
    interp = viseme_interpolation(model, sp.audio, sp.sr, sp.segments)
    up = int(np.ravel(model.regions["landmark_upper_lip"])[0])
    lo = int(np.ravel(model.regions["landmark_lower_lip"])[0])
    n = min(len(sp.frames), len(hyb.meshes), len(interp))
    g = {name: opening(v[:n], up, lo, vertical=True) for name, v in
         (("truth", sp.frames), ("hybrid", hyb.meshes), ("interpolation", interp))}
    conf = np.asarray(hyb.trace.confidence[:n], float)
    fps = model.fps
    t = np.arange(n) / fps
    seg = sp.segments
    idx = np.clip(np.searchsorted(seg.ends, t, side="right"), 0, len(seg.labels) - 1)
    phone = np.array(seg.labels)[idx]
    print(f"{rec.name}: {n} frames, {len(seg.labels)} phones; front end {model.config.features.frontend}")
    r_h, r_i = _r(g["hybrid"], g["truth"]), _r(g["interpolation"], g["truth"])
    print(f"lip-opening r: hybrid {r_h:.3f}, interpolation {r_i:.3f}; mean confidence {np.nanmean(conf):.2f}")
    speech = np.r_[False, phone != "sil", False].astype(int)
    edges = np.flatnonzero(np.diff(speech))
    words = list(zip(edges[::2], edges[1::2]))  # runs of speech frames between silences
    print("\n| span (s) | phones | r hybrid | r interpolation | mean opening truth / hybrid / interpolation (mm) |")
    print("|---|---|---|---|---|")
    for k0, k1 in words:
        lab = " ".join(dict.fromkeys(phone[k0:k1]))
        s = slice(k0, k1)
        means = " / ".join(f"{g[m][s].mean():.1f}" for m in ("truth", "hybrid", "interpolation"))
        print(f"| {t[k0]:.2f}-{t[k1 - 1]:.2f} | {lab} | {_r(g['hybrid'][s], g['truth'][s]):.2f} | "
              f"{_r(g['interpolation'][s], g['truth'][s]):.2f} | {means} |")
    # r is the correlation: the error that matters is the one about each curve's own mean, in units of its sd
    z = {k: (v - v.mean()) / max(v.std(), 1e-9) for k, v in g.items()}
    err = {m: (z[m] - z["truth"]) ** 2 for m in ("hybrid", "interpolation")}
    print("\n| phone | frames | share of the hybrid's error | share of interpolation's | hybrid minus interpolation |")
    print("|---|---|---|---|---|")
    rows = []
    for p in dict.fromkeys(phone):
        m = phone == p
        rows.append((p, int(m.sum()), err["hybrid"][m].sum() / err["hybrid"].sum(),
                     err["interpolation"][m].sum() / err["interpolation"].sum(),
                     (err["hybrid"][m] - err["interpolation"][m]).sum() / err["interpolation"].sum()))
    for p, c, sh, si, d in sorted(rows, key=lambda r: -r[4]):
        print(f"| {p} | {c} | {100 * sh:.0f} % | {100 * si:.0f} % | {100 * d:+.0f} % |")
    print(f"\nthe {a.worst} frames where the hybrid's (standardised) opening is furthest from the truth's:")
    print("| frame | time (s) | phone | truth (mm) | hybrid | interpolation | confidence |")
    print("|---|---|---|---|---|---|---|")
    for i in np.argsort(-err["hybrid"])[:a.worst]:
        print(f"| {i} | {t[i]:.2f} | {phone[i]} | {g['truth'][i]:.1f} | {g['hybrid'][i]:.1f} | "
              f"{g['interpolation'][i]:.1f} | {conf[i]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
