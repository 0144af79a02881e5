"""The public API on the face model: decompose / relight / delight / estimate_lighting (Algorithm 1, Eq. 13,
16, 22).

Synthetic renders of the model with known identity, expression, pose and lighting (:func:`render`): the
round trip of Algorithm 1; the relit region covers the whole rendered face; the non-skin parts (eyes,
eyebrows, lips, the inner mouth and teeth) are relit by their shading ratio and an open mouth's teeth are
what the z-buffer shows; the new shading fades out beyond the face (the halo); the fitted ICT face is
exported with its UV albedo. Real photos: the contract on a colour portrait, relight and delight leave the
rest of the photo alone, gray crops of 8 and 16 bits, RGBA, refusals, progress and cancelling.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import OBAMA_GROUP

import solver
from solver.decompose import NoFaceError, rotated_shb
from solver.errors import RelightError
from solver.fit import Pose, rendered_landmarks
from solver.model.ict import PART_NAMES
from solver.raster import CanonicalSampler, rasterize
from solver.relight import prepare
from solver.relight.shading_ratio import RATIO_MAX
from solver.sh import lighting_from_direction
from solver.relight.shading_ratio import normal_ratio_eps

pytestmark = [pytest.mark.slow,        # whole solves of real photos: not in `make test-fast`
              pytest.mark.xdist_group(OBAMA_GROUP)]    # shares solved_photo's solves (conftest)

SHAPE = (420, 380)


@pytest.fixture(scope="module")
def model(shipped_model):
    return shipped_model


def render(model, *, yaw=0.0, jaw=0.0, lighting=None, seed=3, identity=None, gamma=None):
    """A face of the model rendered by Eq. 10 (``I = b . l``) on a gray background: the SH basis of the
    texels (the model's mean, or ``b_mean + B gamma``) on the ICT geometry of ``identity`` (default: a
    random one, N(0, 0.5) on 20 modes, from ``seed``) with ``jawOpen = jaw``; the non-face parts (teeth,
    eyes, inner mouth) take a flat albedo of 0.6 under the same light on their mesh normals. Returns the
    image, the landmarks a detector would mark, the face-part coverage, the part of every pixel and the
    pose."""
    from solver.model.uv import vertex_normals

    rng = np.random.default_rng(seed)
    mesh, rm = model.ict_mesh(), model.render_mesh()
    identity = rng.normal(size=20) * 0.5 if identity is None else np.asarray(identity, dtype=np.float64)
    expression = np.zeros(len(mesh.expression_names))
    expression[mesh.expression_names.index("jawOpen")] = jaw
    pose = Pose(15.0, 4.0, yaw, -2.0, (SHAPE[1] / 2, SHAPE[0] / 2 + 10))
    V = mesh.vertices(identity, expression)
    xy, depth = pose.project(V)
    nrm = vertex_normals(V, mesh.triangles) @ pose.rotation.T
    keep = np.flatnonzero(rm.part != PART_NAMES.index("head_neck"))
    r = rasterize(xy[rm.vertex], depth[rm.vertex], rm.triangles[keep], SHAPE,
                  np.concatenate([rm.texel, nrm[rm.vertex]], axis=1))
    L = lighting_from_direction([0.4, 0.3, 0.85], intensity=0.8, ambient=0.25) if lighting is None else lighting
    H, W = SHAPE
    img = np.full(H * W, 0.35)
    part = np.full(H * W, -1)
    cov = r.coverage.ravel()
    part[cov] = rm.part[keep[r.triangle.ravel()[cov]]]
    a = r.attributes.reshape(H * W, -1)
    face = np.flatnonzero(part == PART_NAMES.index("face"))
    b_mean, comps = rotated_shb(model, pose.rotation)
    b = b_mean if gamma is None else b_mean + np.tensordot(gamma, comps, axes=1)
    img[face] = CanonicalSampler(model, a[face, :2].astype(np.float64))(b) @ L[:, 0]
    other = np.flatnonzero(cov & (part != PART_NAMES.index("face")))
    n = a[other, 2:5] / np.linalg.norm(a[other, 2:5], axis=1, keepdims=True)
    img[other] = 0.6 * (solver.sh_basis(n) @ L[:, 0])
    lm = rendered_landmarks(mesh, pose, identity, expression)
    return (np.clip(img, 0, 1).reshape(H, W).astype(np.float32), lm,
            (part == PART_NAMES.index("face")).reshape(H, W), part.reshape(H, W), pose)


@pytest.fixture(scope="module")
def open_mouth(model):
    return render(model, jaw=0.7)


# --------------------------------------------------------------------------------------------------------------
# synthetic renders of the model

def test_synthetic_round_trip_recovers_lighting_and_relights(model):
    """A model exemplar (SH basis ``b_mean + B gamma``) of the mean identity, turned 12 degrees: the exact
    landmarks give back the pose, Algorithm 1 the lighting, and relighting matches the render under
    another light."""
    gamma = np.random.default_rng(1).normal(size=model.shb.std.size) * model.shb.std * 0.5
    L1 = lighting_from_direction([0.4, 0.3, 0.85], intensity=1.0, ambient=0.2)
    L2 = lighting_from_direction([-0.6, 0.1, 0.8], intensity=1.0, ambient=0.2)
    img, lm, face, _, pose = render(model, yaw=12.0, lighting=L1, identity=np.zeros(0), gamma=gamma)
    ref, *_ = render(model, yaw=12.0, lighting=L2, identity=np.zeros(0), gamma=gamma)
    d = solver.decompose(img, model=model, landmarks=lm, prior=0.0, method="shbmm")
    # the exact landmarks give back the pose (measured: yaw 11.97, scale 14.991)
    assert d.pose.yaw == pytest.approx(12.0, abs=0.1) and d.pose.scale == pytest.approx(15.0, rel=1e-3)
    # Algorithm 1 recovers the lighting to 5% (measured 2.7%; the remaining gamma/lighting trade-off of
    # Eq. 11). Its residual is that of the truth itself (0.0059 RMS: the texels are sampled through the
    # fitted mesh, 0.07 px from the true one), so 0.01 (the 2D model's test asked 0.005)
    err = np.linalg.norm(d.raw_lighting - L1) / np.linalg.norm(L1)
    assert err < 0.05, err
    assert d.converged and d.shbmm.result.history[-1] < 0.01 and d.mrf is None
    # relighting to the second lighting matches that lighting's rendering: the SHBMM rendering (Eq. 10)
    # to a mean error of 2% (measured 1.1%); the ratio image (Eq. 16) carries the photo's residual
    # against the fit, scaled by the change of light (up to 3x on the picture's left), so 3% (measured
    # 2.1%; the 2D model's test asked 2% of both)
    inner = (d.mask > 0.99) & face
    assert inner.sum() > 0.98 * face.sum()
    out_nd = solver.relight(d, L2, detail=False)
    assert np.abs(out_nd[inner] - ref[inner]).mean() < 0.02
    out = solver.relight(d, L2)
    assert np.abs(out[inner] - ref[inner]).mean() < 0.03
    assert np.abs(img[inner] - ref[inner]).mean() > 0.3                 # a large change of light


@pytest.mark.parametrize("method", ["mrf", "shbmm"])
def test_relit_region_covers_the_whole_rendered_face(model, open_mouth, method):
    img, lm, face, part, pose = open_mouth
    d = solver.decompose(img, model=model, landmarks=lm, method=method)
    assert abs(d.pose.yaw - pose.yaw) < 3.0
    coverage = float((d.mask[face] > 0.5).mean())
    assert coverage >= 0.97, coverage
    # the region stops at the face: little of it lies on the background
    spill = float(((d.mask > 0.5) & (part < 0)).sum() / max((d.mask > 0.5).sum(), 1))
    assert spill < 0.03, spill


def test_open_mouth_and_eyes_are_relit_by_their_shading_ratio(model, open_mouth):
    img, lm, face, part, _ = open_mouth
    d = solver.decompose(img, model=model, landmarks=lm, method="mrf")
    H, W = img.shape
    rows, cols = np.divmod(d.face_index, W)
    p = part[rows, cols]
    teeth = np.isin(p, [PART_NAMES.index(n) for n in ("teeth", "gums_tongue", "mouth_socket")])
    eyes = np.isin(p, [PART_NAMES.index("eyeball_left"), PART_NAMES.index("eyeball_right")])
    assert teeth.sum() > 300 and eyes.sum() > 300             # the open mouth shows its inside
    assert np.all(d.ratio_weight[teeth | eyes] == 1.0)
    assert not d.region.skin[teeth | eyes].any()
    assert d.weights[teeth | eyes].max() == 0                 # no data term for the MRF there
    # their own texture, newly shaded: relit / photo is the shading ratio on the (smoothed) mesh normals
    L = lighting_from_direction([-0.7, 0.1, 0.7], intensity=0.9, ambient=0.2)
    out = solver.relight(d, L)
    sel = (teeth | eyes) & (d.mask.ravel()[d.face_index] > 0.99) & (img.ravel()[d.face_index] > 0.05)
    field = prepare(d).field                  # not where the edge-aware change beyond the face ramps in
    sel &= field is None or (field.weight.ravel()[d.face_index] == 0)
    assert sel.sum() > 300
    n = d.normals.reshape(-1, 3)[d.face_index[sel]]
    E = lambda l: np.maximum(solver.sh_basis(n) @ l, 0.0)                          # noqa: E731
    eps = normal_ratio_eps(d)
    want = img.ravel()[d.face_index[sel]] * np.minimum((E(d.target(L))[:, 0] + eps) / (E(d.raw_lighting)[:, 0] + eps),
                                                       RATIO_MAX)
    np.testing.assert_allclose(out.ravel()[d.face_index[sel]], np.clip(want, 0, 1), atol=2e-5)
    # under its own lighting the photo comes back there
    same = solver.relight(d, d.lighting)
    np.testing.assert_allclose(same.ravel()[d.face_index[sel]], img.ravel()[d.face_index[sel]], atol=2e-5)


def test_turned_head(model):
    img, lm, face, part, pose = render(model, yaw=25.0, seed=5)
    ref = solver.decompose(img, model=model, landmarks=lm, method="shbmm")
    assert abs(ref.pose.yaw - 25.0) < 3.0
    assert float((ref.mask[face] > 0.5).mean()) >= 0.95


def test_save_maps_writes_the_fitted_ict_face_with_its_uv_albedo(model, open_mouth, tmp_path):
    import trimesh
    from PIL import Image

    from relight_app.maps import UV_TEXTURE_SIZE, save_maps

    img, lm, face, part, _ = open_mouth
    d = solver.decompose(img, model=model, landmarks=lm, method="shbmm")
    save_maps(d, model, tmp_path, image_name="synthetic")
    mesh = trimesh.load(tmp_path / "face.obj", process=False)
    tri = model.triangle_part == PART_NAMES.index("face")
    assert len(mesh.faces) == int(tri.sum())                       # the ICT face part
    uv = mesh.visual.uv
    assert uv.shape == (len(mesh.vertices), 2) and 0 <= uv.min() and uv.max() <= 1
    # image-aligned: the mesh viewed from +z lies over the face in the photo
    x, y = mesh.vertices[:, 0], -mesh.vertices[:, 1]
    assert np.median(x) == pytest.approx(np.median(np.nonzero(face)[1]), abs=10)
    assert np.median(y) == pytest.approx(np.median(np.nonzero(face)[0]), abs=15)
    tex = np.asarray(Image.open(tmp_path / "face_albedo.png"))
    assert tex.shape[:2] == (UV_TEXTURE_SIZE, UV_TEXTURE_SIZE)
    # the albedo lands where the face's UVs are: the texels of the cheeks and nose are filled
    filled = tex > 0
    lm_uv = model.landmark_texels / model.resolution                 # texel (x, y) -> [0, 1], rows down
    for k in (30, 33, 2, 14):                                        # nose tip, under the nose, cheeks
        c, r = (lm_uv[k] * UV_TEXTURE_SIZE).astype(int)
        assert filled[r - 3:r + 4, c - 3:c + 4].mean() > 0.5, k


def test_the_new_shading_fades_out_beyond_the_face(model, open_mouth):
    """Pixels just beyond the face take the new shading (the halo), fading to the photo within
    HALO_REACH; the renderer's maps carry the same halo (numpy reference = solver.relight)."""
    from scipy.ndimage import distance_transform_edt

    from relight_app.render.reference import render as render_maps
    from solver.decompose import HALO_REACH
    from solver.relight import prepare

    img, lm, face, part, _ = open_mouth
    d = solver.decompose(img, model=model, landmarks=lm, method="mrf")
    assert d.halo is not None and np.all(d.coverage.ravel()[d.halo.index] == 0)
    L = lighting_from_direction([-0.8, 0.1, 0.6], intensity=1.0, ambient=0.1)
    out = solver.relight(d, L)
    dist = distance_transform_edt(~d.coverage)
    iod = float(np.linalg.norm(lm[36] - lm[45]))
    near = (dist > 0) & (dist < 0.1 * iod)
    far = dist > 1.05 * HALO_REACH * iod
    change = np.abs(out - img)
    assert change[near].mean() > 0.01                       # the light goes on beyond the model's edge
    assert change[far].max() == 0                           # and has faded out by HALO_REACH
    # it fades: the change falls with the distance from the face
    mid = (dist > 0.15 * iod) & (dist < 0.25 * iod)
    assert change[mid].mean() < change[near].mean()
    same = solver.relight(d, d.lighting)
    np.testing.assert_allclose(same.ravel()[d.halo.index], img.ravel()[d.halo.index], atol=2e-5)
    maps = prepare(d)
    np.testing.assert_allclose(render_maps(maps, L, mode=maps.mode)[..., 0], out, atol=1e-5)


