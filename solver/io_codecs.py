"""The image codecs behind :mod:`solver.io`: how each file format's samples are decoded and encoded, with
Pillow, tifffile and OpenCV.

Pillow reads every header (size, mode, EXIF orientation) and decodes everything except the samples it would
reduce to 8 bits: 16-bit colour PNG and PPM are decoded by OpenCV, 16-bit colour / gray + alpha and
floating-point TIFF by tifffile (also the TIFFs Pillow cannot open). Encoding: Pillow for 8 bits and 16-bit
gray, tifffile for 16-bit TIFF, OpenCV for 16-bit colour PNG / PPM. The array conventions, the checks and
the public functions are :mod:`solver.io`'s; every failure here is an :class:`solver.errors.ImageError`
naming the file (or an exception :mod:`solver.io` turns into one).
"""

from __future__ import annotations

import warnings
from io import BytesIO
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import tifffile
from PIL import ExifTags, Image, ImageOps, PngImagePlugin, UnidentifiedImageError

from .errors import ImageError, one_line

__all__ = ["ALPHA_FORMATS", "READ_FORMATS", "check_layout", "decode", "encode", "looks_like_image", "scaled",
           "to_float"]

#: Pillow format names :func:`solver.io.read_image` accepts (Pillow's JPEG opener also yields "MPO" files).
READ_FORMATS = ("PNG", "JPEG", "TIFF", "PPM", "BMP", "GIF", "WEBP")

#: Formats :func:`encode` writes an alpha channel in.
ALPHA_FORMATS = {"PNG", "TIFF", "WEBP"}

SizeCheck = Callable[[Path, int, int], None]


def scaled(samples, top) -> np.ndarray:
    """``samples.astype(float32) / float32(top)``, divided in place.

    The same values, one float copy of the image instead of two (a 48 MP RGB photo: 576 MB less at the peak).

    Parameters
    ----------
    samples : array_like
        Integer (or float) samples.
    top : int or float
        The divisor (255, 65535 or a PPM's maxval).

    Returns
    -------
    float32, the samples' shape
    """
    a = np.asarray(samples).astype(np.float32)
    a /= np.float32(top)
    return a


def to_float(samples: np.ndarray, top: int = 0) -> np.ndarray:
    """uint8 / 255, uint16 / ``top`` (default 65535); float samples (checked already) as they are.

    Parameters
    ----------
    samples : numpy.ndarray
        uint8, uint16 or float samples.
    top : int, optional
        The largest uint16 sample value (0, the default: 65535).

    Returns
    -------
    numpy.ndarray
        float32 in [0, 1] for integer samples; float samples unchanged (the same array).
    """
    if samples.dtype == np.uint8:
        return scaled(samples, 255)
    if samples.dtype == np.uint16:
        return scaled(samples, top or 65535)
    return samples


def _float_samples(path: Path, raw: np.ndarray) -> np.ndarray:
    """Floating-point samples (TIFF, PFM) as float32: NaN/infinity refused, the rest clipped to [0, 1]."""
    if not np.isfinite(raw).all():
        raise ImageError(f"cannot read {path}: the floating-point samples hold NaN or infinity")
    return np.clip(raw, 0.0, 1.0).astype(np.float32)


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


def _pillow_samples(path: Path, im: Image.Image) -> tuple[np.ndarray, str, int]:
    """(samples, source mode, bit depth) of a loaded Pillow image: uint8 (8-bit files, bilevel as 0/255),
    uint16 (16-bit gray and the 32-bit integer mode within the 16-bit range) or float32 (``"F"``); gray +
    alpha as RGBA, palette / CMYK / YCbCr / colour-keyed transparency converted to RGB(A)."""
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
    if mode == "F":                                    # e.g. a PFM file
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


