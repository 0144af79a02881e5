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

Reading (:func:`read_image`) handles PNG, JPEG, TIFF, PGM/PPM, BMP, GIF (first frame) and WebP, 8 and 16
bit, in gray, RGB, RGBA, gray + alpha, palette and CMYK, and floating-point TIFF (clipped to [0, 1]).
Pillow reads every header and decodes everything except the samples it would reduce to 8 bits: 16-bit
colour PNG and PPM are decoded by OpenCV, 16-bit colour / gray + alpha and floating-point TIFF by tifffile.

Writing (:func:`write_image`, :func:`write_like`) handles PNG and TIFF (8/16 bit, gray/RGB/RGBA), PGM/PPM
(8/16 bit, no alpha), JPEG (8 bit, no alpha), WebP (8 bit, RGB/RGBA) and BMP (8 bit, no alpha), with Pillow,
tifffile (16-bit TIFF) and OpenCV (16-bit colour PNG / PPM). Writes are atomic (temporary file in the target folder, fsync, rename) and never overwrite a protected input.

Every failure raises :class:`solver.errors.ImageError` with a one-line message that names the file.
"""

from __future__ import annotations

import os
import stat
import tempfile
import warnings
from contextlib import suppress
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Iterable, Union

import cv2
import numpy as np
import tifffile
from PIL import ExifTags, Image, ImageOps, PngImagePlugin, UnidentifiedImageError

from .errors import ImageError, one_line

__all__ = [
    "MAX_PIXELS",
    "ImageMemoryError",
    "FLOAT_TOLERANCE",
    "READ_FORMATS",
    "WRITE_SUFFIXES",
    "ImageInfo",
    "read_image",
    "read_samples",
    "image_pixels",
    "as_float_image",
    "from_float_image",
    "write_image",
    "write_like",
    "atomic_write_bytes",
    "same_file",
    "looks_like_image",
]

PathLike = Union[str, "os.PathLike[str]"]

#: Largest image (width * height) :func:`read_image` decodes; checked on the header, before decoding. A guard
#: against decompression bombs (a few kB of PNG that claim gigapixels), above the 100 MP class of medium-format
#: cameras (11648 x 8736 = 101.8 MP) and below Pillow's own refusal (2 x 89.5 MP): large photos are solved on a
#: bounded working copy (:mod:`solver.working`), so a photo this size needs about 20 bytes a pixel, not 300.
MAX_PIXELS = 160_000_000

#: Float images may stray this far outside [0, 1] (rounding noise); such values are clipped.
FLOAT_TOLERANCE = 1e-3

#: Pillow format names :func:`read_image` accepts (Pillow's JPEG opener also yields "MPO" camera files).
READ_FORMATS = ("PNG", "JPEG", "TIFF", "PPM", "BMP", "GIF", "WEBP")

#: File suffix -> format written by :func:`write_image`.
WRITE_SUFFIXES = {
    ".png": "PNG", ".tif": "TIFF", ".tiff": "TIFF", ".jpg": "JPEG", ".jpeg": "JPEG",
    ".webp": "WEBP", ".bmp": "BMP", ".pgm": "PGM", ".ppm": "PPM", ".pnm": "PNM",
}

_SIXTEEN_BIT_FORMATS = {"PNG", "TIFF", "PGM", "PPM", "PNM"}
_ALPHA_FORMATS = {"PNG", "TIFF", "WEBP"}
_GRAY_MODES = {"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"}


class ImageMemoryError(ImageError, MemoryError):
    """Not enough memory to read or write an image: an :class:`ImageError` (one line) that is also a
    MemoryError (the command line's exit code 1, not 4)."""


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


# --------------------------------------------------------------------------------------------- reading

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
    """The size guard, on the header's size. Pillow's own ``Image.MAX_IMAGE_PIXELS`` is a process-wide
    setting (and warns at half of where it refuses), so it is left alone and this limit is checked here."""
    if width <= 0 or height <= 0:
        raise ImageError(f"cannot read {path}: the image has zero width or height ({width} x {height})")
    if width * height > MAX_PIXELS:
        raise ImageError(f"cannot read {path}: {width} x {height} pixels is more than the limit of "
                         f"{MAX_PIXELS / 1e6:g} megapixels (a guard against decompression bombs)")


def _exif_orientation(im: Image.Image) -> int:
    """EXIF (or XMP) orientation of an opened Pillow image; 1 when absent or unreadable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")            # "Corrupt EXIF data" and friends
            value = int(im.getexif().get(ExifTags.Base.Orientation, 1))
    except Exception:                                  # a broken EXIF block must not block the pixels
        return 1
    return value if 1 <= value <= 8 else 1


def _orient(array: np.ndarray, orientation: int) -> np.ndarray:
    """``ImageOps.exif_transpose`` for samples decoded outside Pillow (OpenCV, tifffile): each channel
    goes through Pillow as a float32 ("F") image, so every reader shares Pillow's orientation rules."""
    if orientation == 1:
        return array

    def one(channel):
        im = Image.fromarray(np.ascontiguousarray(channel, dtype=np.float32))
        im.getexif()[ExifTags.Base.Orientation] = orientation
        return np.asarray(ImageOps.exif_transpose(im))

    if array.ndim == 2:
        return one(array)
    return np.stack([one(array[..., c]) for c in range(array.shape[2])], axis=2)


def _tiff_layout(im: Image.Image) -> tuple[int, int, int]:
    """(max bits per sample, samples per pixel, sample format) of a TIFF, from Pillow's tags."""
    tags = getattr(im, "tag_v2", {})

    def first(tag, default):
        v = tags.get(tag, default)
        return max(v) if isinstance(v, tuple) else int(v)

    return first(258, (8,)), first(277, 1), first(339, (1,))


def _scaled(samples, top) -> np.ndarray:
    """``samples.astype(float32) / float32(top)``, divided in place: the same values, one float copy of the
    image instead of two (a 48 MP RGB photo: 576 MB less at the peak)."""
    a = np.asarray(samples).astype(np.float32)
    a /= np.float32(top)
    return a


def _float_samples(path: Path, raw: np.ndarray) -> np.ndarray:
    """Floating-point samples (TIFF, PFM) as float32: NaN/infinity refused, the rest clipped to [0, 1]."""
    if not np.isfinite(raw).all():
        raise ImageError(f"cannot read {path}: the floating-point samples hold NaN or infinity")
    return np.clip(raw, 0.0, 1.0).astype(np.float32)


def _pillow_to_array(path: Path, im: Image.Image) -> tuple[np.ndarray, str, int]:
    """Decode a loaded Pillow image to float32; returns (array, source mode, bit depth)."""
    mode = im.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        return _scaled(np.asarray(im), 65535), mode, 16
    if mode == "I":
        if im.format == "TIFF" and _tiff_layout(im)[0] > 16:
            raise ImageError(f"cannot read {path}: 32-bit integer images are not supported")
        raw = np.asarray(im)
        if raw.size and (raw.min() < 0 or raw.max() > 65535):
            raise ImageError(f"cannot read {path}: integer samples outside the 16-bit range")
        return _scaled(raw, 65535), mode, 16
    if mode == "F":                                    # e.g. a PFM file
        return _float_samples(path, np.asarray(im)), mode, 16
    if mode == "1":
        return np.asarray(im).astype(np.float32), mode, 8
    if mode == "L" and "transparency" not in im.info:
        return _scaled(np.asarray(im), 255), mode, 8
    if mode == "LA":
        la = np.asarray(im)
        return _scaled(la[..., [0, 0, 0, 1]], 255), mode, 8
    if mode in ("RGB", "RGBA") and not (mode == "RGB" and "transparency" in im.info):
        return _scaled(np.asarray(im), 255), mode, 8
    # Palette, CMYK, YCbCr, RGBX, premultiplied modes, gray/RGB with a transparent colour key ...
    wants_alpha = "A" in mode or "a" in mode or "transparency" in im.info
    converted = im.convert("RGBA" if wants_alpha else "RGB")
    return _scaled(np.asarray(converted), 255), mode, 8


def _pillow_samples(path: Path, im: Image.Image) -> tuple[np.ndarray, str, int]:
    """:func:`_pillow_to_array`'s samples before the conversion to float: uint8 (8-bit files, bilevel as
    0/255), uint16 (16-bit gray and the 32-bit integer mode within the 16-bit range) or float32 (``"F"``),
    in the same layout; ``v / (2**bits - 1)`` of them is what :func:`_pillow_to_array` returns."""
    mode = im.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        return np.asarray(im).astype(np.uint16), mode, 16
    if mode == "I":
        if im.format == "TIFF" and _tiff_layout(im)[0] > 16:
            raise ImageError(f"cannot read {path}: 32-bit integer images are not supported")
        raw = np.asarray(im)
        if raw.size and (raw.min() < 0 or raw.max() > 65535):
            raise ImageError(f"cannot read {path}: integer samples outside the 16-bit range")
        return raw.astype(np.uint16), mode, 16
    if mode == "F":
        return _float_samples(path, np.asarray(im)), mode, 16
    if mode == "1":
        return np.asarray(im).astype(np.uint8) * np.uint8(255), mode, 8
    if mode == "L" and "transparency" not in im.info:
        return np.asarray(im), mode, 8
    if mode == "LA":
        return np.asarray(im)[..., [0, 0, 0, 1]], mode, 8
    if mode in ("RGB", "RGBA") and not (mode == "RGB" and "transparency" in im.info):
        return np.asarray(im), mode, 8
    wants_alpha = "A" in mode or "a" in mode or "transparency" in im.info
    return np.asarray(im.convert("RGBA" if wants_alpha else "RGB")), mode, 8


def _sixteen_bit_colour(im: Image.Image) -> tuple[int, str]:
    """For a PNG or PPM with more than 8 bits per colour sample (which Pillow reduces to 8 bits): the
    largest sample value (65535, or the PPM's maxval) and the file's layout ("LA", "RGB", "RGBA");
    else ``(0, im.mode)``. Read from the decoder Pillow set up from the header (``im.tile``), before
    anything is decoded."""
    if not im.tile or im.mode not in ("RGB", "RGBA"):
        return 0, im.mode
    args = im.tile[0].args
    if im.format == "PNG" and str(args).endswith(";16B"):          # raw mode "RGB;16B", "LA;16B", ...
        return 65535, str(args).split(";")[0]
    if im.format == "PPM" and isinstance(args, tuple) and len(args) > 1 and int(args[1]) > 255:
        return int(args[1]), im.mode
    return 0, im.mode


def _opencv_decode(path: Path) -> np.ndarray:
    """OpenCV's samples of a file (uint8/uint16/float), channels in RGB(A) order (libpng, libtiff, PNM)."""
    data = np.fromfile(str(path), dtype=np.uint8)
    try:
        raw = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ImageError(f"cannot read {path}: OpenCV could not decode it ({exc.err})") from None
    if raw is None:
        raise ImageError(f"cannot read {path}: the file is corrupt or truncated")
    if raw.ndim == 3 and raw.shape[2] in (3, 4):
        raw = cv2.cvtColor(raw, cv2.COLOR_BGR2RGB if raw.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
    return raw


def _samples_to_float(path: Path, raw: np.ndarray, scale: int = 0) -> tuple[np.ndarray, str, int]:
    """(array, mode, bit depth) of samples decoded by OpenCV or tifffile: uint8 / 255, uint16 / ``scale``
    (default 65535), floating point clipped (reported as 16 bits, the depth :func:`write_like` writes it
    back at); H x W gray, gray + alpha (-> RGBA with the gray replicated), RGB or RGBA."""
    if raw.dtype == np.uint8:
        array, bits = _scaled(raw, 255), 8
    elif raw.dtype == np.uint16:
        array, bits = _scaled(raw, scale or 65535), 16
    elif raw.dtype.kind == "f":
        array, bits = _float_samples(path, raw), 16
    else:
        raise ImageError(f"cannot read {path}: {raw.dtype} samples are not supported (8/16-bit unsigned "
                         f"integers or floating point)")
    if array.ndim == 2:
        return array, {np.dtype(np.uint8): "L", np.dtype(np.uint16): "I;16"}.get(raw.dtype, "F"), bits
    if array.ndim == 3 and array.shape[2] == 2:
        return array[..., [0, 0, 0, 1]], "LA", bits
    if array.ndim == 3 and array.shape[2] in (3, 4):
        return array, "RGB" if array.shape[2] == 3 else "RGBA", bits
    raise ImageError(f"cannot read {path}: unsupported channel layout {raw.shape}")


def _read_tiff(path: Path) -> tuple[np.ndarray, str, int, int]:
    """A TIFF Pillow cannot decode exactly (16-bit colour, gray + alpha, floating point), with tifffile:
    (oriented array, mode, bit depth, orientation). The size is checked on the first page's tags before decoding.
    Compressions tifffile has no built-in codec for (LZW, JPEG without ``imagecodecs``) are decoded by
    OpenCV's libtiff instead."""
    with tifffile.TiffFile(path) as tif:
        page = tif.pages[0]
        _check_size(path, int(page.imagewidth), int(page.imagelength))
        tag = page.tags.get(274)                                    # Orientation, same codes as EXIF
        orientation = int(tag.value) if tag is not None and 1 <= int(tag.value) <= 8 else 1
        if page.photometric not in (tifffile.PHOTOMETRIC.MINISBLACK, tifffile.PHOTOMETRIC.RGB):
            raise ImageError(f"cannot read {path}: {page.photometric.name} TIFF with "
                             f"{page.bitspersample}-bit samples is not supported")
        premultiplied = tuple(page.extrasamples)[:1] == (tifffile.EXTRASAMPLE.ASSOCALPHA,)
        try:
            raw = page.asarray()
        except ValueError as exc:
            if "imagecodecs" not in str(exc):
                raise
            raw = _opencv_decode(path)
        else:
            if page.planarconfig == tifffile.PLANARCONFIG.SEPARATE and raw.ndim == 3:
                raw = np.moveaxis(raw, 0, -1)
    array, mode, bits = _samples_to_float(path, raw)
    if premultiplied and array.ndim == 3 and array.shape[2] == 4:     # associated alpha -> straight
        alpha = array[..., 3:]
        colour = array[..., :3] / np.maximum(alpha, 1e-12)
        array[..., :3] = np.where(alpha > 0, np.minimum(colour, 1), 0)
    return _orient(array, orientation), mode, bits, orientation


def looks_like_image(path: PathLike) -> bool:
    """Whether Pillow (or, for the TIFFs only it reads, tifffile) recognises the file as an image of a
    format :func:`read_image` reads, from its header only; nothing is decoded or validated.

    For folders of images without the usual suffix (the Yale Face Database's ``subject01.happy`` are GIFs).
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(path, formats=READ_FORMATS):
                return True
    except Image.DecompressionBombError:
        return True
    except Exception:                                  # not an image for Pillow; perhaps a deep TIFF
        pass
    try:
        with tifffile.TiffFile(path):
            return True
    except Exception:
        return False


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk, read by Pillow's PNG chunk reader; (1, 1) when the
    file does not start with an IHDR (not a PNG)."""
    try:
        with open(path, "rb") as fp:
            fp.read(8)                                  # the signature
            png = PngImagePlugin.PngStream(fp)
            cid, pos, length = png.read()
            if cid != b"IHDR":
                return 1, 1
            png.call(cid, pos, length)
            return tuple(png.im_size)
    except Exception:
        return 1, 1


def _decode(path: Path, raw: bool = False) -> tuple[str, np.ndarray, str, int, int]:
    """(format, oriented float32 samples, source mode, bit depth, orientation) of an image file; with
    ``raw`` the samples in their own dtype where that needs no float step (:func:`read_samples`)."""
    try:
        im = Image.open(path, formats=READ_FORMATS)
    except UnidentifiedImageError:
        try:                                            # a TIFF that only tifffile reads?
            return ("TIFF", *_read_tiff(path))
        except tifffile.TiffFileError:
            pass
        _check_size(path, *_png_size(path))            # Pillow opens no zero-sized image: say so
        raise ImageError(f"cannot read {path}: not an image in a supported format "
                         f"({', '.join(READ_FORMATS)})") from None
    with im:
        fmt = "JPEG" if im.format == "MPO" else str(im.format)
        _check_size(path, *im.size)                     # from the header: nothing is decoded yet
        mode = im.mode
        bits, samples, sample_format = _tiff_layout(im) if fmt == "TIFF" else (8, 1, 1)
        deep_tiff = sample_format == 3 or (bits == 16 and samples >= 2)      # floats, 16-bit colour
        scale, mode = (0, mode) if deep_tiff else _sixteen_bit_colour(im)
        if not (deep_tiff or scale):
            im.load()                                   # decode now: truncation/corruption surfaces here
        orientation = _exif_orientation(im)             # (after the load: Pillow may decode a PNG to find
        if not (deep_tiff or scale):                    # its EXIF, and that error is swallowed there)
            oriented = ImageOps.exif_transpose(im) if orientation != 1 else im
            array, mode, bit_depth = (_pillow_samples if raw else _pillow_to_array)(path, oriented)
            return fmt, array, mode, bit_depth, orientation
    if deep_tiff:
        return ("TIFF", *_read_tiff(path))
    samples = _opencv_decode(path)
    if raw and orientation == 1 and scale == 65535 and samples.dtype == np.uint16 and samples.ndim == 3 \
            and samples.shape[2] in (3, 4):
        return fmt, samples, mode, 16, orientation
    array, _, bit_depth = _samples_to_float(path, samples, scale)
    return fmt, _orient(array, orientation), mode, bit_depth, orientation


def image_pixels(path: PathLike) -> int | None:
    """width x height of an image file from its header (Pillow opens it lazily; nothing is decoded), or
    None when Pillow cannot open it (:func:`read_image` says why)."""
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
    """:func:`read_image` without the float copy: the samples in their own dtype -- uint8 for 8-bit files,
    uint16 for 16-bit gray (and 16-bit colour PNG/PPM without EXIF rotation), float32 in [0, 1] for the rest
    (floating-point and 16-bit colour TIFF, rotated or non-65535-maxval 16-bit colour) -- in the layout
    :func:`read_image` returns (gray + alpha as RGBA, palette as RGB, bilevel as 0/255). A 48 MP RGB
    photo is 144 MB of uint8 here instead of 576 MB of float32 (what :mod:`solver.working` reads).
    Same errors as :func:`read_image`."""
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

    Notes
    -----
    Pillow opens the file and reads its header (size, mode, EXIF) and decodes it, with
    ``ImageOps.exif_transpose`` for the orientation; the samples Pillow would reduce to 8 bits come
    from OpenCV (16-bit colour PNG / PPM) or tifffile (16-bit colour and gray + alpha TIFF, floating-point
    TIFF, also those Pillow cannot open). Truncated files are refused
    (``ImageFile.LOAD_TRUNCATED_IMAGES`` is left off). An unreadable EXIF block is ignored (the image is
    returned as stored, ``info.orientation == 1``). Pillow's own decompression-bomb warning (~89 MP) is
    superseded by :data:`MAX_PIXELS`; its error (~179 MP) is reported as an ImageError like any other
    oversized image.
    """
    return _read(Path(path), raw=False)


def _read(path: Path, raw: bool) -> tuple[np.ndarray, ImageInfo]:
    _check_file(path)
    try:
        with warnings.catch_warnings():
            # Our MAX_PIXELS check replaces Pillow's lower warning threshold.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            fmt, array, mode, bit_depth, orientation = _decode(path, raw)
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


# ------------------------------------------------------------------------------------- array helpers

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
    if a.dtype == np.uint8:
        return _scaled(a, 255)
    if a.dtype == np.uint16:
        return _scaled(a, 65535)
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
        8 -> ``uint8`` with ``round(x * 255)``; 16 -> ``uint16`` with ``round(x * 65535)``.

    Returns
    -------
    (H, W), (H, W, 3) or (H, W, 4) uint8 or uint16 ndarray
    """
    if bit_depth not in (8, 16) or isinstance(bit_depth, bool):
        raise ImageError(f"bit depth must be 8 or 16, not {bit_depth!r}")
    f = as_float_image(array, name=name)
    top = 255 if bit_depth == 8 else 65535
    scaled = np.rint(f * np.float32(top))
    return np.clip(scaled, 0, top).astype(np.uint8 if bit_depth == 8 else np.uint16)


# --------------------------------------------------------------------------------------------- writing

def _write_format(path: Path) -> str:
    fmt = WRITE_SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ImageError(f"cannot write {path}: unknown image type {path.suffix or '(no suffix)'!r}; "
                         f"use one of "
                         f"{', '.join(sorted(WRITE_SUFFIXES))}")
    return fmt


def _as_path_list(protect) -> list[Path]:
    if protect is None:
        return []
    if isinstance(protect, (str, bytes, os.PathLike)):
        protect = (protect,)
    return [Path(os.fsdecode(p)) for p in protect]


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name the same file (by inode when both exist, else by resolved path)."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.normcase(str(a.resolve())) == os.path.normcase(str(b.resolve()))


def _new_file_mode(target: Path) -> int:
    """Permissions for the written file: the replaced file's, else what ``open()`` would give."""
    with suppress(OSError):
        return stat.S_IMODE(target.stat().st_mode)
    umask = None
    with suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    umask = int(line.split()[1], 8)
    if umask is None:
        umask = os.umask(0o022)
        os.umask(umask)
    return 0o666 & ~umask


def _tiff16_bytes(path: Path, data: np.ndarray, layout: str) -> bytes | memoryview:
    """16-bit TIFF (gray, RGB or RGBA) by ``tifffile.imwrite``: deflate with the horizontal predictor, a
    fourth channel tagged as unassociated (straight) alpha in ExtraSamples, which OpenCV's encoder leaves
    out. 16-bit gray + alpha is written as RGBA (``layout`` "LA"), which every reader opens."""
    if layout == "LA":
        data, layout = data[..., [0, 0, 0, 1]], "RGBA"
    buf = BytesIO()
    try:
        tifffile.imwrite(buf, np.ascontiguousarray(data), photometric="minisblack" if layout == "L" else "rgb",
                         extrasamples=("unassalpha",) if layout == "RGBA" else None, compression="zlib",
                         predictor=True, metadata=None)
    except Exception as exc:
        raise ImageError(f"cannot write {path}: tifffile could not encode it ({one_line(exc)})") from None
    return buf.getbuffer()                             # no copy of a large payload


def _encode(path: Path, fmt: str, data: np.ndarray, layout: str, quality: int) -> bytes | memoryview:
    """Encode uint8/uint16 samples (layout "L", "LA", "RGB" or "RGBA") to file bytes."""
    sixteen = data.dtype == np.uint16
    if sixteen and fmt == "TIFF":
        return _tiff16_bytes(path, data, layout)
    if sixteen and layout != "L":
        if layout == "LA":                              # 16-bit gray + alpha is written as RGBA
            data, layout = data[..., [0, 0, 0, 1]], "RGBA"
        bgr = data[..., ::-1] if layout == "RGB" else data[..., [2, 1, 0, 3]]
        ext = {"PNG": ".png", "PPM": ".ppm", "PNM": ".ppm"}[fmt]
        try:
            ok, buf = cv2.imencode(ext, np.ascontiguousarray(bgr))
        except cv2.error as exc:
            raise ImageError(f"cannot write {path}: OpenCV could not encode it ({exc.err})") from None
        if not ok:
            raise ImageError(f"cannot write {path}: OpenCV could not encode it")
        return buf.tobytes()

    if layout == "LA" and fmt not in ("PNG", "TIFF"):
        data, layout = data[..., [0, 0, 0, 1]], "RGBA"
    options: dict = {}
    pil_format = fmt
    if fmt == "JPEG":
        options = {"quality": quality}
    elif fmt == "WEBP":
        options = {"quality": quality, "lossless": quality == 100, "exact": True}
    elif fmt == "TIFF":
        options = {"compression": "tiff_lzw"}
    elif fmt in ("PGM", "PPM", "PNM"):
        pil_format = "PPM"
    buf = BytesIO()
    try:
        Image.fromarray(np.ascontiguousarray(data)).save(buf, format=pil_format, **options)
    except Exception as exc:
        raise ImageError(f"cannot write {path}: could not encode {layout} as {fmt} ({exc})") from None
    return buf.getbuffer()                             # no copy of a large payload


def _integer_samples(image, bit_depth: int) -> np.ndarray | None:
    """``image`` itself when it already holds samples of ``bit_depth`` (uint8 for 8, uint16 for 16) in an
    image's shape ((H, W, 1) squeezed); else None. Writing them needs no float copy (a 48 MP photo)."""
    a = np.asarray(image)
    if a.dtype != (np.uint8 if bit_depth == 8 else np.uint16):
        return None
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))) or a.shape[0] == 0 or a.shape[1] == 0:
        return None                                    # as_float_image says what is wrong
    return a[..., 0] if a.ndim == 3 and a.shape[2] == 1 else a


