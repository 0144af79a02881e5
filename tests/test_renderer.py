"""The GL renderer (relight_app.render.renderer) against its numpy reference (relight_app.render.reference).

The GL tests take the ``egl`` fixture (tests/conftest.py): without an EGL OpenGL context they skip with
one line naming the Debian packages; CI installs Mesa (.ci/run) and sets ``RELIGHT_REQUIRE_DISPLAY=1``,
under which a missing context is a failure.
"""

import dataclasses

import numpy as np
import pytest
from scipy.ndimage import correlate1d

import solver
from solver.lighting import LUMINANCE
from solver.relight import MODE_NAMES, RenderMaps, prepare
from solver.relight.eq22 import MAX_RADIUS, detail_kernel, gaussian_blur, gaussian_detail, gaussian_kernel
from solver.relight.shading_ratio import RATIO_MAX, ratio_tint
from relight_app.render import reference
from relight_app.state import views
from solver.sh import sh_basis
from solver.relight.shading_ratio import mean_basis, normal_ratio_eps
from relight_app.render.gl import gl_available, load_shader

from conftest import OBAMA_GROUP, PORTRAITS, yale_crop  # noqa: E402  (RELIGHT_SHARED or ../shared/data)

pytestmark = pytest.mark.xdist_group(OBAMA_GROUP)     # shares solved_photo's solves (conftest)
OBAMA = PORTRAITS / "obama.jpg"
YALE = yale_crop()
TOL = 1.0 / 255.0


def test_egl_context_available(egl):
    assert gl_available(), "no EGL OpenGL context (CI installs Mesa: libegl1 libegl-mesa0 libgl1-mesa-dri)"


@pytest.fixture(scope="module")
def renderer(egl):
    from relight_app.render.renderer import Renderer

    return Renderer()


def random_maps(H, W, *, gray=False, seed=0, ratio_weight=False):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(H, W, 3))
    n[..., 2] = np.abs(n[..., 2])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    rho = rng.uniform(0.2, 0.9, (H, W, 1))
    b = (rho * sh_basis(n)).astype(np.float32)
    img = rng.uniform(0, 1, (H, W, 1 if gray else 3)).astype(np.float32)
    mask = np.clip(rng.uniform(-0.5, 1.5, (H, W)), 0, 1).astype(np.float32)
    src = rng.normal(size=(9, 1 if gray else 3)) * 0.3
    src[0] += 2.0
    if gray:
        src = np.repeat(src, 3, axis=1)
    return RenderMaps(image=np.repeat(img, 3, 2) if gray else img,
                         albedo=np.repeat(rho, 3, 2).astype(np.float32), normals=n.astype(np.float32), b=b,
                         mask=mask, source_lighting=src, eps=np.full(3, 0.01),
                         chroma=np.ones(3) if gray else np.array([1.1, 1.0, 0.9]), gray=gray,
                         face_width=0.6 * W,
                         ratio_weight=np.clip(rng.uniform(-1, 2, (H, W)), 0, 1) if ratio_weight else None,
                         normal_eps=np.full(3, 0.02) if ratio_weight else None)


def random_lighting(seed=1, C=3):
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(9, C)) * 0.3
    L[0] += 2.0
    return L


@pytest.fixture(scope="module")
def obama(solved_photo):
    return solved_photo(OBAMA)


@pytest.fixture(scope="module")
def yale():
    return solver.decompose(YALE)


@pytest.fixture(scope="module")
def obama_shbmm(solved_photo):
    return solved_photo(OBAMA, "shbmm")


# ------------------------------------------------------------------ reference
def test_detail_kernel_matches_paper_at_640x480():
    assert detail_kernel(300) == (2.0, 5)          # 11 x 11, sigma 2
    s, r = detail_kernel(1200)
    assert s == pytest.approx(8.0) and r == 20
    assert detail_kernel(1e6)[1] == MAX_RADIUS
    assert detail_kernel(None) == (2.0, 5)


