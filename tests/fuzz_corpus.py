"""Generators of the hostile inputs of ``tests/test_fuzz.py`` (written into a temporary folder at test
time; nothing here is a committed binary). Each returns the path(s) it wrote."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
from PIL import Image


def _u8(img: np.ndarray) -> np.ndarray:
    return np.rint(np.clip(img, 0, 1) * 255).astype(np.uint8)


def image_files(folder: Path, gray: np.ndarray, rgb: np.ndarray) -> dict[str, Path]:
    """Hostile and odd image files made from a gray face crop and an RGB portrait (float in [0, 1])."""
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    g8, c8 = _u8(gray), _u8(rgb)

    def save(name, im, **kw):
        p = folder / name
        im.save(p, **kw)
        out[name] = p
        return p

    good_jpg = save("good.jpg", Image.fromarray(c8), quality=90)
    good_png = save("good.png", Image.fromarray(g8))
    data = good_jpg.read_bytes()
    (folder / "truncated.jpg").write_bytes(data[: len(data) // 2])
    out["truncated.jpg"] = folder / "truncated.jpg"
    png = bytearray(good_png.read_bytes())
    idat = png.find(b"IDAT") + 4
    png[idat:idat + 16] = bytes(range(0xF0, 0x100))      # the compressed stream's start scrambled
    (folder / "corrupt.png").write_bytes(bytes(png))
    out["corrupt.png"] = folder / "corrupt.png"
    (folder / "truncated.png").write_bytes(good_png.read_bytes()[:200])
    out["truncated.png"] = folder / "truncated.png"
    (folder / "zero.png").write_bytes(b"")
    out["zero.png"] = folder / "zero.png"
    (folder / "text.jpg").write_text("this is not a JPEG\n")
    out["text.jpg"] = folder / "text.jpg"
    (folder / "png_named.jpg").write_bytes(good_png.read_bytes())   # a PNG under a .jpg name: read by content
    out["png_named.jpg"] = folder / "png_named.jpg"
    save("one_bit.png", Image.fromarray(g8).convert("1"))
    save("palette.png", Image.fromarray(g8).convert("P"))
    save("cmyk.jpg", Image.fromarray(np.dstack([g8] * 3)).convert("CMYK"), quality=92)
    save("gray_alpha.png", Image.fromarray(np.dstack([g8, np.full_like(g8, 200)]), "LA"))
    p = folder / "gray16.png"
    import cv2
    cv2.imwrite(str(p), np.rint(gray * 65535).astype(np.uint16))
    out["gray16.png"] = p
    p = folder / "float32.tif"
    tifffile.imwrite(p, gray.astype(np.float32))
    out["float32.tif"] = p
    p = folder / "float_nan.tif"
    f = gray.astype(np.float32).copy()
    f[10:20, 10:20] = np.nan
    tifffile.imwrite(p, f)
    out["float_nan.tif"] = p
    save("tiny.png", Image.fromarray(np.full((1, 1), 128, np.uint8)))
    # a PNG whose header claims 100000 x 100000 pixels (a decompression bomb's header; 10 gigapixels)
    sig = b"\x89PNG\r\n\x1a\n"
    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    idat_data = zlib.compress(b"\x00" * 64)
    chunk += struct.pack(">I", len(idat_data)) + b"IDAT" + idat_data + struct.pack(">I", zlib.crc32(b"IDAT" + idat_data))
    chunk += struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    (folder / "huge_header.png").write_bytes(sig + chunk)
    out["huge_header.png"] = folder / "huge_header.png"
    # the portrait upside down (turned 180 degrees) and flipped top to bottom, as photos
    save("upside_down.png", Image.fromarray(np.ascontiguousarray(c8[::-1, ::-1])))
    save("flipped.png", Image.fromarray(np.ascontiguousarray(c8[::-1])))
    save("mirrored.png", Image.fromarray(np.ascontiguousarray(c8[:, ::-1])))
    return out


LIGHTING_TEXTS = {
    "light_bom.json": b"\xef\xbb\xbf" + json.dumps({"coefficients": [1.0] + [0.0] * 8}).encode(),
    "light_nan.json": b'{"coefficients": [NaN, 0, 0, 0, 0, 0, 0, 0, 0]}',
    "light_inf.json": b'{"coefficients": [[Infinity, 1, 1]' + b", [0, 0, 0]" * 8 + b"]}",
    "light_strings.json": json.dumps({"coefficients": ["1"] * 9}).encode(),
    "light_bools.json": json.dumps({"coefficients": [True, 1, 0, 0, 0, 0, 0, 0, 0]}).encode(),
    "light_shape.json": json.dumps({"coefficients": [[1, 2]] * 9}).encode(),
    "light_short.json": json.dumps({"coefficients": [1] * 8}).encode(),
    "light_ragged.json": json.dumps({"coefficients": [[1, 1, 1]] * 8 + [[1]]}).encode(),
    "light_1e300.json": json.dumps({"coefficients": [1e300] + [0] * 8}).encode(),
    "light_object.json": json.dumps({"coefficients": {"h1": 1}}).encode(),
    "light_no_key.json": json.dumps({"lighting": [1] * 9}).encode(),
    "light_broken.json": b'{"coefficients": [1, 2',
    "light_latin1.json": '{"coefficients": [1,0,0,0,0,0,0,0,0], "note": "caf\xe9"}'.encode("latin-1"),
}


def lighting_files(folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, payload in LIGHTING_TEXTS.items():
        (folder / name).write_bytes(payload)
        out[name] = folder / name
    return out


def landmark_files(folder: Path, landmarks: np.ndarray, shape) -> dict[str, Path]:
    """Landmark files from a face's 68 detected landmarks in a photo of ``shape`` (H, W)."""
    folder.mkdir(parents=True, exist_ok=True)
    H, W = shape[:2]
    lm = np.asarray(landmarks, dtype=np.float64)
    sets = {
        "lm_collinear.json": np.c_[np.linspace(10, 150, 68), np.linspace(20, 90, 68)],
        "lm_one_point.json": np.tile(lm[30], (68, 1)),
        "lm_20x.json": lm * 20.0,
        "lm_flipped.json": np.c_[lm[:, 0], H - 1 - lm[:, 1]],
        "lm_mirrored.json": np.c_[W - 1 - lm[:, 0], lm[:, 1]],
        "lm_67.json": lm[:67],
        "lm_3d.json": np.c_[lm, np.zeros(68)],
    }
    out = {}
    for name, pts in sets.items():
        (folder / name).write_text(json.dumps({"landmarks": pts.tolist()}))
        out[name] = folder / name
    (folder / "lm_strings.json").write_text(json.dumps({"landmarks": [["1", "2"]] * 68}))
    (folder / "lm_bools.json").write_text(json.dumps({"landmarks": [[True, 2]] + lm[1:].tolist()}))
    (folder / "lm_nan.json").write_text('{"landmarks": [[NaN, 1]' + ", [1, 1]" * 67 + "]}")
    (folder / "lm_bad.pts").write_text("version: 1\nn_points: 68\n{\n1 2\n}\n")
    for name in ("lm_strings.json", "lm_bools.json", "lm_nan.json", "lm_bad.pts"):
        out[name] = folder / name
    return out


