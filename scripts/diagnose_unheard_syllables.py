"""Why an unheard voice's repeated syllables open less with one front end than another: phone by phone, what the
network hears, how confident the prior weighting is and which states the path takes (diagnosis only: nothing
here chooses a default; the stimuli are the issue's test material).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/diagnose_unheard_syllables.py \
        articulatory_1f articulatory_g4 [--voice festival:ked] [--stimulus "pa pa pa"] [--sentences 24]

For each front end (a bundled name or a weights file) a model of the first ``--sentences`` sentences of the default
virtual speaker is built with the test suite's settings (``tests/conftest.py``: 120 states, 40 components), and the
stimulus said by ``--voice`` goes through viseme interpolation, the hybrid (the synthesis defaults) and the
acoustic evidence alone (``prior_weight=0``).  Printed per phone (the central half of each, as
:func:`vsynth.evaluation.syllables.syllable_contrasts` measures it: a vowel's largest opening, a consonant's
smallest): the opening of the truth, interpolation, the hybrid and the acoustic path (mm); the mean confidence;
the three most probable visemes; the network's lip-opening output against the truth's articulator (both
standardised by the network's training statistics); and the states the hybrid's path visits.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from vsynth.corpus import load_corpus
    from vsynth.evaluation.baselines import viseme_interpolation
    from vsynth.evaluation.metrics import opening
    from vsynth.evaluation.syllables import STIMULI, syllable_contrasts, syllable_takes
    from vsynth.jobs import run
    from vsynth.model import BuildConfig, build
    from vsynth.speaker.articulation import PARAMETERS, is_vowel
    from vsynth.speaker.generate import demo_corpus
    from vsynth.stages.features import FeatureConfig, class_posteriors, features
    from vsynth.synthesis import synthesise
    from vsynth.threads import one_blas_thread

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frontends", nargs="+", help="bundled front-end names or weights files")
    ap.add_argument("--voice", default="festival:ked")
    ap.add_argument("--stimulus", default="pa pa pa", choices=list(STIMULI))
    ap.add_argument("--sentences", type=int, default=24)
    a = ap.parse_args(argv)
    corpus = load_corpus(run(demo_corpus(seed=0, n_sentences=a.sentences)))
    sp = syllable_takes(a.voice, stimuli={a.stimulus: STIMULI[a.stimulus]})[a.stimulus]
    seg = sp.segments
    with one_blas_thread():
        for fe in a.frontends:
            model = build(corpus, BuildConfig(n_states=120, n_components=40, n_dims=10,
                                              features=FeatureConfig(frontend=fe)))
            am = model.config.features.acoustic_model()
            up, lo = int(model.regions["landmark_upper_lip"][0]), int(model.regions["landmark_lower_lip"][0])
            interp = viseme_interpolation(model, sp.audio, sp.sr, seg)
            hyb = synthesise(model, sp.audio, sp.sr, seg)
            acoustic = synthesise(model, sp.audio, sp.sr, seg, prior_weight=0.0)
            n = min(len(interp), len(hyb.meshes), len(sp.frames))
            g = {k: opening(np.asarray(v)[:n], up, lo, vertical=True) for k, v in
                 (("truth", sp.frames), ("interp", interp), ("hybrid", hyb.meshes), ("acoustic", acoustic.meshes))}
            F = features(sp.audio, sr=sp.sr, fps=model.fps, n_frames=n, config=model.config.features)
            post = class_posteriors(F, model.config.features)
            j = am.articulators.index("lip_open")
            lip = F[:, j]
            mean, std = am.meta["articulator_mean"][j], am.meta["articulator_std"][j]
            true_lip = (sp.articulation[:n, PARAMETERS.index("lip_open")] - mean) / std
            conf = hyb.trace.confidence[:n]
            path = hyb.trace.state_path[:n]
            share = {k: syllable_contrasts(g[k], seg, fps=model.fps).mean() / syllable_contrasts(
                g["interp"], seg, fps=model.fps).mean() for k in ("truth", "hybrid", "acoustic")}
            print(f"\n## {fe} ({a.voice}, \"{a.stimulus}\", {a.sentences}-sentence model)\n")
            print(f"share of interpolation's contrast: truth {share['truth']:.2f}, hybrid {share['hybrid']:.2f}, "
                  f"acoustic alone {share['acoustic']:.2f}; mean confidence {conf.mean():.2f}; r of the network's "
                  f"lip opening with the truth's {np.corrcoef(lip, true_lip)[0, 1]:.2f}\n")
            print("| phone | ms | truth | interp. | hybrid | acoustic | confidence | visemes | lip opening: network / "
                  "truth (sd) | hybrid's states |")
            print("|---|---|---|---|---|---|---|---|---|---|")
            for i, p in enumerate(seg.labels):
                lo_s = seg.starts[i] + 0.25 * (seg.ends[i] - seg.starts[i])
                hi_s = seg.ends[i] - 0.25 * (seg.ends[i] - seg.starts[i])
                i0 = int(np.clip(np.ceil(lo_s * model.fps), 0, n - 1))
                s = slice(i0, int(np.clip(max(np.floor(hi_s * model.fps) + 1, i0 + 1), 1, n)))
                pick = np.max if is_vowel(p) else np.min
                top = sorted(((post[s, c].mean(), name) for c, name in enumerate(am.classes)), reverse=True)[:3]
                print(f"| {p} | {1000 * (seg.ends[i] - seg.starts[i]):.0f} | "
                      + " | ".join(f"{pick(g[k][s]):.1f}" for k in ("truth", "interp", "hybrid", "acoustic"))
                      + f" | {conf[s].mean():.2f} | {', '.join(f'{name} {x:.2f}' for x, name in top)} | "
                      f"{lip[s].mean():.2f} / {true_lip[s].mean():.2f} | "
                      f"{' '.join(str(x) for x in dict.fromkeys(path[s].tolist()))} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
