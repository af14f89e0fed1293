"""Benchmark: synthesis speed (real-time factor) and the cost of forced alignment.

    python benchmarks/bench_synth.py [MODEL] [BASELINE_MODEL]

MODEL defaults to the model bench_build.py saved (bench-cache/bench-model.npz). A ~3 s held-out
sentence is synthesised 10 times after a warm-up; the median time per stage and the real-time
factor (audio seconds / synthesis seconds, alignment excluded) are printed, then the DTW kernel is
compared with a plain Python double loop on one phone's candidates (ratio measured in this run).
With BASELINE_MODEL (e.g. a ``vsynth build --paper`` model: the MFCC front end), the two models'
default synthesis is interleaved, run by run, and the ratio of their real-time factors printed.
The default configuration is then measured again with one busy process beside it (a Python loop the
benchmark starts and stops), in the same run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from vsynth.model import load_model
    from vsynth.speaker.generate import speak
    from vsynth.speech.align import align_text
    from vsynth.stages.ranking import dtw_costs
    from vsynth.synthesis import SynthesisConfig, synthesise

    cache = Path(os.environ.get("VSYNTH_CACHE_DIR", Path(__file__).resolve().parent / "bench-cache"))
    default = cache / "bench-model.npz"
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else default
    model = load_model(path)
    text = "The hungry bear broke into the cabin at night."
    sp = speak(text, rng=np.random.default_rng(0), voice={"voice": "en", "rate": 150, "pitch": 50, "range": 50})
    dur = len(sp.audio) / sp.sr
    print(f"model {path.name}: {model.n_frames} frames, {model.states.n_states} states; sentence {dur:.2f} s, "
          f"{len(sp.segments)} phones")
    rtf = {}
    configs = {"default": SynthesisConfig(), "contact off": SynthesisConfig(contact=False),
               "no context cost, no closure guard": SynthesisConfig(context_weight=0.0, closure_guard=False),
               "coupled_dims 100": SynthesisConfig(coupled_dims=100),
               "no phonetic prior": SynthesisConfig(prior_weight=0.0),
               "best path (no state posteriors)": SynthesisConfig(posterior_temperature=0.0)}
    for name, cfg in configs.items():
        synthesise(model, sp.audio, sp.sr, sp.segments, config=cfg)  # warm-up: numba, caches
        times, stages = [], []
        for _ in range(10):
            t = time.perf_counter()
            r = synthesise(model, sp.audio, sp.sr, sp.segments, config=cfg)
            times.append(time.perf_counter() - t)
            stages.append(r.trace.timings)
        med = float(np.median(times))
        st = {k: 1000 * float(np.median([s[k] for s in stages])) for k in stages[0]}
        rtf[name] = dur / med
        print(f"synthesis ({name}): median {1000 * med:.0f} ms -> real-time factor "
              f"{dur / med:.0f}x  (" + ", ".join(f"{k} {v:.0f} ms" for k, v in st.items()) + ")")
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(1.0)
        times = []
        for _ in range(10):
            t = time.perf_counter()
            synthesise(model, sp.audio, sp.sr, sp.segments)
            times.append(time.perf_counter() - t)
        med = float(np.median(times))
        print(f"synthesis (default) with one busy process: median {1000 * med:.0f} ms -> real-time factor "
              f"{dur / med:.0f}x (idle {rtf['default']:.0f}x, this run)")
    finally:
        busy.kill()
        busy.wait()
    print(f"contact term: real-time factor with / without = {rtf['default'] / rtf['contact off']:.2f} (this run)")
    print(f"context cost + closure guard: real-time factor with / without = "
          f"{rtf['default'] / rtf['no context cost, no closure guard']:.2f} (this run)")
    print(f"phonetic prior: real-time factor with / without = {rtf['default'] / rtf['no phonetic prior']:.2f} "
          "(this run)")
    print(f"state posteriors: real-time factor with / without = "
          f"{rtf['default'] / rtf['best path (no state posteriors)']:.2f} (this run)")
    if len(sys.argv) > 2:
        compare_models(model, load_model(Path(sys.argv[2])), sp)
    t = time.perf_counter()
    for _ in range(3):
        align_text(sp.audio, sp.sr, text)
    a = (time.perf_counter() - t) / 3
    print(f"forced alignment (pocketsphinx): {1000 * a:.0f} ms = {dur / a:.1f}x real time")
    # DTW kernel vs a plain Python double loop, on the candidates of one phone
    u = model.units
    cand = u.of_phone("ih")[:40]
    x = model.mfcc[u.start[cand[0]]:u.stop[cand[0]]]
    dtw_costs(x, model.mfcc, u.start[cand], u.stop[cand])
    t = time.perf_counter()
    for _ in range(20):
        dtw_costs(x, model.mfcc, u.start[cand], u.stop[cand])
    fast = (time.perf_counter() - t) / 20
    t = time.perf_counter()
    for c in cand:
        y = model.mfcc[u.start[c]:u.stop[c]]
        D = np.full((len(x), len(y)), np.inf)
        for i in range(len(x)):
            for j in range(len(y)):
                d = float(np.sqrt(((x[i] - y[j]) ** 2).sum()))
                if i == j == 0:
                    D[i, j] = 2 * d
                else:
                    D[i, j] = min(D[i - 1, j] + d if i else np.inf, D[i, j - 1] + d if j else np.inf,
                                  D[i - 1, j - 1] + 2 * d if i and j else np.inf)
    slow = time.perf_counter() - t
    print(f"DTW of {len(cand)} candidates: numba {1000 * fast:.2f} ms, Python double loop {1000 * slow:.0f} ms "
          f"(ratio {slow / fast:.0f}x)")


def compare_models(model, baseline, sp, *, runs: int = 15) -> None:
    """Default synthesis with ``model`` and ``baseline`` interleaved (so both see the same load): the
    ratio of their real-time factors, and the stages that differ."""
    from vsynth.synthesis import synthesise

    times: dict[str, list] = {"model": [], "baseline": []}
    stages: dict[str, list] = {"model": [], "baseline": []}
    for m in (model, baseline):
        synthesise(m, sp.audio, sp.sr, sp.segments)  # warm-up
    for _ in range(runs):
        for name, m in (("model", model), ("baseline", baseline)):
            t = time.perf_counter()
            r = synthesise(m, sp.audio, sp.sr, sp.segments)
            times[name].append(time.perf_counter() - t)
            stages[name].append(r.trace.timings)
    med = {k: float(np.median(v)) for k, v in times.items()}
    for name, m in (("model", model), ("baseline", baseline)):
        st = {k: 1000 * float(np.median([s[k] for s in stages[name]])) for k in stages[name][0]}
        print(f"interleaved, {name} ({m.config.features.kind} front end): median {1000 * med[name]:.0f} ms "
              f"= {sp_s(sp) / med[name]:.0f}x real time (" + ", ".join(f"{k} {v:.0f}" for k, v in st.items()) + " ms)")
    print(f"front end: real-time factor model / baseline = {med['baseline'] / med['model']:.2f} "
          f"(this run, {runs} interleaved runs each)")


def sp_s(sp) -> float:
    return len(sp.audio) / sp.sr


if __name__ == "__main__":
    main()
