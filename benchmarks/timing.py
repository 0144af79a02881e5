"""Benchmark: time per stage of ``decompose`` and of ``relight`` at about 0.25, 1 and 4 megapixels.

    python benchmarks/timing.py [--data DIR] [--json OUT] [--runs N] [--quick]

Photos: ``portraits/ffhq_00040.png`` and ``ffhq_00104.png`` (1024 x 1024), resized with OpenCV to
512 x 512 (INTER_AREA) and 2048 x 2048 (INTER_CUBIC), written as PNG to a temporary folder so the
``load`` stage reads a real file. Warm: the shipped model and the dlib detector / landmark predictor are
loaded first (their one-off load time is reported separately) and one untimed ``decompose`` runs first.
Each figure is the median of ``--runs`` (default 3) runs: the ``timings`` stages (load, landmarks, pose,
rasterize, shbmm, composite), the wall time of ``decompose``, and ``relight`` (to the other photo's
lighting, with detail) and ``delight``.

Both methods are timed: ``mrf`` (the default, Algorithm 2 after Algorithm 1; its ``mrf`` stage and
iterations are reported) and ``shbmm`` (Algorithm 1 alone).

Goals: the MRF refinement under 1 s for a 1 MP portrait, and ``decompose`` with ``shbmm`` under 1 s for a
1 MP photo, on this machine; the output says whether they are met.
Writes benchmarks/results/timing.json unless --json names another file.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

# --blas-threads N must act before numpy loads OpenBLAS: read it from the command line first.
if "--blas-threads" in sys.argv[:-1]:
    _n = sys.argv[sys.argv.index("--blas-threads") + 1]
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _n

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402
from solver import landmarks as lmk  # noqa: E402
from solver.decompose import decompose, delight  # noqa: E402
from solver.relight.core import relight  # noqa: E402
from solver.model import load_model  # noqa: E402

PHOTOS = ("ffhq_00040.png", "ffhq_00104.png")
SIZES = {"0.26 MP": (512, cv2.INTER_AREA), "1.05 MP": (1024, None), "4.19 MP": (2048, cv2.INTER_CUBIC)}
STAGES = ("load", "landmarks", "pose", "rasterize", "shbmm", "mrf", "composite")
METHODS = ("mrf", "shbmm")
GOAL_S = 1.0
#: Goal of the MRF issue: the refinement stage (Algorithm 2) alone on a 1 MP portrait.
MRF_GOAL_S = 1.0
GOAL_SIZE = "1.05 MP"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "portraits")
    ap.add_argument("--json", type=Path, default=C.RESULTS / "timing.json")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="smoke test: one photo, one run per size")
    ap.add_argument("--blas-threads", type=int, default=None,
                    help="OpenBLAS/OpenMP threads (default: the library's own choice, one per core)")
    args = ap.parse_args(argv)
    runs = 1 if args.quick else max(1, args.runs)
    photos = PHOTOS[:1] if args.quick else PHOTOS
    load_avg_start = os.getloadavg()

    t = time.perf_counter()
    model = load_model()
    t_model = time.perf_counter() - t
    t = time.perf_counter()
    lmk._get_detector()
    lmk._get_predictor()
    t_lmk = time.perf_counter() - t
    print(f"one-off loads: face model {t_model:.2f} s, dlib detector + 68-point predictor {t_lmk:.2f} s")

    results = {}
    with tempfile.TemporaryDirectory(prefix="relight-timing-") as tmp:
        files = {}
        for name in photos:
            src = cv2.imread(str(args.data / name), cv2.IMREAD_COLOR)
            if src is None:
                raise SystemExit(f"cannot read {args.data / name}")
            for size, (side, interp) in SIZES.items():
                img = src if interp is None else cv2.resize(src, (side, side), interpolation=interp)
                path = Path(tmp) / f"{Path(name).stem}_{side}.png"
                cv2.imwrite(str(path), img)
                files[(name, size)] = path
        t = time.perf_counter()
        d0 = decompose(files[(photos[0], GOAL_SIZE)], model=model)
        t_first = time.perf_counter() - t
        print(f"first (untimed warm-up) decompose at {GOAL_SIZE}: {t_first:.2f} s")
        target_light = {}
        for method, size in [(m, s) for m in METHODS for s in SIZES]:
            for name in photos:
                walls, stages, rel, dl, iters = [], {k: [] for k in STAGES}, [], [], []
                d = None
                for _ in range(runs):
                    t = time.perf_counter()
                    d = decompose(files[(name, size)], model=model, method=method)
                    walls.append(time.perf_counter() - t)
                    iters.append(int(d.iterations))
                    for k in STAGES:
                        stages[k].append(d.timings.get(k, 0.0))
                target_light.setdefault((method, name), d.lighting)
                other = next((n for n in photos if n != name), None)
                L = target_light.get((method, other), d0.lighting) if other else np.roll(d.lighting, 1, axis=0)
                for _ in range(runs):
                    t = time.perf_counter()
                    relight(d, L)
                    rel.append(time.perf_counter() - t)
                    t = time.perf_counter()
                    delight(d)
                    dl.append(time.perf_counter() - t)
                H, W = d.image.shape[:2]
                results.setdefault(method, {}).setdefault(size, {})[name] = {
                    "iterations": iters,
                    "shape": [H, W], "megapixels": round(H * W / 1e6, 3),
                    "face_pixels": int(d.coverage.sum()), "fit_pixels": d.shbmm.fit_pixels,
                    "decompose_s": round(statistics.median(walls), 4),
                    "stages_s": {k: round(statistics.median(v), 4) for k, v in stages.items()},
                    "relight_s": round(statistics.median(rel), 4),
                    "delight_s": round(statistics.median(dl), 4),
                    "runs_decompose_s": [round(v, 4) for v in walls]}
                print(f"  {method} {name} {size}: decompose {statistics.median(walls):.3f} s", flush=True)

    print(f"\nmedian of {runs} run(s), seconds (warm; model and landmark predictor loaded)")
    head = ["method", "size", "photo", *STAGES, "decompose", "relight", "delight", "iters"]
    widths = [7, 9, 15] + [10] * (len(head) - 3)
    print("".join(f"{h:>{w}s}" for h, w in zip(head, widths)))
    for method, per_size in results.items():
        for size, per in per_size.items():
            for name, r in per.items():
                vals = [r["stages_s"][k] for k in STAGES] + [r["decompose_s"], r["relight_s"], r["delight_s"]]
                print(f"{method:>7s}{size:>9s}{Path(name).stem:>15s}" + "".join(f"{v:10.3f}" for v in vals)
                      + f"{statistics.median(r['iterations']):10.0f}")
    goal = [r["decompose_s"] for r in results["shbmm"][GOAL_SIZE].values()]
    met = max(goal) < GOAL_S
    mrf_goal = [r["stages_s"]["mrf"] for r in results["mrf"][GOAL_SIZE].values()]
    mrf_met = max(mrf_goal) < MRF_GOAL_S
    print(f"goal: MRF refinement (the mrf stage) under {MRF_GOAL_S:.0f} s for a 1 MP portrait: "
          f"{'MET' if mrf_met else 'NOT MET'} (median {', '.join(f'{v:.3f} s' for v in mrf_goal)}; "
          f"iterations {[r['iterations'] for r in results['mrf'][GOAL_SIZE].values()]})")
    print(f"\none-off: face model load {t_model:.2f} s, landmark detector + predictor load {t_lmk:.2f} s, "
          f"first decompose {t_first:.2f} s")
    print(f"goal: decompose (shbmm) under {GOAL_S:.0f} s for a 1 MP photo on this machine ({os.cpu_count()} cores): "
          f"{'MET' if met else 'NOT MET'} (median {', '.join(f'{v:.3f} s' for v in goal)})")
    load_avg_end = os.getloadavg()
    print(f"load average at start / end: {load_avg_start[0]:.2f} / {load_avg_end[0]:.2f} "
          "(other processes share the cores)")
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default (one per core)")
    print(f"BLAS threads: {blas}")
    result = {"benchmark": "timing", "command": C.command(), "machine": C.machine(), "runs": runs,
              "blas_threads": blas,
              "quick": args.quick, "one_off_s": {"model_load": round(t_model, 3),
                                                 "landmark_models_load": round(t_lmk, 3),
                                                 "first_decompose": round(t_first, 3)},
              "results": results,
              "goal": {"decompose_1mp_under_s": GOAL_S, "met": met, "medians_s": goal},
              "mrf_goal": {"mrf_stage_1mp_under_s": MRF_GOAL_S, "met": mrf_met, "medians_s": mrf_goal},
              "load_average_start_end": [round(load_avg_start[0], 2), round(load_avg_end[0], 2)]}
    C.write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
