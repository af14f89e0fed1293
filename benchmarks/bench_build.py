"""Benchmark: generate the default virtual speaker and build a model from it.

    python benchmarks/bench_build.py                 # default corpus (~8 min, ~28,800 frames), exact manifold
    python benchmarks/bench_build.py --minutes 60 --mode landmark   # 1-hour corpus, landmark manifold

Each step runs in a fresh process; wall time, per-stage times and peak memory are printed.
Corpora are generated into $VSYNTH_CACHE_DIR (default: a 'bench-cache' folder next to this file).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from _util import run_child


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=None, help="corpus length (default: the default corpus)")
    ap.add_argument("--mode", default="exact", choices=["exact", "landmark", "auto"])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--solver", default="randomized")
    ap.add_argument("--regenerate", action="store_true")
    a = ap.parse_args()
    cache = os.environ.get("VSYNTH_CACHE_DIR", str(Path(__file__).resolve().parent / "bench-cache"))
    env = {"VSYNTH_CACHE_DIR": cache}
    minutes = "None" if a.minutes is None else repr(a.minutes)
    gen = run_child(f"""
import json, time
from vsynth.jobs import run
from vsynth.speaker.generate import demo_corpus
from vsynth.corpus import load_corpus
t = time.perf_counter()
p = run(demo_corpus(minutes={minutes}, refresh={a.regenerate!r}))
c = load_corpus(p, check_values=False)
print("RESULT " + json.dumps({{"path": str(p), "sentences": c.n_sentences, "frames": c.n_frames,
      "vertices": c.n_vertices, "minutes": c.duration / 60, "seconds": time.perf_counter() - t}}))
""", env=env)
    print(f"corpus   {gen['sentences']} sentences, {gen['frames']} frames x {gen['vertices']} vertices "
          f"({gen['minutes']:.2f} min): {gen['seconds']:.1f} s (0 if cached), peak {gen['peak_rss_gb']:.2f} GB")
    build = run_child(f"""
import json, time
from vsynth.corpus import load_corpus
from vsynth.model import build
c = load_corpus({gen['path']!r}, check_values=False)
t = time.perf_counter()
m = build(c, n_states={a.states}, manifold_mode={a.mode!r}, pca_solver={a.solver!r})
total = time.perf_counter() - t
m.save({str(Path(cache) / 'bench-model.npz')!r})
print("RESULT " + json.dumps({{"total": total, "timings": m.meta["timings"], "mode": m.manifold.mode_,
      "report": m.states.report()}}))
""", env=env)
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in build["timings"].items())
    print(f"build    {a.mode} ({build['mode']}), {a.states} states: {build['total']:.1f} s ({stages}); "
          f"peak {build['peak_rss_gb']:.2f} GB")
    print(json.dumps({"corpus": gen, "build": build}, indent=1))


if __name__ == "__main__":
    main()
