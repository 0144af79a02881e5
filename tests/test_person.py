"""The person's matte and geometry beyond the face (solver.person)."""

import numpy as np
import pytest

from solver import person
from solver import synthetic as S

SHAPE = (300, 260)
BACKGROUND = np.array([0.20, 0.35, 0.70])         # a flat blue backdrop, far from skin and hair colours
HAIR = np.array([0.30, 0.20, 0.12])


@pytest.fixture(scope="module")
def scene(shipped_model):
    """A rendered face, the rest of the posed head and neck painted in a hair colour (shaded by its own
    normals), on a flat backdrop."""
    model = shipped_model
    pose = S.default_pose(model, SHAPE, face_fraction=0.4)
    light = np.zeros((9, 3))
    light[0] = 2.6
    light[1] = 1.2
    face = S.render_face(model, lighting=light, pose=pose, shape=SHAPE, background=BACKGROUND)
    verts = model.ict_mesh().vertices(face.identity, face.expression)
    head = person.head_region(model, pose, verts, SHAPE)
    img = np.broadcast_to(BACKGROUND, SHAPE + (3,)).copy()
    shade = np.clip(0.6 + 0.4 * head.normals[..., 2:3], 0, 1)
    img[head.coverage] = (HAIR * shade)[head.coverage]
    img[face.coverage] = face.image[face.coverage]
    return face, head, np.clip(img, 0, 1).astype(np.float32)


def test_head_region_reaches_beyond_the_face(scene):
    face, head, _ = scene
    assert (head.coverage[face.coverage]).mean() > 0.99          # the face's pixels are the mesh's too
    assert head.head.sum() > 0.3 * face.coverage.sum()           # scalp, ears and neck beyond the face
    assert not (head.head & face.coverage).any()
    n = head.normals[head.coverage]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    assert (head.normals[~head.coverage] == 0).all()


def test_head_region_at_a_smaller_scale(shipped_model, scene):
    face, head, _ = scene
    verts = shipped_model.ict_mesh().vertices(face.identity, face.expression)
    small = person.head_region(shipped_model, face.pose, verts, SHAPE, scale=0.5)
    assert small.coverage.shape == (150, 130)
    big = head.coverage.reshape(150, 2, 130, 2).mean(axis=(1, 3)) > 0.5
    assert (small.coverage == big).mean() > 0.97


def test_matte_holds_the_person_and_leaves_the_backdrop(scene):
    face, head, img = scene
    alpha = person.person_matte(img, face.coverage, head.coverage)
    assert alpha.shape == SHAPE and alpha.dtype == np.float32
    assert alpha.min() >= 0 and alpha.max() <= 1
    assert (alpha[face.coverage] == 1).all()
    assert (alpha[head.coverage] > 0.5).mean() > 0.97
    # the backdrop away from the head (the torso prior below it included) is background
    from scipy import ndimage

    far = ndimage.distance_transform_edt(~head.coverage) > 8
    assert (alpha[far] < 0.5).mean() > 0.97


def test_matte_needs_a_face():
    with pytest.raises(ValueError, match="face mask"):
        person.person_matte(np.zeros((40, 40, 3), np.float32), np.zeros((40, 40)))


def test_inflated_normals_of_a_disc():
    yy, xx = np.mgrid[0:201, 0:201]
    disc = ((xx - 100) ** 2 + (yy - 100) ** 2 <= 80 ** 2).astype(np.float32)
    n = person.inflated_normals(disc, face_width=100)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    assert n[100, 100, 2] > 0.99                                   # the middle faces the camera
    assert n[100, 176, 0] > 0.5 and n[100, 24, 0] < -0.5            # right rim right, left rim left
    assert n[24, 100, 1] > 0.5 and n[176, 100, 1] < -0.5            # top rim up (camera y up), bottom down
    assert (n[disc == 0] == (0, 0, 1)).all()


def test_person_normals_follow_the_mesh_and_are_continuous(scene):
    from scipy import ndimage

    face, head, _ = scene
    # a matte reaching past the mesh all around (hair volume): the mesh's outline lies inside it
    alpha = ndimage.binary_dilation(head.coverage, iterations=20).astype(np.float32)
    fw = float(face.coverage.any(0).sum())
    n = person.person_normals(alpha, head, face_width=fw)
    assert n.shape == SHAPE + (3,)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-4)
    deep = ndimage.distance_transform_edt(head.coverage) > 3.5 * 0.1 * fw     # past the blend's ramp
    assert np.abs(n[deep] - head.normals[deep]).max() < 0.05       # the mesh's own normals inside
    # no seam at the mesh's outline: across it neighbouring normals differ little (a hard switch from the
    # mesh's normals to the inflated ones would jump there)
    inside = alpha > 0.5
    c = head.coverage
    rows = (c[1:] != c[:-1]) & inside[1:] & inside[:-1]
    cols = (c[:, 1:] != c[:, :-1]) & inside[:, 1:] & inside[:, :-1]
    assert rows.sum() > 50 and cols.sum() > 50
    def across(m):
        return np.concatenate([np.linalg.norm(np.diff(m, axis=0), axis=-1)[rows],
                               np.linalg.norm(np.diff(m, axis=1), axis=-1)[cols]])

    hard = np.where(c[..., None], head.normals, person.inflated_normals(alpha, face_width=fw))
    soft_seam, hard_seam = np.percentile(across(n), 90), np.percentile(across(hard), 90)
    assert soft_seam < 0.25 * hard_seam, (soft_seam, hard_seam)
    assert across(n).max() < 0.25
