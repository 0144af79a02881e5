"""Benchmark: the person scope on real portraits (issue 14) -- matte, geometry, relit person.

    python benchmarks/person.py [--data DIR] [--json OUT] [--sheet OUT.png] [--runs N]

Photos: the six FFHQ portraits of ``../shared/data/portraits`` with a skin mask (1024 x 1024, 1 MP; see
benchmarks/portraits.py). Each is decomposed once (the default method, mrf; not timed here: that is
portraits.py's figure), then :func:`solver.person.with_scope` sets it to the person scope, timed ``--runs``
times (median; one BLAS thread; the model loaded and one untimed call first): the matte
(:func:`solver.person.person_matte`: GrabCut at 224 x 224 and the guided-filter refinement at full size)
and the geometry (:func:`solver.person.head_region`, :func:`solver.person.person_normals`,
:func:`solver.person.person_halo`) -- issue 14's goal: <= 0.3 s beyond the decompose at 1 MP.

Per photo: **face in matte**: the share of the face mask's pixels (``Decomposition.mask > 0.5``) with
matte alpha >= 0.5 (goal >= 99 %), and of the skin mask's; **matte share**: the frame's share with alpha
>= 0.5 (a portrait's person is typically 30-70 % of an FFHQ frame: much more is a leak into the
background, which the contact sheet shows); **self-relight**: the person relit to its own lighting against
the photo (PSNR over the matte, should be exact).

``--sheet`` (default ``docs/person.png``): photo | matte | relit person, ``left`` | relit person,
``rembrandt-left`` | relit face only, ``rembrandt-left`` (presets exposure-matched, as ``relight run``), 256 px
each. Results go to ``benchmarks/results/person.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (sets one BLAS thread before numpy loads)
from benchmarks.portraits import DATA, portraits, skin_mask, thumb, write_sheet  # noqa: E402

import numpy as np  # noqa: E402

import solver  # noqa: E402
from solver.person import with_scope  # noqa: E402
from solver.presets import match_exposure, preset_lighting  # noqa: E402

FACE_IN_MATTE_GOAL = 0.99
TIME_GOAL_S = 0.3


def measure(photo: Path, mask_path: Path, runs: int, model):
    d = solver.decompose(photo, model=model)
    seconds, dp = [], None
    for _ in range(max(1, runs)):
        t = time.perf_counter()
        dp = with_scope(d, "person", model=model)
        seconds.append(time.perf_counter() - t)
    alpha = dp.person_alpha
    face = np.asarray(d.mask) > 0.5
    skin = skin_mask(mask_path, d.image.shape[:2])
    inside = alpha >= 0.5
    same = np.asarray(solver.relight(dp, dp.lighting), np.float64)
    diff = (same - np.asarray(d.image, np.float64))[alpha > 0]
    mse = float(np.mean(diff ** 2)) if diff.size else 0.0
    row = {"photo": photo.name, "shape": list(d.image.shape),
           "face_in_matte": float(inside[face].mean()), "skin_in_matte": float(inside[skin].mean()),
           "matte_share": float(inside.mean()),
           "self_relight_psnr_db": None if mse == 0 else float(10 * np.log10(1.0 / mse)),
           "person_s": round(statistics.median(seconds), 4), "runs_person_s": [round(s, 4) for s in seconds]}
    cells = [thumb(d.image), thumb(alpha)]
    cells += [thumb(solver.relight(dp, match_exposure(dp, preset_lighting(p)))) for p in ("left", "rembrandt-left")]
    cells.append(thumb(solver.relight(d, match_exposure(d, preset_lighting("rembrandt-left")))))
    return row, cells


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--json", type=Path, default=C.RESULTS / "person.json")
    ap.add_argument("--sheet", type=Path, default=ROOT / "docs" / "person.png")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)

    from solver.model import load_model

    model = load_model()
    items = portraits(args.data)
    rows, sheet = [], []
    with_scope(solver.decompose(items[0][0], model=model), "person", model=model)      # warm-up, untimed
    for photo, mask, _ in items:
        row, cells = measure(photo, mask, args.runs, model)
        rows.append(row)
        sheet.append((photo.stem, cells))
        ps = row["self_relight_psnr_db"]
        print(f"{photo.name}: face in matte {100 * row['face_in_matte']:.1f} %, skin {100 * row['skin_in_matte']:.1f} %, "
              f"matte {100 * row['matte_share']:.0f} % of the frame, self-relight "
              f"{'exact' if ps is None else f'{ps:.1f} dB'}, person scope {row['person_s']:.2f} s", flush=True)
    t = [r["person_s"] for r in rows]
    summary = {"face_in_matte_min": min(r["face_in_matte"] for r in rows),
               "matte_share": [round(r["matte_share"], 3) for r in rows],
               "person_s": {"median": statistics.median(t), "min": min(t), "max": max(t)},
               "goals": {"face_in_matte_ge_99pct": all(r["face_in_matte"] >= FACE_IN_MATTE_GOAL for r in rows),
                         "person_le_0_3s": statistics.median(t) <= TIME_GOAL_S}}
    print(f"face in matte >= 99 % on every photo: {summary['goals']['face_in_matte_ge_99pct']}; "
          f"person scope median {summary['person_s']['median']:.2f} s (goal <= {TIME_GOAL_S} s: "
          f"{'met' if summary['goals']['person_le_0_3s'] else 'NOT met'})")
    if args.sheet:
        write_sheet(args.sheet, sheet, "mrf", titles=["photo", "matte", "person, left", "person, rembrandt-left",
                                                     "face only, rembrandt-left"])
    out = {"benchmark": "person", "command": " ".join(["benchmarks/person.py", *(argv or sys.argv[1:])]),
           "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()]},
           "runs": args.runs, "rows": rows, "summary": summary}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
