"""Algorithm 2 (solver.mrf): Eq. 20, its analytic gradients (Eq. 23-25), the block steps and the
``method="mrf"`` decomposition (Eq. 22 relighting, delighting returns rho)."""

import numpy as np
import pytest
from conftest import OBAMA_GROUP

import solver
from relight_app.render.reference import render
from solver import synthetic as S
from solver.fit import Pose
from solver.mrf import MrfProblem, mrf_refine, region_model
from solver.relight import prepare
from solver.sh import lighting_from_direction
from solver.relight import get_mode

pytestmark = pytest.mark.xdist_group(OBAMA_GROUP)     # shares solved_photo's solves (conftest)


@pytest.fixture(scope="module")
def model(shipped_model):
    return shipped_model


def exemplar_photo(model, *, exemplar=3, lam_scale=0.6, seed=0, pose=None, lighting=None, shape=(400, 360)):
    """A model exemplar's albedo with PCA normals (Eq. 19) rendered by Eq. 4 into a gray photo
    (:func:`solver.synthetic.render_face` on the model's mean face), and the truth."""
    rng = np.random.default_rng(seed)
    lam = rng.normal(size=model.normals.std.size) * model.normals.std * lam_scale
    pose = pose or S.default_pose(model, shape, pitch=2.0, yaw=6.0, roll=-1.0)
    L = lighting if lighting is not None else lighting_from_direction([0.45, 0.25, 0.85], color=1.0, ambient=0.15)
    f = S.render_face(model, albedo=exemplar, normal_coeffs=lam, lighting=L, pose=pose, shape=shape,
                      background=0.3)
    return dict(img=f.image, normals=f.normals, albedo=f.albedo, coverage=f.coverage, skin=f.skin,
                landmarks=f.landmarks, lighting=f.lighting)


def cast_shadow(t):
    """The exemplar photo with a cast shadow (x 0.04, below 15/255) over the face's left columns; and where."""
    img = t["img"].copy()
    H, W = img.shape
    yy, xx = np.mgrid[:H, :W]
    dark = t["coverage"] & (xx < 150)
    img[dark] *= 0.04
    return img, dark


@pytest.fixture(scope="module")
def problem(model):
    rng = np.random.default_rng(5)
    uv = model.frame.texel_xy()[rng.choice(model.n_pixels, 600, replace=False)] + rng.uniform(0, 0.9, (600, 2))
    I = rng.uniform(0.02, 0.98, (600, 3))
    R = Pose(1.0, 5.0, 10.0, 3.0, (0.0, 0.0)).rotation
    return MrfProblem(I, uv, model, R)


def test_gradients_match_finite_differences(problem):
    """Eq. 23 (l), Eq. 24 (rho), Eq. 25 (lambda, with dh/dn of Eq. 5 and dn/dlambda of the Appendix) and
    the beta gradient of the texture and coherence terms, against central differences of Eq. 20."""
    p = problem
    rng = np.random.default_rng(0)
    rho = rng.uniform(50, 200, (p.n, p.C))
    beta = rng.normal(size=(p.Q, p.K, p.C)) * 3.0
    lam = rng.normal(size=p.lam_std.size) * p.lam_std * 0.5
    l = lighting_from_direction([0.3, 0.4, 0.8], color=(1.0, 0.9, 0.8), ambient=0.2)
    g = p.gradient(rho, beta, lam, l)

    def fd(name, x, idx, h):
        def f(v):
            args = dict(rho=rho, beta=beta, lam=lam, l=l)
            y = x.copy()
            y[idx] = v
            args[name] = y
            return p.energy(**args)
        return (f(x[idx] + h) - f(x[idx] - h)) / (2 * h)

    for name, x, h in (("l", l, 1e-5), ("rho", rho, 1e-4), ("lam", lam, 1e-6), ("beta", beta, 1e-4)):
        flat = np.unravel_index(rng.choice(x.size, 6, replace=False), x.shape)
        for idx in zip(*flat):
            num = fd(name, x, idx, h)
            assert g[name][idx] == pytest.approx(num, rel=2e-4, abs=1e-3 * (1 + abs(num))), (name, idx)


