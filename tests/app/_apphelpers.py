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


def settle(qtbot, window=None, timeout: int = 60_000) -> None:
    """Let the event loop run until the views show the session's state: every deferred view step
    (renders, timeline stages, manifold scene steps; :mod:`app.views._defer`) ran and no view still
    computes in a worker -- what a user sees after waiting a moment."""
    from app.views._defer import settled

    def done():
        return settled() and (window is None or not (window.manifold.busy or window.timeline.arkit.busy))

    qtbot.waitUntil(done, timeout=timeout)


def open_menu(qtbot, window, title: str):
    """Open the menu-bar menu ``title`` ("&View" or "View") with a real click on its title; returns the QMenu."""
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    bar = window.menuBar()
    act = next(a for a in bar.actions() if a.text().replace("&", "") == title.replace("&", ""))
    QTest.mouseClick(bar, Qt.LeftButton, Qt.NoModifier, bar.actionGeometry(act).center())
    menu = act.menu()
    qtbot.waitUntil(menu.isVisible, timeout=5000)
    return menu


def menu_action(menu, text: str):
    return next(a for a in menu.actions() if a.text().replace("&", "") == text.replace("&", ""))


def click_menu(qtbot, window, *path: str) -> None:
    """Choose ``path`` (menu title, [submenu...], action text) as the user does: clicks on the titles, the
    pointer moved onto the item, Return."""
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    menu = open_menu(qtbot, window, path[0])
    for text in path[1:-1]:
        act = menu_action(menu, text)
        QTest.mouseMove(menu, menu.actionGeometry(act).center())
        QTest.mouseClick(menu, Qt.LeftButton, Qt.NoModifier, menu.actionGeometry(act).center())
        sub = act.menu()
        qtbot.waitUntil(sub.isVisible, timeout=5000)
        menu = sub
    act = menu_action(menu, path[-1])
    # a real move along the action (QMenu takes a hover only after the pointer moved some way, or a few times)
    g = menu.actionGeometry(act)
    qtbot.waitUntil(lambda: menu.windowHandle() is not None and menu.windowHandle().isExposed(), timeout=5000)

    def hovered() -> bool:
        # the pointer moves along the item until the menu highlights it, as a user's would: on a busy machine the
        # first moves can reach the popup before it is mapped and be dropped
        for i in range(8):
            QTest.mouseMove(menu, QPoint(g.left() + 2 + (g.center().x() - g.left() - 2) * i // 7, g.center().y()))
        qtbot.wait(30)
        return menu.activeAction() is act

    qtbot.waitUntil(hovered, timeout=10_000)  # the pointer is on it, as a user sees
    # Return on the highlighted item: a synthetic click's release is dropped when QMenu thinks the pointer has
    # not moved since the menu popped up (it compares with the real X pointer, which QTest never moves)
    QTest.keyClick(menu, Qt.Key_Return)
    qtbot.wait(20)


def drag(qtbot, widget, start, end, steps: int = 8) -> None:
    """A real left-button drag on ``widget`` from ``start`` to ``end`` (widget pixels)."""
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    (x0, y0), (x1, y1) = start, end
    QTest.mousePress(widget, Qt.LeftButton, Qt.NoModifier, QPoint(x0, y0))
    for i in range(1, steps + 1):
        QTest.mouseMove(widget, QPoint(x0 + (x1 - x0) * i // steps, y0 + (y1 - y0) * i // steps))
    QTest.mouseRelease(widget, Qt.LeftButton, Qt.NoModifier, QPoint(x1, y1))
    qtbot.wait(10)


def start_build(qtbot, make_window, corpus_path, timeout: int = 60_000):
    """A window that opened ``corpus_path`` and started building its model (Build action): returns
    ``(window, models_dir, model files before, the build worker)``."""
    from vsynth.io.paths import cache_dir

    w = make_window(auto_build=False)
    w.open_corpus(corpus_path, build=False)
    qtbot.waitUntil(lambda: w.session.corpus is not None, timeout=timeout)
    models = cache_dir() / "models"
    before = set(models.iterdir()) if models.exists() else set()
    w.act["build"].trigger()
    return w, models, before, w.jobs.worker("build")
