"""solver.synthetic: ground-truth face renderings (Eq. 20/22's image model) and their damage."""

from dataclasses import replace

import numpy as np
import pytest

import solver
from solver import synthetic as S
from solver.errors import RelightError
from solver.sh import lighting_from_direction, sh_basis


@pytest.fixture(scope="module")
def model(shipped_model):
    return shipped_model


@pytest.fixture(scope="module")
def face(model):
    lam = np.random.default_rng(0).normal(size=model.normals.std.size) * model.normals.std * 0.5
    return S.render_face(model, albedo=3, normal_coeffs=lam,
                         pose=S.default_pose(model, (400, 360), pitch=4.0, yaw=10.0, roll=-3.0))


def test_rendering_is_the_image_model(face, model):
    f = face
    cov = f.coverage
    assert f.image.shape == (400, 360) and f.image.dtype == np.float32 and f.exemplar == model.subjects[3]
    n = f.normals[cov]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # I = clip(rho * sum_i h_i(n) l_i) on the face, the background elsewhere
    expect = np.clip(f.albedo[cov] * (sh_basis(n) @ f.lighting)[:, 0], 0, 1)
    np.testing.assert_allclose(f.image[cov], expect, atol=2e-6)
    np.testing.assert_allclose(f.shading[cov], (sh_basis(n) @ f.lighting)[:, 0], atol=1e-5)
    assert np.all(f.image[~cov] == np.float32(0.35)) and np.all(f.albedo[~cov] == 0)
    assert np.all(f.normals[~cov] == 0)
    # the skin is most of the face; the other parts (eyes, brows, lips) take the flat part albedo
    assert np.all(cov[f.skin]) and 0.7 < f.skin.sum() / cov.sum() < 0.98
    np.testing.assert_allclose(f.albedo[cov & ~f.skin], 0.6, atol=1e-6)
    # default_pose: frontal, the mean face's landmarks centred and its jaw (landmarks 0 and 16) 0.55 W wide
    mesh = model.ict_mesh()
    frontal = S.default_pose(model, (400, 360))
    xy, _ = frontal.project(mesh.neutral[mesh.landmarks])
    assert xy[16, 0] - xy[0, 0] == pytest.approx(0.55 * 360, rel=1e-3)
    np.testing.assert_allclose(xy.mean(axis=0), [179.5, 199.5], atol=0.5)
    # a real exemplar under the default light is well exposed: few pixels at the thresholds
    inner = f.image[cov]
    assert 0.3 < inner.mean() < 0.7 and np.mean((inner < S.SHADOW_LEVEL) | (inner > S.SATURATION_LEVEL)) < 0.02


@pytest.mark.parametrize("yaw", [0.0, 20.0])
def test_each_texel_shows_its_model_values_where_the_mesh_puts_it(model, yaw):
    """The albedo and normals of a texel appear at the pixel its 3D position projects to (the texel's
    position on the mesh, :meth:`TexelFrame.evaluate`, independent of the rasterizer); the normals are
    the model's, rotated by the pose."""
    from solver.model.uv import vertex_normals

    pose = S.default_pose(model, (400, 360), yaw=yaw)
    f = S.render_face(model, albedo=5, pose=pose)
    mesh = model.ict_mesh()
    V = mesh.neutral
    xy, _ = pose.project(model.frame.evaluate(V))
    facing = model.frame.evaluate(vertex_normals(V, mesh.triangles)) @ pose.rotation.T
    facing = facing[:, 2] / np.linalg.norm(facing, axis=1)
    px = np.rint(xy).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < 360) & (px[:, 1] >= 0) & (px[:, 1] < 400)
    # texels facing the camera (so neither hidden nor foreshortened) on the rendered skin
    sel = np.flatnonzero(inside & (facing > 0.8))
    sel = sel[f.skin[px[sel, 1], px[sel, 0]]]
    assert sel.size > 0.1 * model.n_pixels
    got = f.albedo[px[sel, 1], px[sel, 0]]
    truth = model.exemplar_albedo[5][sel]
    # measured: median 0.0005, correlation 0.999 (a pixel centre is within half a pixel of the texel's)
    assert np.median(np.abs(got - truth)) < 0.01 and np.corrcoef(got, truth)[0, 1] > 0.98
    n_model = model.normals.mean.reshape(-1, 3)[sel] @ pose.rotation.T
    n_model /= np.linalg.norm(n_model, axis=1, keepdims=True)
    cosang = np.sum(f.normals[px[sel, 1], px[sel, 0]] * n_model, axis=1)
    assert np.median(np.degrees(np.arccos(np.clip(cosang, -1, 1)))) < 1.0        # measured 0.33 deg
    # turning the head to its left (yaw > 0) turns the nose tip's normal toward +x by the yaw
    c, r = np.rint(f.landmarks[30]).astype(int)
    n = f.normals[r, c]
    assert np.degrees(np.arctan2(n[0], n[2])) == pytest.approx(yaw, abs=3.0)


