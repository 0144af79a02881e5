"""Folder batches (:mod:`relight_app.batch`): ``--jobs 1``, ``--jobs 2`` and a two-worker Dask ``LocalCluster``
give the same bytes and the same report; a bad file is reported and the rest done; Ctrl-C leaves only whole
files; and the start-up imports stay lazy (``relight --help`` loads no numpy)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

PHOTOS = ("ffhq_00104.png", "ffhq_00110.png", "ffhq_00290.png")
#: The report of a run on the folder below: name order, the corrupt file between the photos.
NAMES = ["a_" + PHOTOS[0], "b_corrupt.png", "c_" + PHOTOS[1], "d_" + PHOTOS[2]]
RUN = ("--method", "shbmm", "--light", "left", "--no-progress")


@pytest.fixture(scope="module")
def folder(tmp_path_factory, portraits_dir):
    """Three FFHQ portraits at 320 x 320 (small, so the solve is quick) and a truncated PNG, named so the
    corrupt file sits between the photos in name order."""
    import cv2

    from solver.io import read_image, write_image

    fin = tmp_path_factory.mktemp("batch") / "in"
    fin.mkdir()
    for prefix, name in zip("acd", PHOTOS):
        img, _ = read_image(portraits_dir / name)
        write_image(fin / f"{prefix}_{name}", cv2.resize(img, (320, 320), interpolation=cv2.INTER_AREA))
    (fin / "b_corrupt.png").write_bytes((fin / f"a_{PHOTOS[0]}").read_bytes()[:300])
    return fin


@pytest.fixture(scope="module")
def serial(folder):
    """The ``--jobs 1`` run: its result and output bytes by name."""
    from helpers import CliResult
    from relight_app.cli import main

    out = folder.parent / "out_serial"
    with pytest.MonkeyPatch.context() as mp:
        import io
        o, e = io.StringIO(), io.StringIO()
        mp.setattr(sys, "stdout", o)
        mp.setattr(sys, "stderr", e)
        code = main(["run", str(folder), "-o", str(out), *RUN])
    return CliResult(code, o.getvalue(), e.getvalue()), {p.name: p.read_bytes() for p in out.iterdir()}


def _check_report(r, out):
    """What every backend must print: one line per file in name order, the corrupt one on stderr, exit 4."""
    assert r.returncode == 4, r.stderr                       # the first failure (b_corrupt.png) is unreadable
    lines = r.stdout.splitlines()
    assert lines == [f"relit {n} -> {out / n}" for n in NAMES if n != "b_corrupt.png"] + \
        [f"relit 3 of 4 images into {out}/"]
    err = r.stderr.splitlines()
    assert err[0].startswith("b_corrupt.png: ") and "Traceback" not in r.stderr
    assert err[-1] == "relight: error: 1 of 4 images failed (first: b_corrupt.png)"


def test_serial_run_reports_in_order_and_goes_on(serial, folder):
    r, outputs = serial
    _check_report(r, folder.parent / "out_serial")
    assert sorted(outputs) == [n for n in NAMES if n != "b_corrupt.png"]


def test_jobs_2_gives_the_same_bytes_and_report(cli, serial, folder, tmp_path):
    out = tmp_path / "out"
    r = cli("run", folder, "-o", out, *RUN, "--jobs", "2")
    _check_report(r, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == serial[1]


def test_dask_local_cluster_gives_the_same_bytes_and_report(serial, folder, tmp_path):
    """``python -m relight_app.cli run DIR --dask ADDRESS`` (a whole process, as a user runs it: the tasks it
    sends must unpickle on the scheduler and the workers, which cannot import its ``__main__``)."""
    from helpers import run_cli

    distributed = pytest.importorskip("distributed")

    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        r = run_cli("run", folder, "-o", out, *RUN, "--dask", cluster.scheduler_address)
        with distributed.Client(cluster.scheduler_address) as client:   # each worker loaded the model once
            loaded = client.run(lambda: sorted(map(str, __import__("relight_app.batch").batch._models)))
    _check_report(r, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == serial[1]
    assert len(loaded) == 2 and all(v == ["None"] for v in loaded.values())


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_leaves_only_whole_files(cli, serial, folder, tmp_path, monkeypatch, jobs):
    """A KeyboardInterrupt from the progress callback after the first finished file (the real pipeline):
    exit 130 with one line; pending files are cancelled, running ones finish; every file left is whole."""
    from relight_app import batch

    tick = batch._Report.tick
    seen = []

    def interrupt(self, outcome):
        tick(self, outcome)
        seen.append(outcome.job.src.name)
        raise KeyboardInterrupt

    monkeypatch.setattr(batch._Report, "tick", interrupt)
    out = tmp_path / "out"
    r = cli("run", folder, "-o", out, *RUN, "--jobs", jobs)
    assert r.returncode == 130 and r.stderr.strip().splitlines() == ["relight: interrupted"]
    assert len(seen) == 1
    left = {p.name: p.read_bytes() for p in out.iterdir()}          # hidden temporary files included
    assert all(left[name] == serial[1][name] for name in left), sorted(left)
    if jobs == "1":
        assert sorted(left) == ([] if seen[0] == "b_corrupt.png" else [seen[0]])


def test_jobs_must_be_positive(cli, folder, tmp_path):
    r = cli("run", folder, "-o", tmp_path / "out", "--jobs", "0")
    assert r.returncode == 2 and "--jobs must be a positive integer" in r.stderr
    assert not (tmp_path / "out").exists()


def test_folder_jobs_output_names(tmp_path):
    from relight_app.batch import folder_jobs
    from solver.io import write_image

    write_image(tmp_path / "x.png", np.zeros((4, 4), np.float32))
    png = (tmp_path / "x.png").read_bytes()
    (tmp_path / "x.png").unlink()
    for name in ("a.gif", "a.png", "subject01.happy", "b.jpg", ".hidden.png", "notes.txt"):
        (tmp_path / name).write_bytes(png if name.endswith(".happy") else b"x")
    jobs = folder_jobs(tmp_path, tmp_path / "o", tmp_path / "m")
    assert [(j.src.name, j.out.name, j.maps.name) for j in jobs] == [
        ("a.gif", "a.png", "a.gif"), ("a.png", "a.png.png", "a.png"), ("b.jpg", "b.jpg", "b"),
        ("subject01.happy", "subject01.happy.png", "subject01")]


def test_start_up_commands_import_no_numpy():
    """``relight --help``, ``--version`` and ``run --help`` answer without numpy, scipy, OpenCV or dlib; the
    lazy ``solver`` package still gives its names (``from solver import decompose`` is the function)."""
    code = ("import sys, contextlib, io\n"
            "from relight_app.cli import main\n"
            "for argv in (['--help'], ['--version'], ['run', '--help'], ['delight', '--help']):\n"
            "    with contextlib.redirect_stdout(io.StringIO()):\n"
            "        assert main(argv) == 0\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'cv2', 'dlib', 'PIL', 'moderngl', 'distributed', 'tqdm')\n"
            "               if m in sys.modules)\n"
            "assert not heavy, heavy\n"
            "import solver.decompose, solver\n"
            "from solver import decompose, NoFaceError, sh_basis\n"
            "assert callable(decompose) and decompose is solver.decompose and decompose.__name__ == 'decompose'\n"
            "assert set(solver.__all__) <= set(dir(solver))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_presets_list_without_numpy():
    """``relight presets`` (and ``--json``) list the presets without loading numpy or anything heavier."""
    code = ("import sys, contextlib, io\n"
            "from relight_app.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as f:\n"
            "    assert main(['presets', '--json']) == 0\n"
            "    assert main(['presets']) == 0\n"
            "assert 'rembrandt-left' in f.getvalue()\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'cv2', 'dlib', 'PIL', 'moderngl') if m in sys.modules)\n"
            "assert not heavy, heavy\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_progress_bar_on_request_keeps_the_report(cli, serial, folder, tmp_path):
    """``--progress`` draws tqdm's bar on stderr even when it is not a terminal; the per-file lines stay."""
    out = tmp_path / "out"
    r = cli("run", folder, "-o", out, *RUN[:-1], "--progress")
    assert r.returncode == 4
    assert r.stdout.splitlines() == [line.replace(str(folder.parent / "out_serial"), str(out))
                                     for line in serial[0].stdout.splitlines()]
    assert "4/4" in r.stderr and "photo" in r.stderr and "b_corrupt.png: " in r.stderr
