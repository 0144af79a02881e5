"""solver.fit.fit_plausibility: ordinary photos fit without a warning; mirrored, flipped, upside-down,
20x-scaled landmark sets each warn; degenerate landmarks and an out-of-range face are one-line errors."""

import numpy as np
import pytest

from solver.decompose import find_landmarks, load_image
from solver.errors import RelightError
from solver.fit import fit_face, fit_plausibility
from solver.landmarks import check_landmark_geometry, find_faces, pick_face


@pytest.fixture(scope="module")
def portrait(portraits_dir, shipped_model):
    """(image shape, detected landmarks, mesh) of a real portrait."""
    img, _, _ = load_image(portraits_dir / "ffhq_00104.png")
    return img.shape, find_landmarks(img), shipped_model.ict_mesh()


def warnings_for(portrait, pts):
    shape, _, mesh = portrait
    return fit_plausibility(fit_face(pts, mesh), pts, shape)


@pytest.mark.slow
def test_ordinary_photos_do_not_warn(portrait, yale_frontal, obama_photo, shipped_model):
    assert warnings_for(portrait, portrait[1]) == []
    for path in (yale_frontal, obama_photo):
        img, _, _ = load_image(path)
        lm = find_landmarks(img)
        assert fit_plausibility(fit_face(lm, shipped_model.ict_mesh()), lm, img.shape) == []


@pytest.mark.slow
def test_mirrored_and_flipped_landmarks_warn(portrait):
    (H, W, _), lm, _ = portrait
    for pts in (np.c_[W - 1 - lm[:, 0], lm[:, 1]], np.c_[lm[:, 0], H - 1 - lm[:, 1]]):
        w = warnings_for(portrait, pts)
        assert any("mirrored" in m for m in w), w


def test_upside_down_face_warns(portrait):
    (H, W, _), lm, _ = portrait
    w = warnings_for(portrait, np.c_[W - 1 - lm[:, 0], H - 1 - lm[:, 1]])
    assert any("upside down" in m for m in w), w
    assert not any("mirrored" in m for m in w)          # a rotation is not a mirror


def test_landmarks_20x_too_large_warn(portrait):
    w = warnings_for(portrait, portrait[1] * 20.0)
    assert any("outside" in m for m in w) and any("larger than the photo" in m for m in w), w


def test_landmarks_of_another_face_shape_warn_by_residual(portrait):
    """Shuffled landmark order: no face shape fits them."""
    lm = portrait[1].copy()
    rng = np.random.default_rng(1)
    lm[17:68] = lm[17:68][rng.permutation(51)]
    w = warnings_for(portrait, lm)
    assert any("do not fit a face" in m for m in w), w


def test_warnings_are_one_line_each(portrait):
    (H, _, _), lm, _ = portrait
    for m in warnings_for(portrait, np.c_[lm[:, 0], H - 1 - lm[:, 1]]):
        assert "\n" not in m and m


def test_collinear_landmarks_are_degenerate():
    pts = np.c_[np.linspace(0, 200, 68), np.linspace(0, 100, 68)]
    with pytest.raises(RelightError, match="degenerate"):
        check_landmark_geometry(pts)
    with pytest.raises(RelightError, match="degenerate"):
        check_landmark_geometry(np.zeros((68, 2)))


def test_pick_face_out_of_range(obama_photo):
    img, _, _ = load_image(obama_photo)
    faces = find_faces(img)
    assert len(faces) >= 1 and pick_face(faces, 0) is faces[0]
    for bad in (len(faces), 99, -1, -7, True):
        with pytest.raises(RelightError, match="out of range"):
            pick_face(faces, bad)
    with pytest.raises(RelightError, match="out of range"):
        find_landmarks(img, face=99)


@pytest.mark.slow
def test_upside_down_photo_is_told_by_the_photo(portraits_dir):
    """The shape predictor gives an upside-down face upright-looking landmarks (their fit is plausible), so
    the photo itself is asked: the face's crop scores higher with the detector turned 180 degrees."""
    from solver.landmarks import looks_upside_down, orientation_scores

    for name in ("ffhq_00104.png", "obama.jpg"):
        img, _, _ = load_image(portraits_dir / name)
        face = find_faces(img)[0]
        upright, turned = orientation_scores(img, face)
        assert upright > turned and not looks_upside_down(img, face)
        turned_img = np.ascontiguousarray(img[::-1, ::-1])
        faces = find_faces(turned_img)
        assert faces and looks_upside_down(turned_img, faces[0]), name
