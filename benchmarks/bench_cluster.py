"""Benchmark: the same jobs on a LocalCluster of 1 worker and of 2 workers, in one run; builds through the cluster.

    flock -x /tmp/vsynth-heavy.lock python benchmarks/bench_cluster.py [--parts generate,batch,choose,build]
          [--hours 1] [--batch 200] [--build-hours 0.133,1,3]

* ``generate``: ``vsynth corpus demo --hours H`` (H = 1) into a scratch folder, 1 worker then 2; the two corpora are
  compared byte for byte before they are deleted.
* ``batch``: ``synth --batch`` of N utterances (N = 200: the training and held-out texts spoken by eSpeak NG voices
  the corpus never used, with their labels) through the default model, 1 worker then 2; with cold workers (as
  ``--cluster local:N`` starts them) and/or workers warmed up first (``vsynth.synthesis.warm``, as a standing
  cluster's preloaded workers are; ``--batch-warm``).  The batch's time, and the cluster's start (with any
  warm-up) + the batch.  ``--timeline``: each
  worker's tasks from Dask's task stream (when its first task started after the batch began, how long that first
  task and the later ones took, its busy time), to tell start-up costs from the rows' own.
* ``choose``: ``scripts/choose_synthesis.py --stage 1``, 1 worker then 2 (the time it prints for stage 1).
* ``build``: corpora of the given hours (generated through 2 workers and cached), each built through 2 workers
  (``auto`` manifold: exact up to 40,000 frames, landmark beyond); build time, the slope in seconds per hour of
  speech, and the peak resident memory of each worker (``ru_maxrss``, asked of the workers themselves).
* ``tasks``: each kind of task a build sends, at its full block size (a projection of 8,192 frames, the landmark
  distances of 65,536 states, the moments of 65,536 frames), on a fresh LocalCluster of 1 worker, and that
  worker's peak resident memory. The blocks do not grow with the corpus, so this bounds a worker's memory in a
  build of any size (the client's memory does grow: it holds the coefficients and the state matrix).

Ratios are 1-worker time / 2-worker time in this run.  The machine's load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CACHE = Path(os.environ.get("VSYNTH_CACHE_DIR", ROOT / "benchmarks" / "bench-cache"))
os.environ["VSYNTH_CACHE_DIR"] = str(CACHE)


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _busy_s() -> float:
    """CPU seconds the whole machine has spent busy (user, nice, system, irq, softirq; /proc/stat)."""
    try:
        v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:8]]
    except OSError:
        return float("nan")
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def _proc_cpu_s(pid: int) -> float:
    """CPU seconds of process ``pid`` and of its children it has waited for (eSpeak NG, flite)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(x) for x in f[11:15]) / os.sysconf("SC_CLK_TCK")