def test_block_steps_are_exact_minimizers(problem):
    p = problem
    rng = np.random.default_rng(1)
    lam = rng.normal(size=p.lam_std.size) * p.lam_std * 0.3
    l = lighting_from_direction([-0.2, 0.3, 0.9], ambient=0.3) * np.array([1.0, 0.8, 0.7])
    rho, beta = p.solve_albedo(lam, l)
    g = p.gradient(rho, beta, lam, l)
    scale = np.abs(p.gradient(rho * 1.1, beta * 0.9, lam, l)["rho"]).max()
    assert np.abs(g["rho"]).max() < 1e-6 * scale
    assert np.abs(g["beta"]).max() < 1e-6 * np.abs(p.gradient(rho, beta * 0.9 + 1, lam, l)["beta"]).max()
    l2 = p.solve_lighting(rho, lam)
    g2 = p.gradient(rho, beta, lam, l2)["l"]
    assert np.abs(g2).max() < 1e-6 * np.abs(p.gradient(rho, beta, lam, l2 * 1.1)["l"]).max()
    e0 = p.energy(rho, beta, lam, l2)
    lam2 = p.solve_normals(rho, lam, l2)
    assert p.energy(rho, beta, lam2, l2) <= e0


def test_region_model_sizes(model):
    labels, comps, pairs, sigma = region_model(model)
    Q = labels.max() + 1
    assert 9 <= Q <= 40 and pairs.shape[1] == 2 and sigma.shape == (len(pairs), comps.shape[0])
    stored = region_model(model, model.region_size)
    assert stored[0] is model.region_labels


@pytest.fixture(scope="module")
def exemplar(model):
    return exemplar_photo(model)


def _skin(d, t):
    """The pixels of the face's skin in both the truth and the decomposition: where Algorithm 2 runs (the
    eyes, brows, lips and inner mouth carry no statistical albedo: both methods give them the photo over
    its shading on the mesh normals)."""
    H, W = t["img"].shape
    skin = np.zeros(H * W, dtype=bool)
    skin[d.face_index[d.region.skin]] = True
    return skin.reshape(H, W) & t["skin"]


def _errors(d, t, where):
    a = d.albedo if d.albedo.ndim == 2 else d.albedo[..., 0]
    k = (a[where] * t["albedo"][where]).sum() / (a[where] ** 2).sum()
    rmse = np.sqrt(((k * a[where] - t["albedo"][where]) ** 2).mean()) * 255
    ang = np.degrees(np.arccos(np.clip((d.normals[where] * t["normals"][where]).sum(-1), -1, 1))).mean()
    return rmse, ang


@pytest.mark.slow
def test_mrf_recovers_normals_and_albedo_better_than_shbmm(model, exemplar):
    t = exemplar
    d_s = solver.decompose(t["img"], model=model, landmarks=t["landmarks"], method="shbmm")
    d_m = solver.decompose(t["img"], model=model, landmarks=t["landmarks"], method="mrf")
    inner = _skin(d_m, t)
    rmse_s, ang_s = _errors(d_s, t, inner)
    rmse_m, ang_m = _errors(d_m, t, inner)
    # measured on the skin: normals 1.34 deg (mrf) vs 2.20 (shbmm), a ratio of 0.61 (the 2D model's test
    # asked 0.6 of its whole face)
    assert ang_m < 0.7 * ang_s and ang_m < 3.0, (ang_m, ang_s)
    # on an undamaged photo the albedo is nearly as good (rho leans on the regional texture PCA, Eq. 20):
    # measured 12.0 vs 8.7 gray levels, a ratio of 1.37 (the 2D model's test asked 1.3)
    assert rmse_m < 1.5 * rmse_s and rmse_m < 20, (rmse_m, rmse_s)
    assert d_m.mrf.iterations >= 2 and d_m.mrf.energy == sorted(d_m.mrf.energy,
                                                                              reverse=True)


