"""Large photos (issue 13): solved on a bounded working copy, relit at full resolution band by band.

The big photos are made here from the 1 MP portrait ffhq_00104.png (upscaled or pasted into a canvas with
OpenCV, in tmp_path); nothing binary is committed. PSNR levels asserted are the measured ones less a margin
(measured figures in the comments; ``pytest -s`` prints them).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import solver
from solver import working
from solver.io import read_image, read_samples, write_image
from solver.presets import match_exposure, preset_lighting

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

dec = __import__("solver.decompose", fromlist=["decompose"])


def psnr(a, b, top=255.0) -> float:
    err = np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)
    return float("inf") if err == 0 else float(10 * np.log10(top * top / err))


@pytest.fixture(scope="module")
def portrait(portraits_dir):
    """The 1024 x 1024 portrait as uint8 RGB."""
    img, _ = read_samples(portraits_dir / "ffhq_00104.png")
    assert img.dtype == np.uint8 and img.shape == (1024, 1024, 3)
    return img


@pytest.fixture(scope="module")
def full_res(portrait):
    """The portrait solved at its own size and relit (preset left, exposure matched), as uint8."""
    d = solver.decompose(portrait, direct_pixels=None)
    assert d.working is None
    L = match_exposure(d, preset_lighting("left"))
    relit = solver.relight(d, L)
    return d, L, np.rint(relit * 255).astype(np.uint8)


def test_small_photos_are_solved_as_before(portrait):
    """A 1 MP photo is below the bound: no working copy, the decomposition is the photo's own."""
    assert not working.needs_working_copy(portrait.shape)
    assert working.DIRECT_PIXELS >= 2_500_000 > 1920 * 1080
    d = solver.decompose(portrait, method="shbmm")
    assert d.working is None and d.image.shape == (1024, 1024, 3)
    np.testing.assert_array_equal(d.full_landmarks, d.landmarks)


