"""Benchmark: synthetic stress tests with ground truth (issue 6): cast shadow, saturation, occlusion.

    python benchmarks/stress.py [--methods shbmm,mrf] [--folds K] [--per-fold N] [--json OUT] [--quick]

Faces with known truth (:mod:`solver.synthetic`): each Yale B subject's albedo exemplar (a row of the
SHIPPED model's ``exemplar_albedo`` on its UV texels, i.e. a real face) on the mean ICT face (identity
and expression 0), with normals from its normal PCA (``mean + lambda . components``, lambda drawn per
subject from N(0, (0.5 std)^2), seeded), posed by ``default_pose`` (the jaw 0.55 of the width; pitch 3,
yaw 8, roll -2 degrees) into a 400 x 360 image on a 0.35 gray background and rendered as ``I = clip(rho
h(n) . l)`` (Eq. 20/22) under a key light from the image right plus ambient
(:func:`solver.synthetic.render_face`; the non-skin parts -- eyes, brows, lips, inner mouth -- get a
flat albedo 0.6 on the mesh normals). Damage (defaults of solver.synthetic): ``shadow`` the strip beside the nose on the
side away from the light (x 0.04: every pixel of the mask < 15/255), ``saturation`` a patch on the lit
cheek (+1, clipped: = 255), ``occluder`` a mid-gray textured rectangle over the mouth (values kept in
[20, 235] / 255, so NOT caught by the 15 / 240 thresholds), ``occluder_black`` a flat black one, and
``none`` as the control.

Fair model: the shipped model contains every subject, so each face is decomposed with the
leave-subjects-out FOLD model (benchmarks/common.py) that was built without that subject (the folds
of recognition.py and transfer.py; cached in benchmarks/cache). ``decompose(image, model=fold_model,
landmarks=exact projected landmarks, method=m)`` for each method.

Scores (:func:`solver.synthetic.evaluate`), over the SKIN = the truth's skin pixels (``face.skin``) the
decomposition covers, less a rim of 0.05 inter-ocular distances along the skin's border (the face
outline and the edges of the eyes, brows and lips: mixed pixels). The skin only, because the other
parts have no statistical albedo in the model or in the rendering: their synthetic albedo is flat and
their normals are the mesh's, and decompose relights them by their shading ratio instead of estimating
them, so they say nothing about either method (and mrf gives them W = 0 by construction). The albedo
RMSE over all covered pixels (``face``: the whole face less the rim) is kept in the records as
``face_outside_albedo_rmse``.

* ``inside``: the damage mask (where the damage is complete); ``outside``: the face less every pixel the
  damage changed (a shadow's or highlight's soft edge is in neither);
* albedo RMSE (gray levels, 0-255) of ``d.albedo`` (shbmm: the delit face of Eq. 13; mrf: rho) after
  ONE least-squares gain per channel fitted on the ``outside`` pixels: the image model fixes albedo and
  lighting only up to a factor (``rho l = (k rho)(l / k)``), so the gain that best maps the estimate
  onto the truth on the undamaged face is applied before comparing (both inside and outside);
* normal angular error (degrees, mean) of ``d.normals``;
* lighting error: the estimated lighting's irradiance on the true normals relative to the truth's
  (same gain), ``||h(n) . l_est / k - h(n) . l|| / ||h(n) . l||``;
* for mrf, the share of pixels it gave the weight ``W = 0`` of Eq. 20 (thresholded shadow / saturation,
  and its occlusion test) inside the damage and on the undamaged face (``d.weights``);
* ``iterations`` (``d.iterations``: Algorithm 1's for shbmm, Algorithm 2's for mrf) and seconds
  (the ``shbmm`` and ``mrf`` stages of ``d.timings``, and the whole decompose).

Means over the subjects per damage and method; ``mrf_wins_inside`` counts the faces where mrf's albedo
RMSE inside the damage is below shbmm's. Writes benchmarks/results/stress.json unless --json names
another file.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (first: it limits BLAS to one thread before numpy loads)

import numpy as np  # noqa: E402
from solver import synthetic as S  # noqa: E402
from solver.decompose import decompose  # noqa: E402
from solver.model.face_model import load_model  # noqa: E402
from solver.sh import lighting_from_direction  # noqa: E402

SHAPE = (400, 360)
POSE_ANGLES = {"pitch": 3.0, "yaw": 8.0, "roll": -2.0}   # degrees, for default_pose
FACE_FRACTION = 0.55                     # default_pose: the jaw (landmarks 0-16) 0.55 of the width
LIGHT_DIR = (0.45, 0.25, 0.85)           # toward the light: image right, a little up, front
LIGHTING = lighting_from_direction(LIGHT_DIR, color=1.0, intensity=0.75, ambient=0.25)   # (9, 1): gray
NORMAL_SPREAD = 0.5                      # lambda ~ N(0, (NORMAL_SPREAD * std)^2)
DAMAGES = {
    "none": "undamaged (control)",
    "shadow": "cast shadow beside the nose, away from the light (x 0.04, < 15/255)",
    "saturation": "saturated patch on the lit cheek (clipped to 255)",
    "occluder": "mid-gray textured rectangle over the mouth (in [20, 235]/255: not thresholded)",
    "occluder_black": "flat black rectangle over the mouth",
}
METRICS = ("albedo_rmse", "normal_deg")


def synthetic_face(shipped, subject: str, seed: int = 0) -> S.SyntheticFace:
    """The benchmark's rendering of ``subject`` (its exemplar of the shipped model)."""
    k = shipped.subjects.index(subject)
    rng = np.random.default_rng(seed + k)
    lam = rng.normal(size=shipped.normals.std.size) * shipped.normals.std * NORMAL_SPREAD
    pose = S.default_pose(shipped, SHAPE, face_fraction=FACE_FRACTION, **POSE_ANGLES)
    return S.render_face(shipped, albedo=k, normal_coeffs=lam, lighting=LIGHTING, pose=pose, shape=SHAPE)