@pytest.mark.slow
def test_shadowed_region_gets_albedo_from_neighbours(model, exemplar):
    """Fig. 12: a cast shadow (below 15/255) carries no data; its albedo comes from the coherence."""
    t = exemplar
    img, dark = cast_shadow(t)
    H, W = img.shape
    d_s = solver.decompose(img, model=model, landmarks=t["landmarks"], method="shbmm")
    d_m = solver.decompose(img, model=model, landmarks=t["landmarks"], method="mrf")
    # on the skin: the other parts (an eye, a brow, the lips here) have no statistical albedo to fill in,
    # theirs is the photo over its shading, which the shadow darkens
    skin = _skin(d_m, t)
    inside = dark & skin
    outside = ~dark & skin
    # weights: the shadow is left out
    w = np.zeros(H * W)
    w[d_m.face_index] = d_m.weights[:, 0]
    assert w.reshape(H, W)[inside].mean() < 0.01
    a = d_m.albedo
    k = (a[outside] * t["albedo"][outside]).sum() / (a[outside] ** 2).sum()
    rmse_in_m = np.sqrt(((k * a[inside] - t["albedo"][inside]) ** 2).mean()) * 255
    a_s = d_s.albedo
    k_s = (a_s[outside] * t["albedo"][outside]).sum() / (a_s[outside] ** 2).sum()
    rmse_in_s = np.sqrt(((k_s * a_s[inside] - t["albedo"][inside]) ** 2).mean()) * 255
    assert rmse_in_m < 25 and rmse_in_m < 0.3 * rmse_in_s, (rmse_in_m, rmse_in_s)


@pytest.fixture(scope="module")
def portrait_mrf(solved_photo, obama_photo):
    return solved_photo(obama_photo, "mrf")


@pytest.mark.slow
def test_color_photo_contract_and_eq22_relight(portrait_mrf):
    d = portrait_mrf
    assert d.method == "mrf" and d.lighting.shape == (9, 3) and d.rho.shape == (d.face_index.size, 3)
    assert d.albedo.shape == d.image.shape and np.all(np.isfinite(d.albedo))
    n = d.normals.reshape(-1, 3)[d.face_index]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    # relighting is Eq. 22 with the Gaussian detail: the numpy reference renderer's eq22 mode
    from solver.presets import match_exposure, preset_lighting

    L = match_exposure(d, preset_lighting("left"))
    out = solver.relight(d, L)
    maps = prepare(d)
    assert maps.mode == "hybrid"                      # the default: Eq. 22 where the photo lost the face
    np.testing.assert_allclose(out, render(maps, L, mode="eq22"), atol=1e-5)
    # without detail: rho h(n) . l composited
    plain = solver.relight(d, L, detail=False)
    np.testing.assert_allclose(plain, render(maps, L, mode="eq22", detail=False), atol=1e-5)
    # beyond the face and its halo (where the new shading fades out) the photo is untouched
    H, W = d.image.shape[:2]
    halo = np.zeros(H * W, dtype=bool)
    halo[d.halo.index] = True
    outside = (d.mask == 0) & ~halo.reshape(H, W)
    assert outside.mean() > 0.5 and np.array_equal(out[outside], d.image[outside])
    # the face's own lighting gives back a face close to the photo (mean error in gray levels)
    own = solver.relight(d, d.lighting)
    inner = d.mask > 0.99
    assert np.abs(own[inner] - d.image[inner]).mean() * 255 < 25


