"""Image input/output for the solver: files <-> float32 arrays in [0, 1].

Array conventions (see :mod:`solver`):

* An image is a float32 array with values in [0, 1] and one of the shapes

  - ``(H, W)``       gray,
  - ``(H, W, 3)``    RGB,
  - ``(H, W, 4)``    RGBA (straight, not premultiplied, alpha; alpha is the last channel).

  Row 0 is the top of the picture *as displayed*: EXIF orientation is applied on reading.
  There is no two-channel (gray + alpha) array: a gray-with-alpha file is returned as RGBA with the
  gray value replicated into R, G and B, and its :class:`ImageInfo` remembers ``mode == "LA"`` so that
  :func:`write_like` can write it back as gray + alpha.
* Integer pixel values ``v`` of a ``b``-bit file map to ``v / (2**b - 1)`` (``/255`` or ``/65535``;
  a PGM/PPM with ``maxval`` m maps to ``v / m``), so 16-bit files keep their full precision.

:func:`read_image` reads PNG, JPEG, TIFF, PGM/PPM, BMP, GIF and WebP (8/16 bit, float TIFF); :func:`write_image`
and :func:`write_like` write them (not GIF). The codecs (Pillow, tifffile, OpenCV) are :mod:`solver.io_codecs`',
the atomic, input-protecting file writes :mod:`solver.io_write`'s, the quantisation scikit-image's
(``img_as_ubyte`` / ``img_as_uint``); this module holds the conventions, checks and public functions.

Every failure raises :class:`solver.errors.ImageError` with a one-line message that names the file.
"""

from __future__ import annotations

import os
import stat
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Union

import numpy as np
from PIL import Image
from skimage.util import img_as_ubyte, img_as_uint

from .errors import ImageError, one_line
from .io_codecs import ALPHA_FORMATS as _ALPHA_FORMATS, READ_FORMATS, check_layout, decode as _decode, \
    encode as _encode, looks_like_image, to_float as _to_float
from .io_write import as_path_list as _as_path_list, atomic_write_bytes, check_target, same_file

__all__ = ["MAX_PIXELS", "ImageMemoryError", "FLOAT_TOLERANCE", "READ_FORMATS", "WRITE_SUFFIXES", "ImageInfo",
           "read_image", "read_samples", "image_pixels", "as_float_image", "from_float_image", "write_image",
           "write_like", "atomic_write_bytes", "same_file", "looks_like_image"]

PathLike = Union[str, "os.PathLike[str]"]

#: Largest image (width * height) :func:`read_image` decodes; checked on the header, before decoding. A guard
#: against decompression bombs (a few kB of PNG that claim gigapixels), above the 100 MP class of medium-format
#: cameras (11648 x 8736 = 101.8 MP) and below Pillow's own refusal (2 x 89.5 MP): large photos are solved on a
#: bounded working copy (:mod:`solver.working`), so a photo this size needs about 20 bytes a pixel, not 300.
MAX_PIXELS = 160_000_000

#: Float images may stray this far outside [0, 1] (rounding noise); such values are clipped.
FLOAT_TOLERANCE = 1e-3

#: File suffix -> format written by :func:`write_image`.
WRITE_SUFFIXES = {".png": "PNG", ".tif": "TIFF", ".tiff": "TIFF", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP",
                  ".bmp": "BMP", ".pgm": "PGM", ".ppm": "PPM", ".pnm": "PNM"}

_SIXTEEN_BIT_FORMATS = {"PNG", "TIFF", "PGM", "PPM", "PNM"}
_GRAY_MODES = {"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"}


class ImageMemoryError(ImageError, MemoryError):
    """Not enough memory to read or write an image.

    An :class:`ImageError` (one line) that is also a MemoryError (the command line's exit code 1, not 4).
    """


