"""vsynth-studio responsiveness (issue 6, item 8).

1. **Event-loop stall during a background build**: the main window shows the corpus while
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sentences", type=int, help="small virtual speaker of N sentences (default: 8 minutes)")
    ap.add_argument("--seconds", type=float, default=6.0, help="playback measurement length")
    ap.add_argument("--skip-build", action="store_true", help="only measure playback (uses a cached model)")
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
    if not args.skip_build:
        st = stall_during_build(app, corpus, config)
        model = st.pop("model")
        report["stall_during_build"] = st
    if model is None:
        model = run(cached_build_job(corpus, config))
    report["playback_all_docks"] = playback_fps(app, corpus, model, seconds=args.seconds, docks=True)
    report["playback_pair_timeline"] = playback_fps(app, corpus, model, seconds=args.seconds, docks=False)
    report["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    import pyvista

    pyvista.close_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