def project_files(folder: Path, photo: Path, landmarks: np.ndarray) -> dict[str, Path]:
    """Bad ``.relight.json`` project files naming ``photo``."""
    folder.mkdir(parents=True, exist_ok=True)
    base = {"format": "relight-project", "version": 1, "image": str(photo), "image_relative": None,
            "landmarks": np.asarray(landmarks).tolist(), "face": 0, "lighting": {}, "view": "relit", "split": 0.5}
    cases = {
        "not_json.relight.json": "{ not json",
        "array.relight.json": [1, 2, 3],
        "no_format.relight.json": {k: v for k, v in base.items() if k != "format"},
        "version2.relight.json": {**base, "version": 2},
        "missing_photo.relight.json": {**base, "image": str(folder / "nowhere.png")},
        "landmarks_nan.relight.json": '{"format": "relight-project", "version": 1, "image": "%s", '
                                      '"landmarks": [[NaN, 1]]}' % photo,
        "face_minus_7.relight.json": {**base, "face": -7},
        "face_99.relight.json": {**base, "landmarks": None, "face": 99},
        "face_bool.relight.json": {**base, "face": True},
        "split_2.relight.json": {**base, "split": 2},
        "view_bad.relight.json": {**base, "view": "xray"},
        "lighting_str.relight.json": {**base, "lighting": {"coefficients": "abc"}},
        "mode_bad.relight.json": {**base, "relight_mode": "magic"},
    }
    out = {}
    for name, content in cases.items():
        p = folder / name
        p.write_text(content if isinstance(content, str) else json.dumps(content))
        out[name] = p
    return out
