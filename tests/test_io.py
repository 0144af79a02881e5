"""Tests of solver.io: reading, array conversion, atomic and protected writing.

Every test image is generated here (Pillow, OpenCV, numpy or hand-built bytes); nothing is downloaded.
Files written by other encoders (Pillow, OpenCV) check the reader; files we write are decoded by other
decoders to check the writer, so the two halves do not only agree with each other.
"""

from __future__ import annotations

import dataclasses
import io
import os
import stat
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from PIL import Image, ImageOps

import solver.io as sio
from solver.errors import ImageError
from solver.io import (MAX_PIXELS, ImageInfo, as_float_image, from_float_image, read_image, write_image,
                       write_like)

RNG = np.random.default_rng(20240601)
H, W = 6, 10            # not square, so a transposition shows


def rand8(*shape):
    return RNG.integers(0, 256, shape, dtype=np.uint8)


def rand16(*shape):
    a = RNG.integers(0, 65536, shape, dtype=np.uint16)
    assert (a % 257 != 0).any()            # not representable in 8 bits
    return a


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bytes(width, height, depth=8, colour_type=0, rows=b"", extra=b"") -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + extra
            + png_chunk(b"IDAT", zlib.compress(rows)) + png_chunk(b"IEND", b""))


def cv_write(path: Path, rgb: np.ndarray) -> Path:
    """Encode an RGB(A)/gray array with OpenCV (independent of solver.io's writer)."""
    arr = rgb
    if rgb.ndim == 3:
        arr = rgb[..., ::-1] if rgb.shape[2] == 3 else rgb[..., [2, 1, 0, 3]]
    ok, buf = cv2.imencode(path.suffix, np.ascontiguousarray(arr))
    assert ok
    path.write_bytes(buf.tobytes())
    return path


def cv_read(path: Path) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw.ndim == 3:
        raw = raw[..., ::-1] if raw.shape[2] == 3 else raw[..., [2, 1, 0, 3]]
    return raw


def assert_names(exc_info, path: Path):
    msg = str(exc_info.value)
    assert str(path) in msg, msg
    assert "\n" not in msg


