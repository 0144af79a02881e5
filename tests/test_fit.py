"""Pose and shape from landmarks (Eq. 3) and the mesh rasterizer."""

import numpy as np
import pytest

import solver
from solver.errors import RelightError
from solver.fit import Pose, fit_pose, model_landmarks, model_vertices, rotation_matrix
from solver.raster import grid_triangles, rasterize


@pytest.fixture(scope="module")
def model():
    return solver.load_model()


@pytest.mark.parametrize("yaw", [0.0, 15.0, -30.0, 30.0])
def test_fit_pose_recovers_pose_and_survives_a_wrong_landmark(model, yaw):
    rng = np.random.default_rng(int(yaw) + 100)
    alpha = rng.normal(size=model.shape.std.size) * model.shape.std * 0.7
    true = Pose(2.7, 6.0, yaw, -9.0, (420.0, 360.0))
    lm, _ = true.project(model_landmarks(model, alpha))
    obs = lm + rng.normal(size=lm.shape) * 0.8          # ~1 px landmark noise
    obs[40] += (35.0, -20.0)                             # one landmark badly off
    fit = fit_pose(obs, model)
    p = fit.pose
    assert p.scale == pytest.approx(2.7, rel=0.03)
    assert abs(p.yaw - yaw) < 4.0 and abs(p.pitch - 6.0) < 5.0 and abs(p.roll + 9.0) < 1.5
    assert np.allclose(p.translation, (420, 360), atol=3.0)
    assert not fit.inliers[40] and fit.inliers[17:68].sum() >= 48
    good = np.setdiff1d(np.arange(17, 68), [40])
    assert np.median(fit.residual_px[good]) < 2.0


def test_fit_pose_refuses_bad_landmarks(model):
    with pytest.raises(RelightError):
        fit_pose(np.zeros((10, 2)), model)
    with pytest.raises(RelightError):
        fit_pose(np.zeros((68, 2)), model)
    bad = np.zeros((68, 2))
    bad[5, 1] = np.nan
    with pytest.raises(RelightError, match="NaN"):                    # solver.landmarks.as_landmarks
        fit_pose(bad, model)
    with pytest.raises(RelightError, match="68 finite"):
        fit_pose([["a", "b"]] * 68, model)


def test_rotation_and_projection_conventions():
    R = rotation_matrix(0.0, np.radians(30), 0.0)
    # positive yaw turns the face's +z (toward the viewer) toward camera +x
    assert (R @ [0, 0, 1])[0] > 0.4
    p = Pose(2.0, 0.0, 0.0, 0.0, (10.0, 20.0))
    xy, z = p.project(np.array([[1.0, 1.0, 3.0]]))
    np.testing.assert_allclose(xy, [[12.0, 18.0]])      # y up in the model is up in the picture
    assert z[0] == pytest.approx(6.0)


def test_rasterizer_covers_the_projected_face_with_depth_test(model):
    tri = grid_triangles(model.mask)
    assert tri.shape[1] == 3 and tri.max() < model.n_pixels
    V = model_vertices(model)
    pose = Pose(2.0, 0.0, 35.0, 0.0, (150.0, 150.0))
    xy, z = pose.project(V)
    r = rasterize(xy, z, tri, (300, 300), model.pixel_coords())
    assert r.coverage.sum() > 0.5 * model.n_pixels * 4 * np.cos(np.radians(35))
    # the depth test keeps the front-most surface, whatever the triangle order
    shuffled = rasterize(xy, z, tri[np.random.default_rng(0).permutation(len(tri))], (300, 300),
                         model.pixel_coords())
    np.testing.assert_array_equal(shuffled.coverage, r.coverage)
    np.testing.assert_allclose(shuffled.depth[r.coverage], r.depth[r.coverage], atol=1e-4)
    # at the nose tip's pixel the visible surface is the nose tip itself
    (nx, ny), nz = (v[0] for v in pose.project(model_landmarks(model)[30][None]))
    assert r.depth[int(round(ny)), int(round(nx))] == pytest.approx(nz, abs=3.0)
    # interpolated canonical coordinates reproduce the vertices' own at their projected positions
    i = model.n_pixels // 2
    px = np.rint(xy[i]).astype(int)
    if r.coverage[px[1], px[0]]:
        assert np.abs(r.attributes[px[1], px[0]] - model.pixel_coords()[i]).max() < 1.5
    # nothing outside the image, nothing where no triangle is
    empty = rasterize(xy + 1000, z, tri, (300, 300), model.pixel_coords())
    assert not empty.coverage.any() and np.all(empty.triangle == -1)
