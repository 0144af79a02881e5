"""The main window's GL view on a real display (a private Xvfb, xcb): after a solve, the RelightView's
framebuffer matches the offscreen numpy reference for the same lighting at the widget's size,
dragging an SH coefficient slider changes the face's pixels (without a new solve), and View > Zoom in
enlarges the view inside its scroll area.

The Qt part runs in a subprocess (this file run as a script), as in tests/test_renderer_qt.py, whose
private Xvfb (the ``xvfb`` fixture of tests/conftest.py) is used here too: where Xvfb or Qt's xcb libraries
are missing the tests skip with one line naming the Debian packages; CI installs them (.ci/run) and sets
``RELIGHT_REQUIRE_DISPLAY=1``, under which a missing part is a failure.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

CHILD_TIMEOUT = 180.0


# ------------------------------------------------------------------ child (the Qt part)
def _child(image_path: str, dst: str, mode: str) -> int:
    from PySide6.QtCore import QEventLoop, QTimer
    from PySide6.QtWidgets import QApplication

    from relight_app import gui
    from test_renderer_qt import _grab

    app = QApplication.instance() or QApplication(["relight-app-gl-test"])
    out = {"platform": app.platformName(), "errors": [], "frames": [], "lighting": []}
    window = gui.MainWindow(interactive=False)
    window.state.method = "shbmm"
    out["use_gl"] = window.gl_view is not None
    window.resize(900, 700)
    window.show()
    window.load(image_path)
    if not window.wait_until_idle(120_000) or not window.state.solved:
        out["errors"].append(f"no solve: {window.status_text()} {window.warnings}")
    view = window.gl_view

    def wait_frame(n_before: int, timeout_ms: int = 20_000) -> bool:
        loop = QEventLoop()
        view.frameRendered.connect(loop.quit)
        QTimer.singleShot(timeout_ms, loop.quit)
        if view.frames <= n_before:
            loop.exec()
        view.frameRendered.disconnect(loop.quit)
        for _ in range(5):                    # let Qt finish the paint event
            app.processEvents()
        return view.frames > n_before

    if mode == "fallback" and view is not None:
        loop = QEventLoop()
        QTimer.singleShot(1500, loop.quit)             # the GL failure is noticed after the first paint
        loop.exec()
        window.wait_for_frame()
        out["fallback"] = {"failed": window.frames.gl_failed, "photo_page": window.stack.currentWidget() is window.view,
                           "warnings": list(window.warnings), "frame_pending": window.frames.pending,
                           "gl_error": view.gl_error}
    elif view is not None and not out["errors"]:
        out["page_is_gl"] = window.stack.currentWidget() is window.gl_box
        if not wait_frame(0):
            out["errors"].append(f"no GL frame (gl_error: {view.gl_error})")
        else:
            out["frames"].append(_grab(view))
            out["lighting"].append(np.array(window.state.coefficients))
            out["device_size"] = view.device_size()
            out["maps"] = window.state.maps
            solves = window.state.solve_id
            n = view.frames
            panel = window.panel
            slider = panel.sh_sliders[1][0]            # h2 (z), linked channels: the light towards the viewer
            slider.setValue(slider.value() + max(40, abs(slider.maximum()) // 4))
            if not wait_frame(n):
                out["errors"].append(f"no frame after the slider moved (gl_error: {view.gl_error})")
            else:
                out["frames"].append(_grab(view))
                out["lighting"].append(np.array(window.state.coefficients))
            out["resolved"] = window.state.solve_id != solves or window.state.solving
            # zoom in (View menu), then fit again: the GL view grows, scroll bars appear
            s0 = view.device_size()
            n = view.frames
            window.zoom_in_action.trigger()
            wait_frame(n)
            out["zoom"] = (s0, view.device_size(), window.gl_box.horizontalScrollBar().maximum() > 0,
                           view.gl_error)
            window.fit_action.trigger()
            app.processEvents()
            out["fit"] = view.device_size()
    out["gl_error"] = None if view is None else view.gl_error
    window.close()
    with open(dst, "wb") as f:
        pickle.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(_child(sys.argv[1], sys.argv[2], sys.argv[3]))


# ------------------------------------------------------------------ test
def _run_child(display, tmp_path, photo, mode, **extra_env) -> dict:
    dst = tmp_path / f"{mode}.pkl"
    env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb", QT_ENABLE_HIGHDPI_SCALING="0",
               QT_SCALE_FACTOR="1", **extra_env)
    env.pop("WAYLAND_DISPLAY", None)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root, str(Path(__file__).parent)]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    r = subprocess.run([sys.executable, __file__, str(photo), str(dst), mode], env=env, cwd=root,
                       capture_output=True, text=True, timeout=CHILD_TIMEOUT)
    assert r.returncode == 0 and dst.exists(), (
        f"rc {r.returncode}\nstdout: {r.stdout[-3000:]}\nstderr: {r.stderr[-3000:]}")
    with open(dst, "rb") as f:
        out = pickle.load(f)
    out["stderr"] = r.stderr
    return out


def test_main_window_gl_view_matches_the_offscreen_renderer(xvfb, tmp_path, data_dir):
    from relight_app.render.renderer import render_image

    photo = data_dir / "yalefaces" / "subject01.normal"
    out = _run_child(xvfb, tmp_path, photo, "compare")
    assert out["platform"] == "xcb" and out["use_gl"], out
    assert not out["errors"] and out["gl_error"] is None, (out["errors"], out["gl_error"], out["stderr"][-3000:])
    assert out["page_is_gl"] and len(out["frames"]) == 2
    assert not out["resolved"]                              # a lighting change re-renders, never re-solves
    (z0, z1, scrolls, zoom_error) = out["zoom"]
    assert abs(z1[0] / z0[0] - 1.25) < 0.02 and scrolls and zoom_error is None, out["zoom"]
    assert tuple(out["fit"]) == tuple(z0)
    maps = out["maps"]
    w, h = out["device_size"]
    H, W = maps.image.shape[:2]
    assert abs(w / h - W / H) < 0.02 and w > W              # the photo's aspect, scaled up to the window
    face = render_image(maps, out["lighting"][0], renderer="numpy", mode=maps.mode, size=(w, h))
    mask = render_image(maps, out["lighting"][0], renderer="numpy", mode=maps.mode, size=(w, h), view="mask")
    inside = mask[..., 0] > 0.5
    refs = [face, render_image(maps, out["lighting"][1], renderer="numpy", mode=maps.mode, size=(w, h))]
    for i, (got, want) in enumerate(zip(out["frames"], refs)):
        got = got.astype(np.float64) / 255.0
        assert got.shape == want.shape, (got.shape, want.shape)
        err = np.abs(got - want)
        print(f"frame {i}: mean |GL - numpy| = {err.mean() * 255:.3f}/255, inside the face "
              f"{err[inside].mean() * 255:.3f}/255")
        assert err.mean() < 2 / 255 and err[inside].mean() < 2 / 255
    changed = np.abs(out["frames"][1].astype(int) - out["frames"][0]).max(axis=2)
    assert np.mean(changed[inside] > 2) > 0.3               # the face's pixels changed ...
    assert np.mean(changed[mask[..., 0] == 0] > 0) < 0.001  # ... and not the rest of the photo


def test_main_window_falls_back_to_numpy_frames_without_gl_33(xvfb, tmp_path, data_dir):
    """A GL context below 3.3 (Mesa told to offer 3.0): one warning, frames in the photo view instead."""
    photo = data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+000E+00.pgm"
    out = _run_child(xvfb, tmp_path, photo, "fallback", MESA_GL_VERSION_OVERRIDE="3.0",
                     MESA_GLSL_VERSION_OVERRIDE="130")
    assert out["use_gl"] and not out["errors"], out
    fb = out["fallback"]
    assert fb["gl_error"] and fb["failed"] and fb["photo_page"] and not fb["frame_pending"], fb
    assert len(fb["warnings"]) == 1 and "without OpenGL" in fb["warnings"][0]
