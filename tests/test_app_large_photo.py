"""The desktop app on a photo above solver.working.DIRECT_PIXELS (issue 13): shown, edited and solved on a
working copy of the whole photo scaled down (every view covers the whole photo), projects kept in the
photo's own pixels, exports at full size and close to ``relight run``'s.

The big photo is ffhq_00104.png (1024 x 1024) scaled with OpenCV and pasted off centre into a 2400 x 1400
canvas (3.4 MP) in tmp_path;
nothing binary is committed. The levels asserted are the measured ones less a margin (``pytest -s``
prints them).
"""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from test_app_support import make_window, open_and_solve, wait_idle, warnings_shown  # noqa: F401 - fixtures

from relight_app.state.viewer import VIEW_PIXELS
from solver import working
from solver.io import read_samples, write_image

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

#: The big photo: the portrait upscaled to FACE x FACE, pasted at OFFSET into a gray canvas of CANVAS (w, h)
#: (3.4 MP), so the face is off centre and the command line's crop (the face with 2 eye distances of margin)
#: is not the whole photo.
FACE, OFFSET, CANVAS = 640, (1500, 600), (2400, 1400)


def psnr(a, b, top=255.0) -> float:
    err = np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)
    return float("inf") if err == 0 else float(10 * np.log10(top * top / err))


@pytest.fixture(scope="module")
def big_photo(portraits_dir, tmp_path_factory):
    """ffhq_00104.png scaled to 640 x 640 and pasted off centre into a 2400 x 1400 canvas (above the 2.5 MP
    bound), as an 8-bit PNG."""
    img, _ = read_samples(portraits_dir / "ffhq_00104.png")
    big = np.full((CANVAS[1], CANVAS[0], 3), 128, np.uint8)
    x, y = OFFSET
    big[y:y + FACE, x:x + FACE] = cv2.resize(img, (FACE, FACE), interpolation=cv2.INTER_CUBIC)
    path = tmp_path_factory.mktemp("big") / "big.png"
    write_image(path, big)
    assert working.needs_working_copy(big.shape)
    return path