def test_progress_reports_stages_in_order_and_cancel_stops(model, open_mouth):
    from solver.decompose import STAGES

    img, lm, *_ = open_mouth
    seen = []
    solver.decompose(img, model=model, landmarks=lm, progress=lambda stage, frac: seen.append((stage, frac)))
    stages = [st for i, (st, _) in enumerate(seen) if i == 0 or seen[i - 1][0] != st]
    assert stages == [st for st in STAGES if st in stages] and "shbmm" in stages and "mrf" in stages
    fracs = [f for _, f in seen]
    assert fracs == sorted(fracs) and 0.0 <= fracs[0] and fracs[-1] < 1.0

    def cancel(stage, frac):
        if stage == "shbmm":
            raise solver.Cancelled()
    with pytest.raises(solver.Cancelled):
        solver.decompose(img, model=model, landmarks=lm, progress=cancel)


# --------------------------------------------------------------------------------------------------------------
# real photos

@pytest.fixture(scope="module")
def portrait(solved_photo, obama_photo):
    return solved_photo(obama_photo, "shbmm")


def _halo_map(d) -> np.ndarray:
    H, W = d.image.shape[:2]
    out = np.zeros(H * W, dtype=bool)
    if d.halo is not None:
        out[d.halo.index] = True
    return out.reshape(H, W)