def test_color_and_given_albedo(model):
    L = lighting_from_direction([-0.3, 0.2, 0.9], color=(1.0, 0.8, 0.6), intensity=0.8, ambient=0.2)
    rho = np.full(model.n_pixels, 0.6)
    f = S.render_face(model, albedo=rho, lighting=L, shape=(300, 280), background=(0.1, 0.2, 0.3))
    assert f.image.shape == (300, 280, 3) and f.albedo.shape == (300, 280, 3) and f.exemplar is None
    np.testing.assert_allclose(f.albedo[f.coverage], 0.6, atol=1e-6)
    red, blue = f.image[f.coverage][:, 0], f.image[f.coverage][:, 2]
    # the light is orange: red >= blue wherever it shines (on the sides of the face turned away from it,
    # n . w < 0, the 9-term SH clamped cosine dips below 0, the more so in the brighter channel)
    w = np.array([-0.3, 0.2, 0.9]) / np.linalg.norm([-0.3, 0.2, 0.9])
    lit = f.normals[f.coverage] @ w > 0
    assert lit.mean() > 0.95 and np.all(red[lit] >= blue[lit])
    np.testing.assert_allclose(f.image[~f.coverage], np.tile([0.1, 0.2, 0.3], ((~f.coverage).sum(), 1)),
                               atol=1e-6)
    with pytest.raises(RelightError, match="albedo"):
        S.render_face(model, albedo=np.ones(10))
    with pytest.raises(RelightError, match="lighting"):
        S.render_face(model, lighting=np.ones((8, 1)))
    with pytest.raises(RelightError, match="exemplar"):
        S.render_face(model, albedo=100)


@pytest.mark.slow
def test_expression_and_identity_shape_the_mesh(model):
    neutral = S.render_face(model, albedo=2, shape=(300, 280))
    open_mouth = S.render_face(model, albedo=2, shape=(300, 280), expression={"jawOpen": 0.8})
    assert open_mouth.expression[model.ict_mesh().expression_names.index("jawOpen")] == 0.8
    iod = np.linalg.norm(neutral.landmarks[36] - neutral.landmarks[45])
    # the chin and the lower lip go down, the eyes stay
    assert open_mouth.landmarks[8, 1] - neutral.landmarks[8, 1] > 0.1 * iod
    assert open_mouth.landmarks[57, 1] - neutral.landmarks[57, 1] > 0.1 * iod
    np.testing.assert_allclose(open_mouth.landmarks[36:48], neutral.landmarks[36:48], atol=0.02 * iod)
    # the open mouth shows its inside: more of the face is not skin
    assert (open_mouth.coverage & ~open_mouth.skin).sum() > (neutral.coverage & ~neutral.skin).sum() + 200
    other = S.render_face(model, albedo=2, shape=(300, 280), identity=np.full(10, 1.5))
    assert np.abs(other.landmarks - neutral.landmarks).max() > 0.05 * iod
    with pytest.raises(RelightError, match="identity"):
        S.render_face(model, identity=np.zeros(model.n_identity + 1))
    with pytest.raises(RelightError, match="expression"):
        S.render_face(model, expression={"grin": 1.0})
    with pytest.raises(RelightError, match="does not cover"):
        S.render_face(model, pose=replace(S.default_pose(model), translation=(5000.0, 0.0)))


