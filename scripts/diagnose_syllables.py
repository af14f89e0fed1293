"""Where the repeated-syllable contrast is lost: the virtual speaker's truth, the oracle state path, or the
hybrid's weighting of the acoustic evidence against the phonetic prior (issue 23).

    flock -s /tmp/vsynth-heavy.lock python scripts/diagnose_syllables.py MODEL.npz [--weights 0,0.5,2,8]
        [--voices espeak:en,...] [--out FILE.json]

Every stimulus of :data:`vsynth.evaluation.syllables.STIMULI` in every voice (default: the three training
voices and the three held out, as ``vsynth evaluate --syllables``) goes through viseme interpolation, the
oracle path (the states closest to the truth, :func:`vsynth.evaluation.baselines.oracle_path`) and the hybrid
at each ``prior_weight``; each syllable's contrast (:func:`vsynth.evaluation.syllables.syllable_contrasts`) is
also measured on the truth itself.  Printed per voice and per stimulus:

* the share of syllables *showing the contrast* as the evaluation defines it (at least ``CONTRAST_SHARE`` of
  interpolation's contrast), for the truth, the oracle and each weight - a method that follows the truth
  reaches the truth's share, not more;
* the share of syllables whose contrast is at least ``CONTRAST_SHARE`` of the *truth's* (syllables whose
  truth opens more than 1 mm past its consonants): how much of the contrast the speaker really makes the
  method keeps;
* the median vowel duration and the mean contrasts (mm).

Only the stimuli are used (no corpus sentence, no test sentence): a weight chosen from this would still have
to be chosen on the validation sentences (``docs/evaluation/validation_prior_g4.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def contrasts(model, weights, voices) -> list[dict]:
    """One row per voice and stimulus: each syllable's contrast (mm) for interpolation, the truth, the oracle
    path and the hybrid at each weight, and the stimulus's vowel durations (s)."""
    from vsynth.evaluation.baselines import predict
    from vsynth.evaluation.metrics import opening
    from vsynth.evaluation.syllables import syllable_contrasts, syllable_takes
    from vsynth.speaker.articulation import is_vowel
    from vsynth.synthesis import SynthesisConfig

    up, lo = int(model.regions["landmark_upper_lip"][0]), int(model.regions["landmark_lower_lip"][0])
    rows = []
    for voice in voices:
        t0 = time.perf_counter()
        for name, sp in syllable_takes(voice).items():
            interp = predict("interpolation", model, sp.audio, sp.sr, sp.segments)
            n = len(interp)

            def c(meshes, n=n, segments=sp.segments):
                return syllable_contrasts(opening(np.asarray(meshes)[:n], up, lo, vertical=True), segments,
                                          fps=model.fps).tolist()

            s = sp.segments
            row = {"voice": voice, "stimulus": name, "interpolation": c(interp), "truth": c(sp.frames),
                   "oracle": c(predict("oracle", model, sp.audio, sp.sr, s, truth=sp.frames)),
                   "vowel_s": [float(e - a) for a, e, lab in zip(s.starts, s.ends, s.labels) if is_vowel(lab)]}
            for w in weights:
                row[f"hybrid w={w:g}"] = c(predict("hybrid", model, sp.audio, sp.sr, s,
                                                   config=SynthesisConfig(prior_weight=w)))
            rows.append(row)
        print(f"{voice}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return rows


def table(rows, keys) -> str:
    from vsynth.evaluation.syllables import CONTRAST_SHARE

    def cat(rs, k):
        return np.concatenate([r[k] for r in rs]) if rs else np.zeros(0)

    head = (["group", "syllables"] + [f"{k} (vs interp.)" for k in keys]
            + [f"{k} (vs truth)" for k in keys[1:]] + ["vowel ms", "contrast mm: interp. / truth / " + keys[-1]])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups = [("all", rows)] + [(g, [r for r in rows if r[key] == g]) for key in ("voice", "stimulus")
                                for g in dict.fromkeys(r[key] for r in rows)]
    for name, rs in groups:
        ci, ct = cat(rs, "interpolation"), cat(rs, "truth")
        vs_interp = [np.mean(cat(rs, k) >= CONTRAST_SHARE * np.maximum(ci, 1e-6)) for k in keys]
        opens = ct > 1.0
        vs_truth = [np.mean(cat(rs, k)[opens] >= CONTRAST_SHARE * ct[opens]) if opens.any() else np.nan
                    for k in keys[1:]]
        cells = [name, str(len(ci))] + [f"{100 * x:.0f} %" for x in vs_interp] \
            + ["-" if np.isnan(x) else f"{100 * x:.0f} %" for x in vs_truth] \
            + [f"{1000 * np.median(cat(rs, 'vowel_s')):.0f}",
               f"{ci.mean():.1f} / {ct.mean():.1f} / {cat(rs, keys[-1]).mean():.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from vsynth.evaluation.syllables import HELD_OUT_VOICES, TRAINING_VOICES
    from vsynth.model import load_model
    from vsynth.threads import one_blas_thread

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("--weights", default="0,0.5,2,8", help="prior weights of the hybrid, comma-separated")
    ap.add_argument("--voices", default=",".join(TRAINING_VOICES + HELD_OUT_VOICES))
    ap.add_argument("--out", help="write the rows as JSON")
    a = ap.parse_args(argv)
    weights = [float(x) for x in a.weights.split(",")]
    model = load_model(a.model)
    with one_blas_thread():
        rows = contrasts(model, weights, a.voices.split(","))
    if a.out:
        Path(a.out).write_text(json.dumps(rows))
    print(table(rows, ["truth", "oracle"] + [f"hybrid w={w:g}" for w in weights]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
