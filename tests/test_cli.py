"""The `relight` command line: model build/info, the demo job, exit codes and one-line errors.

The commands run in this process (the ``cli`` fixture, :func:`relight_app.cli.main`); the end-to-end
test at the end runs ``python -m relight_app.cli`` and the ``relight`` console script as subprocesses.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import one_line_error, run_cli

from solver.model.face_model import FORMAT, FORMAT_VERSION, load_model, shipped_model_path


def test_version_and_usage(cli):
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("relight ")
    r = cli()
    assert r.returncode == 2 and "COMMAND" in r.stderr                  # the usage, on stderr
    r = cli("frobnicate")
    assert r.returncode == 2 and "invalid choice" in r.stderr
    r = cli("model")                                                    # the model actions, exit 0
    assert r.returncode == 0 and "info" in r.stdout and "build" in r.stdout


@pytest.mark.slow
def test_model_info_describes_shipped_model(cli):
    r = cli("model", "info")
    assert r.returncode == 0
    assert "28 subjects" in r.stdout and "shb" in r.stdout and "loso_normal_error_deg" in r.stdout
    assert "176x176 texels" in r.stdout and "53 expressions" in r.stdout       # the UV frame, the ICT shape
    j = cli("model", "info", "--json")
    assert j.returncode == 0
    info = json.loads(j.stdout)
    assert (info["format"], info["format_version"]) == (FORMAT, FORMAT_VERSION) == ("relight-face-model", 2)
    assert info["path"] == str(shipped_model_path()) and len(info["subjects"]) == 28


def test_model_info_bad_file(cli, tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_text("nope")
    r = cli("model", "info", bad)
    assert r.returncode == 5 and one_line_error(r)
    r = cli("model", "info", tmp_path / "missing.npz")
    assert r.returncode == 5 and one_line_error(r) and "not found" in r.stderr
    # a model file of the old format (version 1, the 2D Yale-crop model) is refused, naming the fix
    from solver.model.face_model import write_model_npz

    old = write_model_npz(tmp_path / "v1.npz", {"mask": np.ones((4, 4), bool)},
                          {"format": FORMAT, "format_version": 1})
    r = cli("model", "info", old)
    assert r.returncode == 5 and one_line_error(r) and "version 1" in r.stderr and "model build" in r.stderr


@pytest.mark.slow
def test_model_build_small_and_refusals(cli, data_dir, tmp_path):
    shipped = shipped_model_path()
    before = shipped.stat().st_mtime_ns
    r = cli("model", "build", "--data", data_dir / "CroppedYale", "--subjects", "yaleB11", "yaleB15",
            "--no-loso", "--resolution", "64", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "face_model.npz"            # the default output is in the working folder
    assert load_model(out).subjects == ["yaleB11", "yaleB15"]
    assert shipped.stat().st_mtime_ns == before   # the shipped model is never touched
    again = cli("model", "build", "--data", data_dir / "CroppedYale", cwd=tmp_path)
    assert again.returncode == 2 and one_line_error(again) and "--overwrite" in again.stderr
    r = cli("model", "build", "--data", tmp_path / "nowhere", "-o", tmp_path / "m.npz")
    assert r.returncode == 5 and one_line_error(r) and "not found" in r.stderr
    r = cli("model", "build", "-o", tmp_path / "m.txt")
    assert r.returncode == 2 and one_line_error(r)


@pytest.mark.slow
def test_demo_writes_results(cli, tmp_path):
    r = cli("demo", "-o", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    assert "wrote results to" in r.stdout
    for name in ("astronaut.png", "landmarks_overlay.png", "landmarks.json", "model_mean_albedo.png",
                 "model_mean_normals.png", "model_mean_depth.png"):
        assert (tmp_path / "demo" / name).is_file(), name
    lm = np.array(json.loads((tmp_path / "demo" / "landmarks.json").read_text())["landmarks"])
    assert lm.shape == (68, 2)
    # the astronaut's face is in the upper middle of the 512 x 512 picture
    assert 150 < lm[:, 0].mean() < 300 and 50 < lm[:, 1].mean() < 250
    r = cli("demo", "-o", tmp_path / "demo")          # refuses to overwrite without --overwrite
    assert r.returncode != 0 and one_line_error(r)


def test_demo_landmark_overlay_draws_discs_only():
    from relight_app.demo import draw_landmarks

    rng = np.random.default_rng(0)
    image = rng.uniform(0.0, 0.05, (60, 80, 3)).astype(np.float32)   # darker than any disc pixel
    points = np.array([[10.2, 12.7], [40.0, 30.0], [79.4, 0.0], [-1.0, 59.0]] * 17)   # 68, two at the edge
    before = image.copy()
    out = draw_landmarks(image, points, radius=2)
    assert out.dtype == np.float32 and out.shape == image.shape
    yy, xx = np.mgrid[:60, :80]
    want = np.zeros((60, 80), bool)
    for x, y in np.rint(points):
        want |= (xx - x) ** 2 + (yy - y) ** 2 <= 4                  # discs of radius 2, clipped at the edge
    assert np.array_equal(np.all(out == np.float32([0.1, 1.0, 0.2]), axis=2), want)
    assert np.array_equal(out[~want], image[~want])                   # nothing else changed
    assert np.array_equal(image, before)                              # the input is left as it was


def test_lighting_and_landmark_file_errors_are_usage_errors(cli, yale_frontal, tmp_path):
    cases = {
        "no_key.json": ({"lighting": [1] * 9}, "no \"coefficients\""),
        "short.json": ({"coefficients": [1.0] * 8}, "shape"),
        "nan.json": ('{"coefficients": [1, 2, 3, 4, 5, 6, 7, 8, NaN]}', "finite"),
        "huge.json": ({"coefficients": [1e300] + [0.0] * 8}, "at most 1e+06 in magnitude"),
        "words.json": ({"coefficients": ["a"] * 9}, "numbers"),
        "bools.json": ({"coefficients": [True] * 9}, "numbers"),
        "broken.json": ('{"coefficients": [1, 2', "not valid JSON"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        path.write_text(content if isinstance(content, str) else json.dumps(content))
        r = cli("run", yale_frontal, "-o", tmp_path / "out.png", "--light", path)
        assert r.returncode == 2 and one_line_error(r), (name, r.stderr)
        assert str(path) in r.stderr and message in r.stderr, (name, r.stderr)
    r = cli("run", yale_frontal, "-o", tmp_path / "out.png", "--light", tmp_path / "missing.json")
    assert r.returncode == 2 and one_line_error(r) and "not found" in r.stderr

    lm = np.zeros((68, 2)).tolist()
    cases = {
        "no_key.json": ({"points": lm}, "no \"landmarks\""),
        "few.json": ({"landmarks": lm[:67]}, "68"),
        "nan.json": ('{"landmarks": [[NaN, 1]' + ", [1, 1]" * 67 + "]}", "finite"),
        "words.json": ({"landmarks": [["a", "b"]] * 68}, "numbers"),
        "few.pts": ("version: 1\nn_points: 2\n{\n1 2\n3 4\n}\n", "68"),
        "bad.pts": ("no braces here\n", "not an iBUG .pts file"),
        "missing.pts": (None, "not found"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / "lm" / name
        path.parent.mkdir(exist_ok=True)
        if content is not None:
            path.write_text(content if isinstance(content, str) else json.dumps(content))
        for command in (("run", yale_frontal, "-o", tmp_path / "out.png"), ("estimate", yale_frontal)):
            r = cli(*command, "--landmarks", path)
            assert r.returncode == 2 and one_line_error(r), (name, command[0], r.stderr)
            assert str(path) in r.stderr and message in r.stderr, (name, command[0], r.stderr)
    assert not (tmp_path / "out.png").exists()


def test_debug_raises_instead_of_one_line(cli, tmp_path):
    from relight_app.cli import CLIError
    from solver.errors import ImageError

    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    for src, error, code in ((tmp_path / "missing.png", CLIError, 4), (corrupt, ImageError, 4)):
        r = cli("run", src, "-o", tmp_path / "out.png")
        assert r.returncode == code and one_line_error(r) and src.name in r.stderr
        for argv in (("--debug", "run"), ("run", "--debug")):           # before or after the command
            with pytest.raises(error, match=src.name):
                cli(*argv, src, "-o", tmp_path / "out.png")
    assert not (tmp_path / "out.png").exists()


@pytest.mark.slow
def test_end_to_end_entry_points(tmp_path):
    """``python -m relight_app.cli`` and the installed ``relight`` console script: exit codes, one-line
    errors, and the ``--debug`` traceback as a user sees them (real processes, real stderr)."""
    v = run_cli("--version")
    assert v.returncode == 0 and v.stdout.startswith("relight ")
    assert run_cli("frobnicate").returncode == 2
    missing = tmp_path / "missing.png"
    r = run_cli("run", missing, "-o", tmp_path / "out.png")
    assert r.returncode == 4 and one_line_error(r) and "missing.png" in r.stderr
    r = run_cli("--debug", "run", missing, "-o", tmp_path / "out.png")
    assert r.returncode == 1 and "Traceback (most recent call last)" in r.stderr
    assert "CLIError" in r.stderr and "missing.png" in r.stderr.splitlines()[-1]

    script = Path(sys.executable).parent / "relight"       # what `pip install -e .` (make test) installs
    assert script.is_file(), f"no relight console script beside {sys.executable}"
    import subprocess

    c = subprocess.run([str(script), "--version"], capture_output=True, text=True)
    assert c.returncode == 0 and c.stdout == v.stdout
    c = subprocess.run([str(script), "run", str(missing), "-o", str(tmp_path / "out.png")],
                       capture_output=True, text=True)
    assert c.returncode == 4 and one_line_error(c)
