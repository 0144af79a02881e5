"""Benchmark: delighting invariance on the cropped Extended Yale B (paper Sec. 8.2, Fig. 10).

    python benchmarks/invariance.py [--methods shbmm,mrf] [--data DIR] [--json OUT] [--folds K] [--quick]

The paper delights 40 photos of one CMU-PIE subject and reports a per-pixel variation of the delit
images of 6.73 intensity levels against 26.32 for the photos themselves (ratio 0.26). Here, on the
leave-subjects-out folds of recognition.py (each subject decomposed by the fold model built without
it; benchmarks/common.py), for every Yale B subject and each method:

* every single-light photo of the subject (subsets 1-5, ``.bad`` and ambient skipped; 64 for most) is
  decomposed (the frontal-landmark fallback of recognition.py when no face is detected; counted) and
  delit: ``delight(d)`` (shbmm: Eq. 13, the model albedo times photo / shading; mrf: the recovered
  albedo rho), composited into the crop through the feathered mask;
* the face ellipse of the subject, from the landmarks of its frontal photo A+000E+00 (the crops of one
  subject are aligned to within a few pixels): centre ``x`` = the mean landmark x, centre ``y`` midway
  between the brows' top (landmarks 17-26) and the chin (8); semi-axes 0.45 x the jaw width (0-16) and
  0.45 x the brow-to-chin height; intersected with the crop and with the pixels the frontal photo's
  decomposition covers with its full feathered mask (so every method is scored on the same pixels);
* per pixel of the ellipse the standard deviation across the photos (gray levels, 0-255) of the delit
  images and of the photos; their means over the ellipse, and the ratio delit / photos;
* the same over the ellipse's SKIN only (``*_skin`` keys: the frontal decomposition's skin pixels, about
  77 % of the ellipse): the rest of the ellipse is the eyes, brows and lips, which have no statistical
  albedo in the model, so neither method estimates an albedo there (their delit values follow the
  photo's shading ratio and keep much of its lighting).

Two delit variants: ``raw`` as delight() returns it, and ``normalised``: each delit image scaled so its
mean in the ellipse equals the mean of ALL the subject's photos there (one gain per photo: the albedo
/ lighting scale ambiguity leaves the delit image's overall level free, and this removes it without
touching its spatial variation). The photos are never normalised. Each also for subsets 1-3 only
(the moderate lights). Photos that fail even with the fallback are left out and counted.
Writes benchmarks/results/invariance.json unless --json names another file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (first: it limits BLAS to one thread before numpy loads)

import numpy as np  # noqa: E402
from solver.decompose import delight  # noqa: E402
from solver.errors import RelightError  # noqa: E402

#: Paper, Sec. 8.2 (CMU-PIE, one subject, 40 photos): variation of the delit images and of the photos.
PAPER = {"delit": 6.73, "photos": 26.32, "ratio": round(6.73 / 26.32, 3)}
VARIANTS = ("raw", "normalised")
GROUPS = {"all": (1, 2, 3, 4, 5), "subsets_1_3": (1, 2, 3)}


def subject_ellipse(landmarks, coverage_full, shape=C.CROP_SHAPE) -> np.ndarray:
    """The face ellipse of a subject from its frontal landmarks (see the module docstring)."""
    lm = np.asarray(landmarks, dtype=np.float64)
    top = lm[17:27, 1].min()
    chin = lm[8, 1]
    cx, cy = lm[:, 0].mean(), 0.5 * (top + chin)
    ax = 0.45 * (lm[16, 0] - lm[0, 0])
    ay = 0.45 * (chin - top)
    return C.ellipse_mask(shape, (cx, cy), (ax, ay)) & coverage_full


def variation(stack, ellipse, normalise: bool, photos_mean: float | None = None) -> float:
    """Mean over the ellipse of the per-pixel std across the stack (n, H, W), in gray levels."""
    X = stack[:, ellipse].astype(np.float64)                     # (n, P)
    if normalise:
        X = X * (photos_mean / np.maximum(X.mean(axis=1, keepdims=True), 1e-9))
    return float(X.std(axis=0).mean() * 255.0)


def run_subject(subject, dec, methods, say):
    photos = C.photos_of(subject, dec.data)
    frontal = C.frontal_of(photos)
    images, delit, subsets, failures, fallbacks = [], {m: [] for m in methods}, [], [], 0
    ellipse = skin = None
    for p in photos:
        try:
            d, fb = dec(p)
            ds = {methods[0]: d}
            for m in methods[1:]:
                ds[m] = dec.again(d, p, m)
        except (RelightError, ValueError) as exc:
            failures.append(f"{subject}_{p.tag}: {exc.__class__.__name__}: {exc}")
            continue
        fallbacks += int(fb)
        if p is frontal:
            ellipse = subject_ellipse(d.landmarks, d.mask >= 0.999, d.image.shape)
            skin = np.zeros(d.coverage.size, bool)
            skin[d.face_index[d.region.skin]] = True
            skin = skin.reshape(d.coverage.shape) & ellipse
        images.append(np.asarray(d.image, dtype=np.float32))
        for m in methods:
            delit[m].append(np.asarray(delight(ds[m]), dtype=np.float32))
        subsets.append(p.subset)
    if ellipse is None:
        raise SystemExit(f"{subject}: the frontal photo could not be decomposed")
    I = np.stack(images)
    subsets = np.array(subsets)
    out = {"subject": subject, "photos": int(len(images)), "fallbacks": fallbacks, "failures": failures,
           "ellipse_pixels": int(ellipse.sum()), "skin_pixels": int(skin.sum())}
    for g, subs in GROUPS.items():
        sel = np.isin(subsets, subs)
        row = {"photos": int(sel.sum())}
        for suffix, region in (("", ellipse), ("_skin", skin)):
            mean_I = float(I[sel][:, region].mean())
            row[f"photo_std{suffix}"] = round(variation(I[sel], region, False), 3)
            for m in methods:
                D = np.stack(delit[m])[sel]
                for v in VARIANTS:
                    s = variation(D, region, v == "normalised", mean_I)
                    row[f"{m}_{v}_std{suffix}"] = round(s, 3)
                    row[f"{m}_{v}_ratio{suffix}"] = round(s / max(row[f"photo_std{suffix}"], 1e-9), 4)
        out[g] = row
    r = out["all"]
    say(f"  {subject}: {len(images)} photos ({fallbacks} fallbacks, {len(failures)} failed), "
        f"photos {r['photo_std']:.2f}, " + ", ".join(
            f"{m} {r[f'{m}_raw_std']:.2f} / norm {r[f'{m}_normalised_std']:.2f}" for m in methods))
    return out


def summarize(subjects, methods) -> dict:
    out = {}
    for g in GROUPS:
        rows = [s[g] for s in subjects]
        e = {"subjects": len(rows), "photos": int(sum(r["photos"] for r in rows))}
        for x in ("", "_skin"):
            e[f"photo_std{x}"] = round(float(np.mean([r[f"photo_std{x}"] for r in rows])), 3)
            for m in methods:
                for v in VARIANTS:
                    e[f"{m}_{v}_std{x}"] = round(float(np.mean([r[f"{m}_{v}_std{x}"] for r in rows])), 3)
                    e[f"{m}_{v}_ratio{x}"] = round(float(np.mean([r[f"{m}_{v}_ratio{x}"] for r in rows])), 4)
        out[g] = e
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    C.add_method_arguments(ap, "invariance.json")
    ap.add_argument("--quick", action="store_true", help="smoke test: fold 0, its first 2 subjects")
    args = ap.parse_args(argv)
    methods = C.parse_methods(args.methods)
    t0 = time.perf_counter()
    code = C.provenance()
    folds = C.make_folds(C.subject_names(args.data), args.folds)
    if args.quick:
        folds = [(folds[0][0][:2], folds[0][1])]
    subjects, fold_info = [], []
    for i, (test, train) in enumerate(folds):
        model, build_s, cached = C.fold_model(i, train, args.data)
        dec = C.RobustDecomposer(model, args.data, method=methods[0], store=C.decomposition_store(train))
        t = time.perf_counter()
        for s in test:
            subjects.append(run_subject(s, dec, methods, lambda msg: print(msg, flush=True)))
        n = sum(r["photos"] for r in subjects[-len(test):])
        fold_info.append({"fold": i, "test_subjects": test, "train_subjects": train, "model_cached": cached,
                          "model_build_seconds": round(build_s, 1), "seconds": round(time.perf_counter() - t, 1),
                          "decompose_seconds_mean": {
                              methods[0]: round(dec.seconds / max(dec.count, 1), 3),
                              **{m: round(dec.method_seconds[m] / max(dec.method_count[m], 1), 3)
                                 for m in dec.method_seconds}},
                          "fallback_photos": dec.fallback_tags,
                          "decompositions_reused": dec.reused})
        print(f"fold {i}: {len(test)} subjects, {n} photos in {time.perf_counter() - t:.0f} s", flush=True)
    summary = summarize(subjects, methods)
    total_s = time.perf_counter() - t0

    print(f"\ndelighting invariance: per-pixel std across a subject's photos, mean over its face ellipse, "
          f"gray levels; means over {len(subjects)} subjects ({len(folds)} fold(s), fold models)")
    for g, e in summary.items():
        for x, where in (("", "ellipse"), ("_skin", "ellipse, skin only")):
            print(f"\n{g}, {where} ({e['photos']} photos): photos {e[f'photo_std{x}']:.2f}")
            print(f"  {'method':8s} {'raw std':>8s} {'ratio':>7s} {'norm std':>9s} {'ratio':>7s}")
            for m in methods:
                print(f"  {m:8s} {e[f'{m}_raw_std{x}']:8.2f} {e[f'{m}_raw_ratio{x}']:7.3f} "
                      f"{e[f'{m}_normalised_std{x}']:9.2f} {e[f'{m}_normalised_ratio{x}']:7.3f}")
    print(f"  paper (CMU-PIE, one subject, 40 photos, SHBMM): delit {PAPER['delit']} vs photos "
          f"{PAPER['photos']} (ratio {PAPER['ratio']})")
    fb = sum(s["fallbacks"] for s in subjects)
    fails = [x for s in subjects for x in s["failures"]]
    print(f"photos needing the landmark fallback: {fb}; failed (left out): {len(fails)}"
          + (": " + "; ".join(fails[:5]) if fails else ""))
    print(f"total time {total_s:.0f} s")

    result = {"benchmark": "invariance", "command": C.command(), "machine": C.machine(), "code": code,
              "seconds": round(total_s, 1), "quick": args.quick, "n_folds": args.folds, "methods": methods,
              "protocol": "per subject: std across its photos of delight(d) per pixel, mean over the "
                          "subject's face ellipse, divided by the same of the photos",
              "normalised": "each delit image scaled so its ellipse mean equals the mean of all the "
                            "subject's photos in the ellipse",
              "skin": "*_skin keys: the same over the ellipse's skin pixels only (the frontal "
                      "decomposition's skin; the eyes, brows and lips left out)",
              "paper_sec_8_2": PAPER, "summary": summary, "fallbacks": fb, "failures": fails,
              "folds": fold_info, "subjects": subjects}
    C.write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
