"""Benchmark: what two plain processes get from this machine's two CPUs on synthesis rows (no Dask).

    flock -x /tmp/vsynth-heavy.lock python benchmarks/bench_cpu_pair.py [MODEL] [--rows 40] [--repeats 2]

Each process (forked from this one, one BLAS thread) synthesises the same four sentences ``--rows`` times
after a warm-up and reports its wall-clock and CPU time per row (time the host takes away shows in the wall
time only). First one process runs alone, then two at once, each with its own copy of the model ("own") and
with the parent's pages shared copy-on-write ("shared"). The throughput ratio of two against one is the
ceiling for any 2-worker job made of such rows (bench_cluster.py's batch).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSYNTH_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TEXTS = ("The hungry bear broke into the cabin at night.", "She sells sea shells by the sea shore.",
         "A quick brown fox jumps over the lazy dog.", "Please call Stella and ask her to bring these things.")


def per_row_ms(model, speech, rows: int) -> float:
    from vsynth.synthesis import synthesise

    for sp in speech:
        synthesise(model, sp.audio, sp.sr, sp.segments)
    t, c = time.perf_counter(), time.process_time()
    for i in range(rows):
        sp = speech[i % len(speech)]
        synthesise(model, sp.audio, sp.sr, sp.segments)
    return (time.perf_counter() - t) / rows * 1e3, (time.process_time() - c) / rows * 1e3


def run(path: Path, speech, procs: int, shared_model, rows: int) -> list[tuple[float, float]]:
    """(wall ms, CPU ms) per row of each of ``procs`` processes running at once."""
    from vsynth.model import load_model

    children = []
    for _ in range(procs):
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            model = shared_model if shared_model is not None else load_model(path)
            os.write(w, "{:.3f} {:.3f}".format(*per_row_ms(model, speech, rows)).encode())
            os._exit(0)
        os.close(w)
        children.append((pid, r))
    out = []
    for pid, r in children:
        out.append(tuple(float(x) for x in os.read(r, 64).split()) or (np.nan, np.nan))
        os.close(r)
        os.waitpid(pid, 0)
    return out


def main() -> None:
    from vsynth.model import load_model
    from vsynth.speaker.generate import speak

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", default=str(ROOT / "benchmarks" / "bench-cache" / "bench-model.npz"))
    ap.add_argument("--rows", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    path = Path(a.model)
    speech = [speak(t, rng=np.random.default_rng(i), voice={"voice": "en", "rate": 150, "pitch": 50, "range": 50})
              for i, t in enumerate(TEXTS)]
    shared = load_model(path)
    print(f"load average {os.getloadavg()[0]:.2f}; wall (CPU) ms per row of each process", flush=True)
    for _ in range(a.repeats):
        for mode in ("own", "shared"):
            model = shared if mode == "shared" else None
            one = run(path, speech, 1, model, a.rows)
            two = run(path, speech, 2, model, a.rows)
            ratio = sum(1 / x[0] for x in two) / (1 / one[0][0])
            print(f"{mode:6s} 1 process {one[0][0]:.1f} ({one[0][1]:.1f}) ms; 2 processes {two[0][0]:.1f} "
                  f"({two[0][1]:.1f}) / {two[1][0]:.1f} ({two[1][1]:.1f}) ms: wall throughput 2 against 1 = "
                  f"{ratio:.2f}x", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}", flush=True)


if __name__ == "__main__":
    main()
