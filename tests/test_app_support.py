"""Fixtures and helpers shared by the desktop-app tests (tests/test_app_*.py); holds no tests itself.

Every test here runs under ``QT_QPA_PLATFORM=offscreen`` with the app's settings redirected to a
temporary folder (never the user's real settings).
"""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPointF, QSettings, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QMessageBox

from relight_app import gui
from solver.io import read_image

SOLVE_TIMEOUT_MS = 120_000


@pytest.fixture(autouse=True)
def private_settings(tmp_path_factory):
    """Every QSettings the app makes lives in a temporary folder, never the user's real settings."""
    folder = tmp_path_factory.mktemp("settings")
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(folder))
    return folder


@pytest.fixture
def warnings_shown(monkeypatch):
    """The warning dialogs the window would have shown: (parent, title, text) each."""
    calls = []
    monkeypatch.setattr(QMessageBox, "warning", lambda *a, **k: calls.append(a) or QMessageBox.StandardButton.Ok)
    return calls


def make_window(qtbot, method: str | None = "shbmm") -> gui.MainWindow:
    """An interactive main window, shown. ``method``: tests whose behaviour does not depend on the fitting
    method use the fast SHBMM fit; None = the library's default."""
    w = gui.MainWindow(interactive=True)
    w.state.method = method
    qtbot.addWidget(w)
    w.show()
    return w


@pytest.fixture
def window(qtbot, warnings_shown):
    return make_window(qtbot)


@pytest.fixture
def yale(data_dir):
    """A 168 x 192 gray face crop (Extended Yale B, frontal light): detected, and solved in ~0.2 s."""
    return data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+000E+00.pgm"


@pytest.fixture
def yale_no_face(data_dir):
    """A side-lit crop in which the detector finds no face."""
    return data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+070E+00.pgm"


def open_and_solve(qtbot, window, path, timeout=SOLVE_TIMEOUT_MS) -> None:
    """Open ``path`` and wait until detection, the solve and the first frame are done."""
    assert window.open_path(str(path))
    assert window.wait_until_idle(timeout), window.status_text()


def wait_idle(window, timeout=SOLVE_TIMEOUT_MS) -> None:
    assert window.wait_until_idle(timeout), window.status_text()


def show_photo_as(window, src, path) -> None:
    """Show the photo ``src`` as if it had been opened from ``path`` (a copy) and wait for its solve."""
    image, info = read_image(src)
    window.set_image(image, path, info)
    wait_idle(window)


def pixels(window) -> np.ndarray:
    """The photo view's pixmap once the newest frame is shown, H x W x 3 uint8."""
    from PySide6.QtGui import QImage

    assert window.wait_for_frame()
    img = window.view.pixmap_item.pixmap().toImage().convertToFormat(QImage.Format.Format_RGB888)
    h, w, bpl = img.height(), img.width(), img.bytesPerLine()
    buf = np.frombuffer(img.constBits(), dtype=np.uint8, count=h * bpl).reshape(h, bpl)
    return buf[:, : w * 3].reshape(h, w, 3).copy()


def _mouse(widget, kind, pos: QPointF, buttons) -> None:
    glob = QPointF(widget.mapToGlobal(pos.toPoint()))
    ev = QMouseEvent(kind, pos, glob, Qt.MouseButton.LeftButton, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(widget, ev)


def drag_item(view, item, dx: float, dy: float, steps: int = 4) -> None:
    """Drag a scene item with the left mouse button by (dx, dy) viewport pixels, like a user."""
    vp = view.viewport()
    start = QPointF(view.mapFromScene(item.pos()))
    _mouse(vp, QEvent.Type.MouseButtonPress, start, Qt.MouseButton.LeftButton)
    for k in range(1, steps + 1):
        _mouse(vp, QEvent.Type.MouseMove, start + QPointF(dx * k / steps, dy * k / steps), Qt.MouseButton.LeftButton)
    _mouse(vp, QEvent.Type.MouseButtonRelease, start + QPointF(dx, dy), Qt.MouseButton.NoButton)


def click_item(view, item) -> None:
    vp = view.viewport()
    p = QPointF(view.mapFromScene(item.pos()))
    _mouse(vp, QEvent.Type.MouseButtonPress, p, Qt.MouseButton.LeftButton)
    _mouse(vp, QEvent.Type.MouseButtonRelease, p, Qt.MouseButton.NoButton)
