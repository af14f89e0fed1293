"""Benchmark: import a synthetic meshes capture of N minutes; wall time and peak memory.

Writes a meshes-folder capture (per sentence: ``<id>.npy`` float32 [frames, vertices, 3],
``<id>.wav`` 16 kHz and an HTK ``<id>.lab``, plus ``template.obj``), then runs
``vsynth corpus import meshes`` in a fresh subprocess and reports its wall time, its peak
resident memory (``resource.getrusage``: ``ru_maxrss``), the peak of Python/numpy allocations
(``tracemalloc``) and both as a multiple of one sentence's size.  Importing streams sentence
by sentence, so the peak should stay a small multiple of one sentence whatever the length.

Usage::

    .venv/bin/python benchmarks/bench_import.py                 # 10 minutes
    .venv/bin/python benchmarks/bench_import.py --minutes 60    # the 1-hour case
    .venv/bin/python benchmarks/bench_import.py --minutes 2 --vertices 1000 --keep /tmp/cap
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_CHILD = r"""
import json, resource, sys, time, tracemalloc
from vsynth.corpus.importers import import_corpus
from vsynth.jobs import run

def peak_rss():
    # VmHWM: peak RSS of this process image (ru_maxrss is carried over from the parent across fork + exec)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

base_rss = peak_rss()
trace = sys.argv[3] == "1"
if trace:
    tracemalloc.start()
t0 = time.perf_counter()
run(import_corpus("meshes", sys.argv[1], sys.argv[2], fps=float(sys.argv[4])))
wall = time.perf_counter() - t0
peak_py = tracemalloc.get_traced_memory()[1] if trace else None
print(json.dumps({"wall_s": wall, "peak_rss": peak_rss(),
                  "base_rss": base_rss, "peak_traced": peak_py}))
"""


def write_capture(root: Path, *, minutes: float, n_vertices: int, fps: float, sentence_s: float, seed: int = 0):
    import numpy as np

    from vsynth.audio import write_wav
    from vsynth.corpus.importers.meshio import write_obj
    from vsynth.corpus.importers.synthetic import buzz, grid_mesh, motion, phone_segments
    from vsynth.labels import write_labels

    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rest, faces = grid_mesh(n_vertices)
    write_obj(root / "template.obj", rest, faces)
    total, k, sizes = 0.0, 0, []
    while total < minutes * 60 - 1e-9:
        dur = min(float(rng.uniform(0.75, 1.25) * sentence_s), minutes * 60 - total)
        dur = max(dur, 0.5)
        k += 1
        sid = f"s{k:05d}"
        frames = motion(rest, round(dur * fps), fps, rng)
        np.save(root / f"{sid}.npy", frames)
        audio = buzz(dur, 16000, rng)
        write_wav(root / f"{sid}.wav", audio, 16000)
        write_labels(root / f"{sid}.lab", phone_segments(dur, rng), format="htk")
        sizes.append(frames.nbytes + audio.nbytes)
        total += dur
    return k, total, sizes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="minutes of capture (10)")
    p.add_argument("--vertices", type=int, default=4320, help="vertices per mesh (4320, the virtual speaker's)")
    p.add_argument("--fps", type=float, default=60.0)
    p.add_argument("--sentence-seconds", type=float, default=4.0, help="mean sentence length (4 s)")
    p.add_argument("--keep", help="write the capture and corpus here and keep them")
    p.add_argument("--no-tracemalloc", action="store_true", help="measure RSS only (tracemalloc slows Python code)")
    a = p.parse_args(argv)

    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="vsynth-bench-import-"))
    cap, out = work / "capture", work / "corpus"
    try:
        if out.exists():
            shutil.rmtree(out)
        t0 = time.perf_counter()
        n, total_s, sizes = write_capture(cap, minutes=a.minutes, n_vertices=a.vertices, fps=a.fps,
                                          sentence_s=a.sentence_seconds)
        t_write = time.perf_counter() - t0
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = [sys.executable, "-c", _CHILD, str(cap), str(out), "0" if a.no_tracemalloc else "1", str(a.fps)]
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        if res.returncode:
            print(res.stderr, file=sys.stderr)
            return res.returncode
        r = json.loads(res.stdout.strip().splitlines()[-1])
        mean_sentence = sum(sizes) / len(sizes)
        largest = max(sizes)
        corpus_bytes = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        mib = 1024 ** 2
        print(f"capture      {n} sentences, {total_s / 60:.1f} min at {a.fps:g} fps, {a.vertices} vertices "
              f"(written in {t_write:.1f} s)")
        print(f"sentence     mean {mean_sentence / mib:.1f} MiB, largest {largest / mib:.1f} MiB (frames float32 + audio)")
        print(f"corpus       {corpus_bytes / mib:.0f} MiB on disk")
        print(f"import       {r['wall_s']:.1f} s wall ({total_s / 60 / max(r['wall_s'], 1e-9):.1f} min of capture per s)")
        print(f"peak RSS     {r['peak_rss'] / mib:.0f} MiB (interpreter + imports before the import: "
              f"{r['base_rss'] / mib:.0f} MiB); increase {(r['peak_rss'] - r['base_rss']) / mib:.0f} MiB = "
              f"{(r['peak_rss'] - r['base_rss']) / largest:.1f} x the largest sentence")
        if r["peak_traced"] is not None:
            print(f"peak traced  {r['peak_traced'] / mib:.0f} MiB of Python/numpy allocations = "
                  f"{r['peak_traced'] / largest:.1f} x the largest sentence")
        print(json.dumps({"minutes": a.minutes, "sentences": n, "vertices": a.vertices, **r,
                          "largest_sentence_bytes": largest, "corpus_bytes": corpus_bytes}))
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