def test_decomposition_contract_color(portrait, model):
    d = portrait
    H, W = d.image.shape[:2]
    assert d.image.shape == (H, W, 3) and d.image.dtype == np.float32
    assert d.albedo.shape == (H, W, 3) and d.normals.shape == (H, W, 3)
    assert d.mask.shape == (H, W) and 0 <= d.mask.min() and d.mask.max() <= 1
    np.testing.assert_array_equal(d.mask > 0, d.coverage)          # relit to the coverage's edge
    assert d.lighting.shape == (9, 3) and d.landmarks.shape == (68, 2)
    assert d.fit.identity.shape == (40,) and d.fit.expression.shape == (53,)
    assert d.shbmm.result.gamma.shape == model.shb.std.shape
    assert d.shbmm.fit_pixels <= 8000 and d.shb.shape == (d.face_index.size, 9)
    assert d.method == "shbmm"
    assert {"landmarks", "pose", "rasterize", "shbmm", "composite"} <= set(d.timings)
    n = d.normals[d.coverage]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    assert np.median(n[:, 2]) > 0.5                   # the face looks at the camera
    # the face is where the landmarks are
    cy, cx = np.argwhere(d.coverage).mean(0)
    assert np.linalg.norm([cx, cy] - d.landmarks[27:36].mean(0)) < 0.2 * np.ptp(d.landmarks[:, 0])
    # the halo lies just outside the face
    assert d.halo is not None and not np.any(_halo_map(d) & d.coverage)


