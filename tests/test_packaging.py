"""A wheel built from the repository installs into a fresh venv and finds its data files there."""

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


@pytest.fixture(scope="module")
def wheel(project_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out),
                    str(project_root)], check=True, capture_output=True, text=True)
    wheels = list(out.glob("relight-*.whl"))
    assert len(wheels) == 1
    return wheels[0]


def test_wheel_contains_packages_model_and_shaders(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "solver/sh.py" in names and "relight_app/cli.py" in names
    assert "solver/resources/face_model.npz" in names
    assert "relight_app/shaders/__init__.py" in names and "relight_app/shaders/raster.vert" in names
    assert "relight_app/render/raster_gl.py" in names
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    assert "relight = relight_app.cli:main" in text and "relight-app = relight_app.gui:main" in text


def test_wheel_in_fresh_venv_runs_cli(wheel, project_root, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True, text=True)
    # Dependencies come from the test environment's site-packages (appended after the fresh venv's own,
    # so relight itself is the wheel's copy, not the editable checkout: its finder .pth is not processed).
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run = lambda *a: subprocess.run([str(venv / "bin" / "relight"), *a], cwd=tmp_path, env=env,
                                    capture_output=True, text=True)
    v = run("--version")
    assert v.returncode == 0 and v.stdout.strip().startswith("relight ")
    info = run("model", "info")
    assert info.returncode == 0, info.stderr
    assert "28 subjects" in info.stdout and str(venv) in info.stdout    # the installed copy
    where = subprocess.run([str(py), "-c", "import solver, relight_app.shaders as s; "
                            "print(solver.__file__); print(s.__file__)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, check=True).stdout
    assert str(project_root) not in where and where.count(str(venv)) == 2


def test_every_benchmark_imports(project_root):
    """`make bench` runs each script of benchmarks/: none of them imports a name the package moved."""
    names = sorted(p.stem for p in (project_root / "benchmarks").glob("*.py") if p.stem != "__init__")
    code = "import sys; sys.path.insert(0, '.'); " + "; ".join(f"import benchmarks.{n}" for n in names)
    r = subprocess.run([sys.executable, "-c", code], cwd=project_root, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr.strip().splitlines()[-1:]