def _as_samples(image, bit_depth: int) -> np.ndarray:
    """:func:`from_float_image`, skipped for samples already of ``bit_depth`` (the same values)."""
    if bit_depth in (8, 16) and not isinstance(bit_depth, bool):
        a = _integer_samples(image, bit_depth)
        if a is not None:
            return a
    return from_float_image(image, bit_depth)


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
        samples = _as_samples(image, bit_depth)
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
    if layout in ("RGBA", "LA") and fmt not in _ALPHA_FORMATS:
        hint = " (drop it with image[..., :3], or write .png)" if fmt == "JPEG" else "; write .png or .tif"
        raise ImageError(f"cannot write {target}: {fmt} cannot store an alpha channel{hint}")
    if fmt == "PGM" and layout != "L":
        raise ImageError(f"cannot write {target}: a .pgm file holds gray images only; use .ppm for colour")
    if fmt == "PPM" and layout == "L":
        raise ImageError(f"cannot write {target}: a .ppm file holds colour images; use .pgm for gray")

    parent = target.parent
    if not parent.is_dir():
        raise ImageError(f"cannot write {target}: the folder {parent} does not exist")
    if target.is_dir():
        raise ImageError(f"cannot write {target}: it is a directory")
    for source in _as_path_list(protect):
        if same_file(target, source):
            raise ImageError(f"cannot write {target}: it is the input {source}; "
                             f"refusing to overwrite an input")
    if target.exists() and not overwrite:
        raise ImageError(f"cannot write {target}: the file already exists "
                         f"(pass overwrite=True to replace it)")

    try:
        payload = _encode(target, fmt, samples, layout, int(quality))
    except MemoryError as exc:
        raise ImageMemoryError(f"cannot write {target}: not enough memory ({one_line(exc) or 'MemoryError'})") from None
    atomic_write_bytes(target, payload, overwrite=overwrite)
    return target


