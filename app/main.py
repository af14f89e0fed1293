"""``vsynth-studio [PATH...] [--demo-sentences N]``: start the app.

With no PATH the virtual speaker opens (generated and its model built in the background the
first time, then taken from the cache).  PATHs may be corpus folders, model or result ``.npz``
files, or audio with a label file or a transcript ``.txt``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

__all__ = ["create_app", "main", "make_parser"]


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vsynth-studio", description="vsynth-studio: explore the speech manifold, "
                                "debug states and unit selection, play real against synthetic speech.")
    p.add_argument("paths", nargs="*", metavar="PATH",
                   help="corpus folder, model .npz, result .npz, or audio with labels/transcript")
    p.add_argument("--demo-sentences", type=int, metavar="N",
                   help="open a small virtual speaker of N sentences (quick looks, tests)")
    p.add_argument("--no-audio", action="store_true", help="play silently")
    p.add_argument("--no-build", action="store_true", help="do not build a model automatically")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    return p


def create_app(argv=None):
    from PySide6.QtWidgets import QApplication

    from . import APPLICATION, ORGANISATION

    app = QApplication.instance() or QApplication(list(argv or sys.argv[:1]))
    app.setOrganizationName(ORGANISATION)
    app.setApplicationName(APPLICATION)
    app.setApplicationDisplayName("vsynth-studio")
    return app


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    if args.version:
        import vsynth

        print(f"vsynth-studio {vsynth.__version__}")
        return 0
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if sys.platform.startswith("linux") and not any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY",
                                                                                "QT_QPA_PLATFORM")):
        print("vsynth-studio: no display (DISPLAY is not set); run it on a desktop, or under Xvfb: "
              "xvfb-run -a vsynth-studio", file=sys.stderr)
        return 2
    try:
        app = create_app()
    except Exception as exc:  # no display and the like
        print(f"vsynth-studio: cannot start the GUI ({exc})", file=sys.stderr)
        return 2
    from PySide6.QtCore import QTimer

    from .main_window import MainWindow

    win = MainWindow(audio=not args.no_audio, auto_build=not args.no_build)
    win.show()
    win.warm_up()
    import signal

    signal.signal(signal.SIGINT, lambda *_: win.close())  # Ctrl+C in the terminal closes cleanly
    heartbeat = QTimer()
    heartbeat.timeout.connect(lambda: None)  # lets the interpreter run signal handlers
    heartbeat.start(300)
    win.loaded.connect(lambda what: logging.getLogger("vsynth.app").info("loaded %s", what))
    if args.paths:
        QTimer.singleShot(0, lambda: win.open_paths(args.paths))
    else:
        QTimer.singleShot(0, lambda: win.open_demo(args.demo_sentences))
    return app.exec()


if __name__ == "__main__":
    sys.exit(main())