def test_relight_shapes_identity_and_outside(portrait):
    d = portrait
    same = solver.relight(d, d.lighting)
    assert same.shape == d.image.shape and same.dtype == np.float32
    np.testing.assert_allclose(same, d.image, atol=1e-5)            # its own lighting: the photo back
    L = lighting_from_direction([-0.8, 0.2, 0.6], intensity=1.0)
    # beyond the face and its halo (where the new shading fades out) the photo is untouched
    outside = (d.mask == 0) & ~_halo_map(d)
    inner = d.mask > 0.99
    for light in (L, L[:, 0], L[:, :1]):
        out = solver.relight(d, light)
        assert out.shape == d.image.shape
        np.testing.assert_array_equal(out[outside], d.image[outside])
        assert np.abs(out[inner] - d.image[inner]).mean() > 0.01
    # a light from the picture's left brightens the left half of the face more than the right
    out = solver.relight(d, L)
    cols = np.nonzero(inner)[1]
    mid = np.median(cols)
    gain = out.mean(-1) - d.image.mean(-1)
    xs = np.arange(d.image.shape[1])[None, :]
    assert gain[inner & (xs < mid)].mean() > gain[inner & (xs > mid)].mean()
    with pytest.raises(RelightError):
        solver.relight(d, np.zeros((8, 3)))