def test_gaussian_blur_is_separable_clamp_to_edge():
    img = np.random.default_rng(3).uniform(size=(23, 31, 3)).astype(np.float32)
    w = gaussian_kernel(2.0, 5)
    full = np.concatenate([w[:0:-1], w])
    want = correlate1d(correlate1d(img, full, axis=1, mode="nearest"), full, axis=0, mode="nearest")
    assert np.abs(gaussian_blur(img, 2.0, 5) - want).max() < 1e-6
    ratio = gaussian_detail(np.zeros((5, 5)), 2.0, 5)
    assert np.all(ratio == 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["obama", "yale", "obama_shbmm"])
@pytest.mark.parametrize("detail", [True, False])
def test_reference_reproduces_relight(which, detail, request):
    d = request.getfixturevalue(which)
    maps = prepare(d)
    for L in (solver.lighting_from_direction([0.5, 0.3, 1.0], ambient=0.3), d.lighting,
              random_lighting(5, 3) * 0.5):
        want = solver.relight(d, L, detail=detail)
        got = reference.render(maps, L, mode=maps.mode, detail=detail)     # eq22 for mrf, ratio for shbmm
        if want.ndim == 2:
            assert np.all(got[..., 0] == got[..., 1]) and np.all(got[..., 1] == got[..., 2])
            got = got[..., 0]
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-5


# ------------------------------------------------------------------ GL against the reference
def test_shaders_load_by_name():
    for name in ("relight.vert", "relight_frame.frag", "blur.frag"):
        assert load_shader(name).startswith("#version 330 core")


@pytest.mark.slow
@pytest.mark.parametrize("shape", [(1, 1), (37, 53), (333, 517)])
@pytest.mark.parametrize("gray", [False, True])
@pytest.mark.parametrize("ratio_weight", [False, True])
def test_gl_matches_reference_random(renderer, shape, gray, ratio_weight):
    maps = random_maps(*shape, gray=gray, seed=shape[0], ratio_weight=ratio_weight)
    renderer.upload(maps)
    L = random_lighting(shape[1])
    for mode in MODE_NAMES:
        for detail in (True, False):
            for view in views.VIEWS:
                kw = dict(mode=mode, detail=detail, view=view, split=0.4)
                got = renderer.render(L, **kw)
                want = reference.render(maps, L, **kw)
                assert got.shape == want.shape == shape + (3,)
                assert np.isfinite(got).all()
                assert np.abs(got - want).max() <= TOL, kw


def test_gl_display_size_and_tiles(renderer):
    from relight_app.render.renderer import Renderer

    maps = random_maps(37, 53, seed=7)
    renderer.upload(maps)
    L = random_lighting(8)
    for kw in ({"exposure": 0.7, "gamma": 2.2}, {"exposure": -1.0}, {"size": (20, 31)}, {"size": (101, 7)},
               {"size": (1, 1)}, {"view": "split", "size": (64, 64), "split": 0.3}):
        for mode in MODE_NAMES:
            got = renderer.render(L, mode=mode, **kw)
            want = reference.render(maps, L, mode=mode, **kw)
            assert got.shape == want.shape
            assert np.abs(got - want).max() <= TOL, kw
    tiled = Renderer(renderer.ctx, max_tile=16)
    tiled.upload(maps)
    for mode in MODE_NAMES:
        for view in ("relit", "split"):
            a = tiled.render(L, mode=mode, view=view)
            b = renderer.render(L, mode=mode, view=view)
            assert np.array_equal(a, b)
    tiled.release()


@pytest.mark.slow
@pytest.mark.parametrize("which", ["obama", "yale"])
def test_gl_matches_reference_on_real_decomposition(renderer, which, request):
    d = request.getfixturevalue(which)
    maps = prepare(d)
    renderer.upload(maps)
    L = solver.lighting_from_direction([-0.6, 0.2, 0.8], color=(1.0, 0.9, 0.8), ambient=0.2)
    for mode in MODE_NAMES:
        for detail in (True, False):
            for view in ("relit", "split", "shading", "albedo"):
                kw = dict(mode=mode, detail=detail, view=view)
                got = renderer.render(L, **kw)
                want = reference.render(maps, L, **kw)
                assert np.abs(got - want).max() <= TOL, kw
    # the GL frame in the decomposition's mode is solver.decompose.relight
    want = solver.relight(d, L)
    got = renderer.render(L, mode=maps.mode)
    got = got[..., 0] if want.ndim == 2 else got
    assert np.abs(got - want).max() <= TOL


