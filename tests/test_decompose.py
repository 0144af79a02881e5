"""The public API: decompose / relight / delight / estimate_lighting (Algorithm 1, Eq. 13, 16)."""

import numpy as np
import pytest

import solver
from solver.decompose import NoFaceError, rotated_shb
from solver.errors import RelightError
from solver.fit import Pose, model_landmarks, model_vertices
from solver.raster import CanonicalSampler, grid_triangles, rasterize
from solver.sh import lighting_from_direction


@pytest.fixture(scope="module")
def model(shipped_model):
    return shipped_model


def render_exemplar(model, gamma, pose, lighting, shape=(420, 400), background=0.3):
    """A model exemplar (SH basis b_mean + B gamma) rendered under ``lighting`` (Eq. 10) into a photo."""
    H, W = shape
    xy, z = pose.project(model_vertices(model))
    r = rasterize(xy, z, grid_triangles(model.mask), shape, model.pixel_coords())
    bm, comps = rotated_shb(model, pose.rotation)
    fi = np.flatnonzero(r.coverage)
    b = CanonicalSampler(model, r.attributes.reshape(-1, 2)[fi].astype(float))(bm + np.tensordot(gamma, comps, 1))
    img = np.full((H * W, lighting.shape[1]), background, np.float32)
    img[fi] = b @ lighting
    return np.clip(img.reshape(H, W, -1), 0, 1), fi


@pytest.fixture(scope="module")
def synthetic(model):
    rng = np.random.default_rng(1)
    gamma = rng.normal(size=model.shb.std.size) * model.shb.std * 0.5
    pose = Pose(2.5, 4.0, 12.0, -3.0, (200.0, 215.0))
    L1 = lighting_from_direction([0.4, 0.3, 0.85], intensity=1.0, ambient=0.2)
    L2 = lighting_from_direction([-0.6, 0.1, 0.8], intensity=1.0, ambient=0.2)
    img, fi = render_exemplar(model, gamma, pose, L1)
    lm, _ = pose.project(model_landmarks(model))
    return dict(gamma=gamma, pose=pose, L1=L1, L2=L2, img=img, lm=lm, model=model)


def test_synthetic_round_trip_recovers_lighting_and_relights(synthetic):
    s = synthetic
    d = solver.decompose(s["img"], model=s["model"], landmarks=s["lm"], prior=0.0, method="shbmm")
    # the exact landmarks give back the pose
    assert d.pose.yaw == pytest.approx(12.0, abs=0.1) and d.pose.scale == pytest.approx(2.5, rel=1e-3)
    # Algorithm 1 recovers the lighting to 5% (the remaining gamma/lighting trade-off of Eq. 11)
    err = np.linalg.norm(d.raw_lighting - s["L1"]) / np.linalg.norm(s["L1"])
    assert err < 0.05, err
    assert d.converged and d.shbmm.result.history[-1] < 0.005 and d.mrf is None
    # relighting to a second lighting matches that lighting's rendering (mean error < 2%)
    ref, _ = render_exemplar(s["model"], s["gamma"], s["pose"], s["L2"])
    out = solver.relight(d, s["L2"])
    inner = d.mask > 0.99
    assert np.abs(out[inner] - ref[inner]).mean() < 0.02
    # and without detail (the SHBMM rendering of Eq. 10) as well
    out_nd = solver.relight(d, s["L2"], detail=False)
    assert np.abs(out_nd[inner] - ref[inner]).mean() < 0.02


@pytest.fixture(scope="module")
def portrait(obama_photo):
    return solver.decompose(obama_photo, method="shbmm")


def test_decomposition_contract_color(portrait):
    d = portrait
    H, W = d.image.shape[:2]
    assert d.image.shape == (H, W, 3) and d.image.dtype == np.float32
    assert d.albedo.shape == (H, W, 3) and d.normals.shape == (H, W, 3)
    assert d.mask.shape == (H, W) and 0 <= d.mask.min() and d.mask.max() <= 1
    assert d.lighting.shape == (9, 3) and d.landmarks.shape == (68, 2)
    assert d.pose_fit.alpha.shape == (27,) and d.shbmm.result.gamma.shape == (27,)
    assert d.shbmm.fit_pixels <= 8000 and d.shb.shape == (d.face_index.size, 9)
    assert d.method == "shbmm"
    assert {"landmarks", "pose", "rasterize", "shbmm", "composite"} <= set(d.timings)
    n = d.normals[d.coverage]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    assert np.median(n[:, 2]) > 0.5                   # the face looks at the camera
    # the face is where the landmarks are
    cy, cx = np.argwhere(d.coverage).mean(0)
    assert np.linalg.norm([cx, cy] - d.landmarks[27:36].mean(0)) < 0.2 * np.ptp(d.landmarks[:, 0])


