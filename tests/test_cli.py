"""The `relight` command line: model build/info, the demo job, exit codes and one-line errors."""


import numpy as np

from helpers import one_line_error, run_cli

from solver.model.face_model import load_model, shipped_model_path


relight = run_cli


def test_version_and_usage():
    r = relight("--version")
    assert r.returncode == 0 and r.stdout.startswith("relight ")
    assert relight().returncode == 2
    assert relight("frobnicate").returncode == 2


def test_model_info_describes_shipped_model():
    r = relight("model", "info")
    assert r.returncode == 0
    assert "28 subjects" in r.stdout and "shb" in r.stdout and "loso_normal_error_deg" in r.stdout
    j = relight("model", "info", "--json")
    assert j.returncode == 0 and '"format_version": 1' in j.stdout


def test_model_info_bad_file(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_text("nope")
    r = relight("model", "info", bad)
    assert r.returncode == 5 and one_line_error(r)
    r = relight("model", "info", tmp_path / "missing.npz")
    assert r.returncode == 5 and one_line_error(r) and "not found" in r.stderr


def test_model_build_small_and_refusals(data_dir, tmp_path):
    shipped = shipped_model_path()
    before = shipped.stat().st_mtime_ns
    r = relight("model", "build", "--data", data_dir / "CroppedYale", "--subjects", "yaleB11", "yaleB15",
                "--no-loso", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "face_model.npz"            # the default output is in the working folder
    assert load_model(out).subjects == ["yaleB11", "yaleB15"]
    assert shipped.stat().st_mtime_ns == before   # the shipped model is never touched
    again = relight("model", "build", "--data", data_dir / "CroppedYale", cwd=tmp_path)
    assert again.returncode == 2 and one_line_error(again) and "--overwrite" in again.stderr
    r = relight("model", "build", "--data", tmp_path / "nowhere", "-o", tmp_path / "m.npz")
    assert r.returncode == 5 and one_line_error(r) and "not found" in r.stderr
    r = relight("model", "build", "-o", tmp_path / "m.txt")
    assert r.returncode == 2 and one_line_error(r)


def test_demo_writes_results(tmp_path):
    r = relight("demo", "-o", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    assert "wrote results to" in r.stdout
    for name in ("astronaut.png", "landmarks_overlay.png", "landmarks.json", "model_mean_albedo.png",
                 "model_mean_normals.png", "model_mean_depth.png"):
        assert (tmp_path / "demo" / name).is_file(), name
    import json
    lm = np.array(json.loads((tmp_path / "demo" / "landmarks.json").read_text())["landmarks"])
    assert lm.shape == (68, 2)
    # the astronaut's face is in the upper middle of the 512 x 512 picture
    assert 150 < lm[:, 0].mean() < 300 and 50 < lm[:, 1].mean() < 250
    r = relight("demo", "-o", tmp_path / "demo")          # refuses to overwrite without --overwrite
    assert r.returncode != 0 and one_line_error(r)
