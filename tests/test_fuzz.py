"""A fuzz corpus of hostile inputs (issue 13): files generated into a temporary folder at test time
(``tests/fuzz_corpus.py``; no committed binaries) -- truncated, corrupt, empty and mislabelled images,
odd modes (1-bit, palette, CMYK, gray + alpha, 16-bit, float TIFF with and without NaN), a 1 x 1 photo,
a decompression bomb's header, photos upside down / flipped / mirrored, bad lighting files (BOM, NaN,
infinity, strings, booleans, wrong shapes, 1e300, not UTF-8), bad landmark files (collinear, one point,
20x, flipped, mirrored, wrong counts, strings, booleans, NaN), unwritable and missing output folders,
outputs that are inputs, and bad project files for ``relight-app``.

Every case asserts its exit code; its stderr: nothing for a clean success, else exactly one line (the
error, or the warning / note) and never a traceback; that every input file is byte-identical after; that
a failing command wrote nothing and a succeeding one wrote only whole files without NaN.

Run time is kept modest: the commands run in this process (the ``cli`` fixture, the model loaded once),
the gray 168 x 192 Yale crop is solved by SHBMM with its landmarks given (no detection), and the cases
that would solve an implausible face use ``--strict``, which stops before the solve.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")       # the relight-app cases (qapp), run alone too

import fuzz_corpus
import numpy as np
import pytest
from helpers import unwritable_folder

from solver.io import read_image

FAST = ("--method", "shbmm")


@dataclass(frozen=True)
class Corpus:
    root: Path
    img: dict
    light: dict
    lm: dict
    good_lm: Path           # the Yale crop's own landmarks


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, yale_frontal) -> Corpus:
    from relight_app.demo import sample_portrait
    from solver.decompose import find_landmarks

    root = tmp_path_factory.mktemp("fuzz")
    gray, _ = read_image(yale_frontal)
    lm = find_landmarks(gray)
    good_lm = root / "maps" / "landmarks.json"        # where --save-maps root/maps would write its own
    good_lm.parent.mkdir()
    good_lm.write_text(json.dumps({"landmarks": lm.tolist()}))
    return Corpus(root, fuzz_corpus.image_files(root / "img", gray, sample_portrait()),
                  fuzz_corpus.lighting_files(root / "light"), fuzz_corpus.landmark_files(root / "lm", lm, gray.shape),
                  good_lm)


def _snapshot(root: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@dataclass(frozen=True)
class Case:
    id: str
    argv: object            # (corpus, out folder) -> argv list
    code: int
    message: str | None     # a substring of the one stderr line; None: stderr must be empty
    kind: str = "error"     # the line's kind: error, warning or note


def _img(name, *extra, landmarks=True):
    def argv(c, o):
        lm = ("--landmarks", c.good_lm) if landmarks else ()
        return ["run", c.img[name], "-o", o / "out.png", *FAST, *lm, *extra]
    return argv


def _light(name):
    return lambda c, o: ["run", c.img["good.png"], "-o", o / "out.png", *FAST, "--landmarks", c.good_lm,
                         "--light", c.light[name]]


def _lm(name, *extra):
    return lambda c, o: ["run", c.img["good.png"], "-o", o / "out.png", *FAST, "--landmarks", c.lm[name], *extra]


CASES = [
    # unreadable images: exit 4
    Case("truncated_jpeg", _img("truncated.jpg"), 4, "corrupt or truncated"),
    Case("corrupt_png", _img("corrupt.png"), 4, "corrupt or truncated"),
    Case("truncated_png", _img("truncated.png"), 4, "corrupt or truncated"),
    Case("zero_bytes", _img("zero.png"), 4, "empty"),
    Case("text_named_jpg", _img("text.jpg"), 4, "not an image"),
    Case("float_tiff_nan", _img("float_nan.tif"), 4, "NaN"),
    Case("huge_header", _img("huge_header.png"), 4, "megapixels"),
    Case("tiny_1x1", _img("tiny.png", landmarks=False), 3, "no face found"),
    # odd but valid images: relit, nothing said
    Case("png_named_jpg", _img("png_named.jpg"), 0, None),
    Case("palette", _img("palette.png"), 0, None),
    Case("cmyk_jpeg", _img("cmyk.jpg"), 0, None),
    Case("gray_alpha", _img("gray_alpha.png"), 0, None),
    Case("gray_16_bit", _img("gray16.png"), 0, None),
    Case("float32_tiff", _img("float32.tif"), 0, None),
    Case("one_bit", _img("one_bit.png"), 1, "too few usable face pixels"),
    # faces the wrong way round, as photos
    Case("photo_upside_down", _img("upside_down.png", "--strict", landmarks=False), 3, "upside down"),
    Case("photo_flipped", _img("flipped.png", "--strict", landmarks=False), 3, "upside down"),
    Case("photo_mirrored", _img("mirrored.png", "--strict", landmarks=False), 0, "2 faces found", "note"),
    Case("face_out_of_range", _img("mirrored.png", "--face", "5", landmarks=False), 2, "out of range"),
    # lighting files
    Case("light_bom", _light("light_bom.json"), 0, None),
    Case("light_nan", _light("light_nan.json"), 2, "finite"),
    Case("light_inf", _light("light_inf.json"), 2, "finite"),
    Case("light_strings", _light("light_strings.json"), 2, "numbers"),
    Case("light_booleans", _light("light_bools.json"), 2, "true/false"),
    Case("light_shape", _light("light_shape.json"), 2, "shape"),
    Case("light_short", _light("light_short.json"), 2, "shape"),
    Case("light_ragged", _light("light_ragged.json"), 2, "shape"),
    Case("light_1e300", _light("light_1e300.json"), 2, "at most 1e+06"),
    Case("light_object", _light("light_object.json"), 2, "numbers"),
    Case("light_no_key", _light("light_no_key.json"), 2, "no \"coefficients\""),
    Case("light_broken_json", _light("light_broken.json"), 2, "not valid JSON"),
    Case("light_not_utf8", _light("light_latin1.json"), 2, "cannot read the lighting file"),
    Case("light_empty_name", lambda c, o: ["run", c.img["good.png"], "-o", o / "out.png", "--light", ""], 2, "empty"),
    # landmark files
    Case("lm_collinear", _lm("lm_collinear.json"), 2, "degenerate"),
    Case("lm_one_point", _lm("lm_one_point.json"), 2, "degenerate"),
    Case("lm_20x", _lm("lm_20x.json"), 0, "lie outside", "warning"),
    Case("lm_20x_strict", _lm("lm_20x.json", "--strict"), 3, "lie outside"),
    Case("lm_flipped", _lm("lm_flipped.json"), 0, "mirrored", "warning"),
    Case("lm_mirrored_strict", _lm("lm_mirrored.json", "--strict"), 3, "mirrored"),
    Case("lm_67", _lm("lm_67.json"), 2, "(67, 2)"),
    Case("lm_3d", _lm("lm_3d.json"), 2, "(68, 3)"),
    Case("lm_strings", _lm("lm_strings.json"), 2, "numbers"),
    Case("lm_booleans", _lm("lm_bools.json"), 2, "true/false"),
    Case("lm_nan", _lm("lm_nan.json"), 2, "finite"),
    Case("lm_bad_pts", _lm("lm_bad.pts"), 2, "found 1"),
    # outputs
    Case("out_unwritable_folder", lambda c, o: ["run", c.img["good.png"], "-o", "/proc/relight-fuzz.png", *FAST], 1,
         "cannot write into"),
    Case("out_missing_folder", lambda c, o: ["run", c.img["good.png"], "-o", o / "no" / "such" / "out.png"], 2,
         "does not exist"),
    Case("out_bad_suffix", lambda c, o: ["run", c.img["good.png"], "-o", o / "out.foo"], 2, "unknown image type"),
    Case("out_is_input", lambda c, o: ["run", c.img["good.png"], "-o", c.img["good.png"], "--overwrite"], 2,
         "refusing to overwrite an input"),
    Case("out_maps_over_landmarks", lambda c, o: ["run", c.img["good.png"], "-o", o / "out.png", "--landmarks",
                                                  c.good_lm, "--save-maps", c.good_lm.parent, "--overwrite"], 2,
         "refusing to overwrite an input"),
    Case("delight_is_input", lambda c, o: ["delight", c.img["good.png"], "-o", c.img["good.png"], "--overwrite"], 2,
         "refusing to overwrite an input"),
]


def _check_outputs(out: Path, code: int) -> None:
    files = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    if code != 0:
        assert files == [], files                     # a failing command writes nothing
        return
    assert files, "a successful command wrote nothing"
    for p in files:
        assert not p.name.startswith("."), p          # no temporary left behind
        if p.suffix == ".json":
            bad = []
            json.loads(p.read_text(), parse_constant=bad.append)
            assert bad == [], f"{p} holds {bad}"
        elif p.suffix in (".png", ".tif", ".jpg"):
            a, _ = read_image(p)
            assert np.all(np.isfinite(a)), p


def _check_stderr(r, case: Case) -> None:
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    if case.message is None:
        assert lines == [], r.stderr
        return
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"relight: {case.kind}:"), lines[0]
    assert case.message in lines[0], lines[0]


#: The cases that solve (exit 0) or detect faces in a whole photo: not in `make test-fast`.
SLOW_CASES = {c.id for c in CASES if c.code == 0 or c.id.startswith("photo_")}


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=[pytest.mark.slow] * (c.id in SLOW_CASES))
                                  for c in CASES])
def test_fuzz_cli(cli, corpus, case, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    before = _snapshot(corpus.root)
    r = cli(*case.argv(corpus, out))
    assert r.returncode == case.code, (r.returncode, r.stderr)
    _check_stderr(r, case)
    assert _snapshot(corpus.root) == before            # no input changed
    _check_outputs(out, case.code)


def test_fuzz_read_only_output_folder(cli, corpus):
    folder, reason = unwritable_folder()           # refuses new files, root included
    before = sorted(os.listdir(folder))
    r = cli("run", corpus.img["good.png"], "-o", folder / "relight-fuzz-out.png", *FAST)
    assert r.returncode == 1 and "cannot write into" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert reason in r.stderr, r.stderr
    assert sorted(os.listdir(folder)) == before


PROJECT_CASES = {
    "not_json.relight.json": (2, "invalid JSON"),
    "array.relight.json": (2, "not a relight project"),
    "no_format.relight.json": (2, "not a relight project"),
    "version2.relight.json": (2, "version"),
    "missing_photo.relight.json": (4, "nowhere.png"),
    "landmarks_nan.relight.json": (2, "landmarks"),
    "face_minus_7.relight.json": (2, '"face"'),
    "face_99.relight.json": (2, "face 99 is out of range"),
    "face_bool.relight.json": (2, '"face"'),
    "split_2.relight.json": (2, '"split"'),
    "view_bad.relight.json": (2, "unknown view"),
    "lighting_str.relight.json": (2, '"lighting"'),
    "mode_bad.relight.json": (2, "relight mode"),
}


def test_fuzz_project_files(qapp, corpus, tmp_path, capsys):
    """``relight-app PROJECT --screenshot OUT`` on bad project files: one line, its exit code, nothing written."""
    from relight_app import gui

    folder = corpus.root / "projects"
    projects = fuzz_corpus.project_files(folder, corpus.img["good.png"],
                                         json.loads(corpus.good_lm.read_text())["landmarks"])
    before = _snapshot(corpus.root)
    for name, (code, message) in PROJECT_CASES.items():
        shot = tmp_path / f"{name}.png"
        capsys.readouterr()
        got = gui.main([str(projects[name]), "--screenshot", str(shot), *FAST])
        err = capsys.readouterr().err.strip()
        assert got == code, (name, got, err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err and message in err, (name, err)
        assert not shot.exists()
    assert _snapshot(corpus.root) == before


@pytest.mark.slow
def test_fuzz_library_lighting(corpus, shipped_model):
    """``solver.relight`` with hostile lighting arrays: one-line LightingError (was a bare ValueError for
    strings), and the decomposition is left as it was."""
    import solver
    from solver.errors import LightingError

    lm = np.asarray(json.loads(corpus.good_lm.read_text())["landmarks"])
    d = solver.decompose(corpus.img["good.png"], model=shipped_model, method="shbmm", landmarks=lm)
    image = d.image.copy()
    for bad in (np.array([["a"] * 3] * 9), [["1"] * 3] * 9, np.ones((9, 3), bool), np.full((9, 3), np.nan),
                np.full(9, np.inf), np.full((9, 2), 0.5), [[1e300] * 3] * 9, "front", None):
        with pytest.raises(LightingError) as info:
            solver.relight(d, bad)
        assert "\n" not in str(info.value) and "lighting" in str(info.value)
    np.testing.assert_array_equal(d.image, image)
    out = solver.relight(d, np.r_[1.0, [0.0] * 8])                   # a valid lighting still relights
    assert np.all(np.isfinite(out))