@pytest.mark.slow
@pytest.mark.parametrize("which", ["obama", "obama_shbmm"])
def test_ratio_weight_relights_by_the_shading_ratio_on_the_normals(renderer, which, request):
    """Pixels with ratio_weight 1 (parts without a statistical albedo: eyes, teeth) keep the photo's
    texture: relit / photo is the smooth shading ratio there, the photo's own lighting gives the photo
    back, and solver.relight = the numpy reference = GL."""
    d0 = request.getfixturevalue(which)
    lm = d0.landmarks
    H, W = d0.image.shape[:2]
    rows, cols = np.divmod(d0.face_index, W)
    (x0, y0), (x1, y1) = lm[36:48].min(0) - 3, lm[36:48].max(0) + 3         # the eyes' box
    eyes = (cols >= x0) & (cols <= x1) & (rows >= y0) & (rows <= y1)
    # the eyes' box (skin around the eyes too) added to the decomposition's own weight (1 on the model's
    # parts without a statistical albedo -- eyeballs, brows, lips, the inner mouth -- with a ramp into the
    # skin: relight's Eq. 22 has no albedo for them, so the weight is never taken off them)
    d = dataclasses.replace(d0, recovered=dataclasses.replace(
        d0.recovered, ratio_weight=np.maximum(d0.ratio_weight, eyes).astype(np.float32)))
    same = solver.relight(d, d.lighting)
    np.testing.assert_allclose(same.reshape(-1, 3)[d.face_index[eyes]],
                               d.image.reshape(-1, 3)[d.face_index[eyes]], atol=2e-6)
    L = solver.lighting_from_direction([-0.7, 0.2, 0.7], ambient=0.15)
    out = solver.relight(d, L)
    I = d.image.reshape(-1, 3)[d.face_index[eyes]]
    ratio = out.reshape(-1, 3)[d.face_index[eyes]] / np.maximum(I, 1e-3)
    n = d.normals.reshape(-1, 3)[d.face_index[eyes]]
    w, ew = LUMINANCE, float(normal_ratio_eps(d) @ LUMINANCE)     # one luminance ratio, tinted:
    E = lambda lt: np.maximum(solver.sh_basis(n) @ (lt @ w), 0.0)    # noqa: E731  (the luminance light's)
    tint = ratio_tint(mean_basis(d), d.target(L), d.raw_lighting)
    want = np.minimum(((E(d.target(L)) + ew) / (E(d.raw_lighting) + ew))[:, None] * tint, RATIO_MAX)
    bright = (I > 0.1).all(1) & (out.reshape(-1, 3)[d.face_index[eyes]] < 0.99).all(1)
    field = prepare(d).field                  # not where the edge-aware change beyond the face ramps in
    if field is not None:
        bright &= field.weight.ravel()[d.face_index[eyes]] == 0
    assert bright.sum() > 100
    m = d.mask.ravel()[d.face_index[eyes]][:, None]
    np.testing.assert_allclose((ratio[bright] - 1) / m[bright] + 1, want[bright], rtol=2e-3)
    # outside the eyes' box the decomposition relights as before (its own weight)
    np.testing.assert_array_equal(out.reshape(-1, 3)[d.face_index[~eyes]],
                                  solver.relight(d0, L).reshape(-1, 3)[d.face_index[~eyes]])
    maps = prepare(d)
    ref = reference.render(maps, L, mode=maps.mode)
    assert np.abs(ref - out).max() <= 1e-5
    renderer.upload(maps)
    assert np.abs(renderer.render(L, mode=maps.mode) - ref).max() <= TOL


def test_changing_only_lighting_does_not_reupload(renderer):
    maps = random_maps(64, 48, seed=11)
    renderer.upload(maps)
    count = renderer.upload_count
    frames = [renderer.render(random_lighting(s)) for s in range(5)]
    renderer.render(random_lighting(9), mode="eq22", view="split", exposure=0.3, gamma=1.8)
    assert renderer.upload_count == count
    assert not np.array_equal(frames[0], frames[1])
    renderer.upload(maps)
    assert renderer.upload_count > count