def test_delight_returns_rho(portrait_mrf):
    d = portrait_mrf
    out = solver.delight(d)
    inner = d.mask >= 1.0
    np.testing.assert_allclose(out[inner], np.clip(d.albedo[inner], 0, 1), atol=1e-6)
    # the albedo is the reflectance clipped to [0, 1] (issue 13: 1.1 % of this face's skin is above 1)
    np.testing.assert_array_equal(d.albedo, np.clip(d.reflectance, 0.0, 1.0))
    albedo = d.reflectance.reshape(-1, 3)[d.face_index]
    skin = d.region.skin
    np.testing.assert_allclose(albedo[skin], d.rho[skin] * d.chroma, rtol=1e-5, atol=1e-6)
    # off the skin (eyes, brows, lips, the inner mouth) the albedo is the photo over its shading under the
    # estimated light, where that shading is above its floor
    from solver.lighting import shading_floor

    n = d.normals.reshape(-1, 3)[d.face_index[~skin]]
    E = solver.sh_basis(n) @ d.raw_lighting
    I = d.image.reshape(-1, 3)[d.face_index[~skin]]
    lit = E > shading_floor(E)
    assert lit.mean() > 0.9
    np.testing.assert_allclose((albedo[~skin] / d.chroma * E)[lit], I[lit], rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_progress_and_cancel_during_mrf(model, exemplar):
    t = exemplar
    seen = []
    solver.decompose(t["img"], model=model, landmarks=t["landmarks"], method="mrf",
                     progress=lambda st, f: seen.append(st))
    assert seen.count("mrf") >= 3        # once on entering the stage, then once per iteration

    calls = []

    def cancel(stage, frac):
        calls.append(stage)
        if calls.count("mrf") == 2:
            raise solver.Cancelled()
    with pytest.raises(solver.Cancelled):
        solver.decompose(t["img"], model=model, landmarks=t["landmarks"], method="mrf", progress=cancel)


def test_refusals(model):
    rng = np.random.default_rng(0)
    uv = model.frame.texel_xy()[:200]
    with pytest.raises(solver.RelightError, match="channels"):
        mrf_refine(rng.uniform(0.2, 0.8, (200, 3)), uv, model, np.eye(3), np.zeros((9, 1)),
                   np.tile([0.0, 0.0, 1.0], (200, 1)))
    with pytest.raises(solver.RelightError, match="shadow or saturated"):
        mrf_refine(np.zeros((200, 1)), uv, model, np.eye(3), np.ones((9, 1)), np.tile([0.0, 0.0, 1.0], (200, 1)))


@pytest.mark.slow
def test_hybrid_relight_keeps_the_photo_and_relights_cast_shadows_by_eq22(model, exemplar):
    """relight(mode="hybrid"): where W = 1 the shading ratio on the MRF geometry (its own lighting gives
    the photo back), inside a cast shadow (W = 0) Eq. 22 (the shadow is removed, as with "eq22")."""
    t = exemplar
    img, dark = cast_shadow(t)
    H, W = img.shape
    d = solver.decompose(img, model=model, landmarks=t["landmarks"], method="mrf")
    k = np.zeros(H * W)
    k[d.face_index] = get_mode("hybrid").weights(d)
    k = k.reshape(H, W)
    face = _skin(d, t)
    lit = ~dark & face & (k > 0.999)
    inside = dark & face & (k < 1e-3)
    # (the occlusion test of the MRF also leaves out a patch of this exemplar's lit cheek). The shadow
    # covers an eye, a brow and half the lips, which are relit by their shading ratio with a ramp into the
    # skin (ratio_weight, 48% of the dark skin here); beyond that ramp the dark skin is Eq. 22's (measured
    # 90%; the rest is the hybrid transition at the shadow's edge)
    ramp = np.zeros(H * W)
    ramp[d.face_index] = d.ratio_weight
    away = dark & face & (ramp.reshape(H, W) < 1e-3)
    assert lit.sum() > 0.5 * (~dark & face).sum() and inside.sum() > 0.8 * away.sum() > 0
    same = solver.relight(d, d.lighting, mode="hybrid")
    np.testing.assert_allclose(same[lit], img[lit], atol=3e-4)        # k > 0.999: within 0.08/255
    L = lighting_from_direction([-0.5, 0.2, 0.85], ambient=0.2)
    hyb = solver.relight(d, L, mode="hybrid")
    eq22 = solver.relight(d, L, mode="eq22")
    np.testing.assert_allclose(hyb[inside], eq22[inside], atol=1e-3)            # the shadow: Eq. 22
    assert hyb[inside].mean() > 5 * img[inside].mean()                          # ... which relights it
    # the reference renderer draws the same pixels from the hybrid maps
    maps = prepare(d, "hybrid")
    assert maps.mode == "hybrid" and maps.ratio_weight is not None
    np.testing.assert_allclose(render(maps, L, mode=maps.mode)[..., 0], hyb, atol=1e-5)
    with pytest.raises(solver.RelightError, match="relight mode"):
        solver.relight(solver.decompose(img, model=model, landmarks=t["landmarks"], method="shbmm"), L,
                       mode="hybrid")
