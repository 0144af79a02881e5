"""RelightView (relight_app.render.qt_view) on screen: QOpenGLWidget + Renderer.render_to under Xvfb.

QOpenGLWidget needs a real windowing platform (not ``offscreen``, which test_gui.py sets for this
pytest process), so the Qt part runs in a subprocess (this file run as a script) with
``QT_QPA_PLATFORM=xcb`` on a private Xvfb server (the ``xvfb`` fixture of tests/conftest.py). The subprocess shows a
view of exactly the image size, grabs its framebuffer after a frame and after a change of one SH
coefficient, and writes both to a file; the comparison with the offscreen renderer and the numpy
reference is done here.

Where Xvfb, Qt's xcb libraries or EGL are missing the test skips with one line naming the Debian packages
(the ``xvfb`` and ``egl`` fixtures of tests/conftest.py); CI installs them (.ci/run) and sets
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

TOL = 2.0 / 255.0            # 8-bit framebuffer
CROP = (227, 0, 767, 675)    # the head and shoulders of obama.jpg (910 x 1137) ...
SIZE = (320, 400)            # ... resized to (w, h)
CHILD_TIMEOUT = 90.0


# ------------------------------------------------------------------ child (the Qt part)
def _grab(view) -> np.ndarray:
    """The view's framebuffer as H x W x 3 uint8 (rows top first)."""
    from PySide6.QtGui import QImage

    img = view.grabFramebuffer().convertToFormat(QImage.Format_RGBA8888)
    w, h, bpl = img.width(), img.height(), img.bytesPerLine()
    buf = np.frombuffer(img.constBits(), np.uint8, count=bpl * h).reshape(h, bpl)
    return buf[:, :w * 4].reshape(h, w, 4)[..., :3].copy()


def _child(src: str, dst: str) -> int:
    """Show a RelightView of the maps in ``src``, grab two frames, write them to ``dst``."""
    from PySide6.QtCore import QEventLoop, QTimer
    from PySide6.QtWidgets import QApplication

    from relight_app.render.qt_view import RelightView

    with open(src, "rb") as f:
        job = pickle.load(f)
    maps, steps, options = job["maps"], job["steps"], job["options"]
    H, W = maps.image.shape[:2]
    app = QApplication.instance() or QApplication(["relight-qt-test"])
    out = {"platform": app.platformName(), "frames": [], "errors": []}

    def wait_frame(view, timeout_ms=20000) -> bool:
        loop = QEventLoop()
        got = []
        view.frameRendered.connect(loop.quit)
        view.frameRendered.connect(lambda: got.append(1))
        QTimer.singleShot(timeout_ms, loop.quit)
        poll = QTimer()                           # a GL failure draws nothing: stop waiting at once
        poll.timeout.connect(lambda: view.gl_error is not None and loop.quit())
        poll.start(50)
        if not got:
            loop.exec()
        poll.stop()
        view.frameRendered.disconnect()
        return bool(got)

    view = RelightView(**options)
    view.set_maps(maps)                       # before the context exists: deferred to initializeGL
    view.set_lighting(steps[0][1])
    view.setFixedSize(W, H)
    view.show()
    ok = wait_frame(view)
    out["gl_error"] = view.gl_error
    if view.ctx is not None:
        out["gl"] = {k: view.ctx.info.get(k) for k in ("GL_RENDERER", "GL_VERSION")}
    out["dpr"] = view.devicePixelRatioF()
    out["device_size"] = view.device_size()
    if ok:
        out["frames"].append(_grab(view))
        for kind, arg in steps[1:]:           # ("lighting", L) or ("view", {options})
            n = view.frames
            view.set_lighting(arg) if kind == "lighting" else view.set_view(**arg)
            if not wait_frame(view) or view.frames <= n:
                out["errors"].append(f"no frame after set_{kind} (gl_error: {view.gl_error})")
                break
            out["frames"].append(_grab(view))
    else:
        out["errors"].append(f"no frame drawn (gl_error: {view.gl_error}; waited up to 20 s)")
    out["frame_count"] = view.frames
    view.release()
    view.close()
    with open(dst, "wb") as f:
        pickle.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1], sys.argv[2]))


# ------------------------------------------------------------------ fixtures
import pytest  # the child above needs no pytest

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


@pytest.fixture(scope="module")
def portrait_maps(data_dir):
    from PIL import Image

    import solver
    from solver.relight import prepare

    im = Image.open(data_dir / "portraits" / "obama.jpg").convert("RGB").crop(CROP).resize(SIZE, Image.BILINEAR)
    d = solver.decompose(np.asarray(im))
    return prepare(d), d


