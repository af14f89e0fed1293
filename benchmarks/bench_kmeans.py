"""The states step's k-means in steps (issue 24, "Jobs"): its cost against one ``KMeans`` call per
fit, and the longest time between two cancel checks.

    python benchmarks/bench_kmeans.py            # the default 8-minute speaker's manifold (cached model)
    python benchmarks/bench_kmeans.py --rounds 5

Interleaved rounds in one process: scikit-learn's ``KMeans(n_init=3)`` and
:func:`vsynth.stages.kmeans.kmeans_restarts` on the same manifold coordinates, same seed; the two
clusterings are checked to be identical.  The gaps between consecutive
:func:`vsynth.jobs.checkpoint` calls are timed (the cancel latency of the states step's k-means).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sentences", type=int, help="a small virtual speaker of N sentences (default: 8 minutes)")
    args = ap.parse_args(argv)
    from sklearn.cluster import KMeans

    import vsynth.stages.kmeans as km
    from app.window_open import build_config_for
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import cached_build_job
    from vsynth.speaker.generate import demo_corpus

    corpus = load_corpus(run(demo_corpus(seed=0, n_sentences=args.sentences)))
    config = build_config_for(corpus)
    model = run(cached_build_job(corpus, config))
    Y = np.asarray(model.manifold.Y_, np.float64)
    k, n_init = model.states.n_states, 3 if len(Y) <= 60_000 else 1
    gaps: list[float] = []
    last = [0.0]
    real = km.checkpoint

    def timed():
        now = time.perf_counter()
        gaps.append(now - last[0])
        last[0] = now
        real()

    whole_s, stepped_s = [], []
    for _ in range(args.rounds):
        t = time.perf_counter()
        ref = KMeans(n_clusters=k, n_init=n_init, random_state=config.random_state).fit(Y)
        whole_s.append(time.perf_counter() - t)
        km.checkpoint = timed
        try:
            t = last[0] = time.perf_counter()
            ours = km.kmeans_restarts(Y, k, n_init=n_init, random_state=config.random_state)
            stepped_s.append(time.perf_counter() - t)
        finally:
            km.checkpoint = real
        assert np.array_equal(ours.labels_, ref.labels_) and np.array_equal(ours.cluster_centers_,
                                                                              ref.cluster_centers_)
    g = np.asarray(gaps[1:])  # (the first gap is from the start)
    out = {"frames": len(Y), "dims": Y.shape[1], "states": k, "restarts": n_init,
           "load_average": os.getloadavg()[0], "kmeans_s": [round(x, 3) for x in whole_s],
           "stepped_s": [round(x, 3) for x in stepped_s],
           "ratio_stepped_over_kmeans": round(float(np.median(np.asarray(stepped_s) / np.asarray(whole_s))), 3),
           "checks_per_fit": len(gaps) // args.rounds, "gap_between_checks_ms": {
               "median": round(1000 * float(np.median(g)), 2), "p99": round(1000 * float(np.percentile(g, 99)), 2),
               "max": round(1000 * float(g.max()), 2)}, "identical": True}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
