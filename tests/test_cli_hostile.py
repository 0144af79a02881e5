"""``relight`` on hostile input (issue 13, item 6): implausible fits warn (``--strict``: exit 3), several
faces are named and ``--face N`` picks one, degenerate landmarks are usage errors, outputs are checked
before the solve, every input file is protected from every output, a closed stdout is quiet, and the
lighting file's small traps (BOM, booleans, an empty ``--light``).

The commands run in this process (the ``cli`` fixture), except the closed-pipe test."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import one_line_error, unwritable_folder

from solver.decompose import find_landmarks, load_image
from solver.io import read_image, write_image
from solver.landmarks import detect_faces


@pytest.fixture(scope="module")
def yale_landmarks(yale_frontal):
    img, _, _ = load_image(yale_frontal)
    return img.shape[:2], find_landmarks(img)


def _landmark_file(path, points):
    path.write_text(json.dumps({"landmarks": np.asarray(points).tolist()}))
    return path


def _stderr_lines(r):
    return r.stderr.strip().splitlines()


@pytest.mark.slow
def test_mirrored_landmarks_warn_and_strict_exits_3(cli, yale_frontal, yale_landmarks, tmp_path):
    (_, W), lm = yale_landmarks
    mirrored = _landmark_file(tmp_path / "mirrored.json", np.c_[W - 1 - lm[:, 0], lm[:, 1]])
    out = tmp_path / "out.png"
    r = cli("run", yale_frontal, "-o", out, "--landmarks", mirrored, "--method", "shbmm")
    assert r.returncode == 0 and out.is_file()
    lines = _stderr_lines(r)
    assert len(lines) == 1 and lines[0].startswith("relight: warning: implausible face fit"), r.stderr
    assert "mirrored" in lines[0] and "--strict" in lines[0]
    strict = tmp_path / "strict.png"
    r = cli("run", yale_frontal, "-o", strict, "--landmarks", mirrored, "--method", "shbmm", "--strict")
    assert r.returncode == 3 and one_line_error(r) and "mirrored" in r.stderr, r.stderr
    assert not strict.exists()
    r = cli("estimate", yale_frontal, "--landmarks", mirrored, "--method", "shbmm", "--json")
    assert r.returncode == 0 and "mirrored" in r.stderr
    assert any("mirrored" in w for w in json.loads(r.stdout)["fit"]["warnings"])


def test_upside_down_photo_with_its_landmarks_warns(cli, yale_frontal, yale_landmarks, tmp_path):
    (H, W), lm = yale_landmarks
    img, _ = read_image(yale_frontal)
    photo = tmp_path / "upside_down.png"
    write_image(photo, img[::-1, ::-1])
    turned = _landmark_file(tmp_path / "turned.json", np.c_[W - 1 - lm[:, 0], H - 1 - lm[:, 1]])
    r = cli("run", photo, "-o", tmp_path / "out.png", "--landmarks", turned, "--method", "shbmm")
    assert r.returncode == 0 and len(_stderr_lines(r)) == 1 and "upside down" in r.stderr, r.stderr
    r = cli("delight", photo, "-o", tmp_path / "delit.png", "--landmarks", turned, "--method", "shbmm", "--strict")
    assert r.returncode == 3 and one_line_error(r) and "upside down" in r.stderr


@pytest.mark.slow
def test_ordinary_photo_does_not_warn(cli, yale_frontal, tmp_path):
    r = cli("run", yale_frontal, "-o", tmp_path / "out.png", "--method", "shbmm", "--strict")
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_degenerate_landmarks_are_usage_errors(cli, yale_frontal, yale_landmarks, tmp_path):
    lm = yale_landmarks[1].copy()
    collinear = _landmark_file(tmp_path / "collinear.json", np.c_[np.linspace(10, 150, 68), np.linspace(20, 90, 68)])
    lm[45] = lm[36]
    same_corners = _landmark_file(tmp_path / "corners.json", lm)
    for path in (collinear, same_corners):
        for command in (("run", yale_frontal, "-o", tmp_path / "out.png"), ("estimate", yale_frontal)):
            r = cli(*command, "--landmarks", path, "--method", "shbmm")
            assert r.returncode == 2 and one_line_error(r) and "degenerate" in r.stderr, (path.name, r.stderr)
    assert not (tmp_path / "out.png").exists()


@pytest.mark.slow
def test_several_faces_named_and_picked(cli, data_dir, tmp_path):
    photo = data_dir / "landmarks" / "breakingbad.jpg"
    img, _, _ = load_image(photo)
    faces = detect_faces(img)
    assert len(faces) == 2
    for index in (0, 1):
        args = ("estimate", photo, "--json", "--method", "shbmm") + (("--face", "1") if index else ())
        r = cli(*args)
        assert r.returncode == 0, r.stderr
        lines = _stderr_lines(r)
        assert len(lines) == 1 and lines[0].startswith("relight: note: 2 faces found"), r.stderr
        assert f"solving face {index}" in lines[0] and "--face N" in lines[0]
        left, top, right, bottom = faces[index].box
        centre = np.asarray(json.loads(r.stdout)["landmarks"]).mean(0)
        assert left < centre[0] < right and top < centre[1] < bottom
    for bad in ("2", "99"):
        r = cli("run", photo, "-o", tmp_path / "out.png", "--face", bad)
        assert r.returncode == 2 and one_line_error(r) and "out of range: 2 faces found" in r.stderr, r.stderr
    r = cli("run", photo, "-o", tmp_path / "out.png", "--face", "-7")
    assert r.returncode == 2 and one_line_error(r) and "--face" in r.stderr
    lm = _landmark_file(tmp_path / "lm.json", faces[1].landmarks)
    r = cli("run", photo, "-o", tmp_path / "out.png", "--face", "1", "--landmarks", lm)
    assert r.returncode == 2 and one_line_error(r) and "--landmarks" in r.stderr
    assert not (tmp_path / "out.png").exists()


@pytest.fixture
def blank(tmp_path):
    """A photo without a face: a command that solves it fails with exit 3 -- unless it stops earlier."""
    path = tmp_path / "blank.png"
    write_image(path, np.full((64, 64, 3), 0.5, np.float32))
    return path


def test_output_checked_before_the_solve(cli, blank, tmp_path):
    r = cli("run", blank, "-o", "/proc/relight-out.png")             # not writable, even by root
    assert r.returncode == 1 and one_line_error(r) and "cannot write into" in r.stderr, r.stderr
    r = cli("run", blank, "-o", tmp_path / "out.foo")
    assert r.returncode == 2 and one_line_error(r) and "unknown image type" in r.stderr
    (tmp_path / "file").write_text("x")
    r = cli("run", blank, "-o", tmp_path / "out.png", "--save-maps", tmp_path / "file" / "maps")
    assert r.returncode == 2 and one_line_error(r) and "not a folder" in r.stderr, r.stderr
    r = cli("run", tmp_path, "-o", "/proc/relight-dir")                 # a folder IN
    assert r.returncode == 1 and one_line_error(r) and "cannot write into" in r.stderr, r.stderr


def test_read_only_folder_checked_before_the_solve(cli, blank):
    """A folder that exists but refuses new files (root included): exit 1 before the solve, naming why."""
    folder, reason = unwritable_folder()
    before = sorted(os.listdir(folder))
    r = cli("run", blank, "-o", folder / "relight-out.png")
    assert r.returncode == 1 and one_line_error(r) and "cannot write into" in r.stderr, r.stderr
    assert reason in r.stderr, r.stderr
    assert sorted(os.listdir(folder)) == before


def test_full_disk_on_stdout_is_one_line():
    """stdout on a full disk (``/dev/full``, ENOSPC for root too): exit 1 and one line, no traceback."""
    for args in (["presets", "--json"], ["presets"]):
        with open("/dev/full", "w") as full:
            p = subprocess.run([sys.executable, "-m", "relight_app.cli", *args], stdout=full,
                               stderr=subprocess.PIPE, text=True, check=False)
        assert p.returncode == 1 and one_line_error(p) and "No space left on device" in p.stderr, (args, p.stderr)


def test_lighting_and_landmark_files_are_inputs(cli, yale_frontal, yale_landmarks, tmp_path):
    maps = tmp_path / "maps"
    maps.mkdir()
    lm = _landmark_file(maps / "landmarks.json", yale_landmarks[1])
    light = maps / "lighting.json"
    light.write_text(json.dumps({"coefficients": [1.0] + [0.0] * 8}))
    before = {p: p.read_bytes() for p in (lm, light)}
    for extra in (("--landmarks", lm), ("--light", light)):
        r = cli("run", yale_frontal, "-o", tmp_path / "out.png", *extra, "--save-maps", maps, "--overwrite")
        assert r.returncode == 2 and one_line_error(r) and "refusing to overwrite an input" in r.stderr, r.stderr
    assert {p: p.read_bytes() for p in before} == before
    assert not (tmp_path / "out.png").exists()


def test_lighting_file_traps(cli, blank, yale_frontal, tmp_path):
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf" + json.dumps({"coefficients": [1.0] + [0.0] * 8}).encode())
    r = cli("run", blank, "-o", tmp_path / "out.png", "--light", bom)
    assert r.returncode == 3, r.stderr                         # the file was read: the photo has no face
    mixed = tmp_path / "mixed.json"
    mixed.write_text('{"coefficients": [true, 1, 0, 0, 0, 0, 0, 0, 0]}')
    r = cli("run", blank, "-o", tmp_path / "out.png", "--light", mixed)
    assert r.returncode == 2 and one_line_error(r) and "true/false" in r.stderr
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"landmarks": [[True, 1]] + [[1, 2]] * 67}))
    r = cli("run", blank, "-o", tmp_path / "out.png", "--landmarks", lm)
    assert r.returncode == 2 and one_line_error(r) and "true/false" in r.stderr
    r = cli("run", blank, "-o", tmp_path / "out.png", "--light", "")
    assert r.returncode == 2 and one_line_error(r) and "empty" in r.stderr
    for text in ("[NaN, 0, 0, 0, 0, 0, 0, 0, 0]", "[Infinity, 0, 0, 0, 0, 0, 0, 0, 0]"):
        f = tmp_path / "bad.json"
        f.write_text('{"coefficients": %s}' % text)
        r = cli("run", blank, "-o", tmp_path / "out.png", "--light", f)
        assert r.returncode == 2 and "finite" in r.stderr and "shape" not in r.stderr
    # estimate --json writes booleans (fit.converged) beside the coefficients: still a lighting file
    est = tmp_path / "est.json"
    r = cli("estimate", yale_frontal, "--json", "--method", "shbmm")
    est.write_text(r.stdout)
    r = cli("run", blank, "-o", tmp_path / "out.png", "--light", est)
    assert r.returncode == 3, r.stderr


def test_closed_stdout_is_quiet():
    """``relight presets --json | head -0``: the reader is gone; no broken-pipe message."""
    for args in (["presets", "--json"], ["presets"]):
        read_end, write_end = os.pipe()
        os.close(read_end)
        try:
            p = subprocess.run([sys.executable, "-m", "relight_app.cli", *args], stdout=write_end,
                               stderr=subprocess.PIPE, text=True, check=False)
        finally:
            os.close(write_end)
        assert p.returncode == 141 and p.stderr == "", (args, p.stderr)
