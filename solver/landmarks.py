"""Face detection and 68-point facial landmarks (dlib).

Faces are found with dlib's HOG + linear-SVM frontal face detector
(``dlib.get_frontal_face_detector()``) and their landmarks placed with dlib's ensemble-of-regression-trees
shape predictor, the method of V. Kazemi and J. Sullivan, "One Millisecond Face Alignment with an Ensemble of
Regression Trees", CVPR 2014, using the 68-point model trained on the iBUG 300-W data set (C. Sagonas,
G. Tzimiropoulos, S. Zafeiriou, M. Pantic, "300 Faces in-the-Wild Challenge: The first facial landmark
localization Challenge", ICCV Workshops 2013) and shipped by the ``face_recognition_models`` package.
Landmarks follow the iBUG 300-W 68-point scheme (0-based indices here): jaw 0-16, eyebrows 17-26,
nose 27-35, eyes 36-47 (outer corners 36 and 45), mouth 48-67.

Coordinates are the package's pixel coordinates (see :mod:`solver`): ``(x, y)`` = (column, row), origin at the
centre of the top-left pixel, as dlib uses them. iBUG ``.pts`` files count from 1, so :func:`read_pts`
subtracts 1 and :func:`write_pts` adds it back.

Detection runs on a copy downscaled so its long side is at most ``max_detect_side`` (area averaging); the
boxes are scaled back and the shape predictor runs at full resolution on the original image. Tight crops
in which the face fills the frame (the 192 x 168 Extended Yale B crops) usually give no detection, because
the detector's window needs some margin around the face; :func:`detect_faces` then retries on a copy padded
on every side (black, then edge-replicated) and maps the results back.
"""

from __future__ import annotations

import importlib.util
import os
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .errors import RelightError

__all__ = [
    "Face", "detect_faces", "landmarks_in_box", "read_pts", "write_pts", "normalized_mean_error",
    "N_LANDMARKS", "PREDICTOR_ENV", "as_landmarks", "check_landmark_geometry", "find_faces", "pick_face",
    "load_detector", "WEAK_SCORE", "CROP_SCORE", "CROP_AREA", "orientation_scores", "turned_score",
    "looks_upside_down", "UPSIDE_DOWN_MARGIN",
]

N_LANDMARKS = 68
#: Environment variable that may name another 68-point dlib shape-predictor ``.dat`` file.
PREDICTOR_ENV = "RELIGHT_SHAPE_PREDICTOR"
_PREDICTOR_FILE = "shape_predictor_68_face_landmarks.dat"

#: Retries on tight crops, in order, until one finds a face: (``numpy.pad`` mode, padding on each side as a
#: fraction of the image's height/width). Black padding gives the tightest, most plausible boxes on the
#: Extended Yale B crops; edge replication finds tight crops of other photos that black padding misses.
PAD_RETRIES = (("constant", 0.3), ("edge", 0.2))
#: Phases of the detector's 5/6 pyramid that are scanned (see ``_detect_once``).
DETECT_PHASES = 3
#: The upsampled detection pass is skipped once a face this wide (detection-copy pixels) is found.
UPSAMPLE_SKIP_SIDE = 160.0


def as_landmarks(points, *, name: str = "landmarks") -> np.ndarray:
    """Validated landmarks (the one landmark check of the package).

    Parameters
    ----------
    points : array_like
        Landmarks to check: 68 ``(x, y)`` points of numbers.
    name : str, optional
        What the error message calls them.

    Returns
    -------
    numpy.ndarray, shape (68, 2)
        float64, finite.

    Raises
    ------
    solver.errors.RelightError
        For anything else, in one line naming ``name``.
    """
    try:
        a = np.array(points)
    except (TypeError, ValueError):
        raise RelightError(f"{name} must be 68 finite (x, y) points of numbers") from None
    if a.dtype.kind not in "iuf" or a.shape != (N_LANDMARKS, 2):
        raise RelightError(f"{name} must be 68 finite (x, y) points of numbers, got shape {a.shape}"
                           + ("" if a.dtype.kind in "iuf" else f" of {a.dtype.name} values"))
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise RelightError(f"{name} must be 68 finite (x, y) points (they hold NaN or infinity)")
    return a