def test_landmarks_project_onto_the_face(face, model):
    f = face
    lm = np.round(f.landmarks).astype(int)
    inner = lm[27:68]
    assert np.all(f.coverage[inner[:, 1], inner[:, 0]])               # nose, eyes, mouth on the face
    # the exact landmarks give back the pose through the landmark fit (measured: rms 0.06 px,
    # yaw 10.03 deg, scale within 0.01 %)
    pf = solver.fit_face(f.landmarks, model.ict_mesh())
    assert pf.info["rms_px"] < 0.5
    assert pf.pose.yaw == pytest.approx(10.0, abs=0.5) and pf.pose.scale == pytest.approx(f.pose.scale, rel=0.01)
    # and a real detector finds them on the rendering (measured: median 0.034 iod)
    faces = solver.detect_faces(f.image)
    assert faces, "no face detected on the synthetic rendering"
    iod = np.linalg.norm(f.landmarks[36] - f.landmarks[45])
    err = np.linalg.norm(faces[0].landmarks[17:68] - f.landmarks[17:68], axis=1)
    assert np.median(err) < 0.1 * iod


def _centroid(mask):
    r, c = np.nonzero(mask)
    return np.array([c.mean(), r.mean()])


def test_cast_shadow(face):
    f = face
    before = f.image.copy()
    out, mask = S.cast_shadow(f.image, f.landmarks, side=1)
    np.testing.assert_array_equal(f.image, before)                     # the input is not modified
    assert mask.sum() > 1000 and np.all(f.coverage[mask])
    assert np.all(out[mask] < S.SHADOW_LEVEL)                          # the paper's shadow threshold
    changed = out != f.image
    assert np.all(changed[mask & (f.image > 0)])
    assert changed.sum() < 2.5 * mask.sum()                            # the soft edge is a thin band
    lm = f.landmarks
    cx, cy = _centroid(mask)
    assert lm[33, 0] < cx < lm[45, 0] and lm[29, 1] < cy < lm[51, 1]  # right of the nose, below the eye
    _, left = S.cast_shadow(f.image, f.landmarks, side=-1)
    assert lm[36, 0] < _centroid(left)[0] < lm[33, 0]
    out_b, blob = S.cast_shadow(f.image, f.landmarks, region="blob", centre=(150, 220), radii=(20, 15))
    assert np.linalg.norm(_centroid(blob) - [150, 220]) < 1.0 and np.all(out_b[blob] < S.SHADOW_LEVEL)
    assert blob.sum() == pytest.approx(np.pi * 20 * 15, rel=0.05)
    with pytest.raises(RelightError):
        S.cast_shadow(f.image, f.landmarks, region="square")


def test_saturated_patch(face):
    f = face
    out, mask = S.saturate(f.image, f.landmarks, side=-1)
    assert mask.sum() > 500 and np.all(f.coverage[mask])
    assert np.all(out[mask] == 1.0) and np.all(out[mask] > S.SATURATION_LEVEL)
    assert np.all(out >= f.image) and out.max() <= 1.0
    cx, cy = _centroid(mask)
    lm = f.landmarks
    assert lm[36, 0] < cx < lm[31, 0] and lm[36, 1] < cy < lm[48, 1]  # the left cheek