def _layout(path: Path, raw: np.ndarray) -> tuple[np.ndarray, str, int]:
    """(samples, mode, bit depth) of samples decoded by OpenCV or tifffile: uint8, uint16 or floating point
    (checked and clipped; reported as 16 bits, the depth :func:`solver.io.write_like` writes it back at);
    H x W gray, gray + alpha (-> RGBA with the gray replicated), RGB or RGBA."""
    if raw.dtype.kind == "f":
        samples, bits = _float_samples(path, raw), 16
    elif raw.dtype in (np.uint8, np.uint16):
        samples, bits = raw, 8 if raw.dtype == np.uint8 else 16
    else:
        raise ImageError(f"cannot read {path}: {raw.dtype} samples are not supported (8/16-bit unsigned "
                         f"integers or floating point)")
    if samples.ndim == 2:
        return samples, {np.dtype(np.uint8): "L", np.dtype(np.uint16): "I;16"}.get(raw.dtype, "F"), bits
    if samples.ndim == 3 and samples.shape[2] == 2:
        return samples[..., [0, 0, 0, 1]], "LA", bits
    if samples.ndim == 3 and samples.shape[2] in (3, 4):
        return samples, "RGB" if samples.shape[2] == 3 else "RGBA", bits
    raise ImageError(f"cannot read {path}: unsupported channel layout {raw.shape}")


def _read_tiff(path: Path, check_size: SizeCheck) -> tuple[np.ndarray, str, int, int]:
    """A TIFF Pillow cannot decode exactly (16-bit colour, gray + alpha, floating point), with tifffile:
    (oriented float32 array, mode, bit depth, orientation). The size is checked on the first page's tags
    before decoding. Compressions tifffile has no built-in codec for (LZW, JPEG without ``imagecodecs``) are
    decoded by OpenCV's libtiff instead."""
    with tifffile.TiffFile(path) as tif:
        page = tif.pages[0]
        check_size(path, int(page.imagewidth), int(page.imagelength))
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
    samples, mode, bits = _layout(path, raw)
    array = to_float(samples)
    if premultiplied and array.ndim == 3 and array.shape[2] == 4:     # associated alpha -> straight
        alpha = array[..., 3:]
        colour = array[..., :3] / np.maximum(alpha, 1e-12)
        array[..., :3] = np.where(alpha > 0, np.minimum(colour, 1), 0)
    return _orient(array, orientation), mode, bits, orientation


