"""Benchmark: wall time and peak memory of ``relight run`` on 1, 12 and 48 MP photos (issue 13).

    python benchmarks/large_photos.py [--sizes 1 12 48] [--json OUT] [--keep DIR] [--light left]

Photos: ``portraits/ffhq_00104.png`` (1024 x 1024) upscaled with ``cv2.resize`` (INTER_CUBIC) to 4:3 frames of
about the named megapixels (1 MP: the 1024 x 1024 original itself; 12 MP: 4000 x 3000; 48 MP: 8000 x 6000;
100 MP: 11548 x 8661) and written as JPEG (quality 95) to a temporary folder. Each is relit by
``relight run PHOTO -o OUT.jpg --light left`` (the command line as a user runs it, a fresh process, model
and detector loads included) under ``/usr/bin/time -v``: its "Elapsed (wall clock) time" and "Maximum
resident set size" are recorded, with the output's size and the machine's load average before and after
(``os.getloadavg``; the machine may be shared, which inflates the times: see the loads).

Photos above :data:`solver.working.DIRECT_PIXELS` are solved on a working copy of at most
:data:`solver.working.WORK_PIXELS` pixels and relit at full size band by band (:mod:`solver.working`).
Goal (issue 13): 48 MP in <= 2 GB peak and <= 15 s. Writes ``benchmarks/results/large_photos.json``
unless ``--json`` names another file; prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from solver import __version__  # noqa: E402
from solver.working import DIRECT_PIXELS, WORK_PIXELS  # noqa: E402

SIZES = {1: None, 12: (4000, 3000), 48: (8000, 6000), 100: (11548, 8661)}
GOAL = {"megapixels": 48, "peak_gb": 2.0, "wall_s": 15.0}


def shared_data() -> Path:
    env = os.environ.get("RELIGHT_SHARED")
    return (Path(env) if env else ROOT.parent / "shared") / "data"


def make_photo(source: Path, mp: int, folder: Path) -> Path:
    img = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if SIZES[mp] is not None:
        img = cv2.resize(img, SIZES[mp], interpolation=cv2.INTER_CUBIC)
    path = folder / f"portrait_{mp}mp.jpg"
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95]):
        raise SystemExit(f"could not write {path}")
    return path


def relight_command() -> list[str]:
    exe = Path(sys.executable).with_name("relight")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "relight_app.cli"]


def timed_run(photo: Path, out: Path, light: str) -> dict:
    cmd = ["/usr/bin/time", "-v", *relight_command(), "run", str(photo), "-o", str(out), "--light", light,
           "--overwrite"]
    load_before = os.getloadavg()
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    wall_outer = time.perf_counter() - t
    load_after = os.getloadavg()
    err = r.stderr
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", err)
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", err)
    seconds = None
    if wall:
        parts = [float(p) for p in wall.group(1).split(":")]
        seconds = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
    messages = [ln for ln in err.splitlines() if ln.startswith("relight:") or "error" in ln.lower()][:3]
    return {"returncode": r.returncode, "wall_s": seconds if seconds is not None else round(wall_outer, 2),
            "peak_rss_mb": round(int(rss.group(1)) / 1024, 1) if rss else None,
            "stdout": r.stdout.strip()[-300:], "stderr": messages,
            "load_before": [round(v, 2) for v in load_before], "load_after": [round(v, 2) for v in load_after]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 12, 48], choices=sorted(SIZES))
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "large_photos.json")
    ap.add_argument("--light", default="left")
    ap.add_argument("--keep", type=Path, help="write the photos and outputs here instead of a temporary folder")
    args = ap.parse_args(argv)
    source = shared_data() / "portraits" / "ffhq_00104.png"
    if not source.is_file():
        raise SystemExit(f"missing {source} (set RELIGHT_SHARED)")
    rows = []
    with tempfile.TemporaryDirectory(prefix="relight_large_") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for mp in args.sizes:
            photo = make_photo(source, mp, folder)
            h, w = cv2.imread(str(photo), cv2.IMREAD_REDUCED_GRAYSCALE_8).shape[:2]
            out = folder / f"relit_{mp}mp.jpg"
            res = timed_run(photo, out, args.light)
            size = None
            if out.exists():
                o = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
                size = [int(o.shape[1]), int(o.shape[0])]
            W, H = SIZES[mp] or (1024, 1024)
            row = {"megapixels": round(W * H / 1e6, 2), "size": [W, H], "photo_bytes": photo.stat().st_size,
                   "output_size": size, **res}
            rows.append(row)
            print(f"{row['megapixels']:7.2f} MP  {W:5d} x {H:<5d}  exit {res['returncode']}  "
                  f"{res['wall_s']:7.2f} s  {res['peak_rss_mb'] or float('nan'):8.1f} MB peak  "
                  f"load {res['load_before'][0]:.2f} -> {res['load_after'][0]:.2f}", flush=True)
            del h, w
    goal_row = next((r for r in rows if abs(r["megapixels"] - GOAL["megapixels"]) < 1), None)
    met = None
    if goal_row and goal_row["returncode"] == 0:
        met = bool(goal_row["peak_rss_mb"] <= GOAL["peak_gb"] * 1024 and goal_row["wall_s"] <= GOAL["wall_s"])
    record = {
        "benchmark": "large_photos", "version": __version__, "command": "relight run PHOTO -o OUT.jpg --light "
        f"{args.light} --overwrite under /usr/bin/time -v", "source": "portraits/ffhq_00104.png upscaled (INTER_CUBIC), "
        "JPEG q95", "direct_pixels": DIRECT_PIXELS, "work_pixels": WORK_PIXELS, "goal": GOAL, "goal_met": met,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "note": "shared machine: times inflate with the load averages recorded per row"},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    from solver.io import atomic_write_bytes

    atomic_write_bytes(args.json, (json.dumps(record, indent=2) + "\n").encode(), overwrite=True)
    print(f"goal (48 MP <= 2 GB, <= 15 s): {'met' if met else 'not met' if met is False else 'not measured'}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
