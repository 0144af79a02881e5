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
bit, in gray, RGB, RGBA, gray + alpha, palette and CMYK. Pillow decodes everything except 16-bit colour
files (PNG, TIFF, PPM), which Pillow reduces to 8 bits; those are decoded with OpenCV.

Writing (:func:`write_image`, :func:`write_like`) handles PNG and TIFF (8/16 bit, gray/RGB/RGBA), PGM/PPM
(8/16 bit, no alpha), JPEG (8 bit, no alpha), WebP (8 bit, RGB/RGBA) and BMP (8 bit, no alpha). Writes are
atomic (temporary file in the target folder, fsync, rename) and never overwrite a protected input.

Every failure raises :class:`solver.errors.ImageError` with a one-line message that names the file.
"""

from __future__ import annotations

import os
import stat
import struct
import tempfile
import warnings
import zlib
from contextlib import suppress
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Iterable, Union

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from .errors import ImageError

__all__ = [
    "MAX_PIXELS",
    "FLOAT_TOLERANCE",
    "READ_FORMATS",
    "WRITE_SUFFIXES",
    "ImageInfo",
    "read_image",
    "as_float_image",
    "from_float_image",
    "write_image",
    "write_like",
    "atomic_write_bytes",
    "same_file",
    "looks_like_image",
]

PathLike = Union[str, "os.PathLike[str]"]

#: Largest image (width * height) :func:`read_image` decodes; checked on the header, before decoding.
MAX_PIXELS = 100_000_000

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
_GRAY_MODES = {"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N"}
_ORIENTATION_TAG = 0x0112
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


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
        ``"P"``, ``"RGB"``, ``"RGBA"``, ``"CMYK"``, ... 16-bit colour files read with OpenCV report
        ``"RGB"``, ``"RGBA"`` or ``"LA"`` together with ``bit_depth == 16``.
    bit_depth : int
        8 or 16: bits per sample of the file (1-, 2- and 4-bit files report 8).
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

@dataclass(frozen=True)
class _Header:
    """Size and sample layout parsed from the first bytes of a PNG or PNM file."""

    width: int
    height: int
    bit_depth: int
    mode: str          # "L", "LA", "RGB", "RGBA", "P" (PNG colour type / PNM magic)
    maxval: int = 0    # PNM only


def _sniff_header(head: bytes) -> _Header | None:
    """Parse PNG IHDR or a PGM/PPM header; None for other formats (Pillow's header is used then)."""
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR" and len(head) >= 26:
        width, height, depth, colour_type = struct.unpack(">IIBB", head[16:26])
        mode = {0: "L", 2: "RGB", 3: "P", 4: "LA", 6: "RGBA"}.get(colour_type, "?")
        return _Header(width, height, depth, mode)
    if head[:2] in (b"P2", b"P3", b"P5", b"P6"):
        tokens: list[bytes] = []
        for line in head[2:].split(b"\n"):
            tokens.extend(line.split(b"#", 1)[0].split())
            if len(tokens) >= 3:
                break
        if len(tokens) >= 3 and all(t.isdigit() for t in tokens[:3]):
            width, height, maxval = (int(t) for t in tokens[:3])
            mode = "L" if head[:2] in (b"P2", b"P5") else "RGB"
            return _Header(width, height, 16 if maxval > 255 else 8, mode, maxval)
    return None


def _check_size(path: Path, width: int, height: int) -> None:
    if width <= 0 or height <= 0:
        raise ImageError(f"cannot read {path}: the image has zero width or height ({width} x {height})")
    if width * height > MAX_PIXELS:
        raise ImageError(f"cannot read {path}: {width} x {height} pixels is more than the limit of "
                         f"{MAX_PIXELS / 1e6:g} megapixels")


def _apply_orientation(array: np.ndarray, orientation: int) -> np.ndarray:
    """Flip/rotate ``array`` (H x W [x C]) the way Pillow's ``ImageOps.exif_transpose`` does."""
    if orientation == 2:                       # mirrored horizontally
        return array[:, ::-1]
    if orientation == 3:                       # rotated 180
        return array[::-1, ::-1]
    if orientation == 4:                       # mirrored vertically
        return array[::-1, :]
    if orientation == 5:                       # transpose
        return array.swapaxes(0, 1)
    if orientation == 6:                       # displayed after 90 degrees clockwise
        return np.rot90(array, -1)
    if orientation == 7:                       # transverse
        return array[::-1, ::-1].swapaxes(0, 1)
    if orientation == 8:                       # displayed after 90 degrees counter-clockwise
        return np.rot90(array, 1)
    return array


def _exif_orientation(im: Image.Image) -> int:
    """EXIF (or XMP) orientation of a loaded Pillow image; 1 when absent or unreadable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")            # "Corrupt EXIF data" and friends
            value = int(im.getexif().get(_ORIENTATION_TAG, 1))
    except Exception:                                  # a broken EXIF block must not block the pixels
        return 1
    return value if 1 <= value <= 8 else 1


def _tiff_bits(im: Image.Image) -> tuple[int, int]:
    """(max bits per sample, samples per pixel) of a TIFF, from its tags."""
    tags = getattr(im, "tag_v2", {})
    bits = tags.get(258, (8,))
    bits = max(bits) if isinstance(bits, tuple) else int(bits)
    return int(bits), int(tags.get(277, 1))


def _pillow_to_array(path: Path, im: Image.Image) -> tuple[np.ndarray, str, int]:
    """Decode a loaded Pillow image to float32; returns (array, source mode, bit depth)."""
    mode = im.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        return np.asarray(im).astype(np.float32) / np.float32(65535), mode, 16
    if mode == "I":
        if im.format == "TIFF" and _tiff_bits(im)[0] > 16:
            raise ImageError(f"cannot read {path}: 32-bit integer images are not supported")
        raw = np.asarray(im)
        if raw.size and (raw.min() < 0 or raw.max() > 65535):
            raise ImageError(f"cannot read {path}: integer samples outside the 16-bit range")
        return raw.astype(np.float32) / np.float32(65535), mode, 16
    if mode == "F":
        raise ImageError(f"cannot read {path}: floating-point images are not supported")
    if mode == "1":
        return np.asarray(im).astype(np.float32), mode, 8
    if mode == "L" and "transparency" not in im.info:
        return np.asarray(im).astype(np.float32) / np.float32(255), mode, 8
    if mode == "LA":
        la = np.asarray(im)
        rgba = la[..., [0, 0, 0, 1]]
        return rgba.astype(np.float32) / np.float32(255), mode, 8
    if mode in ("RGB", "RGBA") and not (mode == "RGB" and "transparency" in im.info):
        return np.asarray(im).astype(np.float32) / np.float32(255), mode, 8
    # Palette, CMYK, YCbCr, RGBX, premultiplied modes, gray/RGB with a transparent colour key ...
    wants_alpha = "A" in mode or "a" in mode or "transparency" in im.info
    converted = im.convert("RGBA" if wants_alpha else "RGB")
    return np.asarray(converted).astype(np.float32) / np.float32(255), mode, 8


def _opencv_16bit(path: Path, scale: int) -> np.ndarray:
    """Decode a 16-bit colour file with OpenCV to float32 RGB(A) (or gray), divided by ``scale``."""
    data = np.fromfile(str(path), dtype=np.uint8)
    try:
        raw = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ImageError(f"cannot read {path}: OpenCV could not decode it ({exc.err})") from None
    if raw is None:
        raise ImageError(f"cannot read {path}: the file is corrupt or truncated")
    if raw.ndim == 3 and raw.shape[2] == 3:
        raw = raw[..., ::-1]                    # BGR -> RGB
    elif raw.ndim == 3 and raw.shape[2] == 4:
        raw = raw[..., [2, 1, 0, 3]]            # BGRA -> RGBA
    elif raw.ndim != 2:
        raise ImageError(f"cannot read {path}: unsupported channel layout {raw.shape}")
    if raw.dtype == np.uint8:
        scale = 255
    elif raw.dtype != np.uint16:
        raise ImageError(f"cannot read {path}: unsupported sample type {raw.dtype}")
    return raw.astype(np.float32) / np.float32(scale)


_SIGNATURES = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"GIF87a", b"GIF89a", b"II*\x00", b"MM\x00*", b"BM",
               b"P2", b"P3", b"P5", b"P6")


def looks_like_image(path: PathLike) -> bool:
    """Whether a file starts with the signature of a format :func:`read_image` reads (cheap sniff).

    For folders of images without the usual suffix (the Yale Face Database's ``subject01.happy`` are
    GIFs). It reads 12 bytes; it does not validate the file.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(12)
    except OSError:
        return False
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return True
    return any(head.startswith(sig) for sig in _SIGNATURES) and not (head[:2] == b"BM" and len(head) < 12)


def read_image(path: PathLike) -> tuple[np.ndarray, ImageInfo]:
    """Read an image file as a float32 array in [0, 1].

    Parameters
    ----------
    path : str or os.PathLike
        PNG, JPEG, TIFF, PGM/PPM, BMP, GIF (first frame) or WebP file, 8 or 16 bits per sample.

    Returns
    -------
    image : (H, W), (H, W, 3) or (H, W, 4) float32 ndarray
        Gray, RGB or RGBA with values in [0, 1]; samples ``v`` of a b-bit file become
        ``v / (2**b - 1)`` exactly as float32 can hold them (16-bit files keep 16-bit precision).
        Conversions: palette -> RGB (RGBA when the palette has a transparent entry); gray + alpha ->
        RGBA with the gray replicated (``info.mode == "LA"``); CMYK / YCbCr -> RGB; a colour-keyed
        transparent gray/RGB -> RGBA. The EXIF orientation is applied, so row 0 is the displayed top.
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
    Truncated files are refused (``ImageFile.LOAD_TRUNCATED_IMAGES`` is left off). An unreadable EXIF
    block is ignored (the image is returned as stored, ``info.orientation == 1``). Pillow's own
    decompression-bomb warning (~89 MP) is superseded by :data:`MAX_PIXELS`; its error (~179 MP) is
    reported as an ImageError like any other oversized image.
    """
    path = Path(path)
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

    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise ImageError(f"cannot read {path}: {exc.strerror or exc}") from None
    header = _sniff_header(head)
    if header is not None:
        _check_size(path, header.width, header.height)

    try:
        with warnings.catch_warnings():
            # Our MAX_PIXELS check below replaces Pillow's lower warning threshold.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path, formats=READ_FORMATS) as im:
                fmt = "JPEG" if im.format == "MPO" else str(im.format)
                _check_size(path, *im.size)
                cv_scale = 0                          # nonzero: decode with OpenCV, divide by this
                premultiplied = False                 # TIFF "associated alpha"
                cv_mode = im.mode
                if header is not None and fmt == "PNG" and header.bit_depth == 16 \
                        and header.mode in ("RGB", "LA", "RGBA"):
                    cv_scale, cv_mode = 65535, header.mode
                elif header is not None and fmt == "PPM" and header.maxval > 255 and header.mode == "RGB":
                    cv_scale, cv_mode = header.maxval, "RGB"
                elif fmt == "TIFF":
                    bits, samples = _tiff_bits(im)
                    if bits == 16 and samples >= 2:
                        cv_scale = 65535
                        cv_mode = {2: "LA", 3: "RGB"}.get(samples, "RGBA")
                        extra = im.tag_v2.get(338, ())
                        premultiplied = (extra if isinstance(extra, tuple) else (extra,))[:1] == (1,)
                im.load()                             # decode now: truncation/corruption surfaces here
                orientation = _exif_orientation(im)
                if cv_scale:
                    mode, bit_depth = cv_mode, 16
                else:
                    array, mode, bit_depth = _pillow_to_array(path, im)
        if cv_scale:
            array = _opencv_16bit(path, cv_scale)
            if premultiplied and array.ndim == 3 and array.shape[2] == 4:
                alpha = array[..., 3:]
                colour = array[..., :3] / np.maximum(alpha, 1e-12)
                array[..., :3] = np.where(alpha > 0, np.minimum(colour, 1), 0)
    except ImageError:
        raise
    except Image.DecompressionBombError:
        raise ImageError(f"cannot read {path}: more than the limit of {MAX_PIXELS / 1e6:g} megapixels "
                         f"(possible decompression bomb)") from None
    except UnidentifiedImageError:
        raise ImageError(f"cannot read {path}: not an image in a supported format "
                         f"({', '.join(READ_FORMATS)})") from None
    except MemoryError:
        raise ImageError(f"cannot read {path}: not enough memory to decode it") from None
    except Exception as exc:                          # Pillow/zlib/struct errors from a damaged file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ImageError(f"cannot read {path}: the file is corrupt or truncated ({reason})") from None

    array = np.ascontiguousarray(_apply_orientation(array, orientation), dtype=np.float32)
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
        return a.astype(np.float32) / np.float32(255)
    if a.dtype == np.uint16:
        return a.astype(np.float32) / np.float32(65535)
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


def _tiff16_bytes(data: np.ndarray, associated_alpha: bool = False) -> bytes:
    """Baseline little-endian TIFF of H x W x 3 (RGB) or H x W x 4 (RGBA) uint16 samples.

    Deflate-compressed strips with horizontal differencing (predictor 2). Written here rather than by
    OpenCV because OpenCV leaves out the ExtraSamples tag, so other readers do not know the fourth
    channel is (unassociated) alpha.
    """
    height, width, spp = data.shape
    row_bytes = width * spp * 2
    rows_per_strip = max(1, min(height, (1 << 20) // row_bytes))
    diff = data.astype("<u2")                                    # copy, little-endian
    diff[:, 1:] -= data[:, :-1].astype("<u2")                     # predictor 2 (wraps modulo 2**16)
    strips = [zlib.compress(diff[r:r + rows_per_strip].tobytes(), 6)
              for r in range(0, height, rows_per_strip)]

    SHORT, LONG = 3, 4
    tags: list[tuple[int, int, list[int]]] = [
        (256, LONG, [width]), (257, LONG, [height]), (258, SHORT, [16] * spp),
        (259, SHORT, [8]), (262, SHORT, [2]), (273, LONG, [0] * len(strips)), (277, SHORT, [spp]),
        (278, LONG, [rows_per_strip]), (279, LONG, [len(b) for b in strips]), (284, SHORT, [1]),
        (317, SHORT, [2]), (339, SHORT, [1] * spp),
    ]
    if spp == 4:
        tags.append((338, SHORT, [1 if associated_alpha else 2]))
    tags.sort()
    ifd_offset = 8
    ifd_size = 2 + 12 * len(tags) + 4
    extra_offset = ifd_offset + ifd_size
    # Values longer than 4 bytes live after the IFD; then come the strips.
    sizes = [len(v) * (2 if t == SHORT else 4) for _, t, v in tags]
    data_offset = extra_offset + sum(sz for sz in sizes if sz > 4)
    offsets, pos = [], data_offset
    for b in strips:
        offsets.append(pos)
        pos += len(b)
    tags = [(tag, t, offsets if tag == 273 else v) for tag, t, v in tags]

    entries, extra = bytearray(), bytearray()
    for (tag, t, values), size in zip(tags, sizes):
        packed = struct.pack(f"<{len(values)}{'H' if t == SHORT else 'I'}", *values)
        if size <= 4:
            entries += struct.pack("<HHI", tag, t, len(values)) + packed.ljust(4, b"\0")
        else:
            entries += struct.pack("<HHII", tag, t, len(values), extra_offset + len(extra))
            extra += packed
    ifd = struct.pack("<H", len(tags)) + bytes(entries) + struct.pack("<I", 0)
    return b"II*\0" + struct.pack("<I", ifd_offset) + ifd + bytes(extra) + b"".join(strips)


def _encode(path: Path, fmt: str, data: np.ndarray, layout: str, quality: int) -> bytes:
    """Encode uint8/uint16 samples (layout "L", "LA", "RGB" or "RGBA") to file bytes."""
    sixteen = data.dtype == np.uint16
    if sixteen and layout != "L":
        if layout == "LA":                              # no 16-bit gray+alpha encoder: write RGBA
            data, layout = data[..., [0, 0, 0, 1]], "RGBA"
        if fmt == "TIFF":
            return _tiff16_bytes(data)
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
    return buf.getvalue()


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
        samples = from_float_image(image, bit_depth)
    except ImageError as exc:
        raise ImageError(f"cannot write {target}: {exc}") from None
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

    payload = _encode(target, fmt, samples, layout, int(quality))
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
    The file is encoded in memory first (Pillow; OpenCV for 16-bit colour PNG/PPM; a small built-in
    encoder for 16-bit colour TIFF, deflate + predictor, with the alpha marked unassociated), written to a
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
    try:
        img = as_float_image(image)
    except ImageError as exc:
        raise ImageError(f"cannot write {target}: {exc}") from None
    if img.ndim == 3 and img.shape[2] == 4 and not info.has_alpha:
        img = img[..., :3]
    elif info.has_alpha and fmt in _ALPHA_FORMATS and (img.ndim == 2 or img.shape[2] == 3):
        rgb = np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img
        img = np.concatenate([rgb, np.ones(rgb.shape[:2] + (1,), np.float32)], axis=2)

    layout = None
    if info.is_gray and img.ndim == 3:
        q = from_float_image(img[..., :3], bit_depth if bit_depth in (8, 16) else 8)
        if np.array_equal(q[..., 0], q[..., 1]) and np.array_equal(q[..., 0], q[..., 2]):
            layout = "LA" if img.shape[2] == 4 else "L"
    return _write(target, img, layout, bit_depth=bit_depth, quality=quality, overwrite=overwrite,
                  protect=[info.path, *_as_path_list(protect)])