@dataclass(frozen=True)
class ImageInfo:
    """What :func:`read_image` learnt about a file; enough to write an image back the same way.

    Attributes
    ----------
    path : Path
        The file that was read.
    format : str
        Pillow's format name: ``"PNG"``, ``"JPEG"``, ``"TIFF"``, ``"PPM"`` (also PGM), ``"BMP"``,
        ``"GIF"``, ``"WEBP"`` (camera "MPO" JPEGs are reported as ``"JPEG"``).
    mode : str
        The file's own pixel mode, before conversion: ``"1"``, ``"L"``, ``"LA"``, ``"I;16"``, ``"I"``,
        ``"P"``, ``"RGB"``, ``"RGBA"``, ``"CMYK"``, ... 16-bit colour files report ``"RGB"``, ``"RGBA"``
        or ``"LA"`` together with ``bit_depth == 16``; floating-point files ``"F"`` (gray), ``"LA"``,
        ``"RGB"`` or ``"RGBA"``.
    bit_depth : int
        8 or 16: bits per sample of the file (1-, 2- and 4-bit files report 8; floating-point files 16,
        the depth :func:`write_like` writes them back at).
    channels : int
        Channels of the *returned* array: 1 (H x W), 3 or 4.
    has_alpha : bool
        Whether the returned array carries an alpha channel (``channels == 4``).
    size : tuple of int
        ``(width, height)`` of the returned array, i.e. after the EXIF orientation was applied.
    orientation : int
        The EXIF orientation found in the file (1 = upright, also when there was none).
    orientation_applied : bool
        True when the pixels were flipped/rotated to honour ``orientation``.
    """

    path: Path
    format: str
    mode: str
    bit_depth: int
    channels: int
    has_alpha: bool
    size: tuple[int, int]
    orientation: int = 1
    orientation_applied: bool = False

    @property
    def is_gray(self) -> bool:
        """True when the file stored gray samples (``"L"``, ``"LA"``, 16-bit gray, bilevel)."""
        return self.mode in _GRAY_MODES


def _check_file(path: Path) -> None:
    """Refuse what is not a non-empty regular file, with the reason."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ImageError(f"cannot read {path}: no such file") from None
    except OSError as exc:
        raise ImageError(f"cannot read {path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ImageError(f"cannot read {path}: it is a directory, not an image file")
    if not stat.S_ISREG(st.st_mode):
        raise ImageError(f"cannot read {path}: not a regular file")
    if st.st_size == 0:
        raise ImageError(f"cannot read {path}: the file is empty (0 bytes)")


def _check_size(path: Path, width: int, height: int) -> None:
    """The size guard, on the header's size (Pillow's process-wide ``Image.MAX_IMAGE_PIXELS`` is left alone)."""
    if width <= 0 or height <= 0:
        raise ImageError(f"cannot read {path}: the image has zero width or height ({width} x {height})")
    if width * height > MAX_PIXELS:
        raise ImageError(f"cannot read {path}: {width} x {height} pixels is more than the limit of "
                         f"{MAX_PIXELS / 1e6:g} megapixels (a guard against decompression bombs)")


def image_pixels(path: PathLike) -> int | None:
    """width x height of an image file from its header (Pillow opens it lazily; nothing is decoded).

    Parameters
    ----------
    path : str or os.PathLike
        The image file.

    Returns
    -------
    int or None
        The pixel count (``MAX_PIXELS + 1`` when Pillow refuses it as a decompression bomb), or None when
        Pillow cannot open it (:func:`read_image` says why).
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(path, formats=READ_FORMATS) as im:
                return int(im.size[0]) * int(im.size[1])
    except Image.DecompressionBombError:
        return MAX_PIXELS + 1
    except Exception:
        return None