def test_occluder(face):
    f = face
    out, mask = S.occlude(f.image, f.landmarks)
    rows, cols = np.nonzero(mask)
    x0, y0, x1, y1 = S.occlusion_box(f.landmarks, f.image.shape)
    assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (x0, y0, x1, y1)
    assert mask.sum() == (x1 - x0) * (y1 - y0)
    mouth = f.landmarks[48:68]
    assert np.all((mouth[:, 0] > x0) & (mouth[:, 0] < x1) & (mouth[:, 1] > y0) & (mouth[:, 1] < y1))
    np.testing.assert_array_equal(out[~mask], f.image[~mask])
    v = out[mask]
    # mid-gray and textured, inside the thresholds: not flagged by the 15/240 segmentation
    assert abs(v.mean() - 0.5) < 0.05 and v.std() > 0.05
    assert v.min() >= 20 / 255 - 1e-6 and v.max() <= 235 / 255 + 1e-6
    black, bmask = S.occlude(f.image, f.landmarks, value=0.0, texture=0.0, where="left_eye")
    assert np.all(black[bmask] == 0.0) and f.coverage[bmask].mean() > 0.7
    assert bmask.sum() > 100 and _centroid(bmask)[0] < f.landmarks[27, 0]
    rgb = np.dstack([f.image] * 3)
    c_out, c_mask = S.occlude(rgb, box=(10, 20, 50, 40), value=(0.2, 0.4, 0.6), texture=0.0)
    assert c_mask.sum() == 40 * 20
    np.testing.assert_allclose(c_out[c_mask], np.tile([0.2, 0.4, 0.6], (800, 1)), atol=1e-6)
    with pytest.raises(RelightError):
        S.occlude(f.image, box=(500, 500, 600, 600))


def test_evaluate_scores_against_the_truth(face, model):
    from types import SimpleNamespace

    f = face
    _, mask = S.cast_shadow(f.image, f.landmarks)
    # the truth itself, up to the albedo / lighting scale ambiguity: zero error, the gain found
    exact = SimpleNamespace(albedo=2.0 * f.albedo, normals=f.normals, coverage=f.coverage,
                            raw_lighting=f.lighting / 2.0)
    r = S.evaluate(exact, f, mask)
    assert r["scale"] == pytest.approx([0.5]) and r["lighting_rel_error"] == pytest.approx(0.0, abs=1e-6)
    assert r["inside"]["albedo_rmse"] == pytest.approx(0.0, abs=1e-3)
    assert r["outside"]["normal_deg"] == pytest.approx(0.0, abs=0.05)
    # the rim is left out and inside + outside never overlap
    assert 0.9 * mask.sum() < r["inside"]["pixels"] <= mask.sum()
    assert r["outside"]["pixels"] < (f.coverage & ~mask).sum() - 500
    # an albedo wrong by 10 gray levels inside the damage only
    bad = f.albedo.copy()
    bad[mask] += 10 / 255
    r = S.evaluate(SimpleNamespace(albedo=bad, normals=f.normals, coverage=f.coverage,
                                   raw_lighting=f.lighting), f, mask)
    assert r["inside"]["albedo_rmse"] == pytest.approx(10.0, rel=1e-3)
    assert r["outside"]["albedo_rmse"] == pytest.approx(0.0, abs=1e-3)
    # a real SHBMM decomposition of the undamaged face with the exact landmarks (its own exemplar: measured
    # 9.5 gray levels, 3.8 deg, lighting 1.7 %)
    d = solver.decompose(f.image, model=model, landmarks=f.landmarks, method="shbmm")
    r = S.evaluate(d, f)
    assert r["inside"]["pixels"] == 0 and r["outside"]["albedo_rmse"] < 20
    assert r["outside"]["normal_deg"] < 8 and r["lighting_rel_error"] < 0.05


def test_erode_is_the_four_neighbour_erosion():
    """_erode (scipy.ndimage.binary_erosion) gives the masks of the repeated 4-neighbour AND it replaced."""
    def reference(mask, steps):
        m = mask.copy()
        for _ in range(steps):
            p = np.pad(m, 1, constant_values=False)
            m = m & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
        return m

    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[:60, :50]
    masks = [rng.random((40, 30)) < 0.8, ((yy - 30) / 25.0) ** 2 + ((xx - 20) / 30.0) ** 2 < 1.0,
             np.ones((12, 9), bool)]
    for mask in masks:
        for steps in range(6):
            out = S._erode(mask, steps)
            assert out.dtype == bool and out is not mask
            np.testing.assert_array_equal(out, reference(mask, steps))
    assert S.SHADOW_LEVEL == 15 / 255 and S.SATURATION_LEVEL == 240 / 255