def check_landmark_geometry(landmarks) -> np.ndarray:
    """Check that landmarks span a face-like area.

    The outer eye corners (36, 45) must be more than 1 px apart and the points must not lie on one line
    (the second singular value of the centred points over 1 px).

    Parameters
    ----------
    landmarks : array_like, shape (68, 2)
        Landmarks, e.g. from :func:`as_landmarks`.

    Returns
    -------
    array_like
        ``landmarks``, unchanged.

    Raises
    ------
    solver.errors.RelightError
        For degenerate landmarks (one line).
    """
    a = np.asarray(landmarks, dtype=np.float64)
    iod = float(np.linalg.norm(a[36] - a[45]))
    spread = np.linalg.svd(a - a.mean(0), compute_uv=False)
    if not iod > 1.0 or not spread[1] > 1.0:
        raise RelightError("landmarks are degenerate (the eye corners coincide or the points are collinear)")
    return landmarks


@dataclass(frozen=True, eq=False)
class Face:
    """One detected face. Compared by identity (it holds an array).

    Attributes
    ----------
    box : tuple of float
        ``(left, top, right, bottom)`` in pixel coordinates of the input image (dlib's inclusive rectangle
        corners).
    landmarks : numpy.ndarray, shape (68, 2)
        float64 ``(x, y)`` in iBUG order.
    score : float
        The detector's score (``nan`` for a box that did not come from the detector, e.g. a fallback box
        covering a crop with landmarks from :func:`landmarks_in_box`).

    Raises
    ------
    solver.errors.RelightError
        For a box that is not four numbers or landmarks that are not 68 x 2.
    """

    box: tuple[float, float, float, float]
    landmarks: np.ndarray
    score: float = float("nan")

    def __post_init__(self):
        box = tuple(float(v) for v in self.box)
        if len(box) != 4:
            raise RelightError(f"face box must be (left, top, right, bottom), got {self.box!r}")
        pts = np.asarray(self.landmarks, dtype=np.float64)
        if pts.shape != (N_LANDMARKS, 2):
            raise RelightError(f"face landmarks must be {N_LANDMARKS} x 2, got shape {pts.shape}")
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "landmarks", pts)
        object.__setattr__(self, "score", float(self.score))

    @property
    def area(self) -> float:
        """The box's area in pixels (0 for an empty box)."""
        left, top, right, bottom = self.box
        return max(0.0, right - left) * max(0.0, bottom - top)


# --------------------------------------------------------------------------------------------------------------
# model loading (once, lazily)

_lock = threading.Lock()
_detector = None
_predictor = None
#: dlib does not document its detector and shape predictor objects as safe to run from two threads at
#: once (the app's detection job beside a "match lighting" estimate, or a job a closed window left
#: running), so every call goes through this lock; the detector runs on one core anyway.
_run_lock = threading.Lock()


def _dlib():
    # imported on first use: a process that is given its landmarks (the app after an edit, a batch worker
    # for --landmarks) never loads dlib's native module
    try:
        import dlib  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - dlib is a dependency
        raise RelightError(f"dlib is not installed ({exc}); install dlib-bin or dlib") from exc
    return dlib


def _predictor_path() -> Path:
    """The 68-point model: $RELIGHT_SHAPE_PREDICTOR, else the file shipped in ``face_recognition_models``.

    The package is located without importing it (its ``__init__`` needs ``pkg_resources``, which recent
    setuptools no longer provides).
    """
    env = os.environ.get(PREDICTOR_ENV)
    if env:
        return Path(env)
    try:
        spec = importlib.util.find_spec("face_recognition_models")
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.submodule_search_locations:
        raise RelightError(
            "the 68-point landmark model is missing: install the face-recognition-models package "
            f"or set {PREDICTOR_ENV} to a shape_predictor_68_face_landmarks.dat file")
    return Path(list(spec.submodule_search_locations)[0]) / "models" / _PREDICTOR_FILE


def _get_detector():
    global _detector
    if _detector is None:
        with _lock:
            if _detector is None:
                _detector = _dlib().get_frontal_face_detector()
    return _detector