def read_samples(path: PathLike) -> tuple[np.ndarray, ImageInfo]:
    """:func:`read_image` without the float copy: the samples in their own dtype.

    uint8 for 8-bit files, uint16 for 16-bit gray (and 16-bit colour PNG/PPM without EXIF rotation), float32
    in [0, 1] for the rest (float and 16-bit colour TIFF, rotated or non-65535-maxval 16-bit colour) -- in
    :func:`read_image`'s layout (gray + alpha as RGBA, palette as RGB, bilevel as 0/255). A 48 MP RGB photo is
    144 MB of uint8 here instead of 576 MB of float32 (what :mod:`solver.working` reads).

    Parameters
    ----------
    path : str or os.PathLike
        As for :func:`read_image`.

    Returns
    -------
    samples : (H, W), (H, W, 3) or (H, W, 4) uint8, uint16 or float32 ndarray
        C-contiguous.
    info : ImageInfo
        As for :func:`read_image`.

    Raises
    ------
    ImageError
        Same errors as :func:`read_image` (:class:`ImageMemoryError` when memory runs out).
    """
    return _read(Path(path), raw=True)


def read_image(path: PathLike) -> tuple[np.ndarray, ImageInfo]:
    """Read an image file as a float32 array in [0, 1].

    Parameters
    ----------
    path : str or os.PathLike
        PNG, JPEG, TIFF, PGM/PPM, BMP, GIF (first frame) or WebP file, 8 or 16 bits per sample
        (floating-point TIFFs too).

    Returns
    -------
    image : (H, W), (H, W, 3) or (H, W, 4) float32 ndarray
        Gray, RGB or RGBA with values in [0, 1]; samples ``v`` of a b-bit file become
        ``v / (2**b - 1)`` exactly as float32 can hold them (16-bit files keep 16-bit precision).
        Conversions: palette -> RGB (RGBA when the palette has a transparent entry); gray + alpha ->
        RGBA with the gray replicated (``info.mode == "LA"``); CMYK / YCbCr -> RGB; a colour-keyed
        transparent gray/RGB -> RGBA; floating-point samples clipped to [0, 1] (NaN refused). The EXIF
        orientation is applied, so row 0 is the displayed top.
    info : ImageInfo
        Source format, mode and bit depth (for :func:`write_like`), returned shape, orientation.

    Raises
    ------
    ImageError
        The file is missing, a directory or not a regular file, empty, not an image in a supported
        format, truncated or corrupt, has zero width or height, or has more than :data:`MAX_PIXELS`
        pixels. The size limit is checked on the header, before any pixel is decoded.
    ImageMemoryError
        Not enough memory to decode it.

    Notes
    -----
    The decoders are :mod:`solver.io_codecs`' (Pillow; OpenCV and tifffile for what Pillow reduces to 8
    bits). Truncated files are refused (``ImageFile.LOAD_TRUNCATED_IMAGES`` is left off); an unreadable EXIF
    block is ignored (``info.orientation == 1``). Pillow's decompression-bomb warning (~89 MP) is superseded
    by :data:`MAX_PIXELS`; its error (~179 MP) is an ImageError like any other oversized image.
    """
    return _read(Path(path), raw=False)


def _read(path: Path, raw: bool) -> tuple[np.ndarray, ImageInfo]:
    _check_file(path)
    try:
        with warnings.catch_warnings():
            # Our MAX_PIXELS check replaces Pillow's lower warning threshold.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            fmt, array, mode, bit_depth, orientation = _decode(path, raw, _check_size)
    except ImageError:
        raise
    except Image.DecompressionBombError:
        raise ImageError(f"cannot read {path}: more than the limit of {MAX_PIXELS / 1e6:g} megapixels "
                         f"(possible decompression bomb)") from None
    except MemoryError:
        raise ImageMemoryError(f"cannot read {path}: not enough memory to decode it") from None
    except Exception as exc:                          # Pillow/zlib/tifffile errors from a damaged file
        raise ImageError(f"cannot read {path}: the file is corrupt or truncated ({one_line(exc)})") from None

    array = np.ascontiguousarray(array) if raw else np.ascontiguousarray(array, dtype=np.float32)
    channels = 1 if array.ndim == 2 else array.shape[2]
    info = ImageInfo(path=path, format=fmt, mode=mode, bit_depth=bit_depth, channels=channels,
                     has_alpha=channels == 4, size=(array.shape[1], array.shape[0]),
                     orientation=orientation, orientation_applied=orientation != 1)
    return array, info