def test_degenerate_inputs_give_the_photo(renderer):
    maps = random_maps(40, 30, seed=12)
    H, W = maps.shape
    maps.normals[:10] = 0.0
    maps.normals[10:20] = np.nan
    maps.b[10:15] = np.nan
    maps.mask[20:30] = 0.0
    maps.albedo[:, :5] = np.nan
    renderer.upload(maps)
    L = random_lighting(13)
    for mode in MODE_NAMES:
        for detail in (True, False):
            for view in ("relit", "shading", "albedo", "normals"):
                kw = dict(mode=mode, detail=detail, view=view)
                for out in (renderer.render(L, **kw), reference.render(maps, L, **kw)):
                    assert np.isfinite(out).all()
                    assert np.array_equal(out[:30], maps.image[:30]), kw
                assert np.abs(renderer.render(L, **kw) - reference.render(maps, L, **kw)).max() <= TOL
    # no face at all: the photo, exactly
    maps.mask[:] = 0.0
    renderer.upload(maps)
    for mode in MODE_NAMES:
        assert np.array_equal(renderer.render(L, mode=mode), maps.image)
    assert np.array_equal(reference.render(maps, L), maps.image)


def _boxed_maps(seed=21):
    """Random maps whose face fills rows 6..22, columns 9..39, with a ratio weight of 0 on its left
    part, 1 on its right part and random values between (the three kinds of face blocks)."""
    maps = random_maps(41, 57, seed=seed, ratio_weight=True)
    keep = np.zeros(maps.mask.shape, bool)
    keep[6:23, 9:40] = True                      # the face's box: the relight program's only pixels
    maps.mask[~keep] = 0.0
    maps.ratio_weight[:, :20] = 0.0
    maps.ratio_weight[:, 28:] = 1.0
    return maps


@pytest.mark.slow
def test_gl_blocks_match_reference(renderer):
    """Each block of texels is drawn by the program its face pixels need (none outside the face, Eq. 22 /
    Eq. 16 alone, the normal ratio alone, both); the frame equals the reference in every view, output
    size, tiling and flip, exposure/gamma included, whichever blocks the output pixels fall in."""
    from relight_app.render.renderer import (MIXED, MODEL_ONLY, NO_FACE, RATIO_ONLY, Renderer,
                                             classify_blocks)

    maps = _boxed_maps()
    cls = classify_blocks(maps.mask, maps.ratio_weight, 4)
    assert cls.shape == (11, 15)
    assert (cls[:1] == NO_FACE).all() and (cls[6:] == NO_FACE).all() and (cls[:, 10:] == NO_FACE).all()
    assert cls[2, 3] == MODEL_ONLY and cls[2, 5] == MIXED and cls[2, 8] == RATIO_ONLY
    assert set(np.unique(cls)) == {NO_FACE, MODEL_ONLY, RATIO_ONLY, MIXED}
    L = random_lighting(22)
    small = Renderer(renderer.ctx, block=4)
    tiled = Renderer(renderer.ctx, max_tile=13, block=3)
    for r in (renderer, small, tiled):
        r.upload(maps)
    for kw in ({}, {"size": (23, 17)}, {"size": (130, 97)}, {"exposure": 0.5, "gamma": 2.0}):
        for mode in MODE_NAMES:
            for view in views.VIEWS:
                want = reference.render(maps, L, mode=mode, view=view, split=0.3, **kw)
                for r in (renderer, small, tiled):
                    got = r.render(L, mode=mode, view=view, split=0.3, **kw)
                    assert got.shape == want.shape
                    assert np.abs(got - want).max() <= TOL, (kw, mode, view, r.max_tile, r.block)
    small.release()
    tiled.release()


