"""Benchmark: calibration of :func:`solver.fit.fit_plausibility` (the implausible-fit warnings of
``relight run`` / ``--strict``).

    python benchmarks/plausibility.py [--data DIR] [--yale-sample N] [--json OUT]

On every photo of DATA/portraits (the ``*_skinmask.png`` masks excepted) and DATA/yalefaces, and on the
frontal-light crop plus ``N`` other crops of each CroppedYale subject, the largest face is detected
(:func:`solver.decompose.find_landmarks`) and fitted (:func:`solver.fit.fit_face`); the quantities the
warnings test (residual in inter-ocular units, roll, yaw, pitch, handedness, landmarks outside, inter-ocular
distance over the longer side) and the warnings are recorded: every warning on these ordinary photos is a
false alarm. Then, on each portrait, the hostile landmark sets: mirrored (x -> W-1-x, labels kept),
flipped (y -> H-1-y), the photo turned upside down (both, i.e. the landmarks of the rotated photo) and the
landmarks 20x too large; each should warn. And each portrait turned upside down and flipped as a photo:
no face found, or a warning (the fit's, or :func:`solver.landmarks.looks_upside_down`, which the CLI asks
of every face it solves, as it is asked here of the ordinary photos too).
Writes benchmarks/results/plausibility.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solver.decompose import (
    CROP_SCORE,
    WEAK_SCORE,
    NoFaceError,
    find_landmarks,
    load_image,
)
from solver.fit import _handedness, fit_face, fit_plausibility
from solver.landmarks import find_faces, looks_upside_down, orientation_scores
from solver.model import load_model


def quantities(fit, lm, shape) -> dict:
    iod = float(np.linalg.norm(lm[36] - lm[45]))
    H, W = shape[:2]
    m = 0.5 * iod
    outside = ((lm[:, 0] < -m) | (lm[:, 0] > W - 1 + m) | (lm[:, 1] < -m) | (lm[:, 1] > H - 1 + m)).mean()
    p = fit.pose
    return {"residual_iod": round(fit.info["rms_px"] / iod, 4), "roll_deg": round(p.roll, 2),
            "yaw_deg": round(p.yaw, 2), "pitch_deg": round(p.pitch, 2),
            "handedness": round(_handedness(lm), 4), "outside_fraction": round(float(outside), 4),
            "iod_px": round(iod, 2), "iod_over_side": round(iod / max(H, W), 4)}


def check(mesh, lm, shape) -> dict:
    try:
        fit = fit_face(lm, mesh)
    except Exception as exc:            # degenerate landmarks: recorded
        return {"error": str(exc)}
    return {**quantities(fit, lm, shape), "warnings": fit_plausibility(fit, lm, shape)}


def photos(data: Path, yale_sample: int) -> list[tuple[str, Path]]:
    out = [("portraits", p) for p in sorted((data / "portraits").iterdir())
           if p.is_file() and not p.name.endswith("_skinmask.png") and p.suffix.lower() in (".png", ".jpg", ".jpeg")]
    out += [("yalefaces", p) for p in sorted((data / "yalefaces").iterdir())
            if p.is_file() and p.name.startswith("subject")]
    rng = np.random.default_rng(0)
    for subj in sorted((data / "CroppedYale").iterdir()):
        crops = sorted(p for p in subj.glob("*.pgm") if "Ambient" not in p.name)
        frontal = [p for p in crops if p.name.endswith("A+000E+00.pgm")]
        others = [p for p in crops if p not in frontal]
        pick = list(rng.choice(len(others), size=min(yale_sample, len(others)), replace=False)) if others else []
        out += [("CroppedYale", p) for p in frontal + [others[i] for i in sorted(pick)]]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared")) / "data")
    ap.add_argument("--yale-sample", type=int, default=3)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "plausibility.json")
    args = ap.parse_args()
    mesh = load_model().ict_mesh()
    t0 = time.perf_counter()
    ordinary, hostile = [], []
    for group, path in photos(args.data, args.yale_sample):
        try:
            img, _, _ = load_image(path)
            lm = find_landmarks(img)
            face = find_faces(img, weak_score=WEAK_SCORE, crop_score=CROP_SCORE)[0]
        except NoFaceError:
            ordinary.append({"group": group, "photo": path.name, "no_face": True})
            continue
        except Exception as exc:        # an unreadable photo: recorded
            ordinary.append({"group": group, "photo": path.name, "error": str(exc)})
            continue
        rec = {"group": group, "photo": path.name, "score": round(face.score, 3), **check(mesh, lm, img.shape)}
        up, down = orientation_scores(img, face)
        rec["orientation_scores"] = [round(up, 3), round(down, 3)]
        if looks_upside_down(img, face):
            rec["warnings"] = rec.get("warnings", []) + ["upside-down photo"]
        ordinary.append(rec)
        if rec.get("warnings"):
            print(f"FALSE ALARM {group}/{path.name}: {rec['warnings']}", flush=True)
        if group == "portraits":
            H, W = img.shape[:2]
            cases = {"mirrored": np.c_[W - 1 - lm[:, 0], lm[:, 1]], "flipped": np.c_[lm[:, 0], H - 1 - lm[:, 1]],
                     "upside_down": np.c_[W - 1 - lm[:, 0], H - 1 - lm[:, 1]], "20x": lm * 20.0}
            for case, pts in cases.items():
                r = {"photo": path.name, "case": case, **check(mesh, pts, img.shape)}
                hostile.append(r)
                print(f"{case:12s} {path.name}: {r.get('warnings')}", flush=True)
            # the photo itself upside down (and flipped): no face, or a detection that looks upside down
            for case, turned in (("photo_upside_down", img[::-1, ::-1]), ("photo_flipped", img[::-1])):
                faces = find_faces(np.ascontiguousarray(turned), weak_score=WEAK_SCORE, crop_score=CROP_SCORE)
                r = {"photo": path.name, "case": case, "faces": len(faces)}
                if faces:
                    f = faces[0]
                    lmt = f.landmarks
                    r.update(score=round(f.score, 3), **check(mesh, lmt, turned.shape))
                    up, down = orientation_scores(turned, f)
                    r["orientation_scores"] = [round(up, 3), round(down, 3)]
                    if looks_upside_down(turned, f):
                        r["warnings"] = r.get("warnings", []) + ["upside-down photo"]
                    r["warned_or_no_face"] = bool(r.get("warnings"))
                else:
                    r["warned_or_no_face"] = True
                hostile.append(r)
                print(f"{case:18s} {path.name}: {r}", flush=True)
    fitted = [r for r in ordinary if "warnings" in r]
    summary = {
        "ordinary_fitted": len(fitted),
        "ordinary_no_face": sum(1 for r in ordinary if r.get("no_face")),
        "false_alarms": {g: sum(1 for r in fitted if r["group"] == g and r["warnings"])
                         for g in ("portraits", "yalefaces", "CroppedYale")},
        "fitted_per_group": {g: sum(1 for r in fitted if r["group"] == g) for g in ("portraits", "yalefaces", "CroppedYale")},
        "hostile_warned": {c: f"{sum(1 for r in hostile if r['case'] == c and r.get('warnings'))} of "
                              f"{sum(1 for r in hostile if r['case'] == c)}" for c in ("mirrored", "flipped", "upside_down", "20x")},
        "photos_turned_warned_or_no_face": {c: f"{sum(1 for r in hostile if r['case'] == c and r['warned_or_no_face'])} of "
                                               f"{sum(1 for r in hostile if r['case'] == c)}"
                                            for c in ("photo_upside_down", "photo_flipped")},
        "ordinary_max_turned_minus_upright": float(max(r["orientation_scores"][1] - r["orientation_scores"][0]
                                                       for r in fitted if "orientation_scores" in r)),
        "ordinary_max": {k: float(max(abs(r[k]) for r in fitted)) for k in
                         ("residual_iod", "roll_deg", "yaw_deg", "pitch_deg", "outside_fraction", "iod_over_side")},
        "ordinary_min": {"handedness": float(min(r["handedness"] for r in fitted)),
                         "iod_px": float(min(r["iod_px"] for r in fitted))},
        "time_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary, indent=1))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"command": "python benchmarks/plausibility.py " + " ".join(sys.argv[1:]),
                                     "host": platform.node(), "load_average": os.getloadavg(),
                                     "summary": summary, "ordinary": ordinary, "hostile": hostile}, indent=1))


if __name__ == "__main__":
    main()