def as_float_image(array, *, name: str = "image") -> np.ndarray:
    """Validate an in-memory image and return it as float32 in [0, 1].

    Parameters
    ----------
    array : array_like
        Shape ``(H, W)``, ``(H, W, 1)`` (squeezed to H x W), ``(H, W, 3)`` or ``(H, W, 4)``, with
        H, W > 0. dtype ``uint8`` (divided by 255), ``uint16`` (divided by 65535), ``bool``
        (0.0 / 1.0) or floating point with values in [0, 1]; values at most :data:`FLOAT_TOLERANCE`
        outside that range are clipped.
    name : str, optional
        What to call the array in error messages.

    Returns
    -------
    image : (H, W), (H, W, 3) or (H, W, 4) float32 ndarray
        May be ``array`` itself when it already is a valid float32 image (no copy is made).

    Raises
    ------
    ImageError
        Unsupported shape (the message gives the shape), unsupported dtype (other integer types are
        ambiguous), NaN or infinite values, or float values clearly outside [0, 1].
    """
    try:
        a = np.asarray(array)
    except Exception as exc:
        raise ImageError(f"{name} is not an array ({exc})") from None
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))):
        raise ImageError(f"{name} has shape {a.shape}; expected H x W, H x W x 1, H x W x 3 or H x W x 4")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ImageError(f"{name} is empty (shape {a.shape})")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.dtype == np.bool_:
        return a.astype(np.float32)
    if a.dtype in (np.uint8, np.uint16):
        return _to_float(a)                            # / 255, / 65535
    if not np.issubdtype(a.dtype, np.floating):
        raise ImageError(f"{name} has dtype {a.dtype}; expected uint8, uint16, bool or float in [0, 1]")
    if not np.isfinite(a).all():
        raise ImageError(f"{name} contains NaN or infinite values")
    lo, hi = float(a.min()), float(a.max())
    if lo < -FLOAT_TOLERANCE or hi > 1.0 + FLOAT_TOLERANCE:
        raise ImageError(f"{name} has values from {lo:.4g} to {hi:.4g}; expected float values in [0, 1]")
    out = a.astype(np.float32, copy=False)
    if lo < 0.0 or hi > 1.0:
        out = np.clip(out, 0.0, 1.0)
    return out


def from_float_image(array, bit_depth: int = 8, *, name: str = "image") -> np.ndarray:
    """Quantise an image (anything :func:`as_float_image` accepts) to ``uint8`` or ``uint16``.

    Parameters
    ----------
    array : array_like
        Image as accepted by :func:`as_float_image` (float in [0, 1], uint8, uint16, bool).
    bit_depth : {8, 16}
        8 -> ``uint8`` with ``round(x * 255)``; 16 -> ``uint16`` with ``round(x * 65535)``
        (``skimage.util.img_as_ubyte`` / ``img_as_uint`` of the float32 image).
    name : str, optional
        What to call the array in error messages.

    Returns
    -------
    (H, W), (H, W, 3) or (H, W, 4) uint8 or uint16 ndarray

    Raises
    ------
    ImageError
        For a bit depth other than 8 or 16, or an image :func:`as_float_image` refuses.
    """
    if bit_depth not in (8, 16) or isinstance(bit_depth, bool):
        raise ImageError(f"bit depth must be 8 or 16, not {bit_depth!r}")
    f = as_float_image(array, name=name)
    return img_as_ubyte(f) if bit_depth == 8 else img_as_uint(f)


def _write_format(path: Path) -> str:
    fmt = WRITE_SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ImageError(f"cannot write {path}: unknown image type {path.suffix or '(no suffix)'!r}; "
                         f"use one of {', '.join(sorted(WRITE_SUFFIXES))}")
    return fmt


