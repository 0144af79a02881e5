"""Reading the cropped Extended Yale Face Database B (Georghiades et al. 2001; Lee et al. 2005).

File names are ``yaleBNN_P00AsaaaEsee.pgm``: pose 00 (frontal), light azimuth ``saaa`` and elevation
``see`` in degrees. Light direction convention (checked on the images: at ``A = +70`` the LEFT half of
the picture is lit, i.e. the light is at camera ``-x``; at ``E = +45`` the forehead is lit)::

    w = (-cos E sin A,  sin E,  cos E cos A)      camera space: x right, y up, z toward the camera

Files ending in ``.bad`` are the dataset's own marking of corrupted captures and are skipped, as is the
ambient-only ``_Ambient`` image (it is stored uncropped, 640 x 480, so it does not register with the crops).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ImageError, ModelError
from ..io import read_image

_NAME = re.compile(r"^(yaleB\d\d)_P00A([+-]\d{3})E([+-]\d{2})\.pgm$")
#: Subset boundaries (degrees) on ``arccos(cos A cos E)``, giving 7/12/12/14/19 images per subject.
SUBSET_EDGES = (15.0, 30.0, 55.0, 80.0)


@dataclass(frozen=True)
class YalePhoto:
    """One single-light photo of the cropped Extended Yale B, as its file name describes it (:func:`parse_name`).

    Attributes
    ----------
    path : pathlib.Path
        The ``yaleBNN_P00AsaaaEsee.pgm`` file.
    subject : str
        The subject, ``yaleBNN``.
    azimuth : float
        Light azimuth ``A`` in degrees (``A = +70`` lights the LEFT half of the picture: light at camera ``-x``).
    elevation : float
        Light elevation ``E`` in degrees (``E = +45`` lights the forehead).

    References
    ----------
    Georghiades, Belhumeur & Kriegman, "From few to many", IEEE PAMI 23(6), 2001; Lee, Ho & Kriegman,
    "Acquiring linear subspaces for face recognition under variable lighting", IEEE PAMI 27(5), 2005.
    """

    path: Path
    subject: str
    azimuth: float
    elevation: float

    @property
    def light(self) -> np.ndarray:
        """Unit vector toward the light, camera space, shape (3,) float64 (:func:`light_direction`)."""
        return light_direction(self.azimuth, self.elevation)

    @property
    def angle(self) -> float:
        """Angle in degrees between the light and the camera axis (:func:`light_angle`)."""
        return light_angle(self.azimuth, self.elevation)

    @property
    def subset(self) -> int:
        """Standard Yale B subset 1-5 of the light position (:func:`light_subset`)."""
        return light_subset(self.azimuth, self.elevation)

    @property
    def tag(self) -> str:
        """The light position as the file name writes it, e.g. ``A+000E+00`` (frontal) or ``A-035E+15``."""
        return f"A{int(self.azimuth):+04d}E{int(self.elevation):+03d}"


def light_direction(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector toward the light, camera space, for a Yale B azimuth/elevation in degrees.

    ``w = (-cos E sin A, sin E, cos E cos A)`` (x right, y up, z toward the camera; see the module docstring
    for the convention's check on the images).

    Parameters
    ----------
    azimuth, elevation : float
        ``A`` and ``E`` in degrees.

    Returns
    -------
    numpy.ndarray, shape (3,) float64
        Unit vector toward the light.
    """
    a, e = np.radians(azimuth), np.radians(elevation)
    return np.array([-np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)])


def light_angle(azimuth: float, elevation: float) -> float:
    """Angle between the light and the camera axis, ``arccos(cos A cos E)``.

    Parameters
    ----------
    azimuth, elevation : float
        ``A`` and ``E`` in degrees.

    Returns
    -------
    float
        The angle in degrees, in [0, 180].
    """
    a, e = np.radians(azimuth), np.radians(elevation)
    return float(np.degrees(np.arccos(np.clip(np.cos(a) * np.cos(e), -1.0, 1.0))))


def light_subset(azimuth: float, elevation: float) -> int:
    """Standard Yale B subset 1-5 of a light position.

    The cut points are :data:`SUBSET_EDGES`, 15, 30, 55 and 80 degrees on :func:`light_angle`, giving
    7/12/12/14/19 images per subject.

    Parameters
    ----------
    azimuth, elevation : float
        ``A`` and ``E`` in degrees.

    Returns
    -------
    int
        The subset, 1 (nearly frontal light) to 5 (most oblique).
    """
    return int(np.searchsorted(SUBSET_EDGES, light_angle(azimuth, elevation))) + 1