def test_tiled_equals_untiled(portrait):
    """full_resolution band by band gives the pixels of one band over the whole photo, and those are the
    ratio upsampled by one cv2.resize (INTER_LINEAR) over the whole crop, times the photo (within rounding)."""
    d = solver.decompose(portrait, method="shbmm", direct_pixels=500_000, work_pixels=400_000)
    wc = d.working
    assert wc is not None and wc.size[0] * wc.size[1] <= 400_000
    relit = solver.relight(d, solver.lighting_from_direction((-1.0, 0.3, 1.0)))
    one = working.full_resolution(d, relit, band_rows=10 ** 6)
    for rows in (1, 7, 256):
        np.testing.assert_array_equal(working.full_resolution(d, relit, band_rows=rows), one)
    assert one.shape == portrait.shape and one.dtype == np.uint8
    eps = np.float32(working.RATIO_EPS)
    x0, y0, x1, y1 = wc.box
    ratio = (relit + eps) / (d.image + eps)
    q = cv2.resize(ratio, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    ref = np.array(portrait)
    P = portrait[y0:y1, x0:x1].astype(np.float32) / 255
    ref[y0:y1, x0:x1] = np.rint(np.clip((P + eps) * q - eps, 0, 1) * 255)
    diff = np.abs(one.astype(int) - ref.astype(int))
    assert diff.max() <= 1 and np.mean(diff > 0) < 1e-3
    assert np.mean(one != portrait) > 0.2                   # it did relight the face


@pytest.mark.parametrize("work_pixels,level", [(1_000_000, 44.0), (600_000, 40.0)])
def test_just_above_the_bound_matches_the_full_resolution_relight(portrait, full_res, work_pixels, level):
    """The portrait taken as a photo just above the bound (solved on a working copy of 1.0 or 0.6 MP, then
    relit band by band at 1024 x 1024) against the same photo solved and relit at its own size.
    Measured: 46.1 dB (1.0 MP working copy, 1000 x 1000), 42.3 dB (0.6 MP, 774 x 774)."""
    _, L, reference = full_res
    d = solver.decompose(portrait, direct_pixels=1_000_000, work_pixels=work_pixels)
    assert d.working is not None and d.image.shape[0] * d.image.shape[1] <= work_pixels
    out = working.full_resolution(d, solver.relight(d, L))
    assert out.shape == portrait.shape and out.dtype == np.uint8
    value = psnr(out, reference)
    print(f"working copy {d.working.size}: PSNR {value:.1f} dB against the full-resolution relight")
    assert value >= level
    # the landmarks come back in the photo's pixels
    assert np.abs(d.full_landmarks - full_res[0].landmarks).max() < 3.0


def test_canvas_photo_cli(cli, portrait, full_res, tmp_path):
    """A 4.7 MP photo (the portrait on a plain canvas) through ``relight run --scope face`` (the face's crop
    as the working copy): full size out, the canvas
    beyond the face's crop untouched, the face close to the 1 MP photo's relight: measured 31.5 dB, of which
    the canvas itself accounts for most (the canvas solved at its own size: 32.3 dB against the 1 MP
    relight, a slightly different fit; 37.9 dB between its working-copy and full-size relights)."""
    H, W, oy, ox = 1536, 3072, 256, 1024
    canvas = np.full((H, W, 3), 118, np.uint8)
    canvas[oy:oy + 1024, ox:ox + 1024] = portrait
    src = tmp_path / "canvas.png"
    write_image(src, canvas)
    out = tmp_path / "out.png"
    r = cli("run", src, "-o", out, "--light", "left", "--renderer", "numpy", "--scope", "face")
    assert r.returncode == 0, r.stderr
    relit, _ = read_image(out)
    assert relit.shape == (H, W, 3)
    relit8 = np.rint(relit * 255).astype(np.uint8)
    x0, y0, x1, y1 = working.crop_box(full_res[0].landmarks + (ox, oy), (H, W))   # the crop, within a few px
    outside = np.ones((H, W), bool)
    outside[max(y0 - 8, 0):y1 + 8, max(x0 - 8, 0):x1 + 8] = False
    assert outside.mean() > 0.1
    np.testing.assert_array_equal(relit8[outside], canvas[outside])
    value = psnr(relit8[oy:oy + 1024, ox:ox + 1024], full_res[2])
    print(f"canvas photo: PSNR {value:.1f} dB against the 1 MP relight")
    assert value >= 30.0


def _huge(*_args, **_kwargs):
    """A real allocation failure: numpy cannot give 8 TiB (raises its _ArrayMemoryError)."""
    return np.empty((1 << 40,), dtype=np.float64)


@pytest.mark.parametrize("where", ["find_faces", "make_working_copy", "fit_shbmm", "full_resolution"])
def test_memory_error_is_one_line_and_exit_1(cli, portrait, tmp_path, monkeypatch, where):
    """Out of memory inside the pipeline (the command line's face pick, the working copy, the solve, or while
    relighting the full photo): one line on stderr, exit 1, no output file (nor a temporary one) left; for
    run, delight and a folder."""
    big = cv2.resize(portrait, (1900, 1900), interpolation=cv2.INTER_AREA)    # 3.6 MP: a working copy
    folder = tmp_path / "in"
    folder.mkdir()
    src = folder / "big.jpg"
    write_image(src, big)
    if where == "full_resolution":
        monkeypatch.setattr(working, "_full_resolution", _huge)
    elif where == "find_faces":
        import solver.landmarks

        monkeypatch.setattr(solver.landmarks, "find_faces", _huge)
    else:
        monkeypatch.setattr(dec, where, _huge)
    with pytest.raises(MemoryError):
        _huge()
    outdir = tmp_path / "out"
    outdir.mkdir()
    runs = [("run", src, "-o", outdir / "relit.jpg", "--light", "left")]
    if where == "make_working_copy":
        runs += [("delight", src, "-o", outdir / "delit.png"), ("run", folder, "-o", outdir / "batch")]
    for args in runs:
        r = cli(*args, "--method", "shbmm")
        assert r.returncode == 1, (args, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert "Traceback" not in r.stderr
        if args[1] == folder:
            assert any(ln.startswith("big.jpg: not enough memory") for ln in lines), r.stderr
        else:
            assert len(lines) == 1 and lines[0].startswith("relight: error: not enough memory"), r.stderr
        assert "Unable to allocate" in r.stderr
    assert [p for p in outdir.rglob("*") if p.is_file()] == []
    assert [p.name for p in folder.iterdir()] == ["big.jpg"]


@pytest.mark.parametrize("layout", ["gray", "rgba", "la", "rgb16"])
def test_layouts_kept_through_the_working_copy(cli, portrait, tmp_path, layout):
    """A 2.7 MP gray, RGBA, gray + alpha or 16-bit photo relit (and delit) through a working copy: the output
    has the photo's size, mode, bit depth and its alpha channel unchanged, and the face is relit."""
    from PIL import Image

    big = cv2.resize(portrait, (1650, 1650), interpolation=cv2.INTER_AREA)     # just above DIRECT_PIXELS
    gray = cv2.cvtColor(big, cv2.COLOR_RGB2GRAY)
    alpha = np.full(big.shape[:2], 200, np.uint8)
    alpha[:100] = 0
    src = tmp_path / f"{layout}.png"
    if layout == "rgb16":
        cv2.imwrite(str(src), big[..., ::-1].astype(np.uint16) * 257)
    else:
        {"gray": lambda: Image.fromarray(gray), "rgba": lambda: Image.fromarray(np.dstack([big, alpha])),
         "la": lambda: Image.fromarray(np.dstack([gray, alpha]), "LA")}[layout]().save(src)
    photo, info = read_samples(src)
    # relit in every layout; delit in the two that carry more than the colour (alpha, 16 bits)
    for command in ("run", "delight") if layout in ("rgba", "rgb16") else ("run",):
        out = tmp_path / f"{command}.png"
        r = cli(command, src, "-o", out, "--method", "shbmm")
        assert r.returncode == 0, r.stderr
        result, out_info = read_samples(out)
        assert result.shape == photo.shape and result.dtype == photo.dtype
        assert (out_info.mode, out_info.bit_depth) == (info.mode, info.bit_depth)
        if photo.ndim == 3 and photo.shape[2] == 4:
            np.testing.assert_array_equal(result[..., 3], photo[..., 3])
        colour = (lambda a: a[..., :3] if a.ndim == 3 else a)
        assert np.mean(colour(result) != colour(photo)) > 0.2


def test_app_solves_at_the_photos_own_size(portrait):
    """The desktop app's solve keeps a large photo at its own size (its views and landmarks are in the photo's
    pixels; a working copy showed the relit frame at the working copy's size in a corner of the view)."""
    from relight_app.widgets import workers

    big = cv2.resize(portrait, (1700, 1700), interpolation=cv2.INTER_AREA)       # 2.9 MP
    assert working.needs_working_copy(big.shape)
    lm = solver.decompose(big, method="shbmm").full_landmarks
    d, maps = workers.solve(big, lm, method="shbmm", renderer="numpy")
    assert d.working is None and maps.shape == (1700, 1700)
    np.testing.assert_array_equal(d.landmarks, lm)