@pytest.fixture(scope="module")
def cli_landmarks(big_photo):
    """The landmarks ``relight estimate --json`` finds on the full photo (full-photo pixels)."""
    r = subprocess.run([sys.executable, "-m", "relight_app.cli", "estimate", str(big_photo), "--json",
                        "--method", "shbmm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return np.asarray(json.loads(r.stdout)["landmarks"], dtype=np.float64)


def test_app_solves_a_big_photo_on_the_whole_photo_scaled_down(qtbot, big_photo, cli_landmarks, warnings_shown):
    window = make_window(qtbot)
    open_and_solve(qtbot, window, big_photo)
    st = window.state
    d = st.decomposition
    assert st.working is not None and d.working is not None
    w, h = st.size
    assert w * h <= VIEW_PIXELS and (w, h) == d.working.size
    assert d.working.box == (0, 0) + CANVAS                        # the whole photo, no crop
    assert d.image.shape[:2] == st.image.shape[:2] == (h, w)
    for name in ("albedo", "normals"):                             # every map at the working size
        assert getattr(d, name).shape[:2] == (h, w)
    assert d.mask.shape == (h, w) and window.state.maps.image.shape[:2] == (h, w)
    # the photo view shows the whole photo: the working copy is the photo scaled down
    full, _ = read_samples(big_photo)
    small = cv2.resize(full, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    assert np.abs(st.image - small).max() < 1e-6
    # the face where it is in the photo: the landmarks in full-photo pixels are the command line's
    err = np.linalg.norm(st.full_landmarks - cli_landmarks, axis=1)
    print(f"\napp vs relight estimate landmarks (full-photo px): max {err.max():.3f}, mean {err.mean():.3f}")
    assert err.max() < 0.5                                         # measured: 0.000 (the same detection)
    np.testing.assert_allclose(d.full_landmarks, st.full_landmarks, atol=1e-6)
    ys, xs = np.nonzero(d.mask > 0.5)                              # the face mask around the landmarks
    lm = st.landmarks
    assert xs.min() <= lm[:, 0].min() + 20 and xs.max() >= lm[:, 0].max() - 20
    assert ys.min() <= lm[:, 1].min() + 80 and ys.max() >= lm[:, 1].max() - 20
    text = window.size_label.text()
    assert f"working copy {w} \u00d7 {h} of {CANVAS[0]} \u00d7 {CANVAS[1]} px" in text and "exports at full size" in text
    assert "working copy" in window.about_text()
    assert not warnings_shown


def test_big_photo_project_keeps_full_photo_landmarks_and_export_is_full_size(qtbot, big_photo, tmp_path,
                                                                             warnings_shown):
    window = make_window(qtbot)
    open_and_solve(qtbot, window, big_photo)
    st = window.state
    window.move_landmark(30, float(st.landmarks[30, 0]) + 2.0, float(st.landmarks[30, 1]) - 1.5)   # an edit
    wait_idle(window)
    window.panel.preset_combo.setCurrentText("left")
    wait_idle(window)
    out = window.save_project(tmp_path / "big")
    saved = np.asarray(json.loads(out.read_text())["landmarks"])
    np.testing.assert_allclose(saved, st.working.to_full(st.landmarks), atol=1e-3)     # full-photo pixels
    assert np.abs(saved - st.landmarks).max() > 100                # not the working copy's pixels

    other = make_window(qtbot)
    assert other.open_path(str(out))
    wait_idle(other)
    s2 = other.state
    np.testing.assert_allclose(s2.landmarks, st.landmarks, atol=1e-3)
    np.testing.assert_allclose(s2.decomposition.full_landmarks, saved, atol=1e-3)

    # the export: full size, and close to relight run with the project's landmarks and this lighting
    exported = window.export_relit(tmp_path / "app.png")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("app")] == ["app.png"]   # atomic: no temporary
    a, _ = read_samples(exported)
    photo, _ = read_samples(big_photo)
    assert a.shape == photo.shape and a.dtype == np.uint8
    (tmp_path / "L.json").write_text(json.dumps(st.lighting.to_dict()))
    r = subprocess.run([sys.executable, "-m", "relight_app.cli", "run", str(big_photo), "-o",
                        str(tmp_path / "cli.png"), "--light", str(tmp_path / "L.json"), "--landmarks", str(out),
                        "--method", "shbmm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    b, _ = read_samples(tmp_path / "cli.png")
    relit = np.any(b != photo, axis=2)                             # where relight run changed the photo
    level, changed = psnr(a[relit], b[relit]), psnr(a[relit], photo[relit])
    print(f"\napp export vs relight run on the {relit.mean():.1%} of the photo it relit: {level:.1f} dB (vs the "
          f"photo itself: {changed:.1f} dB); whole photo {psnr(a, b):.1f} dB")
    assert relit.mean() > 0.05
    assert level > 38.0 and level > changed + 15.0                 # measured: 43.1 dB (12.6 dB)

    # the delit photo (File > Export delit image): full size, what relight delight writes
    delit = window.export_delit(tmp_path / "app_delit.png")
    a, _ = read_samples(delit)
    r = subprocess.run([sys.executable, "-m", "relight_app.cli", "delight", str(big_photo), "-o",
                        str(tmp_path / "cli_delit.png"), "--landmarks", str(out), "--method", "shbmm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    b, _ = read_samples(tmp_path / "cli_delit.png")
    assert a.shape == photo.shape
    relit = np.any(b != photo, axis=2)
    level = psnr(a[relit], b[relit])
    print(f"app delit export vs relight delight on the {relit.mean():.1%} it changed: {level:.1f} dB")
    assert level > 35.0                                            # measured: 39.8 dB
    assert not warnings_shown