def parse_name(path: Path) -> YalePhoto | None:
    """The photo a cropped Yale B file name describes.

    Parameters
    ----------
    path : pathlib.Path
        A file; only its name is read, which must be ``yaleBNN_P00AsaaaEsee.pgm`` exactly.

    Returns
    -------
    YalePhoto or None
        The photo, or None for any other name (``.bad`` files, the ``_Ambient`` image, other files).
    """
    m = _NAME.match(path.name)
    if not m:
        return None
    return YalePhoto(path, m.group(1), float(m.group(2)), float(m.group(3)))


def list_subjects(root) -> list[Path]:
    """Subject folders (``yaleBNN``) under ``root``, sorted; a clear error when there are none.

    Parameters
    ----------
    root : str or os.PathLike
        The CroppedYale folder.

    Returns
    -------
    list of pathlib.Path
        The sub-folders named ``yaleBNN``, sorted by name.

    Raises
    ------
    ModelError
        If ``root`` does not exist, is not a folder, or holds no subject folders.
    """
    root = Path(root)
    if not root.exists():
        raise ModelError(f"Yale B folder not found: {root}")
    if not root.is_dir():
        raise ModelError(f"not a folder: {root}")
    subjects = sorted(p for p in root.iterdir() if p.is_dir() and re.fullmatch(r"yaleB\d\d", p.name))
    if not subjects:
        raise ModelError(f"no subject folders (yaleBNN) in {root}")
    return subjects


def subject_photos(folder) -> list[YalePhoto]:
    """The single-light photos of one subject, sorted by file name (``.bad`` and ambient skipped).

    Parameters
    ----------
    folder : str or os.PathLike
        One subject folder, ``yaleBNN``.

    Returns
    -------
    list of YalePhoto
        The files whose names :func:`parse_name` reads, sorted by file name.
    """
    folder = Path(folder)
    photos = [p for p in (parse_name(f) for f in sorted(folder.iterdir())) if p is not None]
    return photos


def load_subject(folder, *, min_photos: int = 12):
    """Load one subject's photos as a (K, H, W) float32 stack in [0, 1] and their (K, 3) light directions.

    Photos that cannot be read, or whose size differs from the subject's most common size, are skipped
    with a warning. Colour images are averaged to gray.

    Parameters
    ----------
    folder : str or os.PathLike
        One subject folder, ``yaleBNN``.
    min_photos : int, optional
        Fewest usable photos (default 12).

    Returns
    -------
    images : numpy.ndarray, shape (K, H, W) float32
        The usable photos, in [0, 1], in file-name order.
    lights : numpy.ndarray, shape (K, 3) float64
        Unit vectors toward each photo's light, camera space (:attr:`YalePhoto.light`).
    photos : list of YalePhoto
        The photos kept, in the same order.

    Raises
    ------
    ModelError
        When fewer than ``min_photos`` usable photos remain.

    Warns
    -----
    UserWarning
        For each photo skipped (unreadable, or of another size).
    """
    folder = Path(folder)
    photos = subject_photos(folder)
    images, kept = [], []
    for ph in photos:
        try:
            img, _ = read_image(ph.path)
        except ImageError as exc:
            warnings.warn(f"skipping {ph.path.name}: {exc}", stacklevel=2)
            continue
        if img.ndim == 3:
            img = img[..., :3].mean(axis=2)
        images.append(img.astype(np.float32))
        kept.append(ph)
    if images:
        shapes = [im.shape for im in images]
        common = max(set(shapes), key=lambda s: (shapes.count(s), s))
        ok = [i for i, s in enumerate(shapes) if s == common]
        for i, s in enumerate(shapes):
            if s != common:
                warnings.warn(f"skipping {kept[i].path.name}: size {s[1]}x{s[0]} differs from the "
                              f"subject's {common[1]}x{common[0]}", stacklevel=2)
        images = [images[i] for i in ok]
        kept = [kept[i] for i in ok]
    if len(images) < min_photos:
        raise ModelError(f"{folder.name}: only {len(images)} usable single-light photos "
                         f"(need at least {min_photos})")
    lights = np.stack([p.light for p in kept])
    return np.stack(images), lights, kept
