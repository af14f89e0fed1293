"""Check: this checkout's synthesis results against another checkout's, on the same inputs.

    python benchmarks/same_results.py BASELINE_CHECKOUT MODEL [--features-atol X]

For a change that must keep the results (a speed-up): five sentences (two voices, spoken once here and
handed to both checkouts) x nine configurations (default, paper, ``relevance='units'``,
``coupled_dims=100``, six sentences left out, ``context_width=2``, ``selection='duration'``, K = 1, and
K = 1 with every frame relevant and no guard or prior), each synthesised by a fresh process of each
checkout.  Prints the largest difference of each quantity and exits 1 when unit choices, candidate order,
state paths or repairs differ, or when the features, costs, ``S^d``, positions or meshes differ by more
than the tolerances (``--features-atol``, default 1e-4; the others follow from it and are printed).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TEXTS = ("The hungry bear broke into the cabin at night.", "Please pass me the blue map of the bay.",
         "A big brown dog jumped over the fence.", "We rarely see whales from the shore.",
         "My father moved the boxes before supper.")
VOICES = ({"voice": "en", "rate": 150, "pitch": 50, "range": 50},
          {"voice": "en-us", "rate": 190, "pitch": 70, "range": 60})
CONFIGS = {"default": {}, "paper": "paper", "relevance units": {"relevance": "units"},
           "coupled_dims 100": {"coupled_dims": 100}, "six left out": {"exclude_sentences": (0, 1, 2, 3, 4, 5)},
           "context_width 2": {"context_width": 2}, "selection duration": {"selection": "duration"},
           "K 1": {"n_units": 1},
           "K 1 all frames": {"n_units": 1, "relevance": "units", "closure_guard": False, "prior_weight": 0.0}}

CHILD = """
import pickle, sys
import numpy as np
from vsynth.model import load_model
from vsynth.synthesis import SynthesisConfig, synthesise
model = load_model(sys.argv[1])
with open(sys.argv[2], "rb") as f:
    inputs, configs = pickle.load(f)
out = {}
for i, (audio, sr, segments) in enumerate(inputs):
    for name, c in configs.items():
        cfg = SynthesisConfig.paper() if c == "paper" else SynthesisConfig(**c)
        r = synthesise(model, audio, sr, segments, config=cfg)
        t = r.trace
        out[i, name] = {"features": t.mfcc, "Sd": t.Sd, "SD": t.SD, "state_path": t.state_path,
                        "positions": t.positions, "meshes": r.meshes, "manifold": t.manifold,
                        "candidates": [s.candidates for s in t.selections], "costs": [s.costs for s in t.selections],
                        "n_used": [s.n_used for s in t.selections],
                        "repairs": [(int(p.frame), tuple(int(x) for x in p.segments), int(p.added), str(p.method))
                                    for p in t.repairs]}
with open(sys.argv[3], "wb") as f:
    pickle.dump(out, f)
"""


def run(tree: Path, model: str, inputs: Path, out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, "-c", CHILD, model, str(inputs), str(out)], cwd=tree, env=env, check=True)
    with open(out, "rb") as f:
        return pickle.load(f)


def _maxdiff(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        return np.inf
    f = np.isfinite(a) | np.isfinite(b)
    if not np.array_equal(np.isfinite(a), np.isfinite(b)):
        return np.inf
    return float(np.abs(a[f] - b[f]).max()) if f.any() else 0.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("baseline", type=Path)
    ap.add_argument("model")
    ap.add_argument("--features-atol", type=float, default=1e-4)
    ap.add_argument("--keep", type=Path, help="write both checkouts' results here (a pickle)")
    args = ap.parse_args()
    from vsynth.speaker.generate import speak

    inputs = []
    for i, text in enumerate(TEXTS):
        sp = speak(text, rng=np.random.default_rng(i), voice=VOICES[i % 2])
        inputs.append((np.asarray(sp.audio, np.float32), int(sp.sr), sp.segments))
    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with open(tmp / "inputs.pkl", "wb") as f:
            pickle.dump((inputs, CONFIGS), f)
        base = run(args.baseline.resolve(), args.model, tmp / "inputs.pkl", tmp / "base.pkl")
        this = run(here, args.model, tmp / "inputs.pkl", tmp / "this.pkl")
    if args.keep:
        with open(args.keep, "wb") as f:
            pickle.dump({"baseline": base, "this": this}, f)
    exact = ("state_path", "candidates", "n_used", "repairs")
    close = ("features", "costs", "Sd", "SD", "positions", "meshes", "manifold")
    worst = dict.fromkeys(close, 0.0)
    bad = []
    for key, b in base.items():
        t = this[key]
        for q in exact:
            if q == "repairs":
                same = b[q] == t[q]
            elif isinstance(b[q], list):
                same = len(b[q]) == len(t[q]) and all(np.array_equal(x, y) for x, y in zip(b[q], t[q]))
            else:
                same = np.array_equal(b[q], t[q])
            if not same:
                bad.append(f"{key}: {q} differ")
        for q in close:
            d = max(_maxdiff(x, y) for x, y in zip(b[q], t[q])) if isinstance(b[q], list) else _maxdiff(b[q], t[q])
            worst[q] = max(worst[q], d)
    bits = all(worst[q] == 0.0 for q in close)
    print(f"{len(base)} syntheses ({len(TEXTS)} sentences x {len(CONFIGS)} configurations): "
          + ("unit choices, candidate order, state paths and repairs identical" if not bad else f"{len(bad)} differ"))
    for q in close:
        print(f"  largest |difference| of {q}: {worst[q]:.3g}")
    for line in bad[:20]:
        print("  " + line)
    if bits and not bad:
        print("identical to the bit")
    if bad or worst["features"] > args.features_atol:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
