"""Benchmark: start-up of the ``relight`` command line -- the median wall time of whole processes.

    python benchmarks/startup.py [--runs N] [--photo-runs M] [--json OUT]

Each command runs as ``python -m relight_app.cli ...`` in a fresh process (this interpreter, the checkout
first on ``sys.path``), ``--runs`` times (default 10) for ``relight --help``, ``relight presets`` and
``relight --version``, and ``--photo-runs`` times (default 5) for one 1 MP photo end to end:
``relight run portraits/ffhq_00104.png -o OUT.jpg --light left --overwrite`` (the default method, mrf, and
renderer, auto). For the photo run it also reports the solve's own stage times (``in X s`` of the command's
report: read, landmarks, pose, rasterize, shbmm, mrf, composite) and the rest: interpreter start, imports, the
face model and dlib models, the relight render and the write; and the one-off costs among them, each timed once
in a fresh process in the order a run meets them (:data:`ONE_OFFS`).

Goals (issue 13): ``--help`` and ``presets`` <= 0.3 s, the 1 MP photo <= 2 s. Writes
``benchmarks/results/startup.json`` (with the load average: on the shared 2-core machine the figures are noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHOTO = Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared")) / "data" / "portraits" / "ffhq_00104.png"
GOALS_S = {"--help": 0.3, "presets": 0.3, "run 1 MP": 2.0}


def _time(argv: list[str], env: dict) -> tuple[float, str]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "relight_app.cli", *argv], cwd=ROOT, env=env, capture_output=True,
                       text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"relight {' '.join(argv)} failed ({r.returncode}): {r.stderr.strip()}")
    return wall, r.stdout


#: The one-off costs of a photo run, each timed in one fresh process in the order a run meets them.
ONE_OFFS = r"""
import json, sys, time
t0 = time.perf_counter(); out = {}
def lap(name):
    global t0
    t = time.perf_counter(); out[name] = round(t - t0, 3); t0 = t
import relight_app.cli; lap("import relight_app.cli")
import numpy; lap("import numpy")
import scipy.optimize, scipy.ndimage, scipy.sparse; lap("import scipy (optimize, ndimage, sparse)")
import cv2, PIL.Image; lap("import cv2, PIL")
import solver.decompose, relight_app.export, relight_app.maps; lap("import solver.decompose, relight_app.export (the rest)")
from solver.model import load_model; m = load_model(); lap("load_model (resources/face_model.npz)")
import dlib; lap("import dlib")
from solver.landmarks import _get_detector, _get_predictor
_get_detector(); lap("dlib frontal face detector")
_get_predictor(); lap("dlib 68-point predictor (99 MB .dat)")
import moderngl; lap("import moderngl")
from relight_app.render.gl import standalone_context; standalone_context(); lap("EGL context")
print(json.dumps(out))
"""


def one_offs(env: dict) -> dict:
    r = subprocess.run([sys.executable, "-c", ONE_OFFS], cwd=ROOT, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"one-off timing failed: {r.stderr.strip()}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--photo-runs", type=int, default=5)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "startup.json")
    args = ap.parse_args(argv)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    load_before = os.getloadavg()
    results = {}
    for name, cmd in (("--help", ["--help"]), ("presets", ["presets"]), ("--version", ["--version"])):
        walls = [_time(cmd, env)[0] for _ in range(args.runs)]
        results[name] = {"median_s": round(statistics.median(walls), 3), "min_s": round(min(walls), 3),
                         "max_s": round(max(walls), 3), "runs": len(walls)}
        print(f"relight {name:10s} median {results[name]['median_s']:.3f} s (min {results[name]['min_s']:.3f})")
    with tempfile.TemporaryDirectory() as tmp:
        walls, solve = [], []
        for _ in range(args.photo_runs):
            wall, out = _time(["run", str(PHOTO), "-o", str(Path(tmp) / "out.jpg"), "--light", "left",
                               "--overwrite"], env)
            walls.append(wall)
            solve.append(float(re.search(r" in ([0-9.]+) s ->", out).group(1)))
    med, med_solve = statistics.median(walls), statistics.median(solve)
    results["run 1 MP"] = {"command": f"relight run {PHOTO.name} -o out.jpg --light left",
                           "median_s": round(med, 3), "min_s": round(min(walls), 3), "max_s": round(max(walls), 3),
                           "runs": len(walls), "solve_stages_median_s": round(med_solve, 3),
                           "rest_median_s": round(med - med_solve, 3)}
    print(f"relight run 1 MP  median {med:.3f} s: solve stages {med_solve:.3f} s, the rest (start, imports, "
          f"models, render, write) {med - med_solve:.3f} s")
    costs = one_offs(env)
    results["run 1 MP"]["one_off_costs_s"] = costs
    print("one-off costs of a run (one process, in order): " + ", ".join(f"{k} {v:.3f} s" for k, v in costs.items()))
    for name, goal in GOALS_S.items():
        results[name]["goal_s"] = goal
        results[name]["goal_met"] = results[name]["median_s"] <= goal
    record = {"benchmark": "startup", "command": "python benchmarks/startup.py " + " ".join(argv or sys.argv[1:]),
              "machine": {"cores": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform()},
              "load_average_before": [round(x, 2) for x in load_before],
              "load_average_after": [round(x, 2) for x in os.getloadavg()],
              "note": "median wall time of whole processes on a machine shared with other jobs (noisy)",
              "results": results}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.json} (load average {record['load_average_before']} -> {record['load_average_after']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