def _get_predictor():
    global _predictor
    if _predictor is None:
        with _lock:
            if _predictor is None:
                path = _predictor_path()
                if not path.is_file():
                    raise RelightError(f"landmark model file not found: {path} (set {PREDICTOR_ENV} "
                                       "to a shape_predictor_68_face_landmarks.dat file)")
                try:
                    predictor = _dlib().shape_predictor(str(path))
                except Exception as exc:  # dlib raises its own RuntimeError subclasses
                    raise RelightError(f"cannot load landmark model {path}: {exc}") from exc
                _predictor = predictor
    return _predictor


def load_detector() -> None:
    """Load dlib's face detector and the 68-point shape predictor now rather than on the first call.

    A batch worker's start-up: about 2 s, paid once per process instead of in the first
    :func:`detect_faces`.

    Raises
    ------
    solver.errors.RelightError
        When dlib or the predictor file (``$RELIGHT_SHAPE_PREDICTOR``, else ``face_recognition_models``'
        file) is missing.
    """
    _get_detector()
    _get_predictor()


# --------------------------------------------------------------------------------------------------------------
# image handling

def _to_uint8(image) -> np.ndarray:
    """uint8 H x W (gray) or H x W x 3 (RGB), C-contiguous, as dlib wants it."""
    a = np.asarray(image)
    if a.ndim == 3:
        c = a.shape[2]
        if c == 1 or c == 2:        # gray (+ alpha)
            a = a[:, :, 0]
        elif c == 3 or c == 4:      # RGB (+ alpha)
            a = a[:, :, :3]
        else:
            raise RelightError(f"image has {c} channels; expected 1, 3 or 4")
    elif a.ndim != 2:
        raise RelightError(f"image has shape {a.shape}; expected H x W or H x W x C")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise RelightError(f"image is empty (shape {a.shape})")
    if a.dtype == np.uint8:
        out = a
    elif a.dtype == np.uint16:
        out = ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)
    elif a.dtype == np.bool_:
        out = a.astype(np.uint8) * 255
    elif np.issubdtype(a.dtype, np.floating):
        f = np.nan_to_num(a.astype(np.float32), nan=0.0, posinf=1.0, neginf=0.0)
        out = np.rint(np.clip(f, 0.0, 1.0) * 255.0).astype(np.uint8)
    else:
        raise RelightError(f"unsupported image dtype {a.dtype}; expected float in [0, 1], uint8 or uint16")
    return np.ascontiguousarray(out)


def _downscale(img: np.ndarray, h_out: int, w_out: int) -> np.ndarray:
    """Area-average resize of a uint8 image to h_out x w_out (both no larger than the input):
    ``cv2.resize`` with ``INTER_AREA``, each output pixel the mean of the input area it covers."""
    h, w = img.shape[:2]
    if (h_out, w_out) == (h, w):
        return img
    return cv2.resize(img, (w_out, h_out), interpolation=cv2.INTER_AREA)


def _shape_to_array(shape) -> np.ndarray:
    if shape.num_parts != N_LANDMARKS:
        raise RelightError(f"the landmark model gives {shape.num_parts} points, expected {N_LANDMARKS}")
    return np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)


def _predict(img_u8: np.ndarray, box) -> np.ndarray:
    dlib = _dlib()
    left, top, right, bottom = (int(round(float(v))) for v in box)
    if right <= left or bottom <= top:
        raise RelightError(f"face box {tuple(box)} is empty")
    predictor = _get_predictor()
    with _run_lock:
        shape = predictor(img_u8, dlib.rectangle(left, top, right, bottom))
    return _shape_to_array(shape)


def _run_detector(img: np.ndarray, scale: float, upsample: int, cache: dict, threshold: float = 0.0):
    """[(box, score)] from the detector on ``img`` resized by ``scale`` (<= 1), boxes in ``img``'s pixels."""
    h, w = img.shape[:2]
    size = (min(h, max(1, int(round(h * scale)))), min(w, max(1, int(round(w * scale)))))
    if size not in cache:                # C-contiguous: dlib reads the buffer as C-ordered
        cache[size] = np.ascontiguousarray(_downscale(img, *size))
    small = cache[size]
    h_s, w_s = small.shape[:2]
    sx, sy = w / w_s, h / h_s        # original pixels per detection pixel, per axis
    detector = _get_detector()
    with _run_lock:
        rects, scores, _ = detector.run(small, int(upsample), float(threshold))
    out = []
    for r, sc in zip(rects, scores):
        # pixel centres: x_orig + 0.5 = (x_small + 0.5) * sx
        box = ((r.left() + 0.5) * sx - 0.5, (r.top() + 0.5) * sy - 0.5,
               (r.right() + 0.5) * sx - 0.5, (r.bottom() + 0.5) * sy - 0.5)
        out.append((box, float(sc)))
    return out


