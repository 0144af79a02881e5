"""Benchmark: where one photo's time goes (issue 22, "profile first") -- a stage-by-stage table and a flame graph.

    python benchmarks/profile.py [--photo PATH] [--runs N] [--json OUT] [--flame docs/profile_solve.svg]

Cold loads, each timed once in this fresh process in the order ``relight run`` pays them: the imports (numpy,
scipy, OpenCV, the solver and the pipeline), the shipped face model, dlib's face detector and its 68-point
predictor (:func:`solver.landmarks.load_detector`), the GL context. Then, warm (one untimed run first), the
median of ``--runs`` runs of the default ``relight run`` of one 1 MP portrait (``ffhq_00104.png``, person scope,
``--light left`` exposure matched): the face detection and 68 landmarks (the command line's own pick,
:func:`solver.landmarks.find_faces`), decompose's stages (load, pose, rasterize, shbmm, mrf, composite, scope:
:data:`solver.decompose.STAGES`), the relight (the GL renderer, and the numpy one for comparison) and the write
(PNG, :func:`solver.io.write_like`). One BLAS thread, as the batch workers run.

``--flame`` also records the warm run with py-spy (``pip install py-spy``; a flame graph SVG, one sample every
5 ms) into that file; open it in a browser. Results: ``benchmarks/results/profile.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT.parent / "shared" / "data" / "portraits" / "ffhq_00104.png"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_t0 = time.perf_counter()
import scipy.ndimage  # noqa: E402,F401
import scipy.optimize  # noqa: E402,F401
import cv2  # noqa: E402,F401

from relight_app import pipeline  # noqa: E402
from solver.io import read_samples, write_like  # noqa: E402
from solver.landmarks import find_faces, load_detector  # noqa: E402
from solver.model import load_model  # noqa: E402
from solver.presets import match_exposure, preset_lighting  # noqa: E402
IMPORT_S = time.perf_counter() - _t0


def one_run(photo: Path, model, out: Path) -> dict:
    """One ``relight run`` of ``photo``, as the command line does it, timed by stage."""
    t = {}
    s = time.perf_counter()
    samples, _ = read_samples(photo)
    faces = find_faces(samples)
    t["detect + 68 landmarks"] = time.perf_counter() - s
    d = pipeline.solve(photo, model=model, landmarks=faces[0].landmarks, scope="person", renderer="auto")
    for k, v in d.timings.items():
        t[k] = t.get(k, 0.0) + v
    L = match_exposure(d, preset_lighting("left"))
    s = time.perf_counter()
    image = pipeline.render_relit(d, L, renderer="gl")
    t["relight (GL)"] = time.perf_counter() - s
    s = time.perf_counter()
    pipeline.render_relit(d, L, renderer="numpy")
    t["relight (numpy, for comparison)"] = time.perf_counter() - s
    s = time.perf_counter()
    write_like(out, image, d.source, overwrite=True)
    t["write (PNG)"] = time.perf_counter() - s
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo", default=str(PHOTO))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "profile.json"))
    ap.add_argument("--flame", default=None, help="record the warm run with py-spy into this SVG")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)    # what py-spy records
    args = ap.parse_args(argv)
    photo = Path(args.photo)
    out = Path(tempfile.mkdtemp()) / "relit.png"
    cold = {"imports": IMPORT_S}
    s = time.perf_counter()
    model = load_model()
    cold["face model"] = time.perf_counter() - s
    s = time.perf_counter()
    load_detector()
    cold["dlib detector + predictor"] = time.perf_counter() - s
    s = time.perf_counter()
    pipeline.make_rasterizer("auto")
    cold["GL context"] = time.perf_counter() - s
    if args.one:
        one_run(photo, model, out)
        return 0
    one_run(photo, model, out)          # warm-up: the model's derived tables, the first GL programs
    runs = [one_run(photo, model, out) for _ in range(max(1, args.runs))]
    stages = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    solve_keys = [k for k in stages if not k.startswith("relight (numpy")]
    total = sum(stages[k] for k in solve_keys)
    H, W = read_samples(photo)[0].shape[:2]
    print(f"{photo.name}, {W} x {H}, median of {len(runs)} warm runs (one BLAS thread):")
    for k, v in stages.items():
        print(f"  {k:34s} {v * 1000:7.0f} ms")
    print(f"  {'total (GL relight)':34s} {total * 1000:7.0f} ms")
    print("cold loads in a fresh process:")
    for k, v in cold.items():
        print(f"  {k:34s} {v * 1000:7.0f} ms")
    result = {"photo": photo.name, "runs": len(runs), "warm_s": {k: round(v, 4) for k, v in stages.items()},
              "warm_total_s": round(total, 4), "cold_s": {k: round(v, 4) for k, v in cold.items()},
              "load_average": list(os.getloadavg()), "command": " ".join(["python", *sys.argv])}
    if args.flame:
        spy = Path(sys.executable).with_name("py-spy")
        cmd = [str(spy) if spy.exists() else "py-spy", "record", "--rate", "200", "--format", "flamegraph", "-o", args.flame, "--",
               sys.executable, __file__, "--one", "--photo", str(photo)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        result["flame_graph"] = args.flame
        print(f"flame graph -> {args.flame}")
    Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    print(f"-> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