def test_relight_shapes_identity_and_outside(portrait):
    d = portrait
    same = solver.relight(d, d.lighting)
    assert same.shape == d.image.shape and same.dtype == np.float32
    np.testing.assert_allclose(same, d.image, atol=1e-5)            # its own lighting: the photo back
    L = lighting_from_direction([-0.8, 0.2, 0.6], intensity=1.0)
    for light in (L, L[:, 0], L[:, :1]):
        out = solver.relight(d, light)
        assert out.shape == d.image.shape
        outside = d.mask == 0
        np.testing.assert_array_equal(out[outside], d.image[outside])
        assert np.abs(out[d.mask > 0.99] - d.image[d.mask > 0.99]).mean() > 0.01
    # a light from the picture's left brightens the left half of the face more than the right
    out = solver.relight(d, L)
    cols = np.nonzero(d.mask > 0.99)[1]
    mid = np.median(cols)
    gain = out.mean(-1) - d.image.mean(-1)
    inner = d.mask > 0.99
    assert gain[inner & (np.arange(d.image.shape[1])[None, :] < mid)].mean() > \
        gain[inner & (np.arange(d.image.shape[1])[None, :] > mid)].mean()
    with pytest.raises(RelightError):
        solver.relight(d, np.zeros((8, 3)))


def test_delight_and_estimate(portrait, data_dir):
    dl = solver.delight(portrait)
    assert dl.shape == portrait.image.shape
    outside = portrait.mask == 0
    np.testing.assert_array_equal(dl[outside], portrait.image[outside])
    inner = portrait.mask > 0.99
    assert np.abs(dl[inner] - portrait.image[inner]).mean() > 0.01         # the face did change
    # the lighting estimated from two photos of one subject lit from opposite sides (Yale B azimuth
    # +-50 degrees) points to opposite sides: h4 is the x (left-right) band-1 coefficient
    crops = data_dir / "CroppedYale" / "yaleB11"
    La = solver.estimate_lighting(crops / "yaleB11_P00A+050E+00.pgm", method="shbmm")
    Lb = solver.estimate_lighting(crops / "yaleB11_P00A-050E+00.pgm", method="shbmm")
    assert La.shape == Lb.shape == (9, 1)
    assert La[3, 0] * Lb[3, 0] < 0 and min(abs(La[3, 0]), abs(Lb[3, 0])) > 0.05 * max(La[0, 0], Lb[0, 0])


def test_gray_crop_uint8_uint16_and_color_lighting(data_dir):
    from solver.io import read_image
    path = data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+000E+00.pgm"
    img, _ = read_image(path)
    d8 = solver.decompose((img * 255).round().astype(np.uint8), method="shbmm")
    d16 = solver.decompose((img * 65535).round().astype(np.uint16), method="shbmm")
    assert d8.lighting.shape == (9, 1) and d8.image.shape == (192, 168)
    np.testing.assert_allclose(d8.lighting, d16.lighting, rtol=0.02, atol=1e-3)
    L = lighting_from_direction([0.5, 0.2, 0.8], color=(1.0, 0.5, 0.2))
    out = solver.relight(d8, L)
    from solver.relighting import LUMINANCE
    lum = L @ LUMINANCE
    np.testing.assert_allclose(out, solver.relight(d8, lum), atol=1e-6)
    assert out.shape == (192, 168)


def test_side_lit_tight_crop(data_dir):
    d = solver.decompose(data_dir / "CroppedYale" / "yaleB20" / "yaleB20_P00A-050E+00.pgm")
    assert d.coverage.mean() > 0.3


def test_rgba_keeps_alpha(portrait):
    rgba = np.dstack([portrait.image, np.linspace(0, 1, portrait.image.size // 3).reshape(
        portrait.image.shape[:2]).astype(np.float32)])
    d = solver.decompose(rgba, landmarks=portrait.landmarks, method="shbmm")
    out = solver.relight(d, lighting_from_direction([0, 0, 1]))
    assert out.shape == rgba.shape
    np.testing.assert_array_equal(out[..., 3], rgba[..., 3])


def test_refusals(portrait):
    with pytest.raises(NoFaceError):
        solver.decompose(np.full((300, 300, 3), 0.5, np.float32))
    with pytest.raises(RelightError, match="mrf, shbmm"):
        solver.decompose(portrait.image, method="mrf2")
    with pytest.raises(RelightError, match="68"):
        solver.decompose(portrait.image, landmarks=np.zeros((5, 2)))


def test_progress_reports_stages_in_order_and_cancel_stops(synthetic):
    from solver.decompose import STAGES

    s = synthetic
    seen = []
    solver.decompose(s["img"], model=s["model"], landmarks=s["lm"],
                     progress=lambda stage, frac: seen.append((stage, frac)))
    stages = [st for i, (st, _) in enumerate(seen) if i == 0 or seen[i - 1][0] != st]
    assert stages == [st for st in STAGES if st in stages] and "shbmm" in stages and "mrf" in stages
    fracs = [f for _, f in seen]
    assert fracs == sorted(fracs) and 0.0 <= fracs[0] and fracs[-1] < 1.0

    def cancel(stage, frac):
        if stage == "shbmm":
            raise solver.Cancelled()
    with pytest.raises(solver.Cancelled):
        solver.decompose(s["img"], model=s["model"], landmarks=s["lm"], progress=cancel)
