"""The face model: the ICT UV texel frame and the builder (ICT geometry + Yale photometric stereo in UV)."""

import shutil

import numpy as np
import pytest

from solver.errors import ModelError, one_line
from solver.model.build import FIT_EXPRESSIONS, build_model, membrane_fill
from solver.model.face_model import load_model, save_model
from solver.model.ict import load_ict
from solver.model.uv import (DEFAULT_RESOLUTION, REGION_NAMES, landmark_uv, region_labels, render_mesh,
                             texel_frame, uv_to_texel, vertex_normals)

from conftest import SMALL_MODEL_RESOLUTION as RESOLUTION, SMALL_MODEL_SUBJECTS as SUBJECTS


@pytest.fixture(scope="module")
def ict(data_dir):
    return load_ict(data_dir / "ict-facekit")



@pytest.mark.slow
def test_texel_frame_at_the_shipped_resolution(ict):
    frame = texel_frame(ict, DEFAULT_RESOLUTION)
    assert frame.mask.shape == (DEFAULT_RESOLUTION, DEFAULT_RESOLUTION)
    assert frame.n_texels >= 20_000
    np.testing.assert_allclose(frame.bary.sum(axis=1), 1.0, atol=1e-6)
    assert frame.bary.min() >= -1e-6
    assert np.all(ict.triangle_part[frame.triangle] == 0)            # only face triangles
    # the barycentric combination of the triangle's corner UVs is the texel centre
    corner_uv = ict.uv[ict.triangle_uv[frame.triangle]]               # (N, 3, 2)
    xy = uv_to_texel((frame.bary[..., None] * corner_uv).sum(axis=1), DEFAULT_RESOLUTION)
    np.testing.assert_allclose(xy, frame.texel_xy(), atol=1e-4)
    # a per-vertex quantity at the texels: evaluate and the sparse matrix agree
    S = frame.matrix(ict.n_vertices)
    np.testing.assert_allclose(S @ ict.neutral, frame.evaluate(ict.neutral), atol=1e-9)


def test_regions_and_mesh_normals_are_where_the_face_is(ict):
    frame = texel_frame(ict, 128)
    labels = region_labels(frame, ict)
    assert set(np.unique(labels)) == set(range(len(REGION_NAMES)))
    lm = uv_to_texel(landmark_uv(ict), 128)
    xy = frame.texel_xy()
    lip = xy[labels == REGION_NAMES.index("lip")].mean(axis=0)
    brow = xy[labels == REGION_NAMES.index("eyebrow")].mean(axis=0)
    assert np.linalg.norm(lip - lm[48:60].mean(axis=0)) < 4
    assert brow[1] < lm[36:48, 1].min()                              # brows above the eyes (rows down)
    n = frame.evaluate(vertex_normals(ict.neutral, ict.triangles[ict.part_mask("face", "head_neck")]))
    nose = np.argmin(np.linalg.norm(xy - lm[30], axis=1))
    assert n[nose, 2] / np.linalg.norm(n[nose]) > 0.8                 # the nose tip faces the viewer
    left_ear = xy[:, 0] < 0.05 * 128
    assert np.median(n[left_ear, 0]) < -0.3                          # the picture's left faces left


def test_render_mesh_splits_at_uv_seams(ict):
    rm = render_mesh(ict, 128)
    kept = ict.part_mask(*("face", "head_neck", "mouth_socket", "eye_socket_left", "eye_socket_right",
                           "gums_tongue", "teeth", "eyeball_left", "eyeball_right"))
    assert rm.triangles.shape == (int(kept.sum()), 3)
    np.testing.assert_array_equal(rm.vertex[rm.triangles], ict.triangles[kept])
    assert rm.vertex.size > np.unique(ict.triangles[kept]).size      # seam vertices were split


def test_membrane_fill_keeps_observations_and_stays_within_them():
    mask = np.ones((30, 40), bool)
    mask[10:15, 18:22] = False                                       # a hole in the chart
    rng = np.random.default_rng(0)
    values = rng.uniform(0.2, 0.8, mask.sum())
    cols = np.nonzero(mask)[1]
    weight = (cols < 15).astype(float)
    filled = membrane_fill(mask, values, weight, eps=0.0)
    np.testing.assert_allclose(filled[weight > 0], values[weight > 0], atol=0.02)
    free = weight == 0
    assert filled[free].min() >= values[~free].min() - 1e-9 and filled[free].max() <= values[~free].max() + 1e-9
    # far from the observations the screened fill goes to the given value
    far = membrane_fill(mask, values, weight, eps=0.05, far_value=0.5)
    assert abs(far[cols == 39].mean() - 0.5) < 0.02