def looks_like_image(path) -> bool:
    """Whether the file is an image of a format :func:`solver.io.read_image` reads, from its header only.

    Pillow (or, for the TIFFs only it reads, tifffile) recognises it; nothing is decoded or validated. For
    folders of images without the usual suffix (the Yale Face Database's ``subject01.happy`` are GIFs).

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    bool
        Also True for a file Pillow refuses as a decompression bomb.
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


def decode(path: Path, raw: bool, check_size: SizeCheck) -> tuple[str, np.ndarray, str, int, int]:
    """Decode an image file: its format, oriented samples, source mode, bit depth and orientation.

    The samples are float32 in [0, 1], or with ``raw`` the samples in their own dtype where that needs no
    float step (:func:`solver.io.read_samples`).

    Parameters
    ----------
    path : pathlib.Path
        The image file.
    raw : bool
        Keep the samples' own dtype where possible.
    check_size : callable
        ``check_size(path, width, height)``, called on the header's size, before anything is decoded (it
        raises to refuse the file).

    Returns
    -------
    format : str
        Pillow's format name (``"MPO"`` reported as ``"JPEG"``).
    samples : (H, W), (H, W, 3) or (H, W, 4) ndarray
        Oriented (EXIF orientation applied): float32, or uint8 / uint16 with ``raw``.
    mode : str
        The file's own pixel mode.
    bit_depth : int
        8 or 16.
    orientation : int
        The EXIF orientation found (1 when none).

    Raises
    ------
    solver.errors.ImageError
        For a file not in a supported format, or samples or layouts that are not supported.
    Exception
        Pillow's, OpenCV's and tifffile's own errors for a damaged file (:mod:`solver.io` turns them into
        an ImageError).
    """
    try:
        im = Image.open(path, formats=READ_FORMATS)
    except UnidentifiedImageError:
        try:                                            # a TIFF that only tifffile reads?
            return ("TIFF", *_read_tiff(path, check_size))
        except tifffile.TiffFileError:
            pass
        check_size(path, *_png_size(path))              # Pillow opens no zero-sized image: say so
        raise ImageError(f"cannot read {path}: not an image in a supported format "
                         f"({', '.join(READ_FORMATS)})") from None
    with im:
        fmt = "JPEG" if im.format == "MPO" else str(im.format)
        check_size(path, *im.size)                      # from the header: nothing is decoded yet
        mode = im.mode
        bits, samples, sample_format = _tiff_layout(im) if fmt == "TIFF" else (8, 1, 1)
        deep_tiff = sample_format == 3 or (bits == 16 and samples >= 2)      # floats, 16-bit colour
        scale, mode = (0, mode) if deep_tiff else _sixteen_bit_colour(im)
        if not (deep_tiff or scale):
            im.load()                                   # decode now: truncation/corruption surfaces here
        orientation = _exif_orientation(im)             # (after the load: Pillow may decode a PNG to find
        if not (deep_tiff or scale):                    # its EXIF, and that error is swallowed there)
            oriented = ImageOps.exif_transpose(im) if orientation != 1 else im
            array, mode, bit_depth = _pillow_samples(path, oriented)
            return fmt, array if raw else to_float(array), mode, bit_depth, orientation
    if deep_tiff:
        return ("TIFF", *_read_tiff(path, check_size))
    samples = _opencv_decode(path)
    if raw and orientation == 1 and scale == 65535 and samples.dtype == np.uint16 and samples.ndim == 3 \
            and samples.shape[2] in (3, 4):
        return fmt, samples, mode, 16, orientation
    samples, _, bit_depth = _layout(path, samples)
    return fmt, _orient(to_float(samples, scale), orientation), mode, bit_depth, orientation


def _tiff16_bytes(path: Path, data: np.ndarray, layout: str) -> memoryview:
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


def check_layout(path: Path, fmt: str, layout: str) -> None:
    """Refuse samples of ``layout`` that a ``fmt`` file cannot store.

    Alpha outside :data:`ALPHA_FORMATS`, colour in PGM, gray in PPM.

    Parameters
    ----------
    path : pathlib.Path
        The target (named in the error).
    fmt : str
        The format written (:data:`solver.io.WRITE_SUFFIXES`' values).
    layout : str
        ``"L"``, ``"LA"``, ``"RGB"`` or ``"RGBA"``.

    Raises
    ------
    solver.errors.ImageError
        When the format cannot store the layout.
    """
    if layout in ("RGBA", "LA") and fmt not in ALPHA_FORMATS:
        hint = " (drop it with image[..., :3], or write .png)" if fmt == "JPEG" else "; write .png or .tif"
        raise ImageError(f"cannot write {path}: {fmt} cannot store an alpha channel{hint}")
    if fmt == "PGM" and layout != "L":
        raise ImageError(f"cannot write {path}: a .pgm file holds gray images only; use .ppm for colour")
    if fmt == "PPM" and layout == "L":
        raise ImageError(f"cannot write {path}: a .ppm file holds colour images; use .pgm for gray")


def encode(path: Path, fmt: str, data: np.ndarray, layout: str, quality: int) -> bytes | memoryview:
    """Encode uint8/uint16 samples to the bytes of a ``fmt`` file.

    Pillow for 8 bits and 16-bit gray, tifffile for 16-bit TIFF (deflate with the horizontal predictor,
    straight alpha), OpenCV for 16-bit colour PNG / PPM; 16-bit gray + alpha is written as RGBA.

    Parameters
    ----------
    path : pathlib.Path
        The target (named in errors).
    fmt : str
        One of :data:`solver.io.WRITE_SUFFIXES`' formats.
    data : (H, W), (H, W, 2), (H, W, 3) or (H, W, 4) uint8 or uint16 ndarray
        The samples, in ``layout``.
    layout : str
        ``"L"``, ``"LA"``, ``"RGB"`` or ``"RGBA"``.
    quality : int
        JPEG / WebP quality, 1 to 100 (WebP 100 lossless).

    Returns
    -------
    bytes or memoryview
        The file's bytes.

    Raises
    ------
    solver.errors.ImageError
        When the encoder fails.
    """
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
    options = {"JPEG": {"quality": quality}, "TIFF": {"compression": "tiff_lzw"},
               "WEBP": {"quality": quality, "lossless": quality == 100, "exact": True}}.get(fmt, {})
    buf = BytesIO()
    try:
        Image.fromarray(np.ascontiguousarray(data)).save(
            buf, format="PPM" if fmt in ("PGM", "PPM", "PNM") else fmt, **options)
    except Exception as exc:
        raise ImageError(f"cannot write {path}: could not encode {layout} as {fmt} ({exc})") from None
    return buf.getbuffer()                             # no copy of a large payload
