"""Write PNG screenshots of vsynth-studio's main window and each panel (docs/screenshots/).

Needs an X server (OpenGL widgets cannot render with QT_QPA_PLATFORM=offscreen)::

    xvfb-run -a -s "-screen 0 1920x1200x24" python scripts/screenshots.py            # 8-minute speaker
    xvfb-run -a -s "-screen 0 1920x1200x24" python scripts/screenshots.py --sentences 24

The virtual speaker (generated and built once, then cached) says a held-out sentence; the app
synthesises it, so every panel shows a synthesis with its ground truth.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PANELS = ("main_window", "mesh", "manifold", "manifold_density", "manifold_phone", "manifold_cycles", "timeline",
          "units", "states", "states_posteriors")


def _pump(app, seconds: float) -> None:
    t = time.perf_counter()
    while time.perf_counter() - t < seconds:
        app.processEvents()
        time.sleep(0.005)


def stage(window, app, *, phone: int | None = None, state: int | None = None, time_s: float | None = None) -> None:
    """Pose the window for pictures: a phone and a state selected, error colours on, mid-utterance."""
    s = window.session
    u = s.utterance
    if u is None:
        return
    if u.kind == "result" and u.segments is not None:
        k = phone if phone is not None else min(6, len(u.segments) - 1)
        s.select_phone(k, seek=False)
        window.units.targets.selectRow(k)
        if window.units.candidates.rowCount() > 2:
            window.units.candidates.selectRow(1)
    if u.states is not None:
        s.select_state(int(state if state is not None else u.states[u.n_frames // 2]))
    if u.real is not None and u.synth is not None:
        window.mesh_view.error_box.setChecked(True)
    window.manifold.edge_box.setChecked(False)
    s.seek(time_s if time_s is not None else 0.45 * u.duration)
    _pump(app, 0.6)
    t0 = time.perf_counter()
    while window.units.alignments_done == 0 and time.perf_counter() - t0 < 10 and u.kind == "result":
        _pump(app, 0.05)
    while window.timeline.arkit.busy and time.perf_counter() - t0 < 20:  # the ARKit row's weights
        _pump(app, 0.05)


def take_screenshots(window, app, out_dir) -> list[Path]:
    """Grab the whole window and each panel into ``out_dir``; returns the files written."""
    from app.views._native import grab  # the 3D views are native windows: read back, not grabbed

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(widget, name):
        _pump(app, 0.3)
        path = out / f"{name}.png"
        tmp = out / f".{name}.tmp.png"
        if not grab(widget).save(str(tmp)):
            raise RuntimeError(f"could not write {path}")
        os.replace(tmp, path)
        written.append(path)

    window.docks["units"].raise_()
    save(window, "main_window")
    save(window.mesh_view, "mesh")
    save(window.docks["manifold"], "manifold")  # opening / closing with the plane of symmetry
    mv = window.manifold
    for mode in ("density", "phone"):
        mv.set_colour_mode(mode)
        save(window.docks["manifold"], f"manifold_{mode}")
    mv.set_colour_mode("opening")
    mv.sentence_box.setChecked(True)
    save(window.docks["manifold"], "manifold_cycles")
    mv.sentence_box.setChecked(False)
    save(window.docks["timeline"], "timeline")
    window.docks["units"].raise_()
    save(window.docks["units"], "units")
    window.docks["states"].raise_()
    save(window.docks["states"], "states")
    vt = window.states.viterbi  # the lower heatmap on the state posteriors MLPG blended, when the result has them
    if vt.lower_box.isEnabled():
        vt.lower_box.setCurrentIndex(vt.lower_box.findData("posteriors"))
        save(window.docks["states"], "states_posteriors")
        vt.lower_box.setCurrentIndex(vt.lower_box.findData("SD"))
    window.docks["units"].raise_()
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sentences", type=int, help="a small virtual speaker (default: the 8-minute one)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "screenshots"))
    ap.add_argument("--heldout", type=int, default=2, help="which held-out sentence the speaker says")
    ap.add_argument("--size", default="1600x1000")
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("needs an X server: xvfb-run -a -s '-screen 0 1920x1200x24' python scripts/screenshots.py",
              file=sys.stderr)
        return 2
    os.environ["VSYNTH_STUDIO_SETTINGS"] = tempfile.mkdtemp(prefix="vsynth-shots-")  # the default layout
    from app.main import create_app
    from app.main_window import MainWindow

    app = create_app()
    w, h = (int(x) for x in args.size.split("x"))
    win = MainWindow(audio=False)
    win.resize(w, h)
    win.show()
    win.open_demo(args.sentences)
    t0 = time.perf_counter()
    while win.session.model is None or win.jobs.active:
        _pump(app, 0.1)
        if win.errors:
            print("error:", win.errors[-1], file=sys.stderr)
            return 1
        if time.perf_counter() - t0 > 900:
            print("timed out waiting for the model", file=sys.stderr)
            return 1
    win.synthesise_heldout(args.heldout)
    while win.session.result is None or win.jobs.active:
        _pump(app, 0.1)
        if win.errors:
            print("error:", win.errors[-1], file=sys.stderr)
            return 1
    stage(win, app)
    for p in take_screenshots(win, app, args.out):
        print("wrote", p)
    win.close()
    import pyvista

    pyvista.close_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