class CpuAccount:
    """How much CPU the machine spent during a run, and how much of it was not this benchmark's (its process,
    its workers and their subprocesses): ``others`` near 0 means the run had the machine to itself."""

    def __init__(self, runner):
        import resource

        self._res = resource
        self.pids = list(runner.client.run(os.getpid).values())
        self.start = (_busy_s(), self._own(), sum(_proc_cpu_s(p) for p in self.pids))

    def _own(self) -> float:
        r = self._res.getrusage(self._res.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def stop(self) -> str:
        busy, own, workers = (_busy_s(), self._own(), sum(_proc_cpu_s(p) for p in self.pids))
        b, o, w = busy - self.start[0], own - self.start[1], workers - self.start[2]
        self.figures = {"machine_cpu_s": b, "client_cpu_s": o, "workers_cpu_s": w, "others_cpu_s": b - o - w}
        return f"CPU: machine {b:.1f} s, this process {o:.1f} s, workers {w:.1f} s, others {b - o - w:.1f} s"


def timed(fn, *args, **kwargs):
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t, out


def peaks(runner) -> list[float]:
    from vsynth.cluster import worker_peak_rss_gb

    return sorted(runner.client.run(worker_peak_rss_gb).values())


def generate(hours: float, workers: int, out: Path) -> tuple[float, list[float]]:
    from vsynth.cluster import connect
    from vsynth.jobs import run
    from vsynth.speaker.generate import generate_corpus

    with connect(f"local:{workers}") as runner:
        account = CpuAccount(runner)
        seconds, _ = timed(run, generate_corpus(out, minutes=60 * hours, runner=runner))
        return seconds, peaks(runner), account.stop()


def same_files(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    if fa != sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()):
        return False
    return all(subprocess.run(["cmp", "-s", a / f, b / f]).returncode == 0 for f in fa)


def part_generate(a) -> dict:
    scratch = Path(tempfile.mkdtemp(prefix="bench-cluster-", dir=CACHE))
    try:
        generate(2 / 60, 1, scratch / "warm-up")  # untimed: the first cluster of a process runs slower
        shutil.rmtree(scratch / "warm-up")
        times, mems = {}, {}
        for workers in a.order:
            out = scratch / f"w{workers}"
            if out.exists():
                shutil.rmtree(out)
            t, m, cpu = generate(a.hours, workers, out)
            times.setdefault(workers, []).append(t)
            mems[workers] = m
            print(f"generate {a.hours:g} h, {workers} worker(s): {t:.1f} s (worker peaks "
                  f"{', '.join(f'{x:.2f}' for x in m)} GB; {cpu})  [{load()}]", flush=True)
        same = same_files(scratch / "w1", scratch / "w2") if {1, 2} <= set(times) else None
        t1, t2 = (float(np.median(times[w])) if w in times else None for w in (1, 2))
        if t1 and t2:
            print(f"generate ratio {t1 / t2:.2f}x; corpora byte-identical: {same}", flush=True)
        return {"hours": a.hours, "one_worker_s": times.get(1), "two_workers_s": times.get(2),
                "ratio": t1 / t2 if t1 and t2 else None, "identical": same,
                "worker_peak_gb": max(x for m in mems.values() for x in m)}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def default_model():
    """The default model of the default corpus (built once, cached in the bench cache)."""
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import cached_build_job
    from vsynth.speaker.generate import demo_corpus

    return run(cached_build_job(load_corpus(run(demo_corpus()), check_values=False)))


def batch_folder(n: int, folder: Path) -> Path:
    """``n`` utterances (wav + HTK labels) of the bundled texts, in eSpeak NG voices drawn outside the corpus's."""
    from vsynth.io.audio import write_wav
    from vsynth.io.labels import write_labels
    from vsynth.speaker.generate import load_sentences, speak_many

    if folder.is_dir() and len(list(folder.glob("*.wav"))) == n:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    texts = [s.text for s in load_sentences()]
    rng = np.random.default_rng(28)
    for a in range(0, n, 32):
        idx = range(a, min(a + 32, n))
        voices = [{"engine": "espeak", "voice": "en-us", "rate": int(rng.integers(140, 190)),
                   "pitch": int(rng.integers(30, 70)), "range": int(rng.integers(30, 70))} for _ in idx]
        spoken = speak_many([texts[i % len(texts)] for i in idx], rngs=[np.random.default_rng(i) for i in idx],
                            voices=voices)
        for i, sp in zip(idx, spoken):
            write_wav(folder / f"u{i:04d}.wav", sp.audio, sp.sr)
            write_labels(folder / f"u{i:04d}.lab", sp.segments, format="htk")
    return folder


def part_batch(a) -> dict:
    from vsynth.cluster import connect, warm_plugin
    from vsynth.jobs import run
    from vsynth.synthesis.batch import batch_job

    model = default_model()
    folder = batch_folder(a.batch, CACHE / f"batch-{a.batch}")
    audio_s = None
    times, totals = {}, {}
    warm_up(model, folder)
    for warm in a.batch_warm:
        for workers in a.order:
            out = Path(tempfile.mkdtemp(prefix="bench-batch-", dir=CACHE))
            try:
                t0 = time.perf_counter()
                with connect(f"local:{workers}") as runner:
                    if warm == "warm":  # as a standing cluster's preloaded workers are
                        runner.client.register_plugin(warm_plugin(("vsynth.synthesis.warm",)))
                    start_s = time.perf_counter() - t0
                    account = CpuAccount(runner)
                    with task_stream(runner, a.timeline) as stream:
                        began = time.time()
                        seconds, rows = timed(run, batch_job(model, folder, out, runner=runner))
                    cpu = account.stop()
                    mem = peaks(runner)
            finally:
                shutil.rmtree(out, ignore_errors=True)
            ok = [r for r in rows if r["status"] == "ok"]
            audio_s = sum(float(r["audio_s"]) for r in ok)
            times.setdefault((warm, workers), []).append(seconds)
            totals.setdefault((warm, workers), []).append(start_s + seconds)
            print(f"batch {len(rows)} utterances ({audio_s:.0f} s of audio, {len(ok)} ok), {workers} worker(s), "
                  f"{warm} workers: {seconds:.1f} s = {audio_s / seconds:.0f}x real time; cluster start "
                  f"{start_s:.1f} s, start + batch {start_s + seconds:.1f} s (worker peak {max(mem):.2f} GB; "
                  f"{cpu})  [{load()}]", flush=True)
            if stream is not None:
                print_timeline(stream.data, began, seconds)
    figures = {"utterances": a.batch, "audio_s": audio_s}
    for warm in a.batch_warm:
        t1, t2 = float(np.median(times[warm, 1])), float(np.median(times[warm, 2]))
        s1, s2 = float(np.median(totals[warm, 1])), float(np.median(totals[warm, 2]))
        print(f"batch ratio, {warm} workers: {t1 / t2:.2f}x the batch, {s1 / s2:.2f}x cluster start + batch "
              f"(medians of {len(times[warm, 1])} and {len(times[warm, 2])} runs)", flush=True)
        figures[warm] = {"one_worker_s": times[warm, 1], "two_workers_s": times[warm, 2], "ratio": t1 / t2,
                         "one_worker_with_start_s": totals[warm, 1], "two_workers_with_start_s": totals[warm, 2],
                         "ratio_with_start": s1 / s2}
    return figures


@contextmanager
def task_stream(runner, on: bool):
    """Dask's task stream of the ``with`` block (``on``), else None."""
    if not on:
        yield None
        return
    from distributed import get_task_stream

    with get_task_stream(runner.client) as stream:
        yield stream


def print_timeline(records, began: float, seconds: float) -> None:
    """Per worker: tasks, the first one's start (after ``began``) and length, the later ones' median, busy time."""
    spans = {}
    for rec in records:
        for s in rec["startstops"]:
            if s["action"] == "compute":
                spans.setdefault(rec["worker"], []).append((s["start"], s["stop"]))
    for worker, ss in sorted(spans.items()):
        ss.sort()
        later = [b - a for a, b in ss[1:]] or [0.0]
        print(f"  {worker}: {len(ss)} tasks; the first began at +{ss[0][0] - began:.2f} s and took "
              f"{ss[0][1] - ss[0][0]:.2f} s, the later ones {np.median(later):.2f} s each (median); busy "
              f"{sum(b - a for a, b in ss):.2f} of {seconds:.2f} s", flush=True)


def warm_up(model, folder: Path, n: int = 16) -> None:
    """An untimed batch of ``n`` rows on one worker: the first cluster a process starts ran 20-35 % slower
    (measured: the same 200-row batch, 17.7-19.9 s first, 13.2 s later), whatever its worker count."""
    from vsynth.cluster import connect
    from vsynth.jobs import run
    from vsynth.synthesis.batch import batch_job

    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        rows = sorted(folder.glob("*.wav"))[:n]
        (Path(tmp) / "list.csv").write_text("audio,labels\n" + "".join(f"{w},{w.with_suffix('.lab')}\n" for w in rows))
        with connect("local:1") as runner:
            run(batch_job(model, Path(tmp) / "list.csv", Path(tmp) / "out", runner=runner))


def part_choose(a) -> dict:
    times = {}
    for workers in a.order:
        with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
            out = subprocess.run([sys.executable, str(ROOT / "scripts" / "choose_synthesis.py"), "--stage", "1",
                                  "--cluster", f"local:{workers}", "--out", str(Path(tmp) / "stage1.json")],
                                 capture_output=True, text=True, cwd=ROOT)
        m = re.search(r"stage 1 in ([\d.]+) s", out.stdout)
        if out.returncode or not m:
            sys.stderr.write(out.stdout[-3000:] + out.stderr[-3000:])
            raise SystemExit("choose_synthesis failed")
        times[workers] = float(m.group(1))
        print(f"choose_synthesis stage 1, {workers} worker(s): {times[workers]:.1f} s  [{load()}]", flush=True)
    if 1 in times and 2 in times:
        print(f"choose_synthesis stage 1 ratio {times[1] / times[2]:.2f}x", flush=True)
    return {"one_worker_s": times.get(1), "two_workers_s": times.get(2),
            "ratio": times[1] / times[2] if 1 in times and 2 in times else None}


def part_build(a) -> dict:
    from vsynth.cluster import connect
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import build
    from vsynth.speaker.generate import demo_corpus

    rows = []
    with connect("local:2") as runner:
        for hours in a.build_hours:
            minutes = None if abs(hours * 60 - 8) < 0.5 else 60 * hours
            gen_s, path = timed(run, demo_corpus(minutes=minutes, runner=runner))
            corpus = load_corpus(path, check_values=False)
            seconds, model = timed(build, corpus, runner=runner)
            mem = peaks(runner)
            rows.append({"hours": corpus.duration / 3600, "frames": corpus.n_frames, "build_s": seconds,
                         "mode": model.manifold.mode_, "timings": model.meta["timings"], "worker_peak_gb": max(mem),
                         "generate_s": gen_s})
            stages = ", ".join(f"{k} {v:.1f} s" for k, v in model.meta["timings"].items())
            print(f"build {corpus.duration / 3600:.2f} h ({corpus.n_frames} frames, {model.manifold.mode_}) through 2 "
                  f"workers: {seconds:.1f} s ({stages}); worker peaks so far {', '.join(f'{x:.2f}' for x in mem)} GB"
                  f"  [{load()}]", flush=True)
            del model, corpus
    if len(rows) >= 2:
        slope = np.polyfit([r["hours"] for r in rows], [r["build_s"] for r in rows], 1)[0]
        print(f"build time against corpus size: {slope:.0f} s per hour of speech (least squares over "
              f"{len(rows)} sizes)", flush=True)
    return {"builds": rows}


def part_tasks(a) -> dict:
    """Peak memory of one worker running the largest block of every kind of build task (bounds any build)."""
    from vsynth.cluster import connect
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import distributed as dist
    from vsynth.speaker.generate import demo_corpus
    from vsynth.stages.manifold import Manifold
    from vsynth.stages.pca import ShapePCA

    corpus = load_corpus(run(demo_corpus()), check_values=False)
    pca = ShapePCA(100, max_fit_frames=4000).fit(corpus.frames)
    rng = np.random.default_rng(0)
    M = rng.uniform(-1, 1, (65536, 200)).astype(np.float32)
    manifold = Manifold(10, mode="landmark", n_landmarks=2000).fit(M[:2000])
    labels = rng.integers(0, 200, 65536)
    rows = {}
    with connect("local:1") as runner:
        base = max(peaks(runner))
        for name, fn, item, extra in (
                ("projection of 8,192 frames", dist._project_block, dist._row_sources(corpus)[0], pca),
                ("landmark distances of 65,536 states", dist._manifold_block, M, manifold),
                ("moments of 65,536 frames", dist._moments_block, (labels, M[:, :100], M[:, 100:]), 200)):
            seconds, _ = timed(run, runner.map(fn, [item], runner.put(extra)))
            rows[name] = {"seconds": seconds, "worker_peak_gb": max(peaks(runner))}
            print(f"task {name}: {seconds:.1f} s; worker peak so far {rows[name]['worker_peak_gb']:.2f} GB "
                  f"(idle worker {base:.2f} GB)  [{load()}]", flush=True)
    return {"idle_worker_gb": base, "tasks": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="generate,batch,choose,build,tasks")
    ap.add_argument("--hours", type=float, default=1.0, help="hours of speech generated by 1 and 2 workers")
    ap.add_argument("--batch", type=int, default=200, help="utterances of the batch")
    ap.add_argument("--build-hours", default="0.133,1,3", help="corpus sizes built through the cluster (hours)")
    ap.add_argument("--order", default="1,2", help="the worker counts of the generate, batch and choose parts, "
                    "in the order run "
                    "(2,1 checks that running second is no advantage; 1,2,1,2 repeats)")
    ap.add_argument("--batch-warm", default="cold", help="batch: 'cold' workers (as --cluster local:N starts "
                    "them) and/or 'warm' ones (vsynth.synthesis.warm first, as a standing cluster's), in the order run")
    ap.add_argument("--timeline", action="store_true", help="batch: each worker's tasks (start-up against rows)")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    a.order = [int(x) for x in a.order.split(",")]
    a.batch_warm = [x for x in a.batch_warm.split(",") if x]
    if set(a.batch_warm) - {"warm", "cold"}:
        ap.error(f"--batch-warm {','.join(a.batch_warm)!r}: each item is 'warm' or 'cold'")
    a.build_hours = [float(x) for x in a.build_hours.split(",") if x]
    CACHE.mkdir(parents=True, exist_ok=True)
    print(f"bench_cluster on {os.cpu_count()} cores  [{load()}]", flush=True)
    results = {}
    for part in a.parts.split(","):
        results[part] = globals()[f"part_{part}"](a)
    print(f"done  [{load()}]")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
