"""Benchmark: the relit photo inside synthetic damage, per relight mode (issue 12).

    python benchmarks/stress_relight.py [--folds K] [--per-fold N] [--json OUT] [--quick]

The faces, damages and fold models of ``benchmarks/stress.py`` (each Yale B subject's exemplar albedo
rendered on the mean ICT face under a key light from the image right plus ambient, 400 x 360; cast shadow,
saturated patch, mid-gray and black occluders, and no damage; decomposed with exact landmarks by the
fold model built without that subject). Each damaged photo is decomposed once (``method="mrf"``) and
relit to a NEW light (from the image left, :data:`TARGET`) in each mode:

* ``hybrid`` (the default), ``eq22`` (the paper's Eq. 22 with the Gaussian detail), ``ratio`` (the shading
  ratio on the recovered geometry everywhere: what ``hybrid`` does outside the damage), and ``shbmm``
  (Algorithm 1's decomposition relit by Eq. 16, the ratio image);

against the truth: the UNDAMAGED face rendered under the new light (the same albedo and normals), after one
least-squares gain fitted on the undamaged skin (the albedo / lighting scale is free). RMSE in gray
levels over the damage's skin pixels (``inside``), over the rest of the skin (``outside``), and the
self-relight error (relit to the photo's own estimated lighting against the damaged photo) on the
undamaged skin. Note what each damage means for a relight: inside a cast shadow or a clipped highlight the
truth is the lit skin (re-synthesis wins); a gray occluder the thresholds do not catch is an object in front
of the face, which ``hybrid`` keeps (so it scores the occluder against skin it hides). Means over the
subjects. Writes benchmarks/results/stress_relight.json unless --json names another file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (first: one BLAS thread before numpy loads)
from benchmarks import stress as ST  # noqa: E402

import numpy as np  # noqa: E402
from solver import synthetic as S  # noqa: E402
from solver.decompose import decompose  # noqa: E402
from solver.relight import relight  # noqa: E402
from solver.model.face_model import load_model  # noqa: E402
from solver.sh import lighting_from_direction  # noqa: E402
from solver.relight.hybrid import resynthesized

#: The new light: from the image left (the side the key light did not come from), a little up, front.
TARGET = lighting_from_direction((-0.55, 0.2, 0.8), color=1.0, intensity=0.75, ambient=0.25)
MODES = ("hybrid", "eq22", "ratio", "shbmm")


def _rmse(a, b, where) -> float | None:
    return round(float(np.sqrt(np.mean((a[where] - b[where]) ** 2)) * 255), 2) if where.any() else None


def run_case(shipped, face, damage, model) -> dict:
    img, mask, changed = ST.damaged(face, damage)
    truth = S.render_face(shipped, albedo=shipped.subjects.index(face.exemplar),
                          normal_coeffs=None if face.exemplar is None else _lam(shipped, face.exemplar),
                          lighting=TARGET, pose=face.pose, shape=ST.SHAPE).image
    d_mrf = decompose(img, model=model, landmarks=face.landmarks, method="mrf")
    d_shb = decompose(img, model=model, landmarks=face.landmarks, method="shbmm")
    inside = mask & face.skin & d_mrf.coverage
    outside = face.skin & ~changed & d_mrf.coverage
    out = {"inside_pixels": int(inside.sum())}
    for mode in MODES:
        d = d_shb if mode == "shbmm" else d_mrf
        m = "ratio" if mode == "shbmm" else mode
        if mode == "ratio":      # the shading ratio everywhere: hybrid with nothing re-synthesized
            r = _ratio_everywhere(d, TARGET)
        else:
            r = relight(d, TARGET, mode=m)
        k = S.albedo_scale(r, truth, outside)[0]
        same = relight(d, d.lighting, mode=None if mode == "ratio" else m) if mode != "ratio" else \
            _ratio_everywhere(d, d.lighting)
        out[mode] = {"inside": _rmse(k * r, truth, inside), "outside": _rmse(k * r, truth, outside),
                     "self_outside": _rmse(same, img, outside)}
    out["resynthesized_inside"] = round(float(_full(d_mrf, resynthesized(d_mrf))[inside].mean()), 3) \
        if inside.any() else None
    return out


def _lam(shipped, subject):
    k = shipped.subjects.index(subject)
    rng = np.random.default_rng(k)                       # as stress.synthetic_face(seed=0)
    return rng.normal(size=shipped.normals.std.size) * shipped.normals.std * ST.NORMAL_SPREAD


def _full(d, values):
    H, W = d.image.shape[:2]
    out = np.zeros(H * W, dtype=bool)
    out[d.face_index] = values
    return out.reshape(H, W)


def _ratio_everywhere(d, lighting):
    """The shading ratio on the MRF geometry on every face pixel (``relight_weights`` 1 everywhere)."""
    import dataclasses

    ones = np.ones(d.face_index.size, dtype=np.float32)
    return relight(dataclasses.replace(d, recovered=dataclasses.replace(d.recovered, ratio_weight=ones)), lighting,
                   mode="eq22")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--per-fold", type=int, default=0, help="subjects per fold (default 0: all)")
    ap.add_argument("--json", type=Path, default=C.RESULTS / "stress_relight.json")
    ap.add_argument("--quick", action="store_true", help="smoke test: fold 0, its first 2 subjects")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    shipped = load_model()
    folds = C.make_folds(C.subject_names(), args.folds)
    if args.quick:
        folds, args.per_fold = folds[:1], 2
    rows = []
    for i, (test, train) in enumerate(folds):
        model, _, _ = C.fold_model(i, train)
        for subject in test[:args.per_fold or None]:
            face = ST.synthetic_face(shipped, subject)
            for damage in ST.DAMAGES:
                r = run_case(shipped, face, damage, model)
                rows.append({"subject": subject, "damage": damage, **r})
                print(subject, damage, {m: r[m]["inside"] for m in MODES}, flush=True)
    summary = {}
    for damage in ST.DAMAGES:
        rs = [r for r in rows if r["damage"] == damage]
        summary[damage] = {m: {k: (round(float(np.mean([r[m][k] for r in rs if r[m][k] is not None])), 2)
                                   if any(r[m][k] is not None for r in rs) else None)
                               for k in ("inside", "outside", "self_outside")} for m in MODES}
        ins = [r for r in rs if r["hybrid"]["inside"] is not None]
        summary[damage]["hybrid_beats_shbmm_inside"] = sum(r["hybrid"]["inside"] < r["shbmm"]["inside"] for r in ins)
        summary[damage]["hybrid_within_10pct_of_eq22_inside"] = sum(
            r["hybrid"]["inside"] <= 1.1 * r["eq22"]["inside"] for r in ins)
        summary[damage]["faces"] = len(rs)
    print(f"\n{'damage':16s}" + "".join(f"{m:>22s}" for m in MODES))
    for damage, s in summary.items():
        print(f"{damage:16s}" + "".join(f"{str(s[m]['inside']) + ' / ' + str(s[m]['outside']):>22s}" for m in MODES))
    C.write_json(args.json, {"benchmark": "stress_relight", "command": C.command(), "machine": C.machine(),
                             "provenance": C.provenance(), "target_lighting": TARGET.tolist(),
                             "summary": summary, "rows": rows, "seconds": round(time.perf_counter() - t0, 1)})
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