def _same_face(a, b) -> bool:
    ix = min(a[2], b[2]) - max(a[0], b[0])
    iy = min(a[3], b[3]) - max(a[1], b[1])
    if ix <= 0 or iy <= 0:
        return False
    inter = ix * iy
    area_a = (a[2] - a[0]) * (a[3] - a[1])
    area_b = (b[2] - b[0]) * (b[3] - b[1])
    return inter / (area_a + area_b - inter) > 0.4 or inter / min(area_a, area_b) > 0.8


def _detect_once(img: np.ndarray, max_detect_side: int, upsample: int, threshold: float = 0.0):
    """[(box, score)] in the coordinates of ``img`` (uint8), duplicates merged (best score kept).

    dlib scans an image pyramid with steps of 5/6, and a face whose score is near the threshold can be found
    at one phase of that pyramid and missed at another (the annotated face of breakingbad.jpg is). So the
    detector is run at ``DETECT_PHASES`` phases, scales (5/6)**(i/DETECT_PHASES), without upsampling, plus
    once with ``upsample`` at the first phase for faces too small for the 80 x 80 window -- unless the
    phases found a face at least ``UPSAMPLE_SKIP_SIDE`` px wide in the detection copy (then the faces it
    could add are under half that size: background faces of a portrait); hits are merged.
    """
    h, w = img.shape[:2]
    base = min(1.0, float(max_detect_side) / max(h, w))
    hits, cache = [], {}
    for i in range(DETECT_PHASES):
        hits.extend(_run_detector(img, base * (5.0 / 6.0) ** (i / DETECT_PHASES), 0, cache, threshold))
    # The upsampled pass (most of the time) only finds faces under the 80 px window of the detection
    # copy; skip it when the pyramid already found a face at least UPSAMPLE_SKIP_SIDE px wide there.
    largest = max(((b[2] - b[0]) * base for b, _ in hits), default=0.0)
    if upsample > 0 and largest < UPSAMPLE_SKIP_SIDE:
        hits.extend(_run_detector(img, base, int(upsample), cache, threshold))
    hits.sort(key=lambda t: t[1], reverse=True)
    kept = []
    for box, sc in hits:
        if not any(_same_face(box, k[0]) for k in kept):
            kept.append((box, sc))
    return kept


# --------------------------------------------------------------------------------------------------------------
# public API

