"""The hybrid in the pauses inside the validation takes: its lip-opening error there against interpolation's, and
the confidence (issue 23's open item: the ALSA recording's pauses; diagnosis only, nothing here chooses a default).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/diagnose_pauses.py

``scripts/choose_frontend.py``'s validation split (training texts only); a model of its 130 training sentences with
the default build; every validation take (own voice, ``flite:awb``, ``festival:ked``) synthesised with the defaults.
A pause is a frame labelled ``sil`` that is neither the leading nor the trailing silence.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from choose_frontend import SETS, validation_split  # noqa: E402


def main() -> int:
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.metrics import opening
    from vsynth.model import BuildConfig, build
    from vsynth.synthesis import synthesise
    from vsynth.threads import one_blas_thread

    corpus, split, sub = validation_split(6)
    with one_blas_thread():
        model = build(sub, BuildConfig())
        up, lo = int(model.regions["landmark_upper_lip"][0]), int(model.regions["landmark_lower_lip"][0])
        for s in SETS:
            eh, ei, conf, frames = [], [], [], 0
            for (y, sr), seg, truth in split.sets[s]:
                hyb = synthesise(model, y, sr, seg)
                interp = viseme_interpolation(model, y, sr, seg)
                n = min(len(hyb.meshes), len(interp), len(truth))
                idx = np.clip(np.searchsorted(seg.ends, np.arange(n) / model.fps, side="right"), 0, len(seg.labels) - 1)
                pause = (np.array(seg.labels)[idx] == "sil") & (idx > 0) & (idx < len(seg.labels) - 1)
                frames += n
                if pause.any():
                    g = {k: opening(np.asarray(v)[:n], up, lo, vertical=True)[pause]
                         for k, v in (("truth", truth), ("hybrid", hyb.meshes), ("interp", interp))}
                    eh.append(np.abs(g["hybrid"] - g["truth"]))
                    ei.append(np.abs(g["interp"] - g["truth"]))
                    conf.append(hyb.trace.confidence[:n][pause])
            if not eh:
                print(f"{s}: no pause in {frames} frames")
                continue
            eh, ei, conf = np.concatenate(eh), np.concatenate(ei), np.concatenate(conf)
            print(f"{s}: {len(eh)} pause frames of {frames}; mean |opening error| hybrid {eh.mean():.2f} mm, "
                  f"interpolation {ei.mean():.2f} mm; confidence mean {conf.mean():.2f}, above 0.5 on "
                  f"{100 * np.mean(conf > 0.5):.0f} %", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
