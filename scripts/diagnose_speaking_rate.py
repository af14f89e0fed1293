"""How much of a held-out voice's LVE gap is its speaking rate (diagnosis only: nothing here chooses a default).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/diagnose_speaking_rate.py [--model M.npz]
          [--rates 140,200] [--every 6]

``festival:ked`` speaks its phones faster than the corpus's voices (on ``choose_frontend.py``'s 22 validation
texts: 77.8 ms a phone against 90.0 ms), and a faster talker's lips move more per frame.  This speaks the same
validation texts with one training voice (eSpeak NG ``en``, pitch 50) at each rate, and prints each rate's mean
phone duration, the hybrid's and interpolation's mean LVE and their ratio, all on the model of the 130 training
texts (``--model``: one already built on that split, e.g. by ``choose_posterior.py``; else it is built here).
If the rate alone moved the LVE by the held-out voice's gap, the gap would be the rate's, not the voice's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def main(argv=None) -> int:
    from choose_frontend import validation_split

    from vsynth.evaluation.baselines import predict
    from vsynth.evaluation.metrics import score
    from vsynth.model import BuildConfig, build, load_model
    from vsynth.speaker.generate import speak

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", help="a model built on the split's training texts (default: build one)")
    ap.add_argument("--rates", default="140,200", help="eSpeak NG rates, words per minute")
    ap.add_argument("--every", type=int, default=6)
    a = ap.parse_args(argv)
    corpus, split, sub = validation_split(a.every)
    model = load_model(a.model) if a.model else build(sub, BuildConfig())
    for rate in (int(x) for x in a.rates.split(",")):
        rows = []
        for i in split.validation:
            rng = np.random.default_rng([7, rate, int(i)])
            sp = speak(corpus.sentences[int(i)].text, rng=rng,
                       voice={"voice": "en", "rate": rate, "pitch": 50, "range": 50})
            seg = sp.segments
            phone_ms = 1000 * np.mean((seg.ends - seg.starts)[[lab != "sil" for lab in seg.labels]])
            lve = []
            for method in ("hybrid", "interpolation"):
                p = predict(method, model, sp.audio, sp.sr, seg, truth=sp.frames)
                n = min(len(p), len(sp.frames))
                lve.append(score(p[:n], sp.frames[:n], regions=model.regions, fps=model.fps, segments=seg)["lve_mm2"])
            rows.append((phone_ms, *lve))
        r = np.array(rows)
        print(f"eSpeak NG en at {rate} wpm: {r[:, 0].mean():.1f} ms a phone; hybrid LVE {r[:, 1].mean():.2f} mm², "
              f"interpolation {r[:, 2].mean():.2f} mm², ratio {r[:, 1].mean() / r[:, 2].mean():.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
