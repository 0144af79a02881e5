"""Face detection and 68-point landmarks (solver.landmarks) against the iBUG-annotated images in
../shared/data/landmarks and the Extended Yale B crops."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from solver import RelightError
from solver import landmarks as lm

ANNOTATED = ["breakingbad.jpg", "takeo.ppm", "lenna.png"]
NME_MAX = 0.08
# Yale subjects whose A+000E+00 crop needs the padded retry (found by hand) and some that do not.
YALE_SUBJECTS = ["yaleB11", "yaleB12", "yaleB18", "yaleB25", "yaleB30", "yaleB36"]


def load(path: Path, mode: str | None = None) -> np.ndarray:
    """float32 [0, 1] array, as solver.io gives it (a local helper: solver.io is written separately)."""
    with Image.open(path) as im:
        if mode is not None:
            im = im.convert(mode)
        elif im.mode not in ("L", "RGB", "RGBA"):
            im = im.convert("RGB")
        return np.asarray(im, dtype=np.float32) / 255.0


def annotated(data_dir: Path, name: str):
    folder = data_dir / "landmarks"
    return load(folder / name), lm.read_pts(folder / (Path(name).stem + ".pts"))


def closest(faces, gt):
    assert faces, "no face detected"
    return min(faces, key=lambda f: float(np.mean(np.linalg.norm(f.landmarks - gt, axis=1))))


@pytest.fixture(scope="module")
def detections(data_dir):
    """{name: (image, gt, faces)} for the annotated images, detected once for the module."""
    out = {}
    for name in ANNOTATED:
        image, gt = annotated(data_dir, name)
        out[name] = (image, gt, lm.detect_faces(image))
    return out


def yale(data_dir: Path, subject: str, condition: str = "A+000E+00") -> np.ndarray:
    return load(data_dir / "CroppedYale" / subject / f"{subject}_P00{condition}.pgm")


# ------------------------------------------------------------------------------------------------------------
# accuracy on annotated images

@pytest.mark.slow
@pytest.mark.parametrize("name", ANNOTATED)
def test_nme_on_annotated_image(detections, name):
    image, gt, faces = detections[name]
    face = closest(faces, gt)
    nme = lm.normalized_mean_error(face.landmarks, gt)
    assert nme <= NME_MAX, f"{name}: NME {nme:.4f}"
    assert face.landmarks.shape == (68, 2) and face.landmarks.dtype == np.float64
    left, top, right, bottom = face.box
    cx, cy = gt.mean(axis=0)
    assert left < cx < right and top < cy < bottom, "the matched face's box does not hold the annotated face"
    assert np.isfinite(face.score)


@pytest.mark.parametrize("name", ANNOTATED)
def test_one_based_pts_shift_helps(detections, name):
    """The .pts files are 1-based: read_pts's points (file - 1) must fit the detections better than the file's
    raw values and, where the fit is tight enough to tell (frontal takeo and lenna), better than file - 2."""
    _, gt, faces = detections[name]
    pred = closest(faces, gt).landmarks
    nme = lm.normalized_mean_error(pred, gt)
    assert nme < lm.normalized_mean_error(pred, gt + 1.0)
    if name != "breakingbad.jpg":
        assert nme < lm.normalized_mean_error(pred, gt - 1.0)


def test_faces_sorted_largest_first(detections):
    _, gt, faces = detections["breakingbad.jpg"]
    # two people (the README's third "face" is a weak false hit on the seat that dlib gives at some scales)
    assert len(faces) >= 2
    areas = [f.area for f in faces]
    assert areas == sorted(areas, reverse=True)
    centres = np.array([[(f.box[0] + f.box[2]) / 2, (f.box[1] + f.box[3]) / 2] for f in faces])
    gt_centre = gt.mean(axis=0)
    assert np.min(np.linalg.norm(centres - gt_centre, axis=1)) < 100          # Walter (annotated), right
    assert np.any((centres[:, 0] > 550) & (centres[:, 0] < 950) & (centres[:, 1] < 600))  # Jesse, left


def test_upscaled_image_uses_full_resolution(data_dir):
    """lenna 3x (1536 px) is detected on an 800 px copy; landmarks must still match the scaled GT."""
    cv2 = pytest.importorskip("cv2")
    image, gt = annotated(data_dir, "lenna.png")
    big = cv2.resize(image, (image.shape[1] * 3, image.shape[0] * 3), interpolation=cv2.INTER_CUBIC)
    big = np.clip(big, 0.0, 1.0)
    gt3 = (gt + 0.5) * 3.0 - 0.5
    faces = lm.detect_faces(big, max_detect_side=800)
    assert len(faces) == 1
    assert lm.normalized_mean_error(faces[0].landmarks, gt3) <= NME_MAX
    # the predictor ran on the 1536 px image: dlib gives integer pixels there, not multiples of ~1.92
    frac = faces[0].landmarks / (1536 / 800)
    assert np.mean(np.abs(frac - np.round(frac)) > 0.05) > 0.5


# ------------------------------------------------------------------------------------------------------------
# input handling

@pytest.mark.parametrize("name", ["lenna.png", "takeo.ppm"])
def test_gray_matches_colour(data_dir, detections, name):
    _, gt, faces = detections[name]
    colour = closest(faces, gt).landmarks
    gray = closest(lm.detect_faces(load(data_dir / "landmarks" / name, "L")), gt).landmarks
    assert lm.normalized_mean_error(gray, colour) <= 0.03
    assert lm.normalized_mean_error(gray, gt) <= NME_MAX


def test_dtypes_and_alpha_agree(detections):
    image, _, faces = detections["takeo.ppm"]
    ref = faces[0].landmarks
    u8 = np.rint(image * 255).astype(np.uint8)
    u16 = u8.astype(np.uint16) * 257
    rgba = np.dstack([image, np.zeros(image.shape[:2], np.float32)])      # alpha must be ignored
    for variant in (u8, u16, image.astype(np.float64), rgba, u8[:, :, :1]):
        got = lm.detect_faces(variant)
        assert len(got) == 1
        if variant.ndim == 3 and variant.shape[2] == 1:
            assert lm.normalized_mean_error(got[0].landmarks, ref) <= 0.03
        else:
            np.testing.assert_array_equal(got[0].landmarks, ref)


@pytest.mark.slow
def test_no_face_gives_empty_list():
    rng = np.random.default_rng(0)
    assert lm.detect_faces(rng.random((300, 400)).astype(np.float32)) == []
    assert lm.detect_faces(rng.random((240, 320, 3)).astype(np.float32)) == []
    assert lm.detect_faces(np.full((200, 200, 3), 0.5, np.float32)) == []


@pytest.mark.parametrize("bad", [np.zeros((4, 4, 5), np.float32), np.zeros((2, 3, 4, 5)), np.zeros((0, 5)),
                                 np.zeros((8, 8), np.int32)])
def test_bad_images_raise(bad):
    with pytest.raises(RelightError):
        lm.detect_faces(bad)


def test_missing_predictor_raises_relight_error(monkeypatch, tmp_path, detections):
    monkeypatch.setattr(lm, "_predictor", None)
    monkeypatch.setenv(lm.PREDICTOR_ENV, str(tmp_path / "nope.dat"))
    image = detections["takeo.ppm"][0]
    with pytest.raises(RelightError, match="not found"):
        lm.detect_faces(image)
    with pytest.raises(RelightError):
        lm.landmarks_in_box(image, (0, 0, 50, 50))


# ------------------------------------------------------------------------------------------------------------
# tight crops (Extended Yale B)

def plausible(points: np.ndarray, shape) -> None:
    h, w = shape[:2]
    inner = points[27:]                            # nose, eyes, mouth: inside the crop
    assert np.all(inner >= -0.5) and np.all(inner[:, 0] <= w - 0.5) and np.all(inner[:, 1] <= h - 0.5)
    margin = 0.15 * np.array([w, h])               # jaw and brow ends may fall just outside a tight crop
    assert np.all(points >= -margin) and np.all(points <= np.array([w, h]) + margin)
    eyes, nose, mouth = points[36:48, 1].mean(), points[30:36, 1].mean(), points[48:68, 1].mean()
    assert eyes < nose < mouth
    assert points[36:42, 0].mean() < points[42:48, 0].mean()   # image-left eye is iBUG's 36-41


@pytest.mark.parametrize("subject", YALE_SUBJECTS)
def test_yale_crop_gives_one_plausible_face(data_dir, subject):
    image = yale(data_dir, subject)
    faces = lm.detect_faces(image)
    assert len(faces) == 1
    plausible(faces[0].landmarks, image.shape)


def test_yale_crop_needs_pad_retry(data_dir):
    image = yale(data_dir, "yaleB12")
    assert lm.detect_faces(image, pad_retry=False) == []
    faces = lm.detect_faces(image)
    assert len(faces) == 1
    left, top, right, bottom = faces[0].box
    assert left < 0 and right > image.shape[1] - 1 - 20        # the face fills the crop


def test_landmarks_in_box(data_dir, detections):
    _, gt, faces = detections["lenna.png"]
    image = detections["lenna.png"][0]
    np.testing.assert_array_equal(lm.landmarks_in_box(image, faces[0].box), faces[0].landmarks)
    crop = yale(data_dir, "yaleB11")
    h, w = crop.shape
    pts = lm.landmarks_in_box(crop, (-0.1 * w, 0.0, 1.1 * w, h))    # a fallback box over the whole crop
    assert pts.shape == (68, 2)
    plausible(pts, crop.shape)
    with pytest.raises(RelightError):
        lm.landmarks_in_box(image, (10, 10, 5, 20))


# ------------------------------------------------------------------------------------------------------------
# .pts and NME

def test_pts_round_trip(tmp_path, data_dir):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 500, size=(68, 2))
    path = tmp_path / "x.pts"
    lm.write_pts(path, pts)
    np.testing.assert_allclose(lm.read_pts(path), pts, atol=1e-6)
    text = path.read_text().splitlines()
    assert text[:3] == ["version: 1", "n_points:  68", "{"] and text[-1] == "}"
    x, y = (float(v) for v in text[3].split())
    assert abs(x - (pts[0, 0] + 1)) < 1e-5 and abs(y - (pts[0, 1] + 1)) < 1e-5    # 1-based on disk
    gt = lm.read_pts(data_dir / "landmarks" / "takeo.pts")
    assert gt.shape == (68, 2)
    np.testing.assert_allclose(gt[0], [32.310345 - 1, 99.612347 - 1])


def test_read_pts_rejects_garbage(tmp_path):
    bad = tmp_path / "bad.pts"
    bad.write_text("version: 1\nn_points: 68\n{\n1 2\n}\n")
    with pytest.raises(RelightError):
        lm.read_pts(bad)
    with pytest.raises(RelightError):
        lm.read_pts(tmp_path / "missing.pts")


def test_normalized_mean_error_definition():
    gt = np.zeros((68, 2))
    gt[36] = [10.0, 20.0]
    gt[45] = [50.0, 20.0]                           # outer eye corners 40 px apart
    pred = gt + [3.0, 4.0]                          # every point 5 px off
    assert lm.normalized_mean_error(pred, gt) == pytest.approx(5.0 / 40.0)
    assert lm.normalized_mean_error(gt, gt) == 0.0
    with pytest.raises(RelightError):
        lm.normalized_mean_error(pred[:67], gt)


# ------------------------------------------------------------------------------------------------------------
# the detection copy: cv2.resize(INTER_AREA) against an exact area average

def area_mean(img: np.ndarray, h_out: int, w_out: int) -> np.ndarray:
    """Reference: each output pixel the exact (float64) mean of the input area it covers (separable
    overlap weights, as the sparse-matrix average solver.landmarks used before it called cv2.resize)."""
    def weights(n_in, n_out):
        edges = np.arange(n_out + 1) * (n_in / n_out)
        cols = np.arange(n_in)[None, :]
        w = np.clip(np.minimum(edges[1:, None], cols + 1) - np.maximum(edges[:-1, None], cols), 0, None)
        return w / w.sum(axis=1, keepdims=True)

    rows = np.tensordot(weights(img.shape[0], h_out), img.astype(np.float64), axes=(1, 0))
    return np.moveaxis(np.tensordot(weights(img.shape[1], w_out), rows, axes=(1, 1)), 0, 1)


def area_average(img: np.ndarray, h_out: int, w_out: int) -> np.ndarray:
    # C-contiguous: dlib reads its input's buffer as C-ordered (the moveaxis above is not)
    return np.ascontiguousarray(np.clip(np.rint(area_mean(img, h_out, w_out)), 0, 255).astype(np.uint8))


@pytest.mark.parametrize("scale", [1.0, 0.9036, 0.8165, 0.5, 0.37])
def test_detection_copy_is_an_area_average(data_dir, scale):
    img = lm._to_uint8(load(data_dir / "landmarks" / "lenna.png"))
    size = (int(round(img.shape[0] * scale)), int(round(img.shape[1] * scale * 0.93)))
    small = lm._downscale(img, *size)
    assert small.shape[:2] == size and small.dtype == np.uint8
    # the exact mean, rounded: only where it is a tie (x.5, up to float32 weights) may the two differ
    assert np.abs(small - area_mean(img, *size)).max() <= 0.5 + 1e-4


@pytest.mark.slow
def test_detections_unchanged_by_the_area_downscale(data_dir, detections, monkeypatch):
    """The boxes and landmarks found on cv2's INTER_AREA copy are those found on the exact area average
    (the annotated photos, and a Yale crop found by the padded retry)."""
    cases = [detections[name][::2] for name in ANNOTATED]
    image = yale(data_dir, "yaleB11")
    cases.append((image, lm.detect_faces(image)))
    monkeypatch.setattr(lm, "_downscale", area_average)
    for image, faces in cases:
        ref = lm.detect_faces(image)
        assert len(faces) == len(ref) >= 1
        for f, r in zip(faces, ref):
            np.testing.assert_allclose(f.box, r.box, atol=1e-9)
            np.testing.assert_allclose(f.landmarks, r.landmarks, atol=0.5)
