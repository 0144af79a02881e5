"""The desktop app (relight_app.gui): photo + detected landmarks, errors, drop, zoom, --screenshot, the
solve with the Relight dock and its views. More in tests/test_app_*.py."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
import pytest
from PIL import Image
from PySide6.QtCore import QMimeData, QPointF, Qt, QUrl
from PySide6.QtGui import QDropEvent

from relight_app import gui, pipeline
from relight_app.widgets import workers
from test_app_support import make_window, pixels, private_settings, warnings_shown  # noqa: F401 - fixtures
from solver import __version__
from solver.io import read_image, write_image
from solver.landmarks import detect_faces

DETECT_TIMEOUT_MS = 60_000


@pytest.fixture
def obama(data_dir):
    return data_dir / "portraits" / "obama.jpg"


#: Tests whose behaviour does not depend on the fitting method use the fast SHBMM fit (Algorithm 1);
#: the default method is exercised by the screenshot, latency and default-method tests.
FAST = ["--method", "shbmm"]


@pytest.fixture
def window(qtbot):
    return make_window(qtbot)


def _gray_png(path, value=0.5, shape=(120, 160)):
    write_image(path, np.full(shape, value, dtype=np.float32))
    return path


def _open_and_wait(qtbot, window, path):
    with qtbot.waitSignal(window.detection_done, timeout=DETECT_TIMEOUT_MS):
        assert window.open_path(str(path))
        assert window.status_text() == gui.DETECTING_TEXT


def _landmark_items(window):
    return [it for it in window.view.scene().items() if it.data(gui.LANDMARK_ROLE)]


@pytest.mark.slow
def test_portrait_landmarks_drawn_where_detected(qtbot, window, obama, warnings_shown):
    _open_and_wait(qtbot, window, obama)
    expected = detect_faces(read_image(obama)[0])
    assert len(expected) == 1
    items = _landmark_items(window)
    assert len(items) == 68
    assert window.status_text().startswith("1 face found")
    assert window.size_label.text().startswith("910 \u00d7 1137")
    assert window.state.path == obama and len(window.state.faces) == 1
    by_index = sorted(items, key=lambda it: it.data(gui.INDEX_ROLE))
    pos = np.array([[it.pos().x(), it.pos().y()] for it in by_index])
    np.testing.assert_allclose(pos, expected[0].landmarks, atol=1e-9)
    assert all(it.data(gui.FACE_ROLE) == 0 for it in items)
    # the photo's pixel centres sit on integer scene coordinates, like the landmark coordinates
    assert window.view.pixmap_item.offset() == QPointF(-0.5, -0.5)
    assert window.view.pixmap_item.pixmap().width() == 910
    assert not warnings_shown


def test_no_face_image(qtbot, window, tmp_path, warnings_shown):
    path = _gray_png(tmp_path / "flat.png")
    _open_and_wait(qtbot, window, path)
    assert window.status_text() == "no face found \u2014 the solver needs a face"
    assert _landmark_items(window) == []
    assert window.state.faces == []
    assert window.view.pixmap_item is not None
    assert not warnings_shown


def test_unreadable_file_warns_and_keeps_previous_image(qtbot, window, tmp_path, warnings_shown):
    good = _gray_png(tmp_path / "good.png")
    _open_and_wait(qtbot, window, good)
    pixmap_before = window.view.pixmap_item
    gen = window.state.generation
    bad = tmp_path / "notes.png"
    bad.write_text("this is not an image\n")
    assert window.open_path(str(bad)) is False
    assert len(warnings_shown) == 1
    assert "notes.png" in warnings_shown[0][2]
    assert window.state.path == good and window.state.generation == gen
    assert window.view.pixmap_item is pixmap_before
    assert window.status_text() == gui.NO_FACE_TEXT


def test_drop_opens_file(qtbot, window, tmp_path, warnings_shown):
    path = _gray_png(tmp_path / "dropped.png")
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(path))])
    event = QDropEvent(QPointF(10, 10), Qt.DropAction.CopyAction, mime, Qt.MouseButton.LeftButton,
                       Qt.KeyboardModifier.NoModifier)
    with qtbot.waitSignal(window.detection_done, timeout=DETECT_TIMEOUT_MS):
        window.view.dropEvent(event)
    assert window.state.path == path


def test_zoom_and_fit(qtbot, window, tmp_path, warnings_shown):
    _open_and_wait(qtbot, window, _gray_png(tmp_path / "z.png"))
    view = window.view
    fitted = view.current_scale()
    view.zoom_in()
    assert view.current_scale() == pytest.approx(fitted * gui.ZOOM_STEP)
    view.zoom_out()
    view.zoom_out()
    assert view.current_scale() == pytest.approx(fitted / gui.ZOOM_STEP)
    view.fit()
    assert view.current_scale() == pytest.approx(fitted)
    assert view.dragMode() == view.DragMode.ScrollHandDrag


def test_about_and_menus(window, tmp_path):
    text = window.about_text()
    assert __version__ in text and "Extended Yale Face Database B" in text and "iBUG 300-W" in text
    assert window.open_action.shortcut().toString() == "Ctrl+O"
    assert window.quit_action.shortcut().toString() == "Ctrl+Q"
    # every suffix the Open dialog offers is a photo the app reads (a small file of each, made by Pillow)
    rgb = (np.arange(12 * 16 * 3).reshape(12, 16, 3) % 251).astype(np.uint8)
    for suffix in gui.IMAGE_SUFFIXES:
        path = tmp_path / f"photo.{suffix}"
        Image.fromarray(rgb[..., 0] if suffix == "pgm" else rgb).save(path)
        image, _ = read_image(path)
        assert image.shape[:2] == (12, 16), suffix


@pytest.mark.parametrize("shape", [(5, 3), (5, 3, 3), (5, 3, 4), (4, 7, 3)])
def test_to_qimage_pixels(shape):
    rng = np.random.default_rng(0)
    img = rng.random(shape, dtype=np.float32)
    qimg, buf = gui.to_qimage(img)
    assert (qimg.width(), qimg.height()) == (shape[1], shape[0])
    u8 = np.rint(img * 255).astype(np.uint8)
    for y in range(shape[0]):
        for x in range(shape[1]):
            c = qimg.pixelColor(x, y)
            if len(shape) == 2:
                assert c.red() == u8[y, x]
            else:
                assert (c.red(), c.green(), c.blue()) == tuple(u8[y, x, :3])
                if shape[2] == 4:
                    assert c.alpha() == u8[y, x, 3]


@pytest.mark.slow
def test_screenshot(qapp, obama, tmp_path, capsys):
    out = tmp_path / "shot.png"
    assert gui.main([str(obama), "--screenshot", str(out)]) == 0
    assert out.stat().st_size > 0
    with Image.open(out) as im:
        assert im.format == "PNG"
        assert im.size == gui.DEFAULT_SIZE
    assert "1 face found \u2014 relit" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["shot.png"]    # no temporary file left behind


@pytest.mark.slow
def test_screenshot_with_preset_shows_the_relit_face(qapp, obama, tmp_path, capsys):
    plain, lit = tmp_path / "plain.png", tmp_path / "lit.png"
    assert gui.main([str(obama), "--screenshot", str(plain), *FAST]) == 0
    assert gui.main([str(obama), "--screenshot", str(lit), "--preset", "split-left", *FAST]) == 0
    assert "relit: split-left" in capsys.readouterr().out
    a = np.asarray(Image.open(plain).convert("RGB"), dtype=np.int16)
    b = np.asarray(Image.open(lit).convert("RGB"), dtype=np.int16)
    assert (np.abs(a - b).max(axis=2) > 8).mean() > 0.005      # the face changed on screen
    assert gui.main([str(obama), "--screenshot", str(tmp_path / "x.png"), "--preset", "nope"]) == 2
    assert gui.main(["--preset", "front"]) == 2
    assert "unknown preset" in capsys.readouterr().err


@pytest.mark.slow
def test_screenshot_with_another_model(qapp, obama, small_model, tmp_path, capsys):
    """--model: another model file (here the small one built from three Yale subjects, on a 96-texel UV
    frame) solves in the app and relights the face otherwise; a missing model file is exit 5, one line."""
    from solver.model.face_model import save_model

    small = save_model(small_model, tmp_path / "small.npz")
    shipped, other = tmp_path / "shipped.png", tmp_path / "other.png"
    assert gui.main([str(obama), "--screenshot", str(shipped), "--preset", "left", *FAST]) == 0
    assert gui.main([str(obama), "--screenshot", str(other), "--preset", "left", *FAST,
                     "--model", str(small)]) == 0
    a = np.asarray(Image.open(shipped).convert("RGB"), dtype=np.int16)
    b = np.asarray(Image.open(other).convert("RGB"), dtype=np.int16)
    assert (np.abs(a - b).max(axis=2) > 8).mean() > 0.005      # another model, another relit face
    capsys.readouterr()
    assert gui.main([str(obama), "--screenshot", str(tmp_path / "x.png"), "--model", str(tmp_path / "no.npz")]) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "face model not found" in err[0] and not (tmp_path / "x.png").exists()


def test_screenshot_size_matches_window(qtbot, window, tmp_path, warnings_shown):
    _open_and_wait(qtbot, window, _gray_png(tmp_path / "s.png"))
    window.resize(640, 480)
    out = gui.save_screenshot(window, tmp_path / "w.png")
    with Image.open(out) as im:
        assert im.size == (window.width(), window.height()) == (640, 480)


def test_screenshot_bad_image_exits_4(qapp, tmp_path, capsys):
    out = tmp_path / "shot.png"
    assert gui.main([str(tmp_path / "missing.jpg"), "--screenshot", str(out)]) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.jpg" in err
    assert not out.exists()


@pytest.mark.parametrize("preset", [None, "left"])
def test_screenshot_of_a_photo_without_a_face_exits_3(qapp, data_dir, tmp_path, capsys, preset):
    """As `relight run` does (exit 3), with or without a preset; nothing is written."""
    out = tmp_path / "shot.png"
    photo = data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+070E+00.pgm"     # no face is detected
    args = [str(photo), "--screenshot", str(out)] + ([] if preset is None else ["--preset", preset])
    assert gui.main(args) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no face" in err
    assert not out.exists()


def test_screenshot_refuses_to_overwrite_input(qapp, tmp_path, capsys):
    src = _gray_png(tmp_path / "in.png")
    before = src.read_bytes()
    assert gui.main([str(src), "--screenshot", str(src)]) == 2
    assert src.read_bytes() == before
    assert "overwrite" in capsys.readouterr().err


def test_version(capsys):
    assert gui.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"relight-app {__version__}"


def test_detection_failure_warns(qtbot, window, tmp_path, warnings_shown, monkeypatch):
    from solver.errors import RelightError

    def broken(image, **kw):
        raise RelightError("landmark model file not found: /nowhere.dat")

    monkeypatch.setattr(workers, "detect_faces", broken)       # the detection job's solver.landmarks.detect_faces
    _open_and_wait(qtbot, window, _gray_png(tmp_path / "f.png"))
    assert window.status_text() == "landmark detection failed"
    assert len(warnings_shown) == 1 and "/nowhere.dat" in warnings_shown[0][2]
    assert _landmark_items(window) == []
    assert window.view.pixmap_item is not None


# --------------------------------------------------------------------------------------------------------------
# solve and relight panel

SOLVE_TIMEOUT_MS = 120_000


def _photo_u8(path) -> np.ndarray:
    return np.rint(np.clip(read_image(path)[0][..., :3], 0, 1) * 255).astype(np.uint8)


@pytest.fixture
def solved(qtbot, window, obama, warnings_shown):
    with qtbot.waitSignal(window.solve_done, timeout=SOLVE_TIMEOUT_MS):
        assert window.open_path(str(obama))
    assert not warnings_shown
    return window


@pytest.mark.slow
def test_solve_then_presets_reset_and_views(solved, obama, warnings_shown):
    from solver import Decomposition
    from solver.presets import match_exposure, preset_lighting

    window, st, panel = solved, solved.state, solved.panel
    d = st.decomposition
    assert isinstance(d, Decomposition) and st.maps is not None
    assert window.status_text() == "1 face found \u2014 relit: estimated lighting"
    assert panel.controls.isEnabled() and window.view_combo.currentText() == "relit"
    photo = _photo_u8(obama)
    face = st.maps.mask > 0.5
    assert face.sum() > 1000
    # the estimated lighting gives the photo back
    np.testing.assert_array_equal(st.coefficients, d.lighting)
    start = pixels(window)
    assert start.shape == photo.shape
    assert np.abs(start.astype(int) - photo).max() <= 1
    assert all(not it.isVisible() for it in _landmark_items(window))    # landmarks: original view only

    panel.preset_combo.setCurrentText("left")
    assert st.lighting.preset == "left"
    left = np.broadcast_to(match_exposure(d, preset_lighting("left")), (9, 3))
    np.testing.assert_allclose(st.coefficients, left, rtol=1e-12)
    lit = pixels(window)
    diff = np.abs(lit.astype(int) - photo).max(axis=2)
    assert np.mean(diff[face] > 8) > 0.2          # the face changed...
    assert diff[~(st.maps.mask > 0)].max() == 0    # ...and nothing outside it
    assert "left" in window.status_text()

    panel.intensity_slider.setValue(150)
    assert st.lighting.intensity == pytest.approx(1.5)
    np.testing.assert_allclose(st.coefficients, 1.5 * left, rtol=1e-12)
    brighter = pixels(window)
    assert brighter[face].astype(int).mean() > lit[face].astype(int).mean()
    panel.ambient_slider.setValue(50)
    assert st.lighting.ambient == pytest.approx(0.5)
    assert not np.array_equal(pixels(window), brighter)

    panel.reset_button.click()
    assert st.lighting.preset is None and st.lighting.intensity == 1.0 and st.lighting.ambient == 0.0
    np.testing.assert_array_equal(st.coefficients, d.lighting)
    assert panel.preset_combo.currentText() == gui.ESTIMATED
    assert panel.intensity_slider.value() == 100 and panel.ambient_slider.value() == 0
    assert np.abs(pixels(window).astype(int) - photo).max() <= 1

    panel.preset_combo.setCurrentText("top")
    window.view_combo.setCurrentText("original")
    assert st.view == "original"
    np.testing.assert_array_equal(pixels(window), photo)
    assert all(it.isVisible() for it in _landmark_items(window))
    window.view_combo.setCurrentText("mask")
    mask_px = pixels(window)
    assert mask_px[face].min() >= 127 and mask_px[~(st.maps.mask > 0)].max() == 0
    assert not warnings_shown


@pytest.mark.slow
def test_newer_image_drops_older_solve(qtbot, window, obama, tmp_path, warnings_shown):
    with qtbot.waitSignal(window.detection_done, timeout=DETECT_TIMEOUT_MS):
        assert window.open_path(str(obama))
    assert window.state.solving and window.status_text().endswith(gui.SOLVING_TEXT)
    old_gen = window.state.generation
    flat = _gray_png(tmp_path / "flat.png")
    with qtbot.waitSignal(window.solve_done, timeout=SOLVE_TIMEOUT_MS) as blocker:
        assert window.open_path(str(flat))
    assert blocker.args == [old_gen + 1]
    assert window.solver.wait_for_workers(SOLVE_TIMEOUT_MS)   # the old solve finishes in the pool, and its
                                                              # queued result is delivered and dropped
    assert window.state.path == flat and window.state.decomposition is None
    assert not window.panel.controls.isEnabled()
    assert not warnings_shown


@pytest.mark.slow
def test_solver_error_warns_and_keeps_running(qtbot, window, obama, warnings_shown, monkeypatch, tmp_path):
    from solver.errors import RelightError

    def broken(image, **kw):
        raise RelightError("the fit did not converge")

    monkeypatch.setattr(pipeline, "decompose", broken)
    with qtbot.waitSignal(window.solve_done, timeout=SOLVE_TIMEOUT_MS):
        assert window.open_path(str(obama))
    assert len(warnings_shown) == 1 and "did not converge" in warnings_shown[0][2]
    assert window.state.solve_error and window.state.decomposition is None
    assert window.status_text() == "1 face found \u2014 solving failed"
    assert not window.panel.controls.isEnabled()
    assert window.view.pixmap_item is not None
    # the app keeps working: another image opens and is detected
    _open_and_wait(qtbot, window, _gray_png(tmp_path / "next.png"))
    assert window.state.faces == []


def test_state_without_solve():
    st = gui.ViewerState()
    assert st.coefficients is None and st.frame_args() is None and not st.solved
    from solver.errors import RelightError

    with pytest.raises(RelightError):
        st.lighting.set_preset("left")
    with pytest.raises(ValueError):
        st.set_view("sideways")


_INTERACTIVE_CHILD = """
import json, sys
from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QApplication, QMessageBox
QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, sys.argv[2])
from relight_app import gui
calls = []
def record(parent, title, text, *a, **k):
    calls.append({"window": isinstance(parent, gui.MainWindow), "text": text,
                  "has_image": parent.state.has_image, "visible": parent.isVisible()})
    QApplication.instance().quit()      # end main()'s event loop once the dialog would be up
    return QMessageBox.StandardButton.Ok
