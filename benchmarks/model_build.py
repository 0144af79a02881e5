"""Benchmark: build the face model from all CroppedYale subjects and report its figures.

    python benchmarks/model_build.py [--data DIR] [--json OUT]

Prints the build time (goal: <= 5 minutes on the 2-core development machine), the photometric-stereo
fit, the leave-one-subject-out reconstruction errors and the explained variance per component.
Writes the figures to benchmarks/results/model_build.json unless --json names another file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solver.model.build import build_model  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "CroppedYale")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "model_build.json")
    args = ap.parse_args(argv)
    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = build_model(args.data, progress=lambda m: print(m, flush=True))
    seconds = time.perf_counter() - t
    fig = model.meta["figures"]
    print(f"\nbuild time: {seconds:.1f} s for {len(model.subjects)} subjects "
          f"({os.cpu_count()} cores, {platform.processor() or platform.machine()})")
    ps = fig["photometric_stereo_mae_gray_levels"]
    print("photometric stereo MAE (gray levels, face region, all pixels): "
          + ", ".join(f"{k} {v:.2f}" for k, v in ps.items()))
    print(f"leave-one-subject-out albedo RMSE: {fig['loso_albedo_rmse_gray_levels']:.2f} gray levels "
          f"(mean face alone: {fig['loso_albedo_rmse_mean_face_gray_levels']:.2f})")
    print(f"leave-one-subject-out normal error: {fig['loso_normal_error_deg']:.2f} deg "
          f"(mean face alone: {fig['loso_normal_error_mean_face_deg']:.2f})")
    for name in ("shape", "normals", "albedo", "shb"):
        ev = fig[f"explained_variance_{name}"]
        print(f"explained variance {name:8s}: " + " ".join(f"{100 * v:.1f}" for v in ev[:10]) + " ... %")
    for w in caught:
        print(f"warning: {w.message}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    result = {"benchmark": "model_build", "seconds": round(seconds, 2), "subjects": model.subjects,
              "cores": os.cpu_count(), "python": platform.python_version(), "figures": fig}
    tmp = args.json.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, args.json)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
