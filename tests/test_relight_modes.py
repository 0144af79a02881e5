"""The relight modes of an mrf decomposition (issue 12): the default ``"hybrid"`` gives the photo back under
its own lighting, re-synthesizes a cast shadow inside the face by Eq. 22, keeps what frames the face (a dark
band of hair at the border) under its shading ratio, and GL draws the same pixels as numpy."""

from __future__ import annotations

import numpy as np
import pytest

import solver
from solver import synthetic as S
from solver.io import read_image
from solver.sh import lighting_from_direction
from solver.relight import default_mode, get_mode
from solver.relight.hybrid import resynthesized

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

SIDE_LIGHT = lighting_from_direction([-0.55, 0.2, 0.8], intensity=0.8, ambient=0.25)[:, :1]


@pytest.fixture(scope="module")
def face(shipped_model):
    return S.render_face(shipped_model, albedo=4, lighting=S.default_lighting(1), background=0.3)


@pytest.fixture(scope="module")
def clean(shipped_model, face):
    return solver.decompose(face.image, model=shipped_model, landmarks=face.landmarks)


def _full(d, values, fill=0.0):
    H, W = d.image.shape[:2]
    out = np.full(H * W, fill, dtype=np.float64)
    out[d.face_index] = values
    return out.reshape(H, W)


def test_hybrid_is_the_mrf_default_and_gives_the_photo_back(clean, face):
    d = clean
    assert default_mode(d.method) == "hybrid"
    assert not resynthesized(d).any()                    # nothing on an undamaged face is re-synthesized
    np.testing.assert_allclose(solver.relight(d, d.lighting), face.image, atol=1e-5)
    # the paper's Eq. 22 renders the smooth MRF albedo instead: the photo does not come back
    eq22 = solver.relight(d, d.lighting, mode="eq22")
    assert np.abs(eq22 - face.image)[face.skin].mean() > 5 * np.abs(solver.relight(d, d.lighting)
                                                                     - face.image)[face.skin].mean() + 1e-4


def test_a_cast_shadow_inside_the_face_is_removed_by_eq22(shipped_model, face):
    img, dmg = S.cast_shadow(face.image, face.landmarks)
    d = solver.decompose(img, model=shipped_model, landmarks=face.landmarks)
    res = _full(d, resynthesized(d)) > 0.5
    inside = dmg & face.skin
    assert res[inside].mean() > 0.95 and res[face.skin & ~dmg].mean() < 0.1
    truth = S.render_face(shipped_model, albedo=4, lighting=SIDE_LIGHT, background=0.3).image
    hyb = solver.relight(d, SIDE_LIGHT)
    eq22 = solver.relight(d, SIDE_LIGHT, mode="eq22")
    k = _full(d, get_mode("hybrid").weights(d), 1.0)
    # the strip runs up to the eye, whose shading-ratio ramp into the skin (ratio_weight) takes part of it:
    # measured k < 0.5 on 99 %, < 0.1 on 81 %, < 1e-3 on 21 % of the shadow's skin
    assert (inside & (k < 0.5)).sum() > 0.95 * inside.sum()
    pure = inside & (k < 1e-3)
    assert pure.sum() > 0.1 * inside.sum()
    np.testing.assert_allclose(hyb[pure], eq22[pure], atol=1e-4)      # the shadow's pixels are Eq. 22's ...
    core = inside & (k < 0.1)
    gain = S.albedo_scale(hyb, truth, face.skin & ~dmg)[0]
    err_hyb = np.sqrt(np.mean((gain * hyb[core] - truth[core]) ** 2)) * 255
    err_photo = np.sqrt(np.mean((img[core] - truth[core]) ** 2)) * 255
    assert err_hyb < 0.4 * err_photo, (err_hyb, err_photo)           # ... and the shadow is gone


def test_a_dark_band_at_the_border_keeps_its_texture(shipped_model, face):
    """Hair over the forehead (a dark, striped band reaching the face region's top edge) is no shadow to
    remove: hybrid relights it by its shading ratio (relit / photo smooth), Eq. 22 paints skin over it."""
    d0 = solver.decompose(face.image, model=shipped_model, landmarks=face.landmarks)
    H, W = face.image.shape
    rows = np.flatnonzero(d0.coverage.any(axis=1))
    top = rows[0]
    yy, xx = np.mgrid[:H, :W]
    band = d0.coverage & (yy < top + 0.12 * (rows[-1] - top))
    stripes = 0.02 + 0.03 * (np.sin(xx * 0.9) > 0)                     # strands, all below 15/255
    img = face.image.copy()
    img[band] = stripes[band]
    d = solver.decompose(img, model=shipped_model, landmarks=face.landmarks)
    res = _full(d, resynthesized(d)) > 0.5
    assert not res[band].any()
    hyb = solver.relight(d, SIDE_LIGHT)
    # the stripes scaled, not replaced: relit / photo is smooth across them (the photo jumps 2.5x between
    # neighbouring strands; the ratio changes by well under 10 % from one pixel to the next)
    ratio = np.where(band, hyb / img, np.nan)
    step = np.abs(np.diff(ratio, axis=1)) / np.nanmean(ratio)
    assert np.nanpercentile(step, 95) < 0.1
    eq22 = solver.relight(d, SIDE_LIGHT, mode="eq22")
    skin_band = band & _full(d, d.region.skin).astype(bool)
    assert eq22[skin_band].mean() > 3 * img[skin_band].mean()          # Eq. 22: the band becomes lit skin


def test_real_portrait_comes_back_unchanged(shipped_model, portraits_dir):
    img, _ = read_image(portraits_dir / "ffhq_00300.png")
    d = solver.decompose(img, model=shipped_model)
    same = solver.relight(d, d.lighting)
    face = d.mask > 0.5
    mse = float(np.mean((same - img)[face] ** 2))
    assert mse == 0.0 or 10 * np.log10(1.0 / mse) >= 40.0


def test_gl_draws_the_hybrid_pixels(clean, egl):
    from relight_app.render.renderer import render_image
    from solver.relight import prepare

    img, _ = S.cast_shadow(clean.image, clean.landmarks)
    d = solver.decompose(img, model=None, landmarks=clean.landmarks)
    maps = prepare(d)
    assert maps.ratio_weight is not None
    gl = render_image(maps, SIDE_LIGHT, renderer="gl", mode=maps.mode)[..., 0]
    ref = solver.relight(d, SIDE_LIGHT)
    assert np.abs(gl - ref).max() < 1 / 255