QMessageBox.warning = record
rc = gui.main([sys.argv[1]])
print(json.dumps({"rc": rc, "calls": calls}))
"""


@pytest.mark.slow
def test_interactive_bad_image_shows_dialog_and_keeps_running(tmp_path):
    """The interactive app (its own event loop, app.exec) in a subprocess: quitting that loop would leave
    this process's later event loops returning at once."""
    import json
    import subprocess
    import sys

    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    r = subprocess.run([sys.executable, "-c", _INTERACTIVE_CHILD, str(tmp_path / "missing.jpg"), str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["rc"] == 0 and len(out["calls"]) == 1
    call = out["calls"][0]
    assert call["window"] and call["visible"] and not call["has_image"] and "missing.jpg" in call["text"]
    assert "\n" not in call["text"]


@pytest.mark.slow
def test_an_exception_in_a_frame_slot_ends_the_wait_with_one_line(qapp, qtbot, tmp_path, capsys, monkeypatch,
                                                                   data_dir):
    """Issue 13.2: an exception raised in a Qt slot (here the frame slot, given a frame it cannot show) used
    to leave ``--screenshot`` waiting for a signal that never came (180 s) and then exit 0. Now the wait
    ends once nothing is pending, the error is a one-line message (a dialog in the app), exit 1."""
    monkeypatch.setattr(workers, "render_frame", lambda maps, lighting, **options: "not a frame")
    yale = data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+000E+00.pgm"
    out = tmp_path / "shot.png"
    capsys.readouterr()
    assert gui.main([str(yale), "--screenshot", str(out), *FAST]) == 1      # its line is no "timed out"
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if ln.startswith("relight-app: error:")]
    assert len(line) == 1 and "unexpected error" in line[0], err
    assert "Traceback" in err                          # the traceback too, on stderr
    assert not out.exists()

    shown = []                                         # the app: one dialog, however often the slot fails
    monkeypatch.setattr(gui.QMessageBox, "warning", lambda *a, **k: shown.append(a[2]))
    window = make_window(qtbot)
    with gui._slot_errors(window):
        assert window.open_path(str(yale))
        assert window.wait_until_idle(30_000)
        window.state.lighting.set_intensity(0.5)       # another frame, failing the same way
        assert window.wait_until_idle(30_000)
    assert window.errors and len(shown) == 1 and shown[0].startswith("unexpected error:") and "\n" not in shown[0]