def detect_faces(image, *, max_detect_side: int = 800, upsample: int = 1, pad_retry: bool = True,
                 threshold: float = 0.0) -> list[Face]:
    """Detect faces and their 68 landmarks.

    The detector is dlib's HOG frontal face detector, the landmarks its 68-point ERT shape predictor.

    Parameters
    ----------
    image : array_like, shape (H, W), (H, W, 3) or (H, W, 4)
        Float in [0, 1], uint8 or uint16; alpha is ignored.
    max_detect_side : int, optional
        The detector runs on a copy whose long side is at most this (never enlarged, except by dlib's
        ``upsample`` doublings of that copy); the shape predictor runs on the full-resolution image.
    upsample : int, optional
        dlib's upsampling doublings of the detection copy.
    pad_retry : bool, optional
        Try an image with no detection again padded on every side (``PAD_RETRIES``: black, then
        edge-replicated), which finds the faces of tight crops; boxes and landmarks are then given in
        the original image's coordinates (they may lie slightly outside it).
    threshold : float, optional
        dlib's detection threshold offset (``adjust_threshold``): negative values also return weaker
        detections, e.g. faces under extreme side light.

    Returns
    -------
    list of Face
        Largest box first; ``[]`` when there is no face.

    References
    ----------
    Kazemi & Sullivan, "One millisecond face alignment with an ensemble of regression trees", CVPR 2014.
    """
    if max_detect_side < 1:
        raise RelightError(f"max_detect_side must be positive, got {max_detect_side}")
    if upsample < 0:
        raise RelightError(f"upsample must be >= 0, got {upsample}")
    img = _to_uint8(image)
    offset = (0.0, 0.0)
    work = img
    dets = _detect_once(img, max_detect_side, upsample, threshold)
    if not dets and pad_retry:
        h, w = img.shape[:2]
        for mode, fraction in PAD_RETRIES:
            py, px = int(round(fraction * h)), int(round(fraction * w))
            pad = ((py, py), (px, px)) + (((0, 0),) if img.ndim == 3 else ())
            work = np.ascontiguousarray(np.pad(img, pad, mode=mode))
            offset = (float(px), float(py))
            # detect the padded copy at the resolution the original was detected at
            side = max(1, int(round(max_detect_side * max(work.shape[:2]) / max(h, w))))
            dets = _detect_once(work, side, upsample, threshold)
            if dets:
                break
    ox, oy = offset
    faces = []
    for box, score in dets:
        pts = _predict(work, box)
        pts[:, 0] -= ox
        pts[:, 1] -= oy
        b = (box[0] - ox, box[1] - oy, box[2] - ox, box[3] - oy)
        faces.append(Face(box=tuple(float(v) for v in b), landmarks=pts, score=score))
    faces.sort(key=lambda f: f.area, reverse=True)
    return faces


#: :func:`find_faces`: when dlib's default threshold finds no face, weaker detections are accepted down to
#: this score anywhere (faces under strong side light score below the default threshold) ...
WEAK_SCORE = -0.5
#: ... and down to this score when the box covers at least :data:`CROP_AREA` of the image (a tight crop such
#: as Extended Yale B's). False detections on these photos score about -0.9 to -1.0 and are small.
CROP_SCORE = -1.0
CROP_AREA = 0.4


def find_faces(image, *, weak_score: float = WEAK_SCORE, crop_score: float = CROP_SCORE) -> list[Face]:
    """The faces the solver works on.

    :func:`detect_faces` at dlib's threshold, or when that finds none, its weaker detections scoring at
    least ``weak_score``, or at least ``crop_score`` when they cover :data:`CROP_AREA` of the image.

    Parameters
    ----------
    image : array_like
        As for :func:`detect_faces`.
    weak_score : float, optional
        Lowest score of a weak detection anywhere (default :data:`WEAK_SCORE`).
    crop_score : float, optional
        Lowest score of a weak detection that fills the image (default :data:`CROP_SCORE`).

    Returns
    -------
    list of Face
        Largest first; possibly empty.
    """
    faces = detect_faces(image)
    if faces:
        return faces
    H, W = np.asarray(image).shape[:2]
    return [f for f in detect_faces(image, threshold=crop_score)
            if f.score >= weak_score or (f.box[2] - f.box[0]) * (f.box[3] - f.box[1]) >= CROP_AREA * H * W]


#: :func:`looks_upside_down`: the face's region, turned 180 degrees, must score this much more with the
#: detector than as it is (calibrated by ``benchmarks/plausibility.py``).
UPSIDE_DOWN_MARGIN = 0.3
#: :func:`orientation_scores` detects in a crop of the face's box widened by this fraction of its size on
#: every side, scaled so that the box is :data:`ORIENTATION_FACE_PX` pixels wide (dlib's window is 80).
ORIENTATION_MARGIN = 0.5
ORIENTATION_FACE_PX = 120


def _overlap(a, b) -> float:
    """The intersection of boxes ``a`` and ``b`` over the smaller one's area (0 when apart)."""
    ix = min(a[2], b[2]) - max(a[0], b[0])
    iy = min(a[3], b[3]) - max(a[1], b[1])
    if ix <= 0 or iy <= 0:
        return 0.0
    small = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
    return ix * iy / max(small, 1e-9)


