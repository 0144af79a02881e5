"""End-to-end check: decompose and relight every photo of ../shared/data/portraits and yalefaces.

    python benchmarks/photos.py [--json OUT] [--sheet OUT.png]

Prints one line per photo (size, time, yaw, landmark RMS, SHBMM iterations, face coverage) and the count
of photos that worked; ``--sheet`` writes a contact sheet (original | relit from the picture's upper left,
exposure matched) to look at. Results go to benchmarks/results/photos.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import solver  # noqa: E402
from solver.io import looks_like_image, write_image  # noqa: E402
from solver.presets import match_exposure  # noqa: E402


def photos(data: Path) -> list[Path]:
    por = sorted(p for p in (data / "portraits").iterdir() if "skinmask" not in p.name and looks_like_image(p))
    yal = sorted(p for p in (data / "yalefaces").iterdir() if looks_like_image(p))
    return por + yal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "photos.json")
    ap.add_argument("--sheet", type=Path, help="write a contact sheet PNG here")
    args = ap.parse_args(argv)
    light = solver.lighting_from_direction([-0.6, 0.3, 0.75], intensity=1.0, ambient=0.15)
    rows, thumbs = [], []
    for p in photos(args.data):
        t = time.perf_counter()
        try:
            d = solver.decompose(p)
            out = solver.relight(d, match_exposure(d, light))
            row = {"photo": p.name, "ok": True, "shape": list(d.image.shape), "seconds": time.perf_counter() - t,
                   "yaw_deg": d.pose.yaw, "landmark_rms_px": d.fit.info["rms_px"],
                   "iterations": d.iterations, "coverage": float(d.coverage.mean())}
            print(f"{p.name:28s} {str(d.image.shape):16s} {row['seconds']:.2f} s  yaw {d.pose.yaw:+5.1f}  "
                  f"landmark rms {row['landmark_rms_px']:.1f} px  {row['iterations']:2d} it", flush=True)
            if args.sheet:
                from PIL import Image
                pair = [a if a.ndim == 3 else np.repeat(a[..., None], 3, 2) for a in (d.image, out)]
                im = Image.fromarray((np.clip(np.concatenate([a[..., :3] for a in pair], 1), 0, 1) * 255)
                                     .astype(np.uint8)).resize((400, 200))
                thumbs.append(np.asarray(im))
        except solver.RelightError as exc:
            row = {"photo": p.name, "ok": False, "error": f"{type(exc).__name__}: {exc}"}
            print(f"{p.name:28s} FAILED {row['error']}", flush=True)
        rows.append(row)
    ok = sum(r["ok"] for r in rows)
    print(f"\n{ok} of {len(rows)} photos decomposed and relit")
    if args.sheet and thumbs:
        while len(thumbs) % 4:
            thumbs.append(np.zeros_like(thumbs[0]))
        sheet = np.concatenate([np.concatenate(thumbs[i:i + 4], 1) for i in range(0, len(thumbs), 4)], 0)
        write_image(args.sheet, sheet / 255.0, overwrite=True)
        print(f"wrote {args.sheet}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.json.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"benchmark": "photos", "ok": ok, "total": len(rows), "cores": os.cpu_count(),
                               "photos": rows}, indent=1))
    os.replace(tmp, args.json)
    print(f"wrote {args.json}")
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