def damaged(face: S.SyntheticFace, damage: str):
    """(image, mask, changed) for one damage of :data:`DAMAGES`."""
    side_away = -1 if LIGHT_DIR[0] > 0 else 1
    if damage == "none":
        img, mask = face.image, np.zeros(face.coverage.shape, bool)
    elif damage == "shadow":
        img, mask = S.cast_shadow(face.image, face.landmarks, side=side_away)
    elif damage == "saturation":
        img, mask = S.saturate(face.image, face.landmarks, side=-side_away)
    elif damage == "occluder":
        img, mask = S.occlude(face.image, face.landmarks)
    elif damage == "occluder_black":
        img, mask = S.occlude(face.image, face.landmarks, value=0.0, texture=0.0)
    else:
        raise SystemExit(f"unknown damage {damage!r}; choose from {', '.join(DAMAGES)}")
    changed = img != face.image
    return img, mask, changed if changed.ndim == 2 else changed.any(axis=-1)


def run_case(face, damage, model, method) -> dict:
    img, mask, changed = damaged(face, damage)
    t = time.perf_counter()
    d = decompose(img, model=model, landmarks=face.landmarks, method=method)
    seconds = time.perf_counter() - t
    skin = dataclasses.replace(face, coverage=face.skin)     # score the skin only (module docstring)
    r = S.evaluate(d, skin, mask, changed=changed)
    whole = S.evaluate(d, face, mask, changed=changed)
    r["face_outside_albedo_rmse"] = whole["outside"]["albedo_rmse"]
    W = getattr(d, "weights", None)                # mrf: the weights W of Eq. 20 it used, per face pixel
    if W is not None:
        w = np.ones(face.coverage.size)
        w[d.face_index] = np.asarray(W).min(axis=-1) if np.ndim(W) == 2 else np.asarray(W)
        w = w.reshape(face.coverage.shape)
        on = d.coverage & face.skin
        inside, outside = mask & on, on & ~changed
        r["w0_inside"] = round(float((w[inside] == 0).mean()), 4) if inside.any() else None
        r["w0_outside"] = round(float((w[outside] == 0).mean()), 4)
    r.update(iterations=d.iterations, seconds=round(seconds, 3),
             stage_seconds={k: round(float(v), 3) for k, v in d.timings.items() if k in ("shbmm", "mrf")},
             converged=d.converged)
    return r


