"""Large photos: the solve on a bounded working copy, the relight applied to the full photo in bands.

The decomposition's memory grows with the pixels it solves (about 300 bytes a pixel), so a photo of more
than :data:`DIRECT_PIXELS` pixels is not solved at its own size. :func:`solver.decompose` then

1. finds the face on the full photo's samples (the detector already runs on a copy downscaled to 800 px,
   the shape predictor on the full resolution), or takes the given landmarks (full-photo pixels);
2. crops the face with a margin of :data:`CROP_MARGIN` eye distances around its landmarks (forehead,
   hair, ears and the :class:`solver.decompose.Halo` fit in it) and scales the crop down by area
   averaging (``cv2.resize`` ``INTER_AREA``) so it has at most :data:`WORK_PIXELS` pixels: the
   :class:`WorkingCopy`, whose ``box`` and ``scale`` map it to the full photo (:meth:`WorkingCopy.to_full`);
3. solves that copy as any photo, so its :class:`solver.decompose.Decomposition` (``image``, maps,
   ``landmarks``, ``pose``) is in working-copy pixels; ``d.working`` says how they map to the photo.

Photos up to :data:`DIRECT_PIXELS` (every 1 and 2 MP photo) are solved as before, bit for bit; so is every
photo given ``direct_pixels=None``. ``decompose(..., crop=False)`` makes the working copy of the **whole**
photo scaled down to at most ``work_pixels`` instead of the face's crop (``box`` = the photo): the desktop
app's solve of a large photo, whose views (relit, original, split, maps, mask) and landmark editor then show
the whole photo at the working copy's resolution, its exports still carried to full size here.

:func:`full_resolution` then carries a working-copy result (a relit or delit photo) to the full photo: the
low-frequency ratio of the result to the working copy,

    q = (R_w + eps) / (I_w + eps),        eps = DETAIL_EPS (15/255, the guard of Eq. 22's detail),

upsampled bilinearly (the ``cv2.resize`` ``INTER_LINEAR`` grid) band by band (:data:`BAND_ROWS` rows at a
time), multiplies the full photo: ``R = (I + eps) q - eps``. On the working copy itself that gives the
result back exactly; at full resolution the photo keeps its own detail under the working copy's change of
shading -- the spirit of the ``hybrid`` relight (the photo's pixels under a shading ratio) and of Sec. 7.1's
Gaussian ratio detail ``I / G(I)`` that Eq. 22 multiplies by: where Eq. 22 re-synthesizes a face,
``q ~ rho E / G(I_w)``, and ``(I + eps) q`` is Eq. 22 with the detail of the full photo, its Gaussian
taken at the working copy's scale. (The approximation: the change of shading is the working copy's,
smooth below its pixel size; a delit photo keeps the photo's detail above the working copy's resolution.)
Outside the crop the photo is copied unchanged. Peak memory: the photo's samples, the output's and a few
bands, never a float copy of the full photo.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from .errors import RelightError, one_line
from .lighting import SHADOW_LEVEL

__all__ = [
    "BAND_ROWS",
    "CROP_MARGIN",
    "DIRECT_PIXELS",
    "RATIO_EPS",
    "WORK_PIXELS",
    "OutOfMemory",
    "WorkingCopy",
    "crop_box",
    "full_resolution",
    "make_working_copy",
    "needs_working_copy",
    "out_of_memory",
    "samples_to_float",
]

#: Largest photo (width x height) solved at its own size (about 750 MB for the solve); every 1 and 2 MP photo
#: (the FFHQ portraits, 1024 x 1024; a 1920 x 1080 frame) is solved as before.
DIRECT_PIXELS = 2_500_000
#: A larger photo is solved on a working copy of at most this many pixels: the face's crop (a face that fills
#: the frame then is about as large as in a 1 MP portrait, a smaller face in a large photo larger), so the
#: solve costs what a 1 MP photo's does, whatever the photo's size.
WORK_PIXELS = 1_200_000
#: Margin of the working copy's crop around the landmarks' bounding box, in eye distances (outer corners):
#: the forehead above the brows (about 0.9) plus the halo's reach and smoothing (0.8), with room to spare.
CROP_MARGIN = 2.0
#: Rows of the full photo relit at a time by :func:`full_resolution`.
BAND_ROWS = 256
#: The guard of the ratio :func:`full_resolution` carries to the full photo (that of Eq. 22's detail).
RATIO_EPS = float(SHADOW_LEVEL)   # the guard of Eq. 22's detail (solver.relight.eq22.DETAIL_EPS)
#: A ratio within this of 1 is 1: the photo's pixel is kept as it is (the result's rounding, e.g. a GL frame).
UNCHANGED = 1e-6


class OutOfMemory(RelightError, MemoryError):
    """Not enough memory for a photo (a one-line :class:`~solver.errors.RelightError`, and still a MemoryError)."""


def out_of_memory(exc: MemoryError, what: str) -> OutOfMemory:
    """The one-line :class:`OutOfMemory` for a MemoryError raised while doing ``what``.

    Parameters
    ----------
    exc : MemoryError
        The error caught (an :class:`OutOfMemory` is returned as it is).
    what : str
        What was being done, e.g. ``"to read the photo"``.

    Returns
    -------
    OutOfMemory
        ``not enough memory {what} ({exc's message})``.
    """
    if isinstance(exc, OutOfMemory):
        return exc
    detail = one_line(exc) or "MemoryError"
    return OutOfMemory(f"not enough memory {what} ({detail})")


@dataclass(frozen=True)
class WorkingCopy:
    """How a decomposition's working copy maps to the full photo.

    A working-copy pixel centre ``(u, v)`` is at ``((u + 0.5) / sx - 0.5 + x0, (v + 0.5) / sy - 0.5 + y0)``
    in the photo, ``(sx, sy)`` = :attr:`scale` (working pixels per photo pixel, <= 1).

    Attributes
    ----------
    photo : numpy.ndarray, shape (H, W) or (H, W, C)
        The full photo's samples in their own dtype: uint8, uint16, or float32 in [0, 1]; alpha and
        gray + alpha as :func:`solver.io.read_samples` gives them.
    box : tuple of int
        (x0, y0, x1, y1): the crop in full-photo pixels, end exclusive.
    size : tuple of int
        (w, h): the working copy's size.
    """

    photo: np.ndarray
    box: tuple[int, int, int, int]
    size: tuple[int, int]

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the full photo."""
        return int(self.photo.shape[0]), int(self.photo.shape[1])

    @property
    def scale(self) -> tuple[float, float]:
        """(sx, sy): working-copy pixels per photo pixel along x and y (<= 1)."""
        x0, y0, x1, y1 = self.box
        return self.size[0] / (x1 - x0), self.size[1] / (y1 - y0)

    @property
    def offset(self) -> tuple[int, int]:
        """(x0, y0): the crop's top-left corner in full-photo pixels."""
        return self.box[0], self.box[1]

    def to_full(self, xy) -> np.ndarray:
        """Working-copy pixel coordinates as full-photo pixel coordinates.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            (x, y) in working-copy pixels.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            (x, y) in full-photo pixels, float64.
        """
        p = np.asarray(xy, dtype=np.float64)
        s = np.array(self.scale)
        return (p + 0.5) / s - 0.5 + np.array(self.offset, dtype=np.float64)

    def to_work(self, xy) -> np.ndarray:
        """Full-photo pixel coordinates as working-copy pixel coordinates (the inverse of :meth:`to_full`).

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            (x, y) in full-photo pixels.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            (x, y) in working-copy pixels, float64.
        """
        p = np.asarray(xy, dtype=np.float64)
        s = np.array(self.scale)
        return (p - np.array(self.offset, dtype=np.float64) + 0.5) * s - 0.5

    def pose_to_full(self, pose):
        """A weak-perspective pose of the working copy in full-photo pixels.

        Its scale is divided by the mean of :attr:`scale` (the two axes' scales differ by the rounding of
        the size only) and its translation mapped by :meth:`to_full`.

        Parameters
        ----------
        pose : solver.fit.Pose
            A pose in working-copy pixels.

        Returns
        -------
        solver.fit.Pose
        """
        s = float(np.mean(self.scale))
        t = self.to_full(np.asarray(pose.translation, dtype=np.float64))
        return replace(pose, scale=float(pose.scale) / s, translation=(float(t[0]), float(t[1])))


def needs_working_copy(shape, direct_pixels=DIRECT_PIXELS) -> bool:
    """Whether a photo is solved on a working copy.

    Parameters
    ----------
    shape : tuple of int
        (H, W, ...) of the photo.
    direct_pixels : int or None, optional
        Largest photo solved at its own size (default :data:`DIRECT_PIXELS`; None: never a working copy).

    Returns
    -------
    bool
        True when ``H * W > direct_pixels``.
    """
    return direct_pixels is not None and int(shape[0]) * int(shape[1]) > int(direct_pixels)


def crop_box(landmarks, shape) -> tuple[int, int, int, int]:
    """The working copy's crop: the landmarks' bounding box grown by :data:`CROP_MARGIN` eye distances.

    Parameters
    ----------
    landmarks : array_like, shape (68, 2)
        Full-photo landmarks (iBUG order; the eye distance is that of points 36 and 45).
    shape : tuple of int
        (H, W, ...) of the photo.

    Returns
    -------
    tuple of int
        (x0, y0, x1, y1), end exclusive, clipped to the photo and never empty.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    H, W = int(shape[0]), int(shape[1])
    iod = float(np.linalg.norm(lm[36] - lm[45]))
    m = CROP_MARGIN * max(iod, 1.0)
    x0 = int(np.clip(np.floor(lm[:, 0].min() - m), 0, W - 1))
    y0 = int(np.clip(np.floor(lm[:, 1].min() - m), 0, H - 1))
    x1 = int(np.clip(np.ceil(lm[:, 0].max() + m) + 1, x0 + 1, W))
    y1 = int(np.clip(np.ceil(lm[:, 1].max() + m) + 1, y0 + 1, H))
    return x0, y0, x1, y1


def samples_to_float(samples) -> np.ndarray:
    """Samples as float32 in [0, 1], as :func:`solver.io.read_image` converts them.

    Parameters
    ----------
    samples : array_like
        uint8 (divided by 255), uint16 (by 65535) or float (clipped to [0, 1]).

    Returns
    -------
    numpy.ndarray
        float32, the shape of ``samples``.
    """
    a = np.asarray(samples)
    if a.dtype == np.uint8:
        return a.astype(np.float32) / np.float32(255)
    if a.dtype == np.uint16:
        return a.astype(np.float32) / np.float32(65535)
    return np.clip(a.astype(np.float32, copy=False), 0.0, 1.0)


def make_working_copy(photo, landmarks, work_pixels: int = WORK_PIXELS, *,
                      crop: bool = True) -> tuple[WorkingCopy, np.ndarray]:
    """The working copy of a photo: the face's :func:`crop_box`, scaled down by area averaging.

    Parameters
    ----------
    photo : numpy.ndarray, shape (H, W) or (H, W, C)
        The photo's samples (uint8, uint16 or float in [0, 1]).
    landmarks : array_like, shape (68, 2), or None
        Full-photo landmarks; not needed (may be None) with ``crop=False``.
    work_pixels : int, optional
        Most pixels of the working copy (default :data:`WORK_PIXELS`); it is never enlarged.
    crop : bool, optional
        True (the command line): the face's crop, whose face gets more of the working copy's pixels.
        False: the whole photo scaled down (``box`` = the photo), so every map of the decomposition covers
        the whole photo at a lower resolution -- the desktop app's view of a large photo
        (``relight_app.state.viewer.VIEW_PIXELS``).

    Returns
    -------
    copy : WorkingCopy
        How the working copy maps to the photo.
    pixels : numpy.ndarray, shape (h, w) or (h, w, C)
        The working copy, float32 in [0, 1].
    """
    if crop:
        x0, y0, x1, y1 = crop_box(landmarks, photo.shape)
    else:
        x0, y0, x1, y1 = 0, 0, int(photo.shape[1]), int(photo.shape[0])
    crop = photo[y0:y1, x0:x1]
    hc, wc = crop.shape[:2]
    s = min(1.0, float(np.sqrt(float(work_pixels) / (hc * wc))))
    w, h = max(1, int(np.floor(wc * s))), max(1, int(np.floor(hc * s)))
    if (w, h) == (wc, hc):
        small = np.array(crop)
    else:
        src = crop if crop.dtype in (np.uint8, np.uint16) else crop.astype(np.float32)
        small = cv2.resize(src, (w, h), interpolation=cv2.INTER_AREA)
        if crop.ndim == 3 and small.ndim == 2:
            small = small[..., None]
    return WorkingCopy(photo=photo, box=(x0, y0, x1, y1), size=(w, h)), samples_to_float(small)


def _rows(h_src: int, h_dst: int):
    """For each destination row of a bilinear resize from ``h_src`` to ``h_dst`` rows (the ``cv2.resize``
    INTER_LINEAR grid, clamped at the borders): the two source rows and the second one's weight."""
    f = (np.arange(h_dst, dtype=np.float64) + 0.5) * (h_src / h_dst) - 0.5
    i0 = np.floor(f).astype(np.int64)
    w = f - i0
    low = i0 < 0
    i0[low], w[low] = 0, 0.0
    high = i0 >= h_src - 1
    i0[high], w[high] = h_src - 1, 0.0
    i1 = np.minimum(i0 + 1, h_src - 1)
    return i0, i1, w.astype(np.float32)


def _colour_view(a: np.ndarray, colour: int) -> np.ndarray:
    return a[..., None] if a.ndim == 2 else a[..., :colour]


def full_resolution(d, result, *, band_rows: int = BAND_ROWS) -> np.ndarray:
    """Carry a working-copy result to the full photo, band by band.

    The full photo ``d.working.photo`` is relit by the ratio of ``result`` to the working copy (see the
    module docstring); outside the crop it is copied unchanged.

    Parameters
    ----------
    d : solver.decompose.Decomposition
        A decomposition solved on a working copy (``d.working`` set).
    result : array_like, shape (h, w) or (h, w, C)
        What :func:`solver.relight` or :func:`solver.delight` returns for ``d``: float in [0, 1], alpha
        ignored.
    band_rows : int, optional
        Rows of the full photo done at a time (default :data:`BAND_ROWS`); changes the memory, never the
        pixels.

    Returns
    -------
    numpy.ndarray
        The full photo's samples relit: its shape and dtype, alpha kept.
    """
    wc = d.working
    if wc is None:
        raise RelightError("full_resolution needs a decomposition of a working copy (d.working is None)")
    try:
        return _full_resolution(d, wc, result, max(1, int(band_rows)))
    except MemoryError as exc:
        raise out_of_memory(exc, f"to relight the {wc.shape[1]} x {wc.shape[0]} photo") from None


def _full_resolution(d, wc: WorkingCopy, result, band_rows: int) -> np.ndarray:
    photo = wc.photo
    C = d.channels
    res = np.asarray(result, dtype=np.float32)
    res = (res[..., None] if res.ndim == 2 else res)[..., :C]
    I_w = d.image if d.image.ndim == 3 else d.image[..., None]
    if res.shape != I_w.shape:
        raise RelightError(f"the result has shape {res.shape[:2]}, the working copy {I_w.shape[:2]}")
    eps = np.float32(RATIO_EPS)
    ratio = np.ascontiguousarray((res + eps) / (I_w + eps), dtype=np.float32)
    ratio[np.abs(ratio - 1.0) < UNCHANGED] = 1.0      # the photo as it was: copied, not recomputed
    changed = np.any(ratio != 1.0, axis=2)
    h, w = ratio.shape[:2]
    x0, y0, x1, y1 = wc.box
    Wc, Hc = x1 - x0, y1 - y0
    colour = 1 if photo.ndim == 2 else min(photo.shape[2], 3)
    top = {np.dtype(np.uint8): 255, np.dtype(np.uint16): 65535}.get(photo.dtype)
    out = photo.copy()
    src_view, dst_view = _colour_view(photo, colour), _colour_view(out, colour)
    i0, i1, wy = _rows(h, Hc)
    sx = w / Wc
    for j0 in range(0, Hc, band_rows):
        j1 = min(j0 + band_rows, Hc)
        s0, s1 = int(i0[j0]), int(i1[j1 - 1]) + 1
        cols = np.flatnonzero(changed[s0:s1].any(axis=0))
        if cols.size == 0:                           # a ratio of 1: the band stays the photo's
            continue
        # the crop's columns whose bilinear weights reach a changed source column (2 columns to spare)
        c0 = max(0, int(np.floor((cols[0] - 2 + 0.5) / sx - 0.5)))
        c1 = min(Wc, int(np.ceil((cols[-1] + 2 + 0.5) / sx - 0.5)) + 1)
        rows = ratio[s0:s1]
        if w != Wc:                                  # the horizontal pass: row by row, so band-exact
            rows = cv2.resize(rows, (Wc, s1 - s0), interpolation=cv2.INTER_LINEAR).reshape(s1 - s0, Wc, C)
        rows = np.ascontiguousarray(rows[:, c0:c1])
        q = np.empty((j1 - j0,) + rows.shape[1:], np.float32)
        for j in range(j0, j1):                      # the vertical pass, one row at a time: q = a (1 - t) + b t
            t = float(wy[j])
            a, b = rows[i0[j] - s0], rows[i1[j] - s0]
            q[j - j0] = a if t == 0.0 else cv2.addWeighted(a, 1.0 - t, b, t, 0.0)
        band = src_view[y0 + j0:y0 + j1, x0 + c0:x0 + c1]
        dst = dst_view[y0 + j0:y0 + j1, x0 + c0:x0 + c1]
        if top:                                      # (I + eps) q - eps in sample units, rounded and clipped
            c = float(eps) * top
            if C != band.shape[-1]:                  # one ratio for the equal channels of gray + alpha
                q = np.repeat(q, band.shape[-1], axis=-1)
            v = cv2.multiply(np.ascontiguousarray(band), q, dtype=cv2.CV_32F)
            v = cv2.scaleAdd(q, c, v)
            depth = cv2.CV_8U if photo.dtype == np.uint8 else cv2.CV_16U
            dst[...] = cv2.add(v, (-c,) * 4, dtype=depth).reshape(dst.shape)     # a Scalar: every channel
        else:
            dst[...] = np.clip((band.astype(np.float32) + eps) * q - eps, 0.0, 1.0)
    return out