def listing(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# ------------------------------------------------------------------------------------------- reading

@pytest.mark.parametrize("suffix,mode,shape", [
    (".png", "L", (H, W)), (".png", "RGB", (H, W, 3)), (".png", "RGBA", (H, W, 4)),
    (".tif", "L", (H, W)), (".tif", "RGB", (H, W, 3)), (".tif", "RGBA", (H, W, 4)),
    (".bmp", "L", (H, W)), (".bmp", "RGB", (H, W, 3)),
    (".pgm", "L", (H, W)), (".ppm", "RGB", (H, W, 3)),
])
def test_read_8bit_written_by_pillow(tmp_path, suffix, mode, shape):
    data = rand8(*shape)
    path = tmp_path / f"x{suffix}"
    Image.fromarray(data).save(path)
    img, info = read_image(path)
    assert img.dtype == np.float32 and img.shape == shape
    np.testing.assert_array_equal(img, data.astype(np.float32) / 255)
    channels = 1 if len(shape) == 2 else shape[2]
    assert (info.mode, info.bit_depth, info.channels, info.has_alpha) == (mode, 8, channels, mode == "RGBA")
    assert info.size == (W, H) and info.path == path and not info.orientation_applied


@pytest.mark.parametrize("suffix", [".png", ".tif", ".pgm"])
def test_read_16bit_gray_keeps_precision(tmp_path, suffix):
    data = rand16(H, W)
    path = tmp_path / f"g{suffix}"
    Image.fromarray(data).save(path)                       # Pillow "I;16"
    img, info = read_image(path)
    np.testing.assert_array_equal(img, data.astype(np.float32) / 65535)
    assert info.bit_depth == 16 and info.channels == 1 and info.is_gray


@pytest.mark.parametrize("suffix,channels",
                         [(".png", 3), (".png", 4), (".tiff", 3), (".tiff", 4), (".ppm", 3)])
def test_read_16bit_colour_keeps_precision(tmp_path, suffix, channels):
    data = rand16(H, W, channels)
    path = cv_write(tmp_path / f"c{suffix}", data)
    with Image.open(path) as im:                           # the case Pillow gets wrong
        assert np.asarray(im).dtype == np.uint8
    img, info = read_image(path)
    assert img.shape == (H, W, channels)
    np.testing.assert_array_equal(img, data.astype(np.float32) / 65535)
    assert info.bit_depth == 16 and info.has_alpha == (channels == 4)
    assert info.mode == ("RGB" if channels == 3 else "RGBA")


def test_read_16bit_gray_alpha_png(tmp_path):
    la = rand16(H, W, 2)
    rows = b"".join(b"\0" + la[r].astype(">u2").tobytes() for r in range(H))
    path = tmp_path / "la16.png"
    path.write_bytes(png_bytes(W, H, 16, 4, rows))
    img, info = read_image(path)
    expected = la[..., [0, 0, 0, 1]].astype(np.float32) / 65535
    np.testing.assert_array_equal(img, expected)
    assert (info.mode, info.bit_depth, info.has_alpha, info.is_gray) == ("LA", 16, True, True)


def test_read_pnm_with_maxval_4095(tmp_path):
    gray = RNG.integers(0, 4096, (H, W)).astype(">u2")
    rgb = RNG.integers(0, 4096, (H, W, 3)).astype(">u2")
    pgm = tmp_path / "m.pgm"
    ppm = tmp_path / "m.ppm"
    pgm.write_bytes(b"P5\n# comment\n%d %d\n4095\n" % (W, H) + gray.tobytes())
    ppm.write_bytes(b"P6\n%d %d\n4095\n" % (W, H) + rgb.tobytes())
    img, info = read_image(pgm)
    np.testing.assert_allclose(img, gray / 4095, atol=1 / 65535)    # Pillow rescales to 16 bits
    assert info.bit_depth == 16
    img, info = read_image(ppm)
    np.testing.assert_allclose(img, rgb / 4095, rtol=0, atol=1e-6)
    assert info.bit_depth == 16 and info.channels == 3


def test_read_la_png_becomes_rgba(tmp_path):
    la = rand8(H, W, 2)
    path = tmp_path / "la.png"
    Image.fromarray(la).save(path)
    img, info = read_image(path)
    np.testing.assert_array_equal(img, la[..., [0, 0, 0, 1]] / np.float32(255))
    assert (info.mode, info.channels, info.has_alpha, info.bit_depth) == ("LA", 4, True, 8)


def test_read_palette_gif_and_transparency(tmp_path):
    palette = [255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30] + [0] * (256 * 3 - 12)
    idx = RNG.integers(0, 4, (H, W), dtype=np.uint8)
    p = Image.fromarray(idx, mode="P")
    p.putpalette(palette)
    lut = np.array(palette, np.float32).reshape(-1, 3)[:4] / 255

    opaque = tmp_path / "p.gif"
    p.save(opaque)
    img, info = read_image(opaque)
    assert (info.format, info.mode, info.channels) == ("GIF", "P", 3)
    np.testing.assert_array_equal(img, lut[idx])

    clear = tmp_path / "t.gif"
    p.save(clear, transparency=1)
    img, info = read_image(clear)
    assert img.shape == (H, W, 4) and info.has_alpha
    np.testing.assert_array_equal(img[..., 3], (idx != 1).astype(np.float32))
    np.testing.assert_array_equal(img[idx != 1][:, :3], lut[idx[idx != 1]])


def test_read_animated_gif_gives_first_frame(tmp_path):
    frames = [Image.fromarray(np.full((H, W), v, np.uint8)) for v in (40, 200)]
    path = tmp_path / "anim.gif"
    frames[0].save(path, save_all=True, append_images=frames[1:])
    img, _ = read_image(path)
    np.testing.assert_allclose(img[..., 0] if img.ndim == 3 else img, 40 / 255, atol=1e-6)


def test_read_cmyk_jpeg_converted_like_pillow(tmp_path):
    path = tmp_path / "cmyk.jpg"
    Image.frombytes("CMYK", (W, H), rand8(H, W, 4).tobytes()).save(path, quality=95)
    img, info = read_image(path)
    with Image.open(path) as im:
        assert im.mode == "CMYK"
        expected = np.asarray(im.convert("RGB")).astype(np.float32) / 255
    assert info.mode == "CMYK" and img.shape == (H, W, 3)
    np.testing.assert_array_equal(img, expected)


def quadrants() -> np.ndarray:
    """16 x 32 RGB: red top-left, green top-right, blue bottom-left, white bottom-right (8-aligned)."""
    a = np.zeros((16, 32, 3), np.uint8)
    a[:8, :16] = (255, 0, 0)
    a[:8, 16:] = (0, 255, 0)
    a[8:, :16] = (0, 0, 255)
    a[8:, 16:] = (255, 255, 255)
    return a


@pytest.mark.parametrize("orientation,corners", [
    # displayed (top-left, top-right, bottom-left, bottom-right) colours
    (6, ("blue", "red", "white", "green")),          # rotate 90 degrees clockwise
    (8, ("green", "white", "red", "blue")),          # rotate 90 degrees counter-clockwise
])
def test_exif_orientation_jpeg(tmp_path, orientation, corners):
    colours = {"red": (1, 0, 0), "green": (0, 1, 0), "blue": (0, 0, 1), "white": (1, 1, 1)}
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.jpg"
    Image.fromarray(quadrants()).save(path, exif=exif, quality=95)
    img, info = read_image(path)
    assert img.shape == (32, 16, 3)                  # transposed
    assert info.orientation == orientation and info.orientation_applied and info.size == (16, 32)
    for (r, c), name in zip([(2, 2), (2, 13), (29, 2), (29, 13)], corners):
        np.testing.assert_allclose(img[r, c], colours[name], atol=0.06)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_matches_pillow(tmp_path, orientation):
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "o.png"
    Image.fromarray(rand8(H, W, 3)).save(path, exif=exif)
    img, info = read_image(path)
    with Image.open(path) as im:
        expected = np.asarray(ImageOps.exif_transpose(im)).astype(np.float32) / 255
    np.testing.assert_array_equal(img, expected)
    assert info.orientation_applied == (orientation != 1)


def test_exif_orientation_16bit_colour_png(tmp_path):
    data = rand16(H, W, 3)
    ok, buf = cv2.imencode(".png", data[..., ::-1])
    raw = buf.tobytes()
    exif = Image.Exif()
    exif[0x0112] = 6
    tiff = exif.tobytes()
    tiff = tiff[6:] if tiff.startswith(b"Exif\0\0") else tiff
    at = raw.index(b"IDAT") - 4                        # insert eXIf before the first IDAT
    path = tmp_path / "o16.png"
    path.write_bytes(raw[:at] + png_chunk(b"eXIf", tiff) + raw[at:])
    img, info = read_image(path)
    assert info.bit_depth == 16 and info.orientation_applied
    np.testing.assert_array_equal(img, np.rot90(data, -1).astype(np.float32) / 65535)


def test_read_webp(tmp_path):
    data = rand8(H, W, 4)
    path = tmp_path / "x.webp"
    Image.fromarray(data).save(path, lossless=True, exact=True)
    img, info = read_image(path)
    assert info.format == "WEBP" and info.has_alpha
    np.testing.assert_array_equal(img, data / np.float32(255))


def test_info_is_frozen(tmp_path):
    path = tmp_path / "x.png"
    Image.fromarray(rand8(H, W)).save(path)
    _, info = read_image(path)
    assert isinstance(info, ImageInfo)
    with pytest.raises(dataclasses.FrozenInstanceError):
        info.bit_depth = 16


# ------------------------------------------------------------------------------------ read refusals

def truncated(tmp_path: Path, fmt: str, suffix: str) -> Path:
    buf = io.BytesIO()
    Image.fromarray(rand8(64, 64, 3)).save(buf, fmt)
    data = buf.getvalue()
    path = tmp_path / f"cut{suffix}"
    path.write_bytes(data[: len(data) // 2])
    return path


@pytest.mark.parametrize("make,words", [
    (lambda d: d / "missing.png", "no such file"),
    (lambda d: (d / "folder.png").mkdir() or d / "folder.png", "directory"),
    (lambda d: (d / "empty.png").write_bytes(b"") and None or d / "empty.png", "empty"),
    (lambda d: (d / "text.png").write_text("hello, not a picture\n") and None or d / "text.png",
     "not an image"),
    (lambda d: truncated(d, "PNG", ".png"), "truncated"),
    (lambda d: truncated(d, "JPEG", ".jpg"), "truncated"),
    (lambda d: truncated(d, "TIFF", ".tif"), "truncated"),
    (lambda d: (d / "zero.png").write_bytes(png_bytes(0, 0)) and None or d / "zero.png", "zero width"),
    (lambda d: (d / "zero2.png").write_bytes(png_bytes(0, 5)) and None or d / "zero2.png", "zero width"),
])
def test_read_refusals(tmp_path, make, words):
    path = make(tmp_path)
    with pytest.raises(ImageError) as exc_info:
        read_image(path)
    assert_names(exc_info, path)
    assert words in str(exc_info.value)


@pytest.mark.parametrize("width,height", [(20000, 20000), (14000, 12000)])   # above / below Pillow's own limit
def test_read_refuses_huge_png_header_without_decoding(tmp_path, width, height):
    path = tmp_path / "bomb.png"
    path.write_bytes(png_bytes(width, height, rows=b"\0" * 100))
    assert path.stat().st_size < 1000
    with pytest.raises(ImageError) as exc_info:
        read_image(path)
    assert_names(exc_info, path)
    assert "megapixels" in str(exc_info.value)


def test_read_refuses_huge_bmp_header(tmp_path):
    """A format without our own header sniffing: Pillow's header size is checked before decoding."""
    buf = io.BytesIO()
    Image.fromarray(rand8(4, 4, 3)).save(buf, "BMP")
    data = bytearray(buf.getvalue())
    data[18:26] = struct.pack("<ii", 14000, 12000)
    path = tmp_path / "bomb.bmp"
    path.write_bytes(bytes(data))
    with pytest.raises(ImageError, match="megapixels") as exc_info:
        read_image(path)
    assert_names(exc_info, path)


def test_max_pixels_is_the_limit(tmp_path, monkeypatch):
    path = tmp_path / "small.jpg"
    Image.fromarray(rand8(H, W, 3)).save(path)
    read_image(path)
    monkeypatch.setattr(sio, "MAX_PIXELS", H * W - 1)
    with pytest.raises(ImageError, match="megapixels"):
        read_image(path)
    assert MAX_PIXELS == 160_000_000      # a 102 MP medium-format photo passes, Pillow's 179 MP refusal is above


# ------------------------------------------------------------------------------------- array helpers

def test_as_float_image_dtypes_and_shapes():
    u8 = np.array([[0, 128, 255]], np.uint8)
    np.testing.assert_array_equal(as_float_image(u8), np.float32([[0, 128, 255]]) / np.float32(255))
    assert as_float_image(u8).dtype == np.float32
    u16 = np.array([[0, 1000, 65535]], np.uint16)
    np.testing.assert_array_equal(as_float_image(u16), np.float32([[0, 1000, 65535]]) / 65535)
    np.testing.assert_array_equal(as_float_image(np.array([[True, False]])), [[1, 0]])
    f32 = RNG.random((H, W, 3), dtype=np.float32)
    assert as_float_image(f32) is f32
    f64 = RNG.random((H, W, 4))
    out = as_float_image(f64)
    assert out.dtype == np.float32 and out.shape == (H, W, 4)
    np.testing.assert_allclose(out, f64, rtol=1e-6)
    assert as_float_image(rand8(H, W, 1)).shape == (H, W)
    clipped = as_float_image(np.array([[-1e-6, 0.5, 1 + 1e-6]]))
    np.testing.assert_array_equal(clipped, np.float32([[0, 0.5, 1]]))


@pytest.mark.parametrize("array,words", [
    (np.zeros((H, W, 2)), "shape (6, 10, 2)"),
    (np.zeros(5), "shape (5,)"),
    (np.zeros((2, H, W, 3)), "shape (2, 6, 10, 3)"),
    (np.zeros((0, W)), "empty"),
    (np.zeros((H, W), np.int32), "dtype int32"),
    (np.zeros((H, W), np.complex64), "dtype complex64"),
    (np.array([[0.5, np.nan]]), "NaN"),
    (np.array([[0.5, np.inf]]), "NaN or infinite"),
    (np.array([[0.5, 1.5]]), "[0, 1]"),
    (np.array([[-0.1, 0.5]]), "[0, 1]"),
    (np.array([[0.5, 255.0]]), "[0, 1]"),
])
def test_as_float_image_refusals(array, words):
    with pytest.raises(ImageError) as exc_info:
        as_float_image(array)
    assert words in str(exc_info.value)


def test_from_float_image_rounds_and_quantises():
    f = np.float32([[0, 0.4 / 255, 0.6 / 255, 1]])
    np.testing.assert_array_equal(from_float_image(f, 8), [[0, 0, 1, 255]])
    assert from_float_image(f, 8).dtype == np.uint8
    out16 = from_float_image(f, 16)
    assert out16.dtype == np.uint16 and out16[0, 3] == 65535
    data = rand16(H, W, 3)
    np.testing.assert_array_equal(from_float_image(as_float_image(data), 16), data)
    with pytest.raises(ImageError, match="bit depth"):
        from_float_image(f, 12)


# ------------------------------------------------------------------------------------------- writing

LOSSLESS = [
    (".png", 8, (H, W)), (".png", 8, (H, W, 3)), (".png", 8, (H, W, 4)),
    (".png", 16, (H, W)), (".png", 16, (H, W, 3)), (".png", 16, (H, W, 4)),
    (".tif", 8, (H, W)), (".tiff", 8, (H, W, 3)), (".tif", 8, (H, W, 4)),
    (".tif", 16, (H, W)), (".tif", 16, (H, W, 3)), (".tif", 16, (H, W, 4)),
    (".pgm", 8, (H, W)), (".pgm", 16, (H, W)), (".ppm", 8, (H, W, 3)), (".ppm", 16, (H, W, 3)),
    (".bmp", 8, (H, W)), (".bmp", 8, (H, W, 3)),
    (".webp", 8, (H, W, 3)), (".webp", 8, (H, W, 4)),          # quality=100 -> lossless WebP
]


@pytest.mark.parametrize("suffix,bit_depth,shape", LOSSLESS)
def test_lossless_round_trip(tmp_path, suffix, bit_depth, shape):
    data = rand16(*shape) if bit_depth == 16 else rand8(*shape)
    path = tmp_path / f"out{suffix}"
    assert write_image(path, as_float_image(data), bit_depth=bit_depth, quality=100) == path
    img, info = read_image(path)
    np.testing.assert_array_equal(from_float_image(img, bit_depth), data)
    assert info.bit_depth == bit_depth and info.has_alpha == (len(shape) == 3 and shape[2] == 4)
    # An independent decoder sees the same samples (OpenCV premultiplies 8-bit RGBA TIFF; WebP: Pillow).
    if suffix == ".webp" or (suffix == ".tif" and bit_depth == 8 and len(shape) == 3 and shape[2] == 4):
        with Image.open(path) as im:
            np.testing.assert_array_equal(np.asarray(im), data)
    else:
        np.testing.assert_array_equal(cv_read(path), data)


def test_16bit_rgba_tiff_marks_unassociated_alpha(tmp_path):
    data = rand16(H, W, 4)
    path = write_image(tmp_path / "a.tif", data, bit_depth=16)
    with Image.open(path) as im:
        assert im.tag_v2[338] in (2, (2,))              # ExtraSamples = unassociated alpha
        assert im.tag_v2[258] == (16, 16, 16, 16)
    np.testing.assert_array_equal(cv_read(path), data)


def test_16bit_premultiplied_tiff_is_unpremultiplied(tmp_path):
    straight = RNG.random((H, W, 4)).astype(np.float32)
    straight[..., 3] = np.clip(straight[..., 3], 0.2, 1)
    premult = straight.copy()
    premult[..., :3] *= premult[..., 3:]
    path = tmp_path / "p.tif"
    tifffile.imwrite(path, from_float_image(premult, 16), photometric="rgb", extrasamples=("assocalpha",))
    img, info = read_image(path)
    assert info.has_alpha and info.bit_depth == 16
    np.testing.assert_allclose(img, straight, atol=5e-4)


@pytest.mark.parametrize("suffix", [".jpg", ".webp"])
def test_lossy_round_trip(tmp_path, suffix):
    yy, xx = np.mgrid[0:48, 0:64].astype(np.float32)
    smooth = np.stack([xx / 63, yy / 47, (xx + yy) / 110], axis=2)
    good, poor = tmp_path / f"q95{suffix}", tmp_path / f"q20{suffix}"
    write_image(good, smooth, quality=95)
    write_image(poor, smooth, quality=20)
    img, info = read_image(good)
    assert info.bit_depth == 8 and img.shape == smooth.shape
    assert np.abs(img - smooth).mean() < 2 / 255
    assert poor.stat().st_size < good.stat().st_size


def test_write_gray_jpeg(tmp_path):
    path = write_image(tmp_path / "g.jpg", np.full((16, 16), 0.5, np.float32))
    with Image.open(path) as im:
        assert im.mode == "L"
    img, _ = read_image(path)
    np.testing.assert_allclose(img, 0.5, atol=2 / 255)


def test_write_refuses_existing_file_without_overwrite(tmp_path):
    path = tmp_path / "x.png"
    write_image(path, rand8(H, W))
    before = path.read_bytes()
    with pytest.raises(ImageError, match="already exists") as exc_info:
        write_image(path, rand8(H, W))
    assert_names(exc_info, path)
    assert path.read_bytes() == before
    new = rand8(H, W)
    write_image(path, new, overwrite=True)
    np.testing.assert_array_equal(from_float_image(read_image(path)[0]), new)
    assert listing(tmp_path) == {"x.png"}


def test_write_refuses_protected_input_even_with_overwrite(tmp_path):
    src = tmp_path / "in.png"
    Image.fromarray(rand8(H, W, 3)).save(src)
    original = src.read_bytes()
    img, info = read_image(src)
    os.symlink(src, tmp_path / "link.png")
    for target in (src, tmp_path / "sub" / ".." / "in.png", tmp_path / "link.png"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(ImageError, match="input") as exc_info:
            write_image(target, 1 - img, overwrite=True, protect=[src])
        assert_names(exc_info, target)
    with pytest.raises(ImageError, match="input"):                       # a single path works too
        write_image(src, 1 - img, overwrite=True, protect=str(src))
    with pytest.raises(ImageError, match="input"):                       # write_like protects info.path
        write_like(src, 1 - img, info, overwrite=True)
    assert src.read_bytes() == original
    assert listing(tmp_path) == {"in.png", "link.png", "sub"}


def test_write_protect_compares_paths_when_input_is_missing(tmp_path):
    with pytest.raises(ImageError, match="input"):
        write_image(tmp_path / "a.png", rand8(H, W), protect=[tmp_path / "." / "a.png"])
    assert listing(tmp_path) == set()


@pytest.mark.parametrize("name,image,kw,words", [
    ("a.jpg", np.zeros((H, W, 4)), {}, "alpha"),
    ("a.bmp", np.zeros((H, W, 4)), {}, "alpha"),
    ("a.ppm", np.zeros((H, W, 4)), {}, "alpha"),
    ("a.jpg", np.zeros((H, W, 3)), {"bit_depth": 16}, "8 bits"),
    ("a.webp", np.zeros((H, W, 3)), {"bit_depth": 16}, "8 bits"),
    ("a.png", np.zeros((H, W, 3)), {"bit_depth": 12}, "bit depth"),
    ("a.jpg", np.zeros((H, W, 3)), {"quality": 0}, "quality"),
    ("a.gif", np.zeros((H, W, 3)), {}, "unknown image type"),
    ("a", np.zeros((H, W, 3)), {}, "unknown image type"),
    ("a.pgm", np.zeros((H, W, 3)), {}, "gray"),
    ("a.ppm", np.zeros((H, W)), {}, "colour"),
    ("a.png", np.zeros((H, W, 2)), {}, "shape"),
    ("a.png", np.full((H, W), 2.0), {}, "[0, 1]"),
    ("nowhere/a.png", np.zeros((H, W)), {}, "does not exist"),
])
def test_write_refusals_leave_nothing_behind(tmp_path, name, image, kw, words):
    target = tmp_path / name
    with pytest.raises(ImageError) as exc_info:
        write_image(target, image, **kw)
    assert_names(exc_info, target)
    assert words in str(exc_info.value)
    assert listing(tmp_path) == set()


def test_jpeg_alpha_refusal_suggests_png(tmp_path):
    with pytest.raises(ImageError, match=r"\.png"):
        write_image(tmp_path / "a.jpg", np.zeros((H, W, 4)))


def test_write_onto_directory_is_refused(tmp_path):
    (tmp_path / "d.png").mkdir()
    with pytest.raises(ImageError, match="directory"):
        write_image(tmp_path / "d.png", np.zeros((H, W)), overwrite=True)


@pytest.mark.parametrize("broken", ["_encode", "replace", "fsync"])
def test_failed_write_keeps_old_file_and_removes_temp(tmp_path, monkeypatch, broken):
    path = tmp_path / "x.png"
    write_image(path, rand8(H, W, 3))
    before = path.read_bytes()

    def fail(*args, **kwargs):
        if broken == "_encode":
            raise ImageError(f"cannot write {path}: simulated encoder failure")
        raise OSError(28, "No space left on device")

    target = {"_encode": sio, "replace": sio.os, "fsync": sio.os}[broken]
    monkeypatch.setattr(target, broken, fail)
    with pytest.raises(ImageError) as exc_info:
        write_image(path, rand8(H, W, 3), overwrite=True)
    assert_names(exc_info, path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert listing(tmp_path) == {"x.png"}


@pytest.mark.skipif(os.name != "posix", reason="POSIX permissions")
def test_written_file_gets_normal_permissions(tmp_path):
    umask = os.umask(0o022)
    try:
        path = write_image(tmp_path / "x.png", rand8(H, W))
    finally:
        os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644       # not tempfile's 0o600
    os.chmod(path, 0o640)
    write_image(path, rand8(H, W), overwrite=True)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640       # a replaced file keeps its mode


# ----------------------------------------------------------------------------------------- write_like

def test_write_like_keeps_16bit_and_falls_back_to_8_for_jpeg(tmp_path):
    data = rand16(H, W, 3)
    src = cv_write(tmp_path / "in.png", data)
    img, info = read_image(src)
    out = write_like(tmp_path / "out.png", img, info)
    np.testing.assert_array_equal(cv_read(out), data)
    jpg = write_like(tmp_path / "out.jpg", img, info)
    assert read_image(jpg)[1].bit_depth == 8


def test_write_like_gray_and_gray_alpha(tmp_path):
    la = rand8(H, W, 2)
    src = tmp_path / "la.png"
    Image.fromarray(la).save(src)
    img, info = read_image(src)                                        # RGBA, mode "LA"
    out = write_like(tmp_path / "out.png", img, info)
    with Image.open(out) as im:
        assert im.mode == "LA"
        np.testing.assert_array_equal(np.asarray(im), la)

    gsrc = tmp_path / "g.png"
    Image.fromarray(la[..., 0]).save(gsrc)
    gimg, ginfo = read_image(gsrc)
    rgb = np.repeat(gimg[..., None], 3, axis=2)
    with Image.open(write_like(tmp_path / "g_out.png", rgb, ginfo)) as im:
        assert im.mode == "L"                                          # equal channels -> gray again
    tinted = rgb * np.float32([1.0, 0.9, 0.8])
    with Image.open(write_like(tmp_path / "t_out.png", tinted, ginfo)) as im:
        assert im.mode == "RGB"                                        # real colour is not discarded


def test_write_like_follows_source_alpha(tmp_path):
    rgba_src = tmp_path / "rgba.png"
    Image.fromarray(rand8(H, W, 4)).save(rgba_src)
    _, rgba_info = read_image(rgba_src)
    rgb = RNG.random((H, W, 3), dtype=np.float32)
    img, info = read_image(write_like(tmp_path / "a.png", rgb, rgba_info))
    assert info.has_alpha and (img[..., 3] == 1).all()

    rgb_src = tmp_path / "rgb.png"
    Image.fromarray(rand8(H, W, 3)).save(rgb_src)
    _, rgb_info = read_image(rgb_src)
    rgba = RNG.random((H, W, 4), dtype=np.float32)
    img, info = read_image(write_like(tmp_path / "b.png", rgba, rgb_info))
    assert not info.has_alpha and img.shape == (H, W, 3)
    np.testing.assert_allclose(img, rgba[..., :3], atol=0.5 / 255 + 1e-6)


def test_looks_like_image_sniffs_signatures(tmp_path):
    from solver.io import looks_like_image
    img = np.zeros((4, 5, 3), np.float32)
    for suffix in (".png", ".jpg", ".tif", ".bmp", ".webp", ".ppm"):
        p = write_image(tmp_path / f"a{suffix}", img)
        renamed = p.rename(tmp_path / f"noext_{suffix[1:]}.happy")
        assert looks_like_image(renamed), suffix
    Image.new("P", (3, 3)).save(tmp_path / "g.gif")
    assert looks_like_image((tmp_path / "g.gif").rename(tmp_path / "subject01.wink"))
    (tmp_path / "Readme.txt").write_text("The Yale Face Database")
    assert not looks_like_image(tmp_path / "Readme.txt")
    assert not looks_like_image(tmp_path / "missing")


# ------------------------------------------------------------------------ TIFFs only tifffile decodes

@pytest.mark.parametrize("channels", [1, 3, 4])
def test_read_float_tiff_clipped_to_unit_range(tmp_path, channels):
    shape = (H, W) if channels == 1 else (H, W, channels)
    data = RNG.uniform(-0.2, 1.2, shape).astype(np.float32)
    path = tmp_path / "f.tif"
    tifffile.imwrite(path, data, photometric="minisblack" if channels == 1 else "rgb",
                     extrasamples=("unassalpha",) if channels == 4 else None)
    img, info = read_image(path)
    np.testing.assert_array_equal(img, np.clip(data, 0, 1))
    assert (info.format, info.bit_depth, info.channels) == ("TIFF", 16, channels)
    assert info.mode == {1: "F", 3: "RGB", 4: "RGBA"}[channels] and info.is_gray == (channels == 1)
    out = write_like(tmp_path / "back.tif", img, info)                 # written back as 16-bit TIFF
    back, back_info = read_image(out)
    assert back_info.bit_depth == 16 and back.shape == img.shape
    np.testing.assert_allclose(back, img, atol=0.5 / 65535 + 1e-7)


def test_read_float64_tiff_and_refuse_nan(tmp_path):
    data = RNG.random((H, W))
    path = tmp_path / "f64.tif"
    tifffile.imwrite(path, data)
    np.testing.assert_array_equal(read_image(path)[0], data.astype(np.float32))
    data[2, 3] = np.nan
    tifffile.imwrite(path, data)
    with pytest.raises(ImageError, match="NaN") as exc_info:
        read_image(path)
    assert_names(exc_info, path)


def test_read_16bit_gray_alpha_tiff(tmp_path):
    la = rand16(H, W, 2)
    path = tmp_path / "la16.tif"
    tifffile.imwrite(path, la, photometric="minisblack", planarconfig="contig", extrasamples=("unassalpha",))
    with pytest.raises(Exception):                          # Pillow has no mode for it
        Image.open(path)
    img, info = read_image(path)
    np.testing.assert_array_equal(img, la[..., [0, 0, 0, 1]].astype(np.float32) / 65535)
    assert (info.mode, info.bit_depth, info.has_alpha, info.is_gray) == ("LA", 16, True, True)


def test_read_16bit_planar_and_lzw_tiff(tmp_path):
    data = rand16(H, W, 3)
    planar = tmp_path / "planar.tif"
    tifffile.imwrite(planar, np.moveaxis(data, -1, 0), photometric="rgb", planarconfig="separate")
    np.testing.assert_array_equal(read_image(planar)[0], data.astype(np.float32) / 65535)
    lzw = cv_write(tmp_path / "lzw.tif", data)             # OpenCV writes LZW, which tifffile alone cannot
    with tifffile.TiffFile(lzw) as tif:
        assert tif.pages[0].compression == tifffile.COMPRESSION.LZW
    np.testing.assert_array_equal(read_image(lzw)[0], data.astype(np.float32) / 65535)


def test_tiff_orientation_tag_applied_to_16bit_colour(tmp_path):
    data = rand16(H, W, 3)
    path = tmp_path / "o.tif"
    tifffile.imwrite(path, data, photometric="rgb", extratags=[(274, "H", 1, 8, True)])
    img, info = read_image(path)
    assert info.orientation == 8 and info.orientation_applied and info.size == (H, W)
    np.testing.assert_array_equal(img, np.rot90(data, 1).astype(np.float32) / 65535)


def test_truncated_16bit_tiff_is_refused(tmp_path):
    buf = io.BytesIO()
    tifffile.imwrite(buf, rand16(64, 64, 3), photometric="rgb", compression="zlib")
    path = tmp_path / "cut.tif"
    path.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    with pytest.raises(ImageError, match="truncated") as exc_info:
        read_image(path)
    assert_names(exc_info, path)


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])     # opened by Pillow / by tifffile alone
def test_huge_deep_tiff_refused_from_the_header(tmp_path, monkeypatch, dtype):
    path = tmp_path / "big.tif"
    tifffile.imwrite(path, np.zeros((40, 30, 3), dtype), photometric="rgb")
    assert read_image(path)[0].shape == (40, 30, 3)
    monkeypatch.setattr(sio, "MAX_PIXELS", 40 * 30 - 1)
    monkeypatch.setattr(tifffile.TiffPage, "asarray", lambda *a, **k: pytest.fail("decoded"))
    with pytest.raises(ImageError, match="megapixels"):
        read_image(path)


def test_32bit_integer_tiff_still_refused(tmp_path):
    path = tmp_path / "i32.tif"
    tifffile.imwrite(path, RNG.integers(0, 2 ** 31, (H, W), dtype=np.uint32))
    with pytest.raises(ImageError, match="32-bit"):
        read_image(path)


def test_looks_like_image_knows_tiffs_only_tifffile_reads(tmp_path):
    from solver.io import looks_like_image
    path = tmp_path / "float_rgb"
    tifffile.imwrite(path, RNG.random((H, W, 3)).astype(np.float32), photometric="rgb")
    assert looks_like_image(path)