@pytest.mark.slow
def test_builder_runs_on_three_subjects(small_model, tmp_path):
    m = small_model
    N = m.n_texels
    assert m.subjects == SUBJECTS and m.resolution == RESOLUTION and N > 5000
    K = len(SUBJECTS) - 1
    for name, D in {"albedo": N, "normals": 3 * N, "normal_detail": 3 * N, "shb": 9 * N}.items():
        p = getattr(m, name)
        assert p.mean.shape == (D,) and p.components.shape == (K, D)
        np.testing.assert_allclose(p.components @ p.components.T, np.eye(K), atol=1e-6)
    b = m.shb.mean.reshape(N, 9)
    np.testing.assert_allclose(np.sqrt(4 * np.pi) * b[:, 0], m.albedo.mean, atol=1e-6)   # b1 = rho h1
    assert m.exemplar_albedo.shape == (3, N) and m.observed.shape == (N,)
    assert m.region_labels.shape == (N,) and np.all(m.region_sigma > 0)
    assert len(m.expression_names) == 53 and m.expression.shape[0] == 53
    ex = np.asarray(m.exemplar_expression)
    fitted = [m.expression_names.index(e) for e in FIT_EXPRESSIONS]
    assert np.all(ex[:, np.setdiff1d(np.arange(53), fitted)] == 0) and ex.min() >= 0 and ex.max() <= 1
    figs = m.meta["figures"]
    for key in ("loso_albedo_rmse_gray_levels", "loso_normal_error_deg", "loso_normal_detail_error_deg",
                "fit_identity_modes_supported", "observed_texels_per_subject"):
        assert key in figs
    # the format round trip (float16 storage)
    path = save_model(m, tmp_path / "model.npz")
    m2 = load_model(path)
    assert m2.subjects == m.subjects and m2.n_texels == N and m2.meta["figures"] == m.meta["figures"]
    np.testing.assert_allclose(m2.albedo.mean, m.albedo.mean, atol=1e-6)
    np.testing.assert_allclose(m2.albedo.components @ m2.albedo.components.T, np.eye(K), atol=1e-9)
    c = m.shb.components
    assert np.abs(m2.shb.components - c).max() < 2e-3 * np.abs(c).max()
    w = np.linspace(-1, 1, m.n_identity)
    np.testing.assert_allclose(m2.vertices(w), m.vertices(w), atol=5e-3)         # cm
    with pytest.raises(ModelError, match="exists"):
        save_model(m, path)


@pytest.mark.slow
def test_fitted_scans_project_onto_their_crops(small_model):
    m = small_model
    for fit in m.meta["fits"]:
        # landmark rms a few percent of the outer-eye-corner distance (about 139 px in these crops)
        assert fit["landmark_rms_px"] < 0.05 * fit["iod_px"], fit
        assert fit["samples"] > 200 and fit["normal_median_deg"] < 20
        assert abs(fit["pose"]["yaw_deg"]) < 15 and abs(fit["pose"]["pitch_deg"]) < 25


@pytest.mark.slow
def test_observed_weight_is_one_in_the_crop_centre_and_zero_outside(small_model):
    m = small_model
    xy = m.frame.texel_xy()
    lm = m.landmark_texels
    nose = np.linalg.norm(xy - lm[30], axis=1) < 3                    # the nose, the crop's centre
    cheeks = (np.linalg.norm(xy - 0.5 * (lm[31] + lm[40]), axis=1) < 3) | \
        (np.linalg.norm(xy - 0.5 * (lm[35] + lm[47]), axis=1) < 3)
    assert m.observed[nose].min() > 0.95
    assert np.median(m.observed[cheeks]) > 0.99 and np.mean(m.observed[cheeks] > 0.9) > 0.9
    top = xy[:, 1] < 0.1 * RESOLUTION                                 # the forehead's top, the scalp line
    ears = (xy[:, 0] < 0.06 * RESOLUTION) | (xy[:, 0] > 0.94 * RESOLUTION)
    assert m.observed[top].max() < 0.01 and m.observed[ears].max() < 0.01
    # unobserved albedo is completed within the observed range, normals are unit everywhere
    A = m.exemplar_albedo
    assert np.isfinite(A).all() and A.min() > -0.05 and A.max() < 1.5
    n = m.normals.mean.reshape(-1, 3)
    assert np.median(np.linalg.norm(n, axis=1)) > 0.95


def test_missing_or_corrupt_ict_folder_is_one_line_error(data_dir, tmp_path):
    yale_dir = data_dir / "CroppedYale"
    with pytest.raises(ModelError) as exc:
        build_model(yale_dir, tmp_path / "nowhere", subjects=SUBJECTS[:2])
    assert "\n" not in one_line(exc.value) and "ICT-FaceKit folder not found" in str(exc.value)
    corrupt = tmp_path / "ict"
    shutil.copytree(data_dir / "ict-facekit", corrupt, ignore=shutil.ignore_patterns("figures", "*.py"))
    blob = (corrupt / "shapes.npz").read_bytes()
    (corrupt / "shapes.npz").write_bytes(blob[:len(blob) // 3])      # truncated
    with pytest.raises(ModelError) as exc:
        build_model(yale_dir, corrupt, subjects=SUBJECTS[:2])
    msg = str(exc.value)
    assert "\n" not in msg and "shapes.npz" in msg
    (corrupt / "shapes.npz").write_bytes(blob)
    (corrupt / "generic_neutral_mesh.obj").write_text("v 0 0 0\n")
    with pytest.raises(ModelError, match="generic_neutral_mesh.obj") as exc:
        build_model(yale_dir, corrupt, subjects=SUBJECTS[:2])
    assert "\n" not in str(exc.value)
