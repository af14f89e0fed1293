"""Helpers for the app tests."""

from __future__ import annotations

import numpy as np


def wait_jobs(qtbot, window, timeout=60_000):
    """Wait until every worker of ``window`` finished and the views show the outcome (:func:`settle`)."""
    qtbot.waitUntil(lambda: not window.jobs.active, timeout=timeout)
    settle(qtbot, window, timeout=timeout)


def non_background_fraction(img: np.ndarray, background=(0x1E, 0x21, 0x27), tol: int = 12) -> float:
    """Share of pixels of an RGB(A) image that differ from the background colour."""
    rgb = np.asarray(img)[..., :3].astype(int)
    return float((np.abs(rgb - np.array(background)).max(axis=-1) > tol).mean())


def qimage_array(qimg) -> np.ndarray:
    from PySide6.QtGui import QImage

    qimg = qimg.convertToFormat(QImage.Format_RGB888)
    w, h = qimg.width(), qimg.height()
    ptr = qimg.constBits()
    arr = np.frombuffer(ptr, np.uint8, count=qimg.sizeInBytes()).reshape(h, qimg.bytesPerLine())
    return arr[:, : w * 3].reshape(h, w, 3).copy()


def screen_pixels(widget) -> np.ndarray:
    """What the X server shows over ``widget`` (RGB [h, w, 3]): read from the screen, so a 3D view
    that renders into its own native window is seen as the user sees it."""
    from PySide6.QtCore import QPoint

    top_left = widget.mapToGlobal(QPoint(0, 0))
    screen = widget.screen()
    pix = screen.grabWindow(0, top_left.x(), top_left.y(), widget.width(), widget.height())
    return qimage_array(pix.toImage())


def vtk_click(qtbot, plotter, x: int, y: int) -> None:
    """A real left click on a pyvistaqt ``plotter`` at VTK display pixel ``(x, y)``: Qt press and
    release events on the widget, which reach VTK through its render window interactor."""
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    ratio = plotter.devicePixelRatioF() or 1.0
    _, h = plotter.ren_win.GetSize()
    pos = QPoint(int(round(x / ratio)), int(round((h - 1 - y) / ratio)))
    QTest.mouseMove(plotter, pos)
    QTest.mousePress(plotter, Qt.LeftButton, Qt.NoModifier, pos)
    QTest.mouseRelease(plotter, Qt.LeftButton, Qt.NoModifier, pos)
    qtbot.wait(10)


def assert_fits_screen(window) -> None:
    """The window (frame included) is no larger than its screen's available area."""
    scr = window.screen().availableGeometry()
    fg = window.frameGeometry()
    assert fg.width() <= scr.width() and fg.height() <= scr.height(), (fg, scr)
    assert window.minimumSizeHint().width() <= scr.width()


def pg_click(qtbot, view_widget, plot, x: float, y: float) -> None:
    """A real left click on pyqtgraph ``plot`` (inside ``view_widget``, a GraphicsView) at data
    coordinates ``(x, y)``: QTest press/release on the view's viewport at that scene position."""
    from PySide6.QtCore import QPointF, Qt
    from PySide6.QtTest import QTest

    scene_pt = plot.vb.mapViewToScene(QPointF(float(x), float(y)))
    pos = view_widget.mapFromScene(scene_pt)
    QTest.mouseClick(view_widget.viewport(), Qt.LeftButton, Qt.NoModifier, pos)
    qtbot.wait(10)


def settle(qtbot, window=None, timeout: int = 20_000) -> None:
    """Let the event loop run until the views show the session's state: every deferred view step
    (renders, timeline stages, manifold scene steps; :mod:`app.views._defer`) ran and no view still
    computes in a worker -- what a user sees after waiting a moment."""
    from app.views._defer import settled

    def done():
        return settled() and (window is None or not window.manifold.busy)

    qtbot.waitUntil(done, timeout=timeout)