def _integer_samples(image, bit_depth: int) -> np.ndarray | None:
    """``image`` itself when it already holds samples of ``bit_depth`` (uint8 for 8, uint16 for 16) in an
    image's shape ((H, W, 1) squeezed); else None. Writing them needs no float copy (a 48 MP photo)."""
    a = np.asarray(image)
    if a.dtype != (np.uint8 if bit_depth == 8 else np.uint16):
        return None
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))) or a.shape[0] == 0 or a.shape[1] == 0:
        return None                                    # as_float_image says what is wrong
    return a[..., 0] if a.ndim == 3 and a.shape[2] == 1 else a


def _write(path: PathLike, image, layout: str | None, *, bit_depth: int, quality: int, overwrite: bool,
           protect) -> Path:
    target = Path(path)
    fmt = _write_format(target)
    if bit_depth not in (8, 16) or isinstance(bit_depth, bool):
        raise ImageError(f"cannot write {target}: bit depth must be 8 or 16, not {bit_depth!r}")
    if bit_depth == 16 and fmt not in _SIXTEEN_BIT_FORMATS:
        raise ImageError(f"cannot write {target}: {fmt} stores only 8 bits per sample; use .png or .tif "
                         f"for 16 bits")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 1 <= quality <= 100:
        raise ImageError(f"cannot write {target}: quality must be an integer from 1 to 100, not {quality!r}")
    try:
        samples = _integer_samples(image, bit_depth)           # the same values, no float copy
        samples = from_float_image(image, bit_depth) if samples is None else samples
    except ImageError as exc:
        raise ImageError(f"cannot write {target}: {exc}") from None
    except MemoryError as exc:
        raise ImageMemoryError(f"cannot write {target}: not enough memory ({one_line(exc) or 'MemoryError'})") from None
    if layout is None:
        layout = {2: "L", 3: "RGB", 4: "RGBA"}[samples.ndim if samples.ndim == 2 else samples.shape[2]]
    elif layout == "L" and samples.ndim == 3:
        samples = samples[..., 0]
    elif layout == "LA":
        samples = samples[..., [0, 3]]
    check_layout(target, fmt, layout)
    check_target(target, overwrite=overwrite, protect=protect)
    try:
        payload = _encode(target, fmt, samples, layout, int(quality))
    except MemoryError as exc:
        raise ImageMemoryError(f"cannot write {target}: not enough memory ({one_line(exc) or 'MemoryError'})") from None
    atomic_write_bytes(target, payload, overwrite=overwrite)
    return target


def write_image(path: PathLike, image, *, bit_depth: int = 8, quality: int = 95, overwrite: bool = False,
                protect: Iterable[PathLike] = ()) -> Path:
    """Write an image atomically; the format follows the file suffix.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; the suffix picks the format (:data:`WRITE_SUFFIXES`): ``.png``, ``.tif``/``.tiff``
        (LZW), ``.jpg``/``.jpeg``, ``.webp``, ``.bmp``, ``.pgm`` (gray), ``.ppm`` (colour), ``.pnm``.
        Its folder must already exist (it is not created, so a mistyped folder is reported).
    image : array_like
        ``(H, W)`` gray, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA; float in [0, 1], uint8, uint16 or
        bool (see :func:`as_float_image`). It is quantised with ``round(x * (2**bit_depth - 1))``.
    bit_depth : {8, 16}
        Bits per sample; 16 is available for PNG, TIFF and PGM/PPM.
    quality : int, 1..100
        JPEG and WebP quality; WebP at 100 is written lossless.
    overwrite : bool
        Replace an existing file. Without it an existing target is an error.
    protect : iterable of paths
        Files that must never be overwritten (the inputs). A target that is the same file as one of
        them (``os.path.samefile``, or equal resolved paths when one does not exist) is refused even
        with ``overwrite=True``. A single path is accepted too.

    Returns
    -------
    Path
        The written file (``Path(path)``).

    Raises
    ------
    ImageError
        Unknown suffix, a bit depth or alpha channel the format cannot store (JPEG, BMP and PGM/PPM
        have no alpha: drop it or write PNG), an invalid image, missing folder, existing or
        protected target, or an OS error while writing.
    ImageMemoryError
        Not enough memory to quantise or encode the image.

    Notes
    -----
    Encoded in memory (:func:`solver.io_codecs.encode`: Pillow; OpenCV for 16-bit colour PNG/PPM; tifffile
    for 16-bit TIFF, deflate + predictor, straight alpha), then written by :func:`atomic_write_bytes`: the
    target is either left as it was or fully replaced, keeping its permissions (new: ``0o666 & ~umask``).
    """
    return _write(path, image, None, bit_depth=bit_depth, quality=quality, overwrite=overwrite,
                  protect=protect)