def orientation_scores(image, face: Face, *, threshold: float = -2.0) -> tuple[float, float]:
    """The detector's scores of a face as it is and turned 180 degrees.

    Both are taken on the same small crop around the face (:data:`ORIENTATION_MARGIN`,
    :data:`ORIENTATION_FACE_PX`), so they compare like with like and cost two detections of a few
    hundred pixels. The shape predictor puts its 68 points in upright order inside any box, so the
    landmarks of an upside-down face look upright and fit the model well: only the photo tells. An
    upright face scores higher as it is; an upside-down one higher turned.

    Parameters
    ----------
    image : array_like
        The photo, as for :func:`detect_faces`.
    face : Face
        The face whose place is scored (detections overlapping its box by half).
    threshold : float, optional
        dlib's threshold offset: lower scores count as none.

    Returns
    -------
    upright, turned : float
        The best scores (dlib's, as :attr:`Face.score`); ``-inf`` for none down to ``threshold``.
    """
    img = _to_uint8(image)
    H, W = img.shape[:2]
    left, top, right, bottom = face.box
    side = max(right - left, bottom - top, 1.0)
    m = ORIENTATION_MARGIN * side
    x0, y0 = max(0, int(np.floor(left - m))), max(0, int(np.floor(top - m)))
    x1, y1 = min(W, int(np.ceil(right + m)) + 1), min(H, int(np.ceil(bottom + m)) + 1)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return float("-inf"), float("-inf")
    crop = np.ascontiguousarray(img[y0:y1, x0:x1])
    h, w = crop.shape[:2]
    detect_side = max(1, int(round(max(h, w) * min(1.0, ORIENTATION_FACE_PX / side))))
    box = (left - x0, top - y0, right - x0, bottom - y0)
    scores = []
    for turned in (False, True):
        work = np.ascontiguousarray(crop[::-1, ::-1]) if turned else crop
        best = float("-inf")
        for (l, t, r, b), score in _detect_once(work, detect_side, 0, threshold):
            if turned:
                l, t, r, b = w - 1 - r, h - 1 - b, w - 1 - l, h - 1 - t
            if _overlap((l, t, r, b), box) > 0.5:
                best = max(best, score)
        scores.append(best)
    return scores[0], scores[1]


def turned_score(image, face: Face, *, threshold: float = CROP_SCORE) -> float:
    """The best detector score at a face's place in the whole photo turned 180 degrees.

    One detection of the photo (:func:`detect_faces`' resolution), for a weak detection (score < 0), which
    may be a box around an upside-down face too small within it for :func:`orientation_scores`' crop.

    Parameters
    ----------
    image : array_like
        The photo.
    face : Face
        The face; detections overlapping its box by half the smaller count.
    threshold : float, optional
        dlib's threshold offset (default :data:`CROP_SCORE`).

    Returns
    -------
    float
        The score, or ``-inf`` when there is none down to ``threshold``.
    """
    img = _to_uint8(image)
    H, W = img.shape[:2]
    best = float("-inf")
    for (l, t, r, b), score in _detect_once(np.ascontiguousarray(img[::-1, ::-1]), 800, 1, threshold):
        if _overlap((W - 1 - r, H - 1 - b, W - 1 - l, H - 1 - t), face.box) > 0.5:
            best = max(best, score)
    return best


def looks_upside_down(image, face: Face) -> bool:
    """Whether a detected face is upside down.

    True when :func:`orientation_scores`' turned score beats the upright one by
    :data:`UPSIDE_DOWN_MARGIN`; or, for a weak detection (score < 0, what :func:`find_faces` accepts when
    nothing is found at dlib's threshold), when :func:`turned_score` reaches dlib's threshold (0) and
    beats the face's own score by the margin.

    Parameters
    ----------
    image : array_like
        The photo.
    face : Face
        One of its faces.

    Returns
    -------
    bool
    """
    upright, turned = orientation_scores(image, face)
    if np.isfinite(turned) and turned > upright + UPSIDE_DOWN_MARGIN:
        return True
    if face.score < 0:
        whole = turned_score(image, face)
        return bool(whole >= 0.0 and whole > face.score + UPSIDE_DOWN_MARGIN)
    return False