def test_delight_and_estimate(portrait, data_dir):
    dl = solver.delight(portrait)
    assert dl.shape == portrait.image.shape
    outside = portrait.mask == 0                     # delighting has no halo: the face alone changes
    np.testing.assert_array_equal(dl[outside], portrait.image[outside])
    inner = portrait.mask > 0.99
    assert np.abs(dl[inner] - portrait.image[inner]).mean() > 0.01         # the face did change
    # the lighting estimated from two photos of one subject lit from opposite sides (Yale B azimuth
    # +-50 degrees; + is the picture's left) lights the face's sides oppositely: the irradiance on a
    # normal turned 45 degrees to the picture's left over one turned to its right (measured 5.9 and 1 / 7.9;
    # the single coefficient h4 is ill-determined on a face, whose normals mix it with h7)
    crops = data_dir / "CroppedYale" / "yaleB11"
    La = solver.estimate_lighting(crops / "yaleB11_P00A+050E+00.pgm", method="shbmm")
    Lb = solver.estimate_lighting(crops / "yaleB11_P00A-050E+00.pgm", method="shbmm")
    assert La.shape == Lb.shape == (9, 1)
    sides = solver.sh_basis(np.array([[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]]) / np.sqrt(2.0))
    Ea, Eb = sides @ La[:, 0], sides @ Lb[:, 0]
    assert Ea[0] > 2.0 * Ea[1] and Eb[1] > 2.0 * Eb[0], (Ea, Eb)


def test_gray_crop_uint8_uint16_and_color_lighting(yale_frontal):
    from solver.io import read_image
    from solver.lighting import LUMINANCE

    img, _ = read_image(yale_frontal)
    d8 = solver.decompose((img * 255).round().astype(np.uint8), method="shbmm")
    d16 = solver.decompose((img * 65535).round().astype(np.uint16), method="shbmm")
    assert d8.lighting.shape == (9, 1) and d8.image.shape == (192, 168)
    np.testing.assert_allclose(d8.lighting, d16.lighting, rtol=0.02, atol=1e-3)
    L = lighting_from_direction([0.5, 0.2, 0.8], color=(1.0, 0.5, 0.2))
    out = solver.relight(d8, L)
    lum = L @ LUMINANCE
    np.testing.assert_allclose(out, solver.relight(d8, lum), atol=1e-6)
    assert out.shape == (192, 168)


def test_side_lit_tight_crop(data_dir):
    """A crop lit from the side (weak detection) decomposes (mrf); the whole face fills a Yale crop, so the
    model covers nearly all of it (measured 99.9%)."""
    d = solver.decompose(data_dir / "CroppedYale" / "yaleB20" / "yaleB20_P00A-050E+00.pgm")
    assert d.method == "mrf" and d.coverage.mean() > 0.9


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
    # landmarks far outside the photo: the posed face covers no pixel of it
    with pytest.raises(NoFaceError, match="fewer than 50"):
        solver.decompose(portrait.image, landmarks=portrait.landmarks + 5000.0, method="shbmm")


def test_binary_opening_is_scipys_at_the_borders_too():
    # the hybrid relight's re-synthesized set opens its masks with OpenCV; outside the image counts as False,
    # as in scipy.ndimage.binary_opening
    from scipy.ndimage import binary_opening

    from solver.filters import binary_opening as opencv_opening

    rng = np.random.default_rng(3)
    m = ndimage_blobs(rng, (120, 97))
    m[:4] = True
    m[:, -2:] = True
    for r in (1, 3, 6):
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        disk = (xx * xx + yy * yy) <= r * r
        assert (opencv_opening(m, disk) == binary_opening(m, structure=disk)).all()


def ndimage_blobs(rng, shape):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    m = np.zeros(shape, bool)
    for _ in range(12):
        y, x, r = rng.integers(0, shape[0]), rng.integers(0, shape[1]), rng.integers(2, 15)
        m |= (yy - y) ** 2 + (xx - x) ** 2 < r * r
    return m ^ (rng.random(shape) < 0.03)