def test_gl_render_to_with_face_box(renderer):
    from relight_app.render.renderer import Renderer

    maps = _boxed_maps(seed=23)
    renderer = Renderer(renderer.ctx, block=4)
    renderer.upload(maps)
    L = random_lighting(24)
    ctx = renderer.ctx
    with ctx:
        tex = ctx.texture((90, 70), 4, dtype="f4")
        fbo = ctx.framebuffer([tex])
    try:
        for mode in MODE_NAMES:
            for view in ("relit", "split", "mask"):
                with ctx:
                    fbo.clear(0.25, 0.5, 0.75, 1.0)
                renderer.render_to(fbo, L, mode=mode, view=view, viewport=(7, 5, 61, 47))
                with ctx:
                    raw = np.frombuffer(fbo.read(components=3, dtype="f4"), np.float32).reshape(70, 90, 3)
                got = raw[5:52, 7:68][::-1]                  # framebuffer rows bottom first
                want = reference.render(maps, L, mode=mode, view=view, size=(61, 47))
                assert np.abs(got - want).max() <= TOL, (mode, view)
                outside = raw.copy()
                outside[5:52, 7:68] = 0.25
                assert np.allclose(outside[..., 0], 0.25)       # nothing drawn outside the viewport
    finally:
        with ctx:
            fbo.release()
            tex.release()


def test_render_image_picks_gl_or_numpy(monkeypatch, egl):
    from relight_app.render import renderer as rmod
    from solver.errors import RelightError

    maps = random_maps(30, 44, seed=31)
    L = random_lighting(32)
    want = reference.render(maps, L, mode="ratio", view="split")
    for choice in ("auto", "gl", "numpy"):
        got = rmod.render_image(maps, L, renderer=choice, mode="ratio", view="split")
        assert got.shape == want.shape and np.abs(got - want).max() <= TOL, choice
    assert np.array_equal(rmod.render_image(maps, L, renderer="numpy"), reference.render(maps, L))
    with pytest.raises(ValueError):
        rmod.render_image(maps, L, renderer="vulkan")
    # maps beyond the GL size limit: GL renders them in tiles (auto and gl alike); a resized view of
    # such maps is left to the numpy reference under auto, and refused clearly under gl
    r = rmod._thread_renderer()
    monkeypatch.setattr(r, "_fb_limit", 40)
    assert not r.fits(maps) and r.fits((40, 12))
    calls = []
    real = reference.render
    monkeypatch.setattr(reference, "render", lambda *a, **k: calls.append(1) or real(*a, **k))
    for choice in ("auto", "gl"):
        assert np.abs(rmod.render_image(maps, L, renderer=choice) - real(maps, L)).max() <= TOL
    assert not calls
    assert np.array_equal(rmod.render_image(maps, L, renderer="auto", size=(20, 30)),
                          real(maps, L, size=(20, 30)))
    assert calls
    with pytest.raises(RelightError, match="size limit"):
        rmod.render_image(maps, L, renderer="gl", size=(20, 30))
    # no GL context at all: auto is the reference, gl an error
    monkeypatch.setattr(rmod, "_thread_renderer", lambda: (_ for _ in ()).throw(RelightError("no GL")))
    assert np.array_equal(rmod.render_image(maps, L), real(maps, L))
    with pytest.raises(RelightError, match="no GL"):
        rmod.render_image(maps, L, renderer="gl")


@pytest.mark.parametrize("view", ["relit", "split", "albedo"])
def test_maps_beyond_the_gl_limit_are_rendered_in_tiles(monkeypatch, view, egl):
    """Maps larger than the GL size limit: overlapping tiles give the full-size result (here the limit is
    lowered to 96 px so that 150 x 230 maps need 2 x 3 tiles)."""
    from relight_app.render import renderer as R
    maps = random_maps(150, 230, seed=5)
    maps = dataclasses.replace(maps, face_width=60.0)      # a 5 px Gaussian radius
    L = random_lighting(6)
    r = R._thread_renderer()
    monkeypatch.setattr(r, "_fb_limit", 96)
    assert not r.fits(maps.shape)
    got = R.render_image(maps, L, renderer="gl", mode="eq22", detail=True, view=view, split=0.37)
    want = reference.render(maps, L, mode="eq22", detail=True, view=view, split=0.37)
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1 / 255


@pytest.mark.slow
def test_8000_px_wide_maps_within_the_gl_limit(egl):
    from relight_app.render.renderer import render_image
    maps = random_maps(40, 8000, seed=8)
    L = random_lighting(9)
    for mode in ("ratio", "eq22"):
        got = render_image(maps, L, renderer="gl", mode=mode, detail=True)
        assert np.abs(got - reference.render(maps, L, mode=mode, detail=True)).max() <= TOL
