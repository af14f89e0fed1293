"""Helpers for the app tests."""

from __future__ import annotations

import numpy as np


def wait_jobs(qtbot, window, timeout=60_000):
    """Wait until every worker of ``window`` finished."""
    qtbot.waitUntil(lambda: not window.jobs.active, timeout=timeout)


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
