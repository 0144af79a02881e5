"""Benchmark: folder throughput of ``relight run DIR -o OUT`` -- ``--jobs 1``, ``--jobs 2`` and a two-worker
Dask ``LocalCluster`` (``--dask``), in photos per second.

    python benchmarks/batch.py [--photos N] [--method mrf|shbmm] [--backends jobs1 jobs2 dask] [--json OUT]

The full figure of issue 13 is ``python benchmarks/batch.py`` (100 photos, the default ``mrf`` method: about
8 minutes for ``--jobs 1`` on the 2-core machine, then the other two backends).

Photos: ``--photos`` (default 100) FFHQ-size (1024 x 1024) colour PNGs made from the six ``portraits/ffhq_*.png``
by a mirror flip, a small rotation (-6..6 degrees) and a zoom of 1.00-1.12 about a slightly moved centre
(OpenCV ``warpAffine``, bicubic, edge-replicated; seeded, so every run makes the same photos), written to a
temporary folder (never the repository). Each backend runs the whole command in a fresh process
(``python -m relight_app.cli run DIR -o OUT --light left --method M --no-progress`` plus ``--jobs N`` or
``--dask ADDRESS``) and is timed end to end, start-up, worker start and model loads included: throughput =
photos / wall time. The Dask cluster (``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)``) is
started before its run; its start-up is reported apart. The outputs of every backend are compared byte for
byte with ``--jobs 1``'s.

Writes ``benchmarks/results/batch.json`` (with the load average: the machine is shared, the figures noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:       # the checkout: the LocalCluster's scheduler (this process) unpickles tasks
    sys.path.insert(0, str(ROOT))
PORTRAITS = Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared")) / "data" / "portraits"


def make_photos(folder: Path, n: int, seed: int = 0) -> list[Path]:
    """``n`` 1024 x 1024 variants of the six FFHQ portraits (module docstring)."""
    sources = sorted(p for p in PORTRAITS.glob("ffhq_*.png") if "skinmask" not in p.name)
    images = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in sources]
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        img = images[i % len(images)]
        if (i // len(images)) % 2:
            img = img[:, ::-1]
        h, w = img.shape[:2]
        centre = (w / 2 + rng.uniform(-20, 20), h / 2 + rng.uniform(-20, 20))
        M = cv2.getRotationMatrix2D(centre, rng.uniform(-6, 6), rng.uniform(1.0, 1.12))
        out = cv2.warpAffine(np.ascontiguousarray(img), M, (1024, 1024), flags=cv2.INTER_CUBIC,
                             borderMode=cv2.BORDER_REPLICATE)
        path = folder / f"photo_{i:04d}.png"
        cv2.imwrite(str(path), out)
        paths.append(path)
    return paths


def run_backend(name: str, src: Path, out: Path, method: str, env: dict, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "relight_app.cli", "run", str(src), "-o", str(out), "--light", "left",
           "--method", method, "--no-progress", *extra]
    load = os.getloadavg()
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    n = len(list(src.iterdir()))
    done = sum(1 for line in r.stdout.splitlines() if line.startswith("relit photo_"))
    rec = {"command": " ".join(["relight", *cmd[3:]]).replace(str(src), "IN").replace(str(out), "OUT"),
           "exit_code": r.returncode, "photos": n, "relit": done, "wall_s": round(wall, 2),
           "photos_per_s": round(n / wall, 4), "s_per_photo": round(wall / n, 3),
           "load_average_before": [round(x, 2) for x in load],
           "load_average_after": [round(x, 2) for x in os.getloadavg()]}
    print(f"{name:6s} {n} photos in {wall:7.1f} s: {n / wall:.3f} photos/s ({wall / n:.2f} s/photo), "
          f"{done} relit, exit {r.returncode}, load {rec['load_average_before'][0]:.2f}", flush=True)
    if r.returncode != 0:
        print(r.stderr[-2000:], file=sys.stderr)
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photos", type=int, default=100)
    ap.add_argument("--method", default="mrf", choices=("mrf", "shbmm"))
    ap.add_argument("--backends", nargs="+", default=["jobs1", "jobs2", "dask"], choices=("jobs1", "jobs2", "dask"))
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "batch.json")
    args = ap.parse_args(argv)
    os.environ["PYTHONPATH"] = str(ROOT)        # the checkout, for the CLI and the Dask workers alike
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="relight_batch_") as tmp:
        src = Path(tmp) / "in"
        src.mkdir()
        t = time.perf_counter()
        make_photos(src, args.photos)
        print(f"made {args.photos} photos in {time.perf_counter() - t:.1f} s", flush=True)
        outputs = {}
        for name in args.backends:
            out = Path(tmp) / f"out_{name}"
            if name == "dask":
                from distributed import LocalCluster

                t = time.perf_counter()
                with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
                    start = time.perf_counter() - t
                    results[name] = run_backend(name, src, out, args.method, env,
                                                ["--dask", cluster.scheduler_address])
                results[name]["cluster_start_s"] = round(start, 2)
                results[name]["cluster"] = "LocalCluster(n_workers=2, threads_per_worker=1, processes=True)"
            else:
                results[name] = run_backend(name, src, out, args.method, env, ["--jobs", name[-1]])
            outputs[name] = {p.name: p.read_bytes() for p in out.iterdir()} if out.is_dir() else {}
        first = args.backends[0]
        for name in args.backends[1:]:
            results[name][f"outputs_identical_to_{first}"] = outputs[name] == outputs[first]
    record = {"benchmark": "batch",
              "command": "python benchmarks/batch.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "machine": {"cores": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform()},
              "photos": args.photos, "size": [1024, 1024], "method": args.method,
              "note": "whole-command wall time (start-up, worker start and model loads included) on a 2-core "
                      "machine shared with other jobs: noisy; see load_average_*",
              "results": results}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