def pick_face(faces: list[Face], index: int) -> Face:
    """The face ``--face N`` names.

    Parameters
    ----------
    faces : list of Face
        Largest first, as :func:`find_faces` gives them.
    index : int
        0 = the largest; a negative index is never counted from the end.

    Returns
    -------
    Face
        ``faces[index]``.

    Raises
    ------
    solver.errors.RelightError
        For an index out of range (one line saying how many faces there are).
    """
    n = len(faces)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
        have = f"faces 0 to {n - 1}" if n > 1 else ("only face 0" if n == 1 else "no face")
        raise RelightError(f"face {index!r} is out of range: {n} face{'s' if n != 1 else ''} found ({have})")
    return faces[int(index)]


def landmarks_in_box(image, box) -> np.ndarray:
    """The 68 landmarks the shape predictor puts in a given box.

    For a box that did not come from :func:`detect_faces` (a user's, or one covering a whole crop). The
    predictor was trained on dlib detector boxes, which cover brows to chin and roughly ear to ear, so
    a box of that extent gives the best result.

    Parameters
    ----------
    image : array_like
        The photo, as for :func:`detect_faces`.
    box : sequence of float
        ``(left, top, right, bottom)`` in pixels.

    Returns
    -------
    numpy.ndarray, shape (68, 2)
        float64 ``(x, y)``, iBUG order.

    Raises
    ------
    solver.errors.RelightError
        For a box that is not four finite numbers.
    """
    b = tuple(float(v) for v in box)
    if len(b) != 4 or not np.all(np.isfinite(b)):
        raise RelightError(f"face box must be 4 finite numbers (left, top, right, bottom), got {box!r}")
    return _predict(_to_uint8(image), b)


def read_pts(path) -> np.ndarray:
    """Read an iBUG ``.pts`` file.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        float64 0-based pixel coordinates (the file's 1-based ones minus 1).

    Raises
    ------
    solver.errors.RelightError
        For an unreadable file, no ``{ ... }`` block, a bad point line or a wrong point count.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise RelightError(f"cannot read landmark file {path}: {exc}") from exc
    lines = [ln.strip() for ln in text.splitlines()]
    try:
        start, end = lines.index("{"), lines.index("}")
    except ValueError:
        raise RelightError(f"{path} is not an iBUG .pts file (no {{ ... }} block)") from None
    n = None
    for ln in lines[:start]:
        if ln.lower().startswith("n_points"):
            n = int(ln.split(":", 1)[1])
    try:
        pts = np.array([[float(v) for v in ln.split()[:2]] for ln in lines[start + 1:end] if ln],
                       dtype=np.float64).reshape(-1, 2)
    except ValueError as exc:
        raise RelightError(f"{path}: bad point line ({exc})") from exc
    if n is not None and len(pts) != n:
        raise RelightError(f"{path}: header says {n} points, found {len(pts)}")
    return pts - 1.0


def write_pts(path, pts) -> None:
    """Write 0-based pixel coordinates as an iBUG ``.pts`` file (1-based).

    Parameters
    ----------
    path : str or os.PathLike
        The file (replaced if it exists).
    pts : array_like, shape (n, 2)
        0-based ``(x, y)``.

    Raises
    ------
    solver.errors.RelightError
        For points that are not n x 2.
    """
    p = np.asarray(pts, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise RelightError(f"points must be n x 2, got shape {p.shape}")
    body = "\n".join(f"{x + 1.0:.6f} {y + 1.0:.6f}" for x, y in p)
    Path(path).write_text(f"version: 1\nn_points:  {len(p)}\n{{\n{body}\n}}\n")


def normalized_mean_error(pred, gt) -> float:
    """Mean point-to-point error over the 68 points divided by the outer-eye-corner distance of ``gt``.

    The inter-ocular normalisation of 300-W: iBUG points 37 and 46 (0-based 36 and 45).

    Parameters
    ----------
    pred, gt : array_like, shape (68, 2)
        Predicted and ground-truth landmarks.

    Returns
    -------
    float
    """
    p, g = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if p.shape != (N_LANDMARKS, 2) or g.shape != (N_LANDMARKS, 2):
        raise RelightError(f"landmarks must be {N_LANDMARKS} x 2, got {p.shape} and {g.shape}")
    d = float(np.linalg.norm(g[36] - g[45]))
    if not d > 0:
        raise RelightError("ground-truth eye corners coincide; cannot normalise")
    return float(np.mean(np.linalg.norm(p - g, axis=1)) / d)
