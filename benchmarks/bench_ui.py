"""vsynth-studio responsiveness (issue 6, item 8; issue 16, item 2).

0. **The longest event-loop gap during every user action** (open corpus, open model, show
   sentence, synthesise, show result, swap unit, compare, colour mode, dims, seek, select state,
   reset each camera, open the synthesis and export dialogs, open the File menu, resize to
   800x600 (docks tab) and back, play): a 5 ms
   QTimer records the gaps between its ticks while the action runs (actions are started from the
   event loop, so their own main-thread time counts) until its workers are done.  Goal: <= 50 ms.
1. **Cancel latency** at each build step (features, PCA, manifold, states): from the Cancel to the
   worker having stopped.  Goal <= 0.5 s.
   **Event-loop stall during a background build**: the main window shows the corpus while
   ``vsynth.model.build_job`` runs in a worker thread; a 5 ms QTimer records the gaps between its
   ticks.  Target: no gap over 50 ms.
2. **Playback frame rate**: a synthesis of a corpus sentence (real and synthetic meshes side by side)
   plays with the timeline playhead moving; frames actually drawn per second of wall time.  Target
   >= 30 fps under Xvfb software GL.  Measured for the whole window (every dock visible) and for the
   mesh pair + timeline alone.

Run under an X server (``xvfb-run -a -s "-screen 0 1600x1000x24" python benchmarks/bench_ui.py``);
``--sentences N`` uses a small virtual speaker (default: the paper-scale 8-minute one, generated once
and cached).  Prints a table and, with ``--json PATH``, writes the numbers.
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


def _app():
    from app.main import create_app

    return create_app()


def _pump(app, seconds: float) -> None:
    t = time.perf_counter()
    while time.perf_counter() - t < seconds:
        app.processEvents()
        time.sleep(0.001)


def stall_during_build(app, corpus, config, *, interval_ms: int = 5) -> dict:
    from PySide6.QtCore import QTimer

    from app.main_window import MainWindow
    from vsynth.model import build_job

    w = MainWindow(audio=False, auto_build=False)
    w.show()
    w.warm_up()  # as vsynth-studio does at startup (loads librosa and the numba caches once)
    while w.jobs.active:
        app.processEvents()
        time.sleep(0.001)
    s = w.session
    s.mean_shape = corpus.mean_shape()
    s.corpus = corpus
    s.show_sentence(0)
    _pump(app, 0.5)
    gaps: list[float] = []
    last = [time.perf_counter()]
    big: list[tuple[float, str]] = []
    holder: list = []

    def tick():
        now = time.perf_counter()
        gaps.append(now - last[0])
        if now - last[0] > 0.05 and holder and holder[0].last_progress is not None:
            big.append((round(1000 * (now - last[0])), holder[0].last_progress.step))
        last[0] = now

    timer = QTimer()
    timer.setInterval(interval_ms)
    timer.timeout.connect(tick)
    done = []
    t0 = time.perf_counter()
    worker = w.jobs.run(build_job(corpus, config), name="build", title="Building the model", dialog=False,
                        on_result=done.append)
    holder.append(worker)
    last[0] = time.perf_counter()
    timer.start()
    while not worker.done:
        app.processEvents()
        time.sleep(0.0005)
    timer.stop()
    build_s = time.perf_counter() - t0
    w.close()
    g = np.asarray(gaps) * 1000
    return {"build_s": round(build_s, 1), "ticks": int(len(g)), "max_gap_ms": round(float(g.max()), 1),
            "p99_gap_ms": round(float(np.percentile(g, 99)), 1), "median_gap_ms": round(float(np.median(g)), 1),
            "gaps_over_50ms": int((g > 50).sum()), "stalls_ms_by_stage": big, "model": done[0] if done else None}


def playback_fps(app, corpus, model, *, seconds: float = 6.0, docks: bool = True, size=(1500, 950)) -> dict:
    from app.main_window import MainWindow
    from vsynth.synthesis import synthesise

    i = int(np.argmax([s.n_frames for s in corpus.sentences[:40]]))
    y, sr = corpus.audio(i)
    result = synthesise(model, y, sr, corpus.segments[i], truth=np.asarray(corpus.sentence_frames(i)))
    w = MainWindow(audio=False, auto_build=False)
    w.resize(*size)
    w.show()
    if not docks:
        for name, d in w.docks.items():
            if name != "timeline":
                d.hide()
    s = w.session
    s.mean_shape = corpus.mean_shape()
    s.corpus = corpus
    s.model = model
    s.show_result(result)
    w.clock.set_loop(True)
    _pump(app, 1.0)
    pair = w.mesh_view.pair
    r0, m0 = pair.renders, w.manifold.renders
    frames: list[int] = []
    w.mesh_view.frame_shown.connect(frames.append)
    t0 = time.perf_counter()
    w.clock.play()
    _pump(app, seconds)
    w.clock.pause()
    el = time.perf_counter() - t0
    fps = (pair.renders - r0) / el
    steps = np.diff(frames) % result.n_frames if len(frames) > 1 else np.zeros(1)
    out = {"window": f"{size[0]}x{size[1]}", "docks": "all" if docks else "mesh pair + timeline",
           "mesh_fps": round(fps, 1), "manifold_renders_per_s": round((w.manifold.renders - m0) / el, 1),
           "frames_skipped_per_s": round(float((steps[steps > 1] - 1).sum()) / el, 1),
           "vertices": int(result.meshes.shape[1]), "utterance_s": round(result.duration, 2),
           "clock_ticks_per_s": round(w.clock.ticks / el, 1)}
    w.close()
    return out


class GapMeter:
    """Records the gaps between the ticks of a 5 ms QTimer."""

    def __init__(self, interval_ms: int = 5):
        from PySide6.QtCore import QTimer

        self.timer = QTimer()
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self._tick)
        self.gaps: list[float] = []
        self.last = time.perf_counter()

    def _tick(self):
        now = time.perf_counter()
        self.gaps.append(now - self.last)
        self.last = now

    def measure(self, app, action, done, *, settle_s: float = 0.3, timeout_s: float = 120.0) -> float:
        """Run ``action`` from the event loop; pump until ``done()`` and ``settle_s`` more; the longest gap (ms)."""
        from PySide6.QtCore import QTimer

        self.gaps = []
        self.last = time.perf_counter()
        self.timer.start()
        QTimer.singleShot(0, action)
        _pump(app, 0.02)
        t = time.perf_counter()
        while not done() and time.perf_counter() - t < timeout_s:
            app.processEvents()
            time.sleep(0.0005)
        _pump(app, settle_s)
        self.timer.stop()
        return round(1000 * max(self.gaps), 1) if self.gaps else float("nan")


def action_gaps(app, corpus_path, model_path) -> dict:
    """The worst event-loop gap of every user action, in a fresh main window (default size)."""
    from app.main_window import MainWindow

    w = MainWindow(audio=False, auto_build=False)
    w.resize(1500, 950)
    w.show()
    w.warm_up()
    _pump(app, 0.2)
    while w.jobs.active:
        app.processEvents()
        time.sleep(0.001)
    s = w.session
    g = GapMeter()
    from app.views._defer import settled

    # done = no job running, no deferred view step waiting, no view computing in a worker
    idle = lambda: not w.jobs.active and settled() and not w.manifold.busy  # noqa: E731
    out = {}
    out["open corpus"] = g.measure(app, lambda: w.open_corpus(corpus_path, build=False),
                                   lambda: s.corpus is not None and idle())
    out["open model"] = g.measure(app, lambda: w.open_model(model_path), lambda: s.model is not None and idle())
    out["show sentence"] = g.measure(app, lambda: s.show_sentence(5), idle)
    before = s.result
    out["synthesise"] = g.measure(app, lambda: w.synthesise_sentence(3),
                                  lambda: s.result is not before and idle(), settle_s=0.5)
    out["show sentence (after a result)"] = g.measure(app, lambda: s.show_sentence(7), idle)
    out["show result"] = g.measure(app, lambda: s.show_result(), idle)
    r = s.result
    k = next(i for i, x in enumerate(r.trace.selections) if len(x.candidates) > 3)
    out["select phone (DTW view)"] = g.measure(app, lambda: s.select_phone(k), idle)
    out["swap unit"] = g.measure(app, lambda: w.resynthesise(k, int(r.trace.selections[k].candidates[3])),
                                 lambda: s.result is not r and idle(), settle_s=0.5)
    out["compare"] = g.measure(app, s.swap_results, idle)
    for mode in ("density", "phone", "state", "opening"):
        out[f"colour mode: {mode}"] = g.measure(app, lambda m=mode: w.manifold.set_colour_mode(m), idle)
    out["dims (1, 2, 5)"] = g.measure(app, lambda: w.manifold.dim_boxes[2].setValue(5), idle)
    out["seek"] = g.measure(app, lambda: [s.seek(t) for t in (0.3, 0.9, 1.4)], idle)
    out["select state"] = g.measure(app, lambda: s.select_state(7), idle)

    out["reset camera: faces"] = g.measure(app, w.act["reset_faces"].trigger, idle)
    out["reset camera: manifold"] = g.measure(app, w.act["reset_manifold"].trigger, idle)
    out["reset camera: state"] = g.measure(app, w.act["reset_state"].trigger, idle)
    out["open the synthesis dialog"] = g.measure(app, w.act["synthesise"].trigger, idle)
    w._synth_dialog.reject()
    out["open the export dialog"] = g.measure(app, w.act["export"].trigger, idle)
    w._export_dialog.reject()
    out["open the File menu"] = g.measure(app, lambda: w.file_menu.popup(w.mapToGlobal(w.rect().center())), idle)
    w.file_menu.hide()
    out["resize to 1280x800 (same layout)"] = g.measure(app, lambda: w.resize(1280, 800), idle, settle_s=0.5)
    out["resize to 800x600 (docks tab)"] = g.measure(app, lambda: w.resize(800, 600), idle, settle_s=0.5)
    out["resize to 1500x950 (docks apart)"] = g.measure(app, lambda: w.resize(1500, 950), idle, settle_s=0.5)

    def play():
        w.clock.play()

    out["play (2 s)"] = g.measure(app, play, lambda: False, timeout_s=2.0, settle_s=0.0)
    w.clock.pause()
    w.close()
    return out


def cancel_latency(app, corpus, config) -> dict:
    """Seconds from the user's Cancel to the build having stopped, at each build step: a fresh build
    (a config no cache holds) is cancelled 50 ms after the step's progress report arrives.  Goal <= 0.5 s."""
    from dataclasses import replace

    from app.main_window import MainWindow
    from app.warm_up import warm_up
    from vsynth.jobs import run
    from vsynth.model import cached_build_job

    run(warm_up())  # as vsynth-studio does at startup: librosa and the numba kernels loaded once
    out = {}
    for i, step in enumerate(("features", "pca", "manifold", "states")):
        w = MainWindow(audio=False, auto_build=False)
        w.show()
        cfg = replace(config, random_state=int(time.time()) % 100_000 + 7919 * (i + 1))  # never cached
        worker = w.jobs.run(cached_build_job(corpus, cfg), name="build", title="Building the model", dialog=False)
        t = time.perf_counter()
        while not worker.done and (worker.last_progress is None or worker.last_progress.step != step):
            app.processEvents()
            time.sleep(0.001)
            if time.perf_counter() - t > 600:
                break
        if worker.done:
            out[step] = None  # the build was over before the step (a tiny corpus)
            w.close()
            continue
        _pump(app, 0.05)
        t0 = time.perf_counter()
        w.jobs.request_cancel(worker)
        while not worker.done:
            app.processEvents()
            time.sleep(0.0005)
        # None: the build ended (with a model) before the cancel reached it (a small corpus)
        out[step] = round(time.perf_counter() - t0, 3) if worker.result is None else None
        w.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sentences", type=int, help="small virtual speaker of N sentences (default: 8 minutes)")
    ap.add_argument("--seconds", type=float, default=6.0, help="playback measurement length")
    ap.add_argument("--skip-build", action="store_true", help="no stall-during-build measurement (uses a cached model)")
    ap.add_argument("--skip-actions", action="store_true", help="no per-action gap table")
    ap.add_argument("--skip-cancel", action="store_true", help="no cancel-latency measurement (four partial builds)")
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("needs an X server: xvfb-run -a -s '-screen 0 1600x1000x24' python benchmarks/bench_ui.py",
              file=sys.stderr)
        return 2
    import tempfile

    os.environ["VSYNTH_STUDIO_SETTINGS"] = tempfile.mkdtemp(prefix="bench-ui-settings-")  # default layout
    app = _app()
    from app.main_window import build_config_for
    from vsynth.corpus import load_corpus
    from vsynth.jobs import run
    from vsynth.model import cached_build_job
    from vsynth.speaker.generate import demo_corpus

    corpus = load_corpus(run(demo_corpus(seed=0, n_sentences=args.sentences)))
    config = build_config_for(corpus)
    report = {"corpus": f"{corpus.n_sentences} sentences, {corpus.n_frames} frames, {corpus.n_vertices} vertices",
              "config": f"{config.n_states} states, {config.n_components} components",
              "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    model = None
    if not args.skip_actions:
        model = run(cached_build_job(corpus, config))
        model_path = model.save(Path(tempfile.mkdtemp(prefix="bench-ui-model-")) / "model.npz")
        gaps = action_gaps(app, corpus.path, model_path)
        report["worst_gap_ms_by_action"] = gaps
        print(f"{'action':<34} {'worst gap (ms)':>15}")
        for name, v in gaps.items():
            print(f"{name:<34} {v:>15.1f}" + ("" if v <= 50 else "   > 50"))
        model = None
    if not args.skip_cancel:
        lat = cancel_latency(app, corpus, config)
        report["cancel_latency_s_by_step"] = lat
        for step, v in lat.items():
            print(f"cancel during {step:<10} stopped after {v} s" + ("" if v is None or v <= 0.5 else "   > 0.5"))
    if not args.skip_build:
        st = stall_during_build(app, corpus, config)
        model = st.pop("model")
        report["stall_during_build"] = st
    if model is None:
        model = run(cached_build_job(corpus, config))
    report["playback_all_docks"] = playback_fps(app, corpus, model, seconds=args.seconds, docks=True)
    report["playback_pair_timeline"] = playback_fps(app, corpus, model, seconds=args.seconds, docks=False)
    report["load_average_end"] = os.getloadavg()[0]
    for key in ("playback_all_docks", "playback_pair_timeline"):
        p = report[key]
        print(f"playback ({p['docks']}, {p['window']}): {p['mesh_fps']} frames/s drawn, "
              f"{p['frames_skipped_per_s']} skipped/s")
    print(json.dumps(report, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    import pyvista

    pyvista.close_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