def atomic_write_bytes(target: PathLike, payload: bytes, *, overwrite: bool = False,
                       error: type[Exception] = ImageError) -> None:
    """Write ``payload`` to a temporary file beside ``target``, fsync it, then rename it over ``target``.

    The one way relight writes any output file (images, models, JSON): a reader never sees a partial
    file, and a failure leaves the old file (if any) untouched. Without ``overwrite`` an existing
    ``target`` is never replaced. Failures raise ``error`` (default :class:`ImageError`).
    """
    target = Path(target)
    mode = _new_file_mode(target)
    tmp: str | None = None
    try:
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp",
                                         delete=False) as fh:
            tmp = fh.name
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        if overwrite:
            os.replace(tmp, target)
        else:
            try:
                os.link(tmp, target)                   # atomic "create, never clobber"
            except FileExistsError:
                raise error(f"cannot write {target}: the file already exists "
                            f"(pass overwrite=True to replace it)") from None
            except OSError:                            # hard links unsupported here
                if target.exists():
                    raise error(f"cannot write {target}: the file already exists "
                                f"(pass overwrite=True to replace it)") from None
                os.replace(tmp, target)
            else:
                os.unlink(tmp)
        tmp = None
        if os.name == "posix":                         # make the rename itself durable
            with suppress(OSError):
                fd = os.open(target.parent, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
    except OSError as exc:
        raise error(f"cannot write {target}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            with suppress(OSError):
                os.unlink(tmp)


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

    Notes
    -----
    The file is encoded in memory first (Pillow; OpenCV for 16-bit colour PNG/PPM; tifffile for 16-bit
    TIFF, deflate + horizontal predictor, the alpha marked unassociated), written to a
    temporary file in the target folder, fsync'ed and renamed onto the target, so the target is
    either left as it was or fully replaced; the temporary file is removed on failure. A replaced
    file keeps its permissions; a new one gets the usual ``0o666 & ~umask``.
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
        if np.array_equal(q[..., 0], q[..., 1]) and np.array_equal(q[..., 0], q[..., 2]):
            layout = "LA" if img.shape[2] == 4 else "L"
    return _write(target, img, layout, bit_depth=bit_depth, quality=quality, overwrite=overwrite,
                  protect=[info.path, *_as_path_list(protect)])