def write_like(path: PathLike, image, info: ImageInfo, *, bit_depth: int | None = None, quality: int = 95,
               overwrite: bool = False, protect: Iterable[PathLike] = ()) -> Path:
    """Write ``image`` with the bit depth, alpha-ness and gray-ness of the file ``info`` describes.

    Parameters
    ----------
    path, quality, overwrite, protect
        As for :func:`write_image`. ``info.path`` is always added to ``protect``.
    image : array_like
        As for :func:`write_image`.
    info : ImageInfo
        From :func:`read_image`.
    bit_depth : {8, 16}, optional
        Defaults to ``info.bit_depth``, or 8 when the target format has no 16-bit variant
        (e.g. a 16-bit PNG written back as JPEG).

    Returns
    -------
    Path
        The written file (``Path(path)``).

    Raises
    ------
    ImageError
        As for :func:`write_image` (:class:`ImageMemoryError` when memory runs out).

    Notes
    -----
    * Alpha follows ``info.has_alpha``: an alpha channel is dropped when the source had none, and an
      opaque one is added when the source had one and the target format can store it.
    * A gray source (``info.is_gray``) is written as gray (or gray + alpha for ``"LA"``) when the
      image's R, G and B samples are equal at the output bit depth; a genuinely coloured image stays
      colour rather than being reduced to gray. 16-bit gray + alpha is written as 16-bit RGBA
      (no encoder offers 16-bit gray + alpha).
    """
    target = Path(path)
    fmt = _write_format(target)
    if bit_depth is None:
        bit_depth = info.bit_depth if fmt in _SIXTEEN_BIT_FORMATS else 8
    ints = _integer_samples(image, bit_depth) if bit_depth in (8, 16) else None
    try:
        img = as_float_image(image) if ints is None else ints
    except ImageError as exc:
        raise ImageError(f"cannot write {target}: {exc}") from None
    except MemoryError as exc:
        raise ImageMemoryError(f"cannot write {target}: not enough memory ({one_line(exc) or 'MemoryError'})") from None
    opaque = np.float32(1) if ints is None else np.iinfo(ints.dtype).max
    if img.ndim == 3 and img.shape[2] == 4 and not info.has_alpha:
        img = img[..., :3]
    elif info.has_alpha and fmt in _ALPHA_FORMATS and (img.ndim == 2 or img.shape[2] == 3):
        rgb = np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img
        img = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), opaque, img.dtype)], axis=2)

    layout = None
    if info.is_gray and img.ndim == 3:
        q = img[..., :3] if ints is not None else from_float_image(img[..., :3], bit_depth if bit_depth in (8, 16) else 8)
        if (q == q[..., :1]).all():                    # R, G and B equal at the output bit depth
            layout = "LA" if img.shape[2] == 4 else "L"
    return _write(target, img, layout, bit_depth=bit_depth, quality=quality, overwrite=overwrite,
                  protect=[info.path, *_as_path_list(protect)])
