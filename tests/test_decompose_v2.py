"""decompose / relight on the v2 (whole-face, ICT-topology) model: a synthetic render of the model with
known identity, expression, pose and lighting; the relit region covers the whole rendered face, the
non-skin parts (eyes, eyebrows, lips, the inner mouth and teeth) are relit by their shading ratio, and an
open mouth's teeth are what the z-buffer shows."""

from __future__ import annotations

import numpy as np
import pytest

import solver
from solver.fit import Pose, rendered_landmarks
from solver.model.ict import PART_NAMES
from solver.raster import CanonicalSampler, rasterize
from solver.relighting import RATIO_MAX
from solver.sh import lighting_from_direction

SHAPE = (420, 380)


@pytest.fixture(scope="module")
def model(project_root):
    from solver.model import load_model

    return load_model(project_root / "resources" / "face_model.npz")


def render(model, *, yaw=0.0, jaw=0.0, lighting=None, seed=3):
    """The model's mean face (mean albedo and SH basis of the texels) on the fitted-ICT geometry of a
    random identity with ``jawOpen = jaw``, rendered by Eq. 10 (``I = b . l``) on a gray background;
    non-face parts (teeth, eyes, inner mouth) take a flat albedo of 0.6 under the same light on their
    mesh normals. Returns the image, the landmarks a detector would mark, the face-part coverage and the
    part of every pixel."""
    from solver.model.uv import vertex_normals

    rng = np.random.default_rng(seed)
    mesh, rm = model.ict_mesh(), model.render_mesh()
    identity = rng.normal(size=20) * 0.5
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
    b_mean = model.shb.mean.reshape(-1, 9) @ solver.sh_rotation(pose.rotation).T
    img[face] = CanonicalSampler(model, a[face, :2].astype(np.float64))(b_mean) @ L[:, 0]
    other = np.flatnonzero(cov & (part != PART_NAMES.index("face")))
    n = a[other, 2:5] / np.linalg.norm(a[other, 2:5], axis=1, keepdims=True)
    img[other] = 0.6 * (solver.sh_basis(n) @ L[:, 0])
    lm = rendered_landmarks(mesh, pose, identity, expression)
    return (np.clip(img, 0, 1).reshape(H, W).astype(np.float32), lm,
            (part == PART_NAMES.index("face")).reshape(H, W), part.reshape(H, W), pose)


@pytest.fixture(scope="module")
def open_mouth(model):
    return render(model, jaw=0.7)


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
    n = d.normals.reshape(-1, 3)[d.face_index[sel]]
    E = lambda l: np.maximum(solver.sh_basis(n) @ l, 0.0)                          # noqa: E731
    eps = d.normal_ratio_eps()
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


def test_gl_rasterizer_agrees_with_numpy(model, egl):
    from relight_app.render.raster_gl import GLRasterizer

    img, lm, face, part, pose = render(model, yaw=25.0, seed=5)
    ref = solver.decompose(img, model=model, landmarks=lm, method="shbmm")

    gl = solver.decompose(img, model=model, landmarks=lm, method="shbmm", rasterizer=GLRasterizer())
    assert abs(int(gl.coverage.sum()) - int(ref.coverage.sum())) < 0.01 * ref.coverage.sum()
    L = lighting_from_direction([0.5, 0.2, 0.8])
    diff = np.abs(solver.relight(gl, L) - solver.relight(ref, L))
    assert np.mean(diff > 2 / 255) < 0.002, np.mean(diff > 2 / 255)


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
    """v2: pixels just beyond the face take the new shading (the halo), fading to the photo within
    HALO_REACH; the renderer's maps carry the same halo (numpy reference = solver.relight)."""
    from relight_app.render.reference import render
    from solver.decompose import HALO_REACH
    from solver.relighting import maps_from_decomposition
    from scipy.ndimage import distance_transform_edt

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
    maps = maps_from_decomposition(d)
    np.testing.assert_allclose(render(maps, L, mode=maps.mode)[..., 0], out, atol=1e-5)