def _run_view(display, tmp_path, maps, steps, options):
    src, dst = tmp_path / "job.pkl", tmp_path / "out.pkl"
    with open(src, "wb") as f:
        pickle.dump({"maps": maps, "steps": steps, "options": options}, f)
    env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb", QT_ENABLE_HIGHDPI_SCALING="0",
               QT_SCALE_FACTOR="1")
    env.pop("WAYLAND_DISPLAY", None)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        r = subprocess.run([sys.executable, __file__, str(src), str(dst)], check=False, env=env, cwd=root,
                           capture_output=True, text=True, timeout=CHILD_TIMEOUT)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the Qt subprocess did not finish in {CHILD_TIMEOUT:.0f} s; stderr: {exc.stderr}")
    assert r.returncode == 0 and dst.exists(), (
        f"the Qt subprocess failed (rc {r.returncode}; no GL under Xvfb? CI installs xvfb and the xcb libs)"
        f"\nstdout: {r.stdout[-3000:]}\nstderr: {r.stderr[-3000:]}")
    with open(dst, "rb") as f:
        out = pickle.load(f)
    out["stderr"] = r.stderr
    return out


def _to8(x) -> np.ndarray:
    return np.rint(np.clip(x, 0.0, 1.0) * 255.0).astype(np.int16)


# ------------------------------------------------------------------ test
def test_relight_view_matches_offscreen_renderer(xvfb, egl, tmp_path, portrait_maps):
    from relight_app.render.renderer import Renderer
    from solver.relight.maps import sanitize
    from relight_app.render import reference

    maps, d = portrait_maps
    H, W = maps.image.shape[:2]
    assert (W, H) == SIZE
    L0 = np.array(d.lighting, dtype=np.float64)
    L0[2] += 0.1 * L0[0]                        # not the photo's own lighting
    L1 = L0.copy()
    L1[1] += 0.3 * np.abs(L0[0])                # one SH coefficient changed
    ratio = {"mode": "ratio", "detail": True, "view": "relit"}
    eq22 = {"mode": "eq22", "detail": True, "view": "relit"}
    # frames: L0, then L1 (set_lighting), then L1 in the Eq. 22 mode (set_view)
    steps = [("lighting", L0), ("lighting", L1), ("view", {"mode": "eq22"})]
    expect = [(L0, ratio), (L1, ratio), (L1, eq22)]

    out = _run_view(xvfb, tmp_path, maps, steps, ratio)
    assert out["platform"] == "xcb", out
    assert not out["errors"] and out.get("gl_error") is None, (
        f"RelightView drew no frame under Xvfb (OpenGL 3.3 via GLX unavailable? CI installs Mesa and the xcb "
        f"libs): {out['errors']}\nstderr: {out['stderr'][-3000:]}")
    assert out["dpr"] == 1.0 and tuple(out["device_size"]) == (W, H), out
    assert len(out["frames"]) == len(steps), out["errors"]
    frames = [np.asarray(f, np.int16) for f in out["frames"]]
    assert all(f.shape == (H, W, 3) for f in frames)

    # the offscreen GL renderer (EGL, float framebuffer) and the numpy reference, same options
    r = Renderer()
    try:
        r.upload(maps)
        gl = [_to8(r.render(L, **o)) for L, o in expect]
    finally:
        r.release()
    ref = [_to8(reference.render(maps, L, **o)) for L, o in expect]

    for i, (got, (L, o)) in enumerate(zip(frames, expect)):
        for name, want in (("Renderer.render", gl[i]), ("numpy reference", ref[i])):
            diff = np.abs(got - want)
            worst = np.unravel_index(np.argmax(diff), diff.shape)
            print(f"frame {i} ({o['mode']}) vs {name}: max |diff| = {diff.max()}/255 (gl: {out.get('gl')})")
            assert diff.max() <= round(TOL * 255), (
                f"frame {i} ({o['mode']}) vs {name}: max |diff| {diff.max()}/255 > {TOL * 255:.0f}/255 at "
                f"(row, col, ch) {worst}; {np.count_nonzero(diff.max(axis=2) > 2)} pixels off")
    # the photo's top is at the top of the view (a flipped frame would be far off)
    assert np.abs(frames[0] - gl[0][::-1]).mean() > 20

    # changing one coefficient changes the face and nothing outside it
    m = sanitize(maps).mask
    changed = np.abs(frames[1] - frames[0]).max(axis=2)
    outside, inside = m == 0, m > 0.5
    assert inside.sum() > 3000 and outside.sum() > 3000
    assert changed[outside].max() == 0, f"{np.count_nonzero(changed[outside])} pixels outside the face changed"
    assert np.mean(changed[inside] > 2) > 0.5, (
        f"only {np.mean(changed[inside] > 2):.1%} of the face pixels changed by more than 2/255")


def test_ci_installs_every_package_a_skip_names(project_root):
    """The Debian packages tests/conftest.py names when it skips are the ones .ci/run installs (both read
    .ci/debian-packages.txt), and .ci/run makes these tests mandatory (RELIGHT_REQUIRE_DISPLAY=1)."""
    import re
    import subprocess

    import conftest

    text = (project_root / ".ci" / "run").read_text()
    listed = subprocess.run(["bash", str(project_root / ".ci" / "run"), "--list-debs"], capture_output=True,
                            text=True, check=True, timeout=30).stdout.split()
    installed = set(listed)
    assert len(listed) == len(installed), listed
    named = set(conftest.XVFB_DEBS) | set(conftest.EGL_DEBS) | set(conftest.QT_DEBS)
    assert named <= installed, sorted(named - installed)
    assert installed <= named, sorted(installed - named)
    assert re.search(r"^export RELIGHT_REQUIRE_DISPLAY=1$", text, re.M)
