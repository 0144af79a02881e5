"""One Extended Yale B subject scanned by photometric stereo: the first stage of the model build
(:func:`solver.model.build.build_model`).

:func:`scan_subject` runs robust photometric stereo on the subject's single-light photos, registered to
each other by translation (:mod:`solver.model.photometric_stereo`), giving albedo and camera-space
normals in the 192 x 168 crop, and finds the 68 landmarks on the frontally lit photo
(:func:`solver.landmarks.detect_faces`). :func:`control_points` adds ten forehead points above the brows
(the crop's face hull reaches the forehead, which the landmarks do not).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..landmarks import detect_faces
from . import yale
from .photometric_stereo import aligned_photometric_stereo

__all__ = ["FRONTAL_TAG", "SubjectScan", "scan_subject", "control_points", "forehead_points"]

BROWS = np.arange(17, 27)
NOSE_TIP = 30
FOREHEAD_FACTOR = 0.6              # forehead points: brow + 0.6 (brow - nose tip)
FRONTAL_TAG = "A+000E+00"


def forehead_points(landmarks) -> np.ndarray:
    """Ten points above the brows, extrapolated away from the nose tip (the same rule for every face).

    ``brow + 0.6 (brow - nose tip)`` for each of the ten brow landmarks 17-26 and the nose tip 30.

    Parameters
    ----------
    landmarks : array_like, shape (68, 2)
        The 68 landmarks (x, y) in pixels.

    Returns
    -------
    numpy.ndarray, shape (10, 2) float64
        The forehead points (x, y), in the order of the brow landmarks.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    return lm[BROWS] + FOREHEAD_FACTOR * (lm[BROWS] - lm[NOSE_TIP])


def control_points(landmarks) -> np.ndarray:
    """The 68 landmarks followed by the ten :func:`forehead_points`.

    The crop's face hull reaches the forehead, which the landmarks do not; the hull of these 78 points
    covers it.

    Parameters
    ----------
    landmarks : array_like, shape (68, 2)
        The 68 landmarks (x, y) in pixels.

    Returns
    -------
    numpy.ndarray, shape (78, 2) float64
        The landmarks, then the forehead points.
    """
    return np.concatenate([np.asarray(landmarks, dtype=np.float64), forehead_points(landmarks)])


@dataclass
class SubjectScan:
    """One Yale B subject scanned by photometric stereo (:func:`scan_subject`).

    Attributes
    ----------
    name : str
        The subject folder's name, ``yaleBNN``.
    images : numpy.ndarray, shape (K, H, W) float32
        The single-light photos, registered to each other.
    shifts : numpy.ndarray, shape (K, 2) float64
        Translation (dx, dy) applied to each photo.
    photos : list of solver.model.yale.YalePhoto
        The photos, in the order of ``images``.
    albedo : numpy.ndarray, shape (H, W) float32
        Photometric-stereo albedo (0 where invalid).
    normals : numpy.ndarray, shape (H, W, 3) float32
        Unit camera-space normals (zero where invalid).
    valid : numpy.ndarray, shape (H, W) bool
        Pixels where photometric stereo succeeded.
    landmarks : numpy.ndarray, shape (68, 2) float64
        The 68 landmarks (x, y) in crop pixels, found on the frontally lit photo.
    """

    name: str
    images: np.ndarray       # (K, H, W), registered to each other
    shifts: np.ndarray       # (K, 2) translation (dx, dy) applied to each photo
    photos: list
    albedo: np.ndarray       # (H, W)
    normals: np.ndarray      # (H, W, 3)
    valid: np.ndarray        # (H, W)
    landmarks: np.ndarray    # (68, 2)


def _frontal_landmarks(scan_images, photos, albedo, normals, name):
    order = sorted(range(len(photos)), key=lambda i: (photos[i].tag != FRONTAL_TAG, photos[i].angle))
    candidates = [scan_images[i] for i in order[:3]]
    candidates.append(np.clip(albedo * np.clip(normals[..., 2], 0, 1) / max(albedo.max(), 1e-6), 0, 1))
    for img in candidates:
        faces = detect_faces(img.astype(np.float32))
        if faces:
            return faces[0].landmarks.astype(np.float64)
    raise ModelError(f"{name}: no face found by the landmark detector")


def scan_subject(folder, *, min_photos: int = 12) -> SubjectScan:
    """Photometric stereo and landmarks of one Yale B subject folder.

    Loads the subject's single-light photos (:func:`solver.model.yale.load_subject`), runs robust
    photometric stereo on them, registered to each other by translation
    (:func:`solver.model.photometric_stereo.aligned_photometric_stereo`), and finds the 68 landmarks
    (:func:`solver.landmarks.detect_faces`) on the frontally lit photo (``A+000E+00``, :data:`FRONTAL_TAG`);
    failing that, on the photos whose light is next closest to the camera axis (three photos in all), then
    on a rendering of the albedo shaded by ``n_z``.

    Parameters
    ----------
    folder : str or os.PathLike
        One subject folder of the CroppedYale set, ``yaleBNN``.
    min_photos : int, optional
        Fewest usable single-light photos (default 12).

    Returns
    -------
    SubjectScan
        Albedo, normals and validity in the 192 x 168 crop, the registered photos and the landmarks.

    Raises
    ------
    ModelError
        When fewer than ``min_photos`` photos are usable, photometric stereo fails on most pixels (more
        than half), or the landmark detector finds no face.
    """
    folder = Path(folder)
    images, lights, photos = yale.load_subject(folder, min_photos=min_photos)
    albedo, normals, valid, _, aligned, shifts = aligned_photometric_stereo(images, lights)
    if valid.mean() < 0.5:
        raise ModelError(f"{folder.name}: photometric stereo failed on most pixels")
    lm = _frontal_landmarks(aligned, photos, albedo, normals, folder.name)
    return SubjectScan(folder.name, aligned, shifts, photos, albedo, normals, valid, lm)
