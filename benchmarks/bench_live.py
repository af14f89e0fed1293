"""Live synthesis latency, idle and beside CPU hogs: audio in -> mesh shown (issue 26; goals: transcript
<= 150 ms p95 and recognition <= 250 ms p95 idle, <= 400 ms p95 with one busy process per core, latency not
growing over a 60 s stream).

Speech is fed to :class:`vsynth.live.LiveSynthesiser` as a microphone delivers it: every ``--chunk-ms`` of
wall time a chunk arrives; each push takes every chunk that arrived while the previous one ran (as
``app.live_mode`` reads its source) with ``arrived_at`` the first one's arrival, and the synthesiser sheds
work when it falls behind (:class:`vsynth.live.shed.ShedPolicy`, as the app and ``vsynth serve`` run it).
The newest rendered frame of a push is drawn (a pyvista window updated in place, at most 30 times a second).
The latency of a drawn frame is the wall time its mesh has been rendered minus the wall time the audio at
the frame's centre was spoken: chunking, features, distances, Viterbi, MLPG and the render included.

Phones (``--phones``): ``labels`` (the label file), ``transcript`` (the text typed beforehand, aligned on the
fly), ``recognise`` (neither: incremental pocketsphinx on a worker thread, :mod:`vsynth.live.recognise`).

Runs: ``--idle`` sentence ``--sentence`` (3.5 s) at each ``--lag``; ``--hog`` a ``--long-s`` stream (corpus
sentences one after another) with one busy process per CPU started before and stopped after by this script,
and the same stream without them.  The *slope* is a straight line fitted to the drawn frames' latency
against their time in the stream (ms of latency per s of audio: 0 = not growing).

Run under an X server: ``xvfb-run -a -s "-screen 0 1600x1000x24" python benchmarks/bench_live.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class Hogs:
    """One busy Python process per CPU, for the duration of a ``with`` block."""

    def __init__(self, n: int):
        self.n, self.procs = int(n), []

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(self.n)]
        time.sleep(1.0)  # let the scheduler see them
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.wait(10)


def _window(model):
    import pyvista as pv

    from app.views._vtk import surface

    plotter = pv.Plotter(off_screen=False, window_size=(640, 480))
    mesh = surface(model.meshes(np.zeros((1, model.pca.components_.shape[0]), np.float32))[0], model.faces)
    plotter.add_mesh(mesh, color="#8fb8de")
    plotter.view_xy()
    plotter.show(auto_close=False, interactive_update=True)
    return plotter, mesh


def _synthesiser(model, sr, phones, segments, text, lag, shed, window_lookahead=None, config=None):
    from vsynth.live import LiveSynthesiser, PhoneStream
    from vsynth.live.recognise import RecognisedPhoneStream
    from vsynth.live.shed import ShedPolicy

    kw = dict(lag_frames=lag, shed=ShedPolicy() if shed else None, window_lookahead=window_lookahead, config=config)
    if phones == "transcript":  # eSpeak NG runs here, before the stream starts
        return LiveSynthesiser(model, sr=sr, transcript=text, **kw)
    source = PhoneStream(segments) if phones == "labels" else RecognisedPhoneStream(sr)
    return LiveSynthesiser(model, sr=sr, phones=source, **kw)


def measure(model, y, sr, segments, *, chunk_ms: float, lag: int, render: bool = True, phones: str = "labels",
            text: str | None = None, shed: bool = True, window_lookahead: int | None = None, config=None) -> dict:
    plotter, mesh = _window(model) if render else (None, None)
    live = _synthesiser(model, sr, phones, segments, text, lag, shed, window_lookahead, config)
    step = max(int(round(chunk_ms / 1000 * sr)), 1)
    n_chunks = int(np.ceil(len(y) / step))
    shown_t, shown_lat, busy, pushes = [], [], 0.0, 0
    last_render, k = -1.0, 0
    t0 = time.perf_counter()
    while k < n_chunks:
        arrive = t0 + min((k + 1) * step, len(y)) / sr  # chunk k is complete when its last sample is spoken
        wait = arrive - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        now = time.perf_counter()
        j = k  # every chunk that has arrived by now
        while j + 1 < n_chunks and t0 + min((j + 2) * step, len(y)) / sr <= now:
            j += 1
        c0 = time.perf_counter()
        frames = live.push(y[k * step:(j + 1) * step], final=j == n_chunks - 1, arrived_at=arrive)
        pushes += 1
        drawable = [f for f in frames if not f.skipped]
        if drawable and time.perf_counter() - last_render >= 1 / 30:  # the newest, at most 30 times a second
            f = drawable[-1]
            if mesh is not None:
                mesh.points[:] = f.vertices
                plotter.render()
            last_render = time.perf_counter()
            shown_t.append((f.index + 0.5) / live.fps)
            shown_lat.append(last_render - (t0 + (f.index + 0.5) / live.fps))
        busy += time.perf_counter() - c0
        k = j + 1
    if plotter is not None:
        plotter.close()
    live.close()
    lat, ts = np.asarray(shown_lat), np.asarray(shown_t)
    slope = float(np.polyfit(ts, lat, 1)[0]) if len(ts) > 2 else float("nan")
    out = {"phones": phones, "frames": int(live.n_frames), "lag_frames": lag, "chunk_ms": chunk_ms,
           "audio_s": len(y) / sr, "pushes": pushes, "algorithmic_ms": 1000 * live.algorithmic_latency_s,
           "latency_median_ms": 1000 * float(np.median(lat)), "latency_p95_ms": 1000 * float(np.percentile(lat, 95)),
           "latency_max_ms": 1000 * float(lat.max()), "slope_ms_per_s": 1000 * slope, "frames_drawn": int(len(lat)),
           "busy_per_audio_s": busy / (len(y) / sr), "shed": live.shed_counts, "timings_s": live.timings,
           "levels": np.bincount(np.asarray(live.frame_shed, np.int64), minlength=4).tolist()}
    if phones == "recognise":  # frames decided with a recognised phone, against the final hypothesis's share
        final = [live.phones.label_at((i + 0.5) / live.fps, live.received_s) != "sil" for i in range(live.n_frames)]
        out["phone_known_share"] = float(np.mean([p != "sil" for p in live.frame_phones]))
        out["phone_final_share"] = float(np.mean(final))
    return out


def long_stream(corpus, seconds: float):
    """Corpus sentences one after another up to ``seconds``: audio, phone segments, text."""
    from vsynth.io.labels import Segments

    ys, starts, ends, labels, texts, t = [], [], [], [], [], 0.0
    sr = None
    for i in range(len(corpus.sentences)):
        y, sr = corpus.audio(i)
        seg = corpus.segments[i]
        ys.append(y)
        starts += list(np.asarray(seg.starts) + t)
        ends += list(np.asarray(seg.ends) + t)
        labels += list(seg.labels)
        texts.append(corpus.sentences[i].text)
        t += len(y) / sr
        if t >= seconds:
            break
    return np.concatenate(ys), sr, Segments(starts, ends, tuple(labels)), " ".join(texts)


def _print(title, rows):
    print(title)
    print(f"{'front end':>26} {'phones':>10} {'lag':>4} "
          f"{'audio s':>8} {'algorithmic':>12} {'median':>7} {'p95':>7} {'max':>7} "
          f"{'slope ms/s':>11} {'busy/audio s':>13}  frames at shed level 0/1/2/3")
    for r in rows:
        print(f"{r.get('front_end', ''):>26} {r['phones']:>10} {r['lag_frames']:>4} "
              f"{r['audio_s']:>8.1f} {r['algorithmic_ms']:>12.0f} "
              f"{r['latency_median_ms']:>7.0f} {r['latency_p95_ms']:>7.0f} {r['latency_max_ms']:>7.0f} "
              f"{r['slope_ms_per_s']:>11.2f} {r['busy_per_audio_s']:>13.2f}  {'/'.join(map(str, r['levels']))}"
              + (f"  (phone known for {100 * r['phone_known_share']:.0f}% of frames at decision, "
                 f"{100 * r['phone_final_share']:.0f}% finally)" if "phone_known_share" in r else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sentences", type=int, default=24)
    ap.add_argument("--sentence", type=int, default=3)
    ap.add_argument("--chunk-ms", type=float, default=50.0)
    ap.add_argument("--lag", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--phones", nargs="+", default=["labels", "transcript", "recognise"],
                    choices=["labels", "transcript", "recognise"])
    ap.add_argument("--long-s", type=float, default=60.0, help="length of the stream beside the hogs (s)")
    ap.add_argument("--hog-lag", type=int, default=4, help="the lag of the long runs")
    ap.add_argument("--no-idle", action="store_true")
    ap.add_argument("--no-hog", action="store_true")
    ap.add_argument("--no-long-idle", action="store_true", help="skip the long stream without hogs")
    ap.add_argument("--no-shed", action="store_true", help="never shed (the previous behaviour)")
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--window-lookahead", type=int, default=None,
                    help="frames of the feature window after a frame its distances use (default: the window's half, "
                         "as offline)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--compare-mfcc", action="store_true",
                    help="also a model built with the paper's MFCC front end, measured interleaved row by row")
    ap.add_argument("--compare-frontend", nargs="+", default=[], metavar="NAME",
                    help="also models built with these articulatory front ends (bundled names or .npz files, e.g. "
                         "'articulatory', the 3-frame one), measured interleaved row by row")
    ap.add_argument("--compare-best-path", action="store_true",
                    help="also live mode as it was before its fixed-lag state posteriors (the decided states' MLPG "
                         "on the plain state means), measured interleaved row by row")
    a = ap.parse_args(argv)
    from app.window_open import build_config_for
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import cached_build_job
    from vsynth.speaker.generate import demo_corpus

    corpus = load_corpus(run(demo_corpus(seed=0, n_sentences=a.sentences)))
    config = build_config_for(corpus)
    from dataclasses import replace

    from vsynth.stages.features import FeatureConfig

    name = config.features.frontend if config.features.kind == "articulatory" else config.features.kind
    models = {name: run(cached_build_job(corpus, config))}
    for fe in a.compare_frontend:
        models[Path(fe).stem] = run(cached_build_job(corpus, replace(config, features=replace(
            config.features, kind="articulatory", frontend=fe))))
    if a.compare_mfcc:
        models["mfcc"] = run(cached_build_job(corpus, replace(config, features=FeatureConfig.paper())))
    model = models[name]
    from vsynth.synthesis import SynthesisConfig

    variants = {fe: (m, None) for fe, m in models.items()}  # front end -> (model, live config)
    if a.compare_best_path:
        variants[f"{name}, best path"] = (model, SynthesisConfig(live_posterior_temperature=0.0, articulation_gain=1.0))
    y, sr = corpus.audio(a.sentence)
    seg, text = corpus.segments[a.sentence], corpus.sentences[a.sentence].text
    kw = dict(chunk_ms=a.chunk_ms, render=not a.no_render, shed=not a.no_shed, window_lookahead=a.window_lookahead)
    for ph in a.phones:  # warm-up (imports, numba, the aligner's templates, pocketsphinx)
        for m, cfg in variants.values():
            measure(m, y[: sr // 2], sr, seg, lag=2, phones=ph, text=text, config=cfg, **{**kw, "render": False})
    report = {"cpus": os.cpu_count()}
    print(f"live synthesis, {a.sentences}-sentence virtual speaker ({model.states.n_states} states), chunks of "
          f"{a.chunk_ms:g} ms, {model.fps:g} fps, {'no shedding' if a.no_shed else 'shedding on'}, "
          f"{'rendered' if not a.no_render else 'not rendered'}, {os.cpu_count()} cpus")
    if not a.no_idle:
        load0 = os.getloadavg()[0]
        rows = [{**measure(m, y, sr, seg, lag=lag, phones=ph, text=text, config=cfg, **kw), "front_end": fe}
                for ph in a.phones for lag in a.lag for fe, (m, cfg) in variants.items()]  # interleaved
        _print(f"\nidle, sentence {a.sentence} ({len(y) / sr:.1f} s); load average {load0:.1f} at the start, "
               f"{os.getloadavg()[0]:.1f} at the end", rows)
        report["idle"] = rows
    ly, lsr, lseg, ltext = long_stream(corpus, a.long_s)
    runs = ([] if a.no_long_idle else [("long, no hogs", 0)]) + ([] if a.no_hog else
                                                                 [("long, one busy process per cpu", os.cpu_count())])
    for title, n_hogs in runs:
        with Hogs(n_hogs):
            load0 = os.getloadavg()[0]
            rows = [{**measure(m, ly, lsr, lseg, lag=a.hog_lag, phones=ph, text=ltext, config=cfg, **kw),
                     "front_end": fe} for ph in a.phones for fe, (m, cfg) in variants.items()]
            load1 = os.getloadavg()[0]
        _print(f"\n{title} ({n_hogs} hogs), {len(ly) / lsr:.1f} s stream of {a.sentences} sentences; load average "
               f"{load0:.1f} at the start, {load1:.1f} at the end", rows)
        report[title] = rows
    print("\ngoals: idle p95 transcript <= 150 ms, recognition <= 250 ms; with the hogs p95 <= 400 ms, slope ~ 0")
    if a.json:
        a.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
