"""Pose and shape from landmarks (Eq. 3, :func:`solver.fit.fit_face`) on the shipped model's mesh, the
pose conventions, and the mesh rasterizer on the model's render mesh (tests/test_fit_face.py tests the fit
itself on the full ICT model)."""

import numpy as np
import pytest

from solver.errors import RelightError
from solver.fit import Pose, fit_face, rendered_landmarks, rotation_matrix
from solver.raster import rasterize


@pytest.fixture(scope="module")
def model(shipped_model):
    return shipped_model


@pytest.mark.parametrize("yaw", [0.0, 15.0, -30.0, 30.0])
def test_fit_face_recovers_pose_and_survives_a_wrong_landmark(model, yaw):
    """What :func:`solver.decompose` fits: the shipped model's mesh (its kept identity modes) to a face of
    another identity, ~1 px landmark noise and one landmark badly off."""
    mesh = model.ict_mesh()
    rng = np.random.default_rng(int(yaw) + 100)
    identity = rng.normal(size=model.n_identity) * 0.7
    true = Pose(11.0, 6.0, yaw, -9.0, (420.0, 360.0))
    lm = rendered_landmarks(mesh, true, identity)
    obs = lm + rng.normal(size=lm.shape) * 0.8          # ~1 px landmark noise
    obs[40] += (35.0, -20.0)                             # one landmark badly off (a third of the iod)
    fit = fit_face(obs, mesh)
    p = fit.pose
    # scale and translation to 5 % and 4 px (the 2D model's test had 3 % and 3 px): the ICT identity
    # modes also change the head's size, and the identity prior pulls the fitted face toward the mean
    # size, which the scale makes up for (measured: up to 4.3 % at yaw 0, 1.9 % elsewhere); the
    # translation places the model's origin, which lies behind the face, so it moves with the pitch
    # error (measured: up to 3.0 px)
    assert p.scale == pytest.approx(11.0, rel=0.05)
    assert abs(p.yaw - yaw) < 4.0 and abs(p.pitch - 6.0) < 5.0 and abs(p.roll + 9.0) < 1.5
    assert np.allclose(p.translation, (420, 360), atol=4.0)
    # the wrong landmark stays off the fit (robust loss) and the others are fitted to the noise level
    assert fit.residual_px[40] > 30.0
    good = np.setdiff1d(np.arange(17, 68), [40])
    assert np.median(fit.residual_px[good]) < 2.0


def test_fit_face_refuses_bad_landmarks(model):
    mesh = model.ict_mesh()
    with pytest.raises(RelightError, match="68"):
        fit_face(np.zeros((10, 2)), mesh)
    with pytest.raises(RelightError, match="degenerate"):
        fit_face(np.zeros((68, 2)), mesh)
    bad = np.zeros((68, 2))
    bad[5, 1] = np.nan
    with pytest.raises(RelightError, match="NaN"):                    # solver.landmarks.as_landmarks
        fit_face(bad, mesh)
    with pytest.raises(RelightError, match="68 finite"):
        fit_face([["a", "b"]] * 68, mesh)


def test_rotation_and_projection_conventions():
    R = rotation_matrix(0.0, np.radians(30), 0.0)
    # positive yaw turns the face's +z (toward the viewer) toward camera +x
    assert (R @ [0, 0, 1])[0] > 0.4
    p = Pose(2.0, 0.0, 0.0, 0.0, (10.0, 20.0))
    xy, z = p.project(np.array([[1.0, 1.0, 3.0]]))
    np.testing.assert_allclose(xy, [[12.0, 18.0]])      # y up in the model is up in the picture
    assert z[0] == pytest.approx(6.0)


def test_rasterizer_covers_the_projected_face_with_depth_test(model):
    """solver.raster.rasterize on the model's render mesh (every part, both sides: the depth test alone
    decides what is seen)."""
    rm = model.render_mesh()
    tri = rm.triangles
    V = model.ict_mesh().neutral[rm.vertex]
    pose = Pose(13.0, 0.0, 35.0, 0.0, (150.0, 150.0))
    xy, z = pose.project(V)
    r = rasterize(xy, z, tri, (300, 300), rm.texel)
    face = tri[rm.part == 0]
    # the face part alone, projected, covers at least this much: the head covers more
    face_only = rasterize(xy, z, face, (300, 300))
    assert r.coverage.sum() > face_only.coverage.sum() > 0.2 * 300 * 300
    # the depth test keeps the front-most surface, whatever the triangle order
    perm = np.random.default_rng(0).permutation(len(tri))
    shuffled = rasterize(xy, z, tri[perm], (300, 300), rm.texel)
    np.testing.assert_array_equal(shuffled.coverage, r.coverage)
    np.testing.assert_allclose(shuffled.depth[r.coverage], r.depth[r.coverage], atol=1e-4)
    np.testing.assert_array_equal(perm[shuffled.triangle[r.coverage]], r.triangle[r.coverage])
    # at the nose tip's pixel the visible surface is the nose tip itself (not the back of the head)
    mesh = model.ict_mesh()
    (nx, ny), nz = (v[0] for v in pose.project(mesh.neutral[mesh.landmarks[30]][None]))
    assert r.depth[int(round(ny)), int(round(nx))] == pytest.approx(nz, abs=0.3 * pose.scale)
    assert r.depth[int(round(ny)), int(round(nx))] > np.percentile(z, 99)
    # interpolated texel coordinates reproduce the vertices' own at their projected positions, where
    # the vertex is visible (its depth is the pixel's) and its triangles are not stretched across a seam
    px = np.rint(xy).astype(int)
    inside = (px >= 0).all(1) & (px < 300).all(1)
    k = np.flatnonzero(inside)
    k = k[r.coverage[px[k, 1], px[k, 0]] & (np.abs(r.depth[px[k, 1], px[k, 0]] - z[k]) < 0.05 * pose.scale)]
    k = k[np.isin(r.triangle[px[k, 1], px[k, 0]], np.flatnonzero(rm.part == 0))]
    assert k.size > 500
    err = np.abs(r.attributes[px[k, 1], px[k, 0]] - rm.texel[k]).max(axis=1)
    assert np.median(err) < 0.5
    # nothing outside the image, nothing where no triangle is
    empty = rasterize(xy + 1000, z, tri, (300, 300), rm.texel)
    assert not empty.coverage.any() and np.all(empty.triangle == -1)