def summarize(records, methods) -> dict:
    out = {}
    for dmg in DAMAGES:
        row = {}
        for m in methods:
            rs = [r[m] for r in records if r["damage"] == dmg and m in r]
            if not rs:
                continue
            e = {}
            for where in ("inside", "outside"):
                for met in METRICS:
                    v = [x[where][met] for x in rs if x[where][met] is not None]
                    e[f"{where}_{met}"] = round(float(np.mean(v)), 3) if v else None
            e["lighting_rel_error"] = round(float(np.mean([x["lighting_rel_error"] for x in rs])), 4)
            v = [x["face_outside_albedo_rmse"] for x in rs if x.get("face_outside_albedo_rmse") is not None]
            e["face_outside_albedo_rmse"] = round(float(np.mean(v)), 3) if v else None
            it = [x["iterations"] for x in rs if x["iterations"] is not None]
            e["iterations_mean"] = round(float(np.mean(it)), 2) if it else None
            e["iterations_max"] = int(max(it)) if it else None
            e["seconds_mean"] = round(float(np.mean([x["seconds"] for x in rs])), 3)
            st = [x["stage_seconds"].get(m) for x in rs if x["stage_seconds"].get(m) is not None]
            e["stage_seconds_mean"] = round(float(np.mean(st)), 3) if st else None
            for key in ("w0_inside", "w0_outside"):
                v = [x[key] for x in rs if x.get(key) is not None]
                e[key] = round(float(np.mean(v)), 4) if v else None
            e["n"] = len(rs)
            row[m] = e
        if "mrf" in methods and "shbmm" in methods and dmg != "none":
            pairs = [(r["mrf"]["inside"]["albedo_rmse"], r["shbmm"]["inside"]["albedo_rmse"])
                     for r in records if r["damage"] == dmg and "mrf" in r and "shbmm" in r]
            row["mrf_wins_inside"] = f"{sum(a < b for a, b in pairs)}/{len(pairs)}"
            pairs = [(r["mrf"]["outside"]["albedo_rmse"], r["shbmm"]["outside"]["albedo_rmse"])
                     for r in records if r["damage"] == dmg and "mrf" in r and "shbmm" in r]
            row["mrf_within_20pct_outside"] = f"{sum(a <= 1.2 * b for a, b in pairs)}/{len(pairs)}"
        out[dmg] = row
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    C.add_method_arguments(ap, "stress.json")
    ap.add_argument("--per-fold", type=int, default=0, help="subjects per fold (default 0: all)")
    ap.add_argument("--quick", action="store_true", help="smoke test: fold 0, its first 2 subjects")
    args = ap.parse_args(argv)
    methods = C.parse_methods(args.methods)
    t0 = time.perf_counter()
    code = C.provenance()
    shipped = load_model()
    folds = C.make_folds(C.subject_names(args.data), args.folds)
    if args.quick:
        folds, args.per_fold = folds[:1], 2
    records, fold_info = [], []
    for i, (test, train) in enumerate(folds):
        model, build_s, cached = C.fold_model(i, train, args.data)
        subjects = [s for s in test if s in shipped.subjects]
        if args.per_fold:
            subjects = subjects[:args.per_fold]
        fold_info.append({"fold": i, "test_subjects": subjects, "train_subjects": train,
                          "model_cached": cached, "model_build_seconds": round(build_s, 1)})
        for s in subjects:
            face = synthetic_face(shipped, s)
            for dmg in DAMAGES:
                rec = {"fold": i, "subject": s, "damage": dmg}
                for m in methods:
                    rec[m] = run_case(face, dmg, model, m)
                records.append(rec)
                print(f"  fold {i} {s} {dmg:15s} " + "  ".join(
                    f"{m}: in {_f(rec[m]['inside']['albedo_rmse'])} out {_f(rec[m]['outside']['albedo_rmse'])}"
                    f" ({rec[m]['iterations']} it, {rec[m]['seconds']:.2f} s)" for m in methods), flush=True)
    summary = summarize(records, methods)
    total_s = time.perf_counter() - t0

    n_faces = len({r["subject"] for r in records})
    print(f"\nsynthetic stress, {n_faces} held-out exemplars, {SHAPE[1]}x{SHAPE[0]} px, exact landmarks, "
          f"fold models; scored on the skin; albedo RMSE in gray levels after one LS gain per channel "
          f"(fitted outside the damage), normals in degrees, means over faces")
    head = (f"{'damage':15s} {'method':6s} {'alb in':>7s} {'alb out':>7s} {'nrm in':>7s} {'nrm out':>7s} "
            f"{'light':>6s} {'iter':>5s} {'stage s':>7s} {'total s':>7s} {'alb face':>8s}")
    print(head)
    for dmg, row in summary.items():
        for m in methods:
            if m not in row:
                continue
            e = row[m]
            print(f"{dmg:15s} {m:6s} {_f(e['inside_albedo_rmse'])} {_f(e['outside_albedo_rmse'])} "
                  f"{_f(e['inside_normal_deg'])} {_f(e['outside_normal_deg'])} {e['lighting_rel_error']:6.3f} "
                  f"{_f(e['iterations_mean'], 5, 1)} {_f(e['stage_seconds_mean'], 7, 2)} "
                  f"{e['seconds_mean']:7.2f} {_f(e['face_outside_albedo_rmse'], 8)}")
        if "mrf_wins_inside" in row:
            print(f"{'':15s} mrf albedo better inside on {row['mrf_wins_inside']} faces, within 20% of "
                  f"shbmm outside on {row['mrf_within_20pct_outside']}")
        w0 = row.get("mrf", {})
        if w0.get("w0_outside") is not None:
            print(f"{'':15s} mrf W = 0 (shadow / saturated / occluded) on "
                  + (f"{100 * w0['w0_inside']:.1f} % of the damage, " if w0.get("w0_inside") is not None else "")
                  + f"{100 * w0['w0_outside']:.1f} % of the undamaged face")
    print(f"total time {total_s:.0f} s")

    result = {"benchmark": "stress", "command": C.command(), "machine": C.machine(), "code": code,
              "seconds": round(total_s, 1), "quick": args.quick, "methods": methods,
              "setup": {"image_hw": list(SHAPE), "pose": pose_dict(shipped), "face_fraction": FACE_FRACTION,
                        "scored_on": "skin (face.skin less the rim); face_outside_albedo_rmse: all covered", "light_direction": list(LIGHT_DIR),
                        "lighting": LIGHTING.ravel().round(5).tolist(), "normal_spread_std": NORMAL_SPREAD,
                        "rim_iod": 0.05, "albedo_scale": "one least-squares gain per channel on the face "
                        "pixels the damage did not change", "model": "leave-subjects-out fold model "
                        "without the subject; exemplar albedo from the shipped model"},
              "damages": DAMAGES, "summary": summary, "folds": fold_info, "records": records}
    C.write_json(args.json, result)
    return 0


def pose_dict(model) -> dict:
    return S.default_pose(model, SHAPE, face_fraction=FACE_FRACTION, **POSE_ANGLES).as_dict()


def _f(v, width: int = 7, digits: int = 2) -> str:
    return f"{'-':>{width}s}" if v is None else f"{v:{width}.{digits}f}"


if __name__ == "__main__":
    sys.exit(main())
