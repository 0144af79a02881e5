"""Benchmark: face recognition on the cropped Extended Yale B, the paper's protocol (Sec. 5.2, 7.2, Fig. 9).

    python benchmarks/recognition.py [--data DIR] [--json OUT] [--folds K] [--quick]

Leave-subjects-out folds (benchmarks/common.py: the 28 subjects dealt round-robin into K = 3 folds of
10 / 9 / 9; each fold's model is built from the other subjects only). In a fold the gallery is each test
subject's A+000E+00 photo and the probes are all its other photos; each probe is given the identity of
its nearest gallery image. Error rates (%) per lighting subset 1-5, (1, 2) combined and overall, summed
over the folds (total errors / total probes), for:

* raw photo correlation -- normalized cross-correlation (NCC) of the photos inside the fixed face
  ellipse (headline; centre (84, 100), semi-axes (60, 80) on the 192 x 168 crop), and of the whole crops;
* SHB parameters gamma (Sec. 5.2) -- Euclidean distance of gamma / model.shb.std (headline), and the
  cosine of the same whitened vectors;
* delit-image correlation (Eq. 13, ``delight(d)``) -- NCC inside the ellipse (headline), and inside
  the pixels both decompositions cover (the model covers the whole face: 97-100 % of the crop, about
  twice the ellipse);
* relit-image correlation (Sec. 7.2 with the SHBMM instead of the MRF): every photo relit
  (``relight(d, frontal, mode="ratio")``, Eq. 16) to one frontal lighting, the mean lighting estimated on
  the fold's gallery photos; NCC inside the ellipse;
* (d) MRF relit-image correlation (Sec. 7.2 as the paper does it): every photo decomposed with
  ``method="mrf"`` (Algorithm 2, from the same landmarks as its SHBMM decomposition) and relit with
  ``relight(d, frontal, mode="eq22")`` (Eq. 22 with the Gaussian ratio detail) to the mean mrf lighting
  of the fold's gallery photos; NCC inside the ellipse. The same with ``mode="hybrid"`` (the library's
  default relight of an mrf decomposition: the shading ratio on the MRF's normals where the photo is
  reliable, Eq. 22 where it lost the face). Also the MRF delit image (``delight(d)`` = rho) NCC inside
  the ellipse. These rows are measured when ``"mrf"`` is in ``solver.decompose.METHODS``
  (``--no-mrf`` skips them). The relight modes are explicit, so a row does not change when the
  library's default mode does;
* the relit rows once more with ONE fixed frontal light for every photo and fold instead of the
  gallery's mean estimate, ``lighting_from_direction((0, 0, 1))`` (:data:`FIXED_FRONTAL`): the
  estimated lightings trade their constant term against the ``n_z`` term (nearly collinear over a
  face's normals), so their mean is not one well-defined light for every subject.

The paper's Fig. 9 "Correlation" row (Yale B, 10 subjects) is 0.0 / 23.3 / 73.6 % for subsets
(1, 2) / 3 / 4, and its MRF relit-image rate 0.0 / 0.0 / 0.1 %; its gamma and delit-image results are
on CMU-PIE (Fig. 5), not Yale B.
Writes benchmarks/results/recognition.json unless --json names another file.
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
from solver.decompose import METHODS as AVAILABLE, delight  # noqa: E402
from solver.relight.core import relight  # noqa: E402
from solver.errors import RelightError  # noqa: E402
from solver.sh import lighting_from_direction  # noqa: E402

METHODS = {
    "raw_ellipse": "raw photo NCC, face ellipse",
    "raw_full": "raw photo NCC, whole 192x168 crop",
    "gamma_euclid": "gamma / shb.std, Euclidean distance",
    "gamma_cosine": "gamma / shb.std, cosine",
    "delit_ellipse": "delit image NCC, face ellipse",
    "delit_coverage": "delit image NCC, pixels both cover",
    "relit_ellipse": "relit to frontal light, NCC, ellipse",
    "relit_fixed_ellipse": "relit to fixed light (0,0,1), NCC",
}
MRF_METHODS = {
    "mrf_delit_ellipse": "MRF delit image (rho) NCC, ellipse",
    "mrf_relit_ellipse": "(d) MRF relit to frontal (Eq. 22), NCC",
    "mrf_relit_fixed_ellipse": "(d) MRF relit to fixed light (0,0,1)",
    "mrf_hybrid_relit_ellipse": "MRF hybrid relit to frontal, NCC",
    "mrf_hybrid_relit_fixed_ellipse": "MRF hybrid relit to fixed light (0,0,1)",
}
#: The relight mode of each method's relit rows (explicit: the library's default may change).
SHBMM_MODE, MRF_MODE, MRF_HYBRID_MODE = "ratio", "eq22", "hybrid"
#: The fixed frontal light of the ``*_relit_fixed_ellipse`` rows (a unit light toward the camera).
FIXED_FRONTAL = lighting_from_direction((0.0, 0.0, 1.0), color=1.0)
HEADLINE = ("raw_ellipse", "gamma_euclid", "delit_ellipse", "relit_ellipse", "mrf_relit_ellipse")
#: Paper, Fig. 9 (Yale B): the MRF-based relit-image correlation error rate (%).
PAPER_FIG9_MRF = {"1,2": 0.0, "3": 0.0, "4": 0.1}
GROUPS = (1, 2, 3, 4, 5, (1, 2), (1, 2, 3, 4, 5))


class Features:
    """What one photo contributes to the comparisons."""

    def __init__(self, d, std, lighting, ellipse, d_mrf=None, lighting_mrf=None):
        self.raw = np.asarray(d.image, dtype=np.float64)
        g = np.asarray(d.shbmm.result.gamma, dtype=np.float64) / std
        self.gamma = g
        self.gamma_unit = g / max(np.linalg.norm(g), 1e-12)
        self.delit = np.asarray(delight(d), dtype=np.float64)
        self.coverage = d.coverage
        self.relit = None if lighting is None else np.asarray(relight(d, lighting, mode=SHBMM_MODE),
                                                              dtype=np.float64)
        self.raw_e = C.ncc_rows(self.raw[ellipse])
        self.raw_f = C.ncc_rows(self.raw.ravel())
        self.delit_e = C.ncc_rows(self.delit[ellipse])
        self.relit_e = None if self.relit is None else C.ncc_rows(self.relit[ellipse])
        self.relit_fixed_e = C.ncc_rows(
            np.asarray(relight(d, FIXED_FRONTAL, mode=SHBMM_MODE), dtype=np.float64)[ellipse])
        self.mrf_delit_e = self.mrf_relit_e = self.mrf_relit_fixed_e = None
        self.mrf_hybrid_relit_e = self.mrf_hybrid_relit_fixed_e = None
        if d_mrf is not None:
            self.mrf_delit_e = C.ncc_rows(np.asarray(delight(d_mrf), dtype=np.float64)[ellipse])

            def relit(L, mode):
                return C.ncc_rows(np.asarray(relight(d_mrf, L, mode=mode), dtype=np.float64)[ellipse])

            if lighting_mrf is not None:
                self.mrf_relit_e = relit(lighting_mrf, MRF_MODE)
                self.mrf_hybrid_relit_e = relit(lighting_mrf, MRF_HYBRID_MODE)
            self.mrf_relit_fixed_e = relit(FIXED_FRONTAL, MRF_MODE)
            self.mrf_hybrid_relit_fixed_e = relit(FIXED_FRONTAL, MRF_HYBRID_MODE)


def predict(probe: Features, gallery: list[Features]) -> dict:
    """Index of the nearest gallery entry per method."""
    out = {
        "raw_ellipse": int(np.argmax([g.raw_e @ probe.raw_e for g in gallery])),
        "raw_full": int(np.argmax([g.raw_f @ probe.raw_f for g in gallery])),
        "gamma_euclid": int(np.argmin([np.linalg.norm(g.gamma - probe.gamma) for g in gallery])),
        "gamma_cosine": int(np.argmax([g.gamma_unit @ probe.gamma_unit for g in gallery])),
        "delit_ellipse": int(np.argmax([g.delit_e @ probe.delit_e for g in gallery])),
        "delit_coverage": int(np.argmax([C.masked_ncc(g.delit, probe.delit, g.coverage & probe.coverage)
                                         for g in gallery])),
        "relit_ellipse": int(np.argmax([g.relit_e @ probe.relit_e for g in gallery])),
        "relit_fixed_ellipse": int(np.argmax([g.relit_fixed_e @ probe.relit_fixed_e for g in gallery])),
    }
    if probe.mrf_relit_e is not None:
        out["mrf_delit_ellipse"] = int(np.argmax([g.mrf_delit_e @ probe.mrf_delit_e for g in gallery]))
        out["mrf_relit_ellipse"] = int(np.argmax([g.mrf_relit_e @ probe.mrf_relit_e for g in gallery]))
        out["mrf_relit_fixed_ellipse"] = int(np.argmax([g.mrf_relit_fixed_e @ probe.mrf_relit_fixed_e
                                                        for g in gallery]))
        out["mrf_hybrid_relit_ellipse"] = int(np.argmax([g.mrf_hybrid_relit_e @ probe.mrf_hybrid_relit_e
                                                         for g in gallery]))
        out["mrf_hybrid_relit_fixed_ellipse"] = int(np.argmax(
            [g.mrf_hybrid_relit_fixed_e @ probe.mrf_hybrid_relit_fixed_e for g in gallery]))
    return out


def run_fold(index, test, train, args, ellipse, say, methods):
    model, build_s, cached = C.fold_model(index, train, args.data, say)
    dec = C.RobustDecomposer(model, args.data, method="shbmm", store=C.decomposition_store(train))
    use_mrf = "mrf_relit_ellipse" in methods
    std = np.maximum(model.shb.std, 1e-12)
    t0 = time.perf_counter()
    gal_d, gal_m, probes = [], [], []
    for s in test:
        photos = C.photos_of(s, args.data)
        g = C.frontal_of(photos)
        others = [p for p in photos if p is not g]
        if args.quick:
            others = C.spread(others, args.quick_probes)
        d, _ = dec(g)
        gal_d.append(d)
        gal_m.append(dec.again(d, g, "mrf") if use_mrf else None)
        probes.extend(others)
    L = np.mean([d.lighting for d in gal_d], axis=0)          # the fold's frontal lighting (9, 1)
    L_mrf = np.mean([d.lighting for d in gal_m], axis=0) if use_mrf else None
    gallery = [Features(d, std, L, ellipse, dm, L_mrf) for d, dm in zip(gal_d, gal_m)]
    del gal_d, gal_m
    counts = {m: {s: [0, 0] for s in C.SUBSETS} for m in methods}   # [errors, probes]
    fallback_probes = {s: 0 for s in C.SUBSETS}
    failures = []
    wrong = {m: [] for m in methods}
    mrf_iterations = []
    for n, p in enumerate(probes):
        try:
            d, fb = dec(p)
            d_mrf = dec.again(d, p, "mrf") if use_mrf else None
        except (RelightError, ValueError) as exc:                 # counted as errors for every method
            failures.append(f"{p.subject}_{p.tag}: {exc.__class__.__name__}: {exc}")
            for m in methods:
                counts[m][p.subset][0] += 1
                counts[m][p.subset][1] += 1
                wrong[m].append(f"{p.subject}_{p.tag}->failed")
            continue
        fallback_probes[p.subset] += int(fb)
        f = Features(d, std, L, ellipse, d_mrf, L_mrf)
        if d_mrf is not None:
            mrf_iterations.append(d_mrf.iterations)
        del d, d_mrf
        truth = test.index(p.subject)
        for m, k in predict(f, gallery).items():
            counts[m][p.subset][1] += 1
            if k != truth:
                counts[m][p.subset][0] += 1
                wrong[m].append(f"{p.subject}_{p.tag}->{test[k]}")
        if (n + 1) % 100 == 0:
            say(f"  fold {index}: {n + 1}/{len(probes)} probes, {time.perf_counter() - t0:.0f} s")
    seconds = time.perf_counter() - t0
    mrf_s = dec.method_seconds.get("mrf", 0.0) / max(dec.method_count.get("mrf", 0), 1)
    say(f"fold {index}: {len(test)} gallery subjects, {len(probes)} probes in {seconds:.0f} s "
        f"({dec.seconds / max(dec.count, 1):.2f} s per shbmm decompose"
        + (f", {mrf_s:.2f} s per mrf decompose" if use_mrf else "") + "), "
        f"{sum(fallback_probes.values())} landmark fallbacks, {len(failures)} failures")
    return {"fold": index, "test_subjects": test, "train_subjects": train, "model_cached": cached,
            "model_build_seconds": round(build_s, 1), "probes": len(probes), "seconds": round(seconds, 1),
            "decompose_seconds_mean": round(dec.seconds / max(dec.count, 1), 3),
            "decompositions_computed": dec.count + sum(dec.method_count.values()),
            "decompositions_reused": dec.reused,
            "mrf_decompose_seconds_mean": round(mrf_s, 3) if use_mrf else None,
            "mrf_iterations_mean": (round(float(np.mean([i for i in mrf_iterations if i is not None])), 2)
                                    if any(i is not None for i in mrf_iterations) else None),
            "counts": counts, "fallback_probes": fallback_probes, "fallback_photos": dec.fallback_tags,
            "failures": failures, "misidentified": wrong,
            "frontal_lighting": L.ravel().round(4).tolist(),
            "frontal_lighting_mrf": None if L_mrf is None else L_mrf.ravel().round(4).tolist()}


def aggregate(folds, methods) -> dict:
    out = {}
    for m in methods:
        row = {}
        for grp in GROUPS:
            subs = grp if isinstance(grp, tuple) else (grp,)
            e = sum(f["counts"][m][s][0] for f in folds for s in subs)
            n = sum(f["counts"][m][s][1] for f in folds for s in subs)
            row[C.subset_key(grp)] = {"errors": e, "probes": n,
                                      "error_pct": round(100.0 * e / n, 2) if n else None}
        out[m] = row
    return out


def fmt(v):
    return "    -" if v is None else f"{v:5.1f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=C.DATA)
    ap.add_argument("--json", type=Path, default=C.RESULTS / "recognition.json")
    ap.add_argument("--folds", type=int, default=3, help="number of leave-subjects-out folds (default 3)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: fold 0 only, its first 3 subjects, 10 probes each")
    ap.add_argument("--no-mrf", action="store_true", help="skip the MRF rows (d)")
    args = ap.parse_args(argv)
    args.quick_probes = 10
    methods = dict(METHODS)
    if "mrf" in AVAILABLE and not args.no_mrf:
        methods.update(MRF_METHODS)
    t0 = time.perf_counter()
    code = C.provenance()
    ellipse = C.ellipse_mask()
    folds = C.make_folds(C.subject_names(args.data), args.folds)
    if args.quick:
        folds = [(folds[0][0][:3], folds[0][1])]
    results = []
    for i, (test, train) in enumerate(folds):
        results.append(run_fold(i, test, train, args, ellipse, lambda m: print(m, flush=True), methods))
    agg = aggregate(results, methods)
    total_s = time.perf_counter() - t0

    keys = [C.subset_key(g) for g in GROUPS]
    heads = ["1", "2", "3", "4", "5", "(1,2)", "all"]
    print(f"\nrecognition error (%), nearest neighbour, gallery = A+000E+00, {len(results)} fold(s), "
          f"errors summed over folds")
    print(f"{'method':40s}" + "".join(f"{h:>7s}" for h in heads))
    for m, label in methods.items():
        star = "*" if m in HEADLINE else " "
        print(f"{star}{label:39s}" + "".join(f"  {fmt(agg[m][k]['error_pct'])}" for k in keys))
    paper = {"3": C.PAPER_FIG9_CORRELATION["3"], "4": C.PAPER_FIG9_CORRELATION["4"],
             "1,2": C.PAPER_FIG9_CORRELATION["1,2"]}
    print(f" {'paper Fig. 9 Correlation (Yale B)':39s}" + "".join(f"  {fmt(paper.get(k))}" for k in keys))
    print(f" {'paper Fig. 9 MRF relit (Yale B)':39s}" + "".join(f"  {fmt(PAPER_FIG9_MRF.get(k))}"
                                                               for k in keys))
    n_probes = {k: agg["raw_ellipse"][k]["probes"] for k in keys}
    print(f" {'probes':39s}" + "".join(f"  {n_probes[k]:5d}" for k in keys))
    fb = {s: sum(f["fallback_probes"][s] for f in results) for s in C.SUBSETS}
    print(f" {'probes needing the landmark fallback':39s}" + "".join(f"  {fb[s]:5d}" for s in C.SUBSETS))
    print("* headline. Paper: Fig. 9 'Correlation' 0.0 / 23.3 / 73.6 % on subsets (1,2) / 3 / 4 (Yale B, "
          "10 subjects); its gamma and delit-image rates are on CMU-PIE (Fig. 5: frontal-flash gallery "
          "93.3 % / 98.9 % recognition), not comparable subset by subset.")
    fails = [x for f in results for x in f["failures"]]
    if fails:
        print(f"{len(fails)} probes failed to decompose (counted as errors): " + "; ".join(fails[:5]))
    print(f"total time {total_s:.0f} s")

    result = {"benchmark": "recognition", "command": C.command(), "machine": C.machine(), "code": code,
              "seconds": round(total_s, 1), "quick": args.quick, "n_folds": args.folds,
              "protocol": "per fold: gallery = each test subject's A+000E+00, probes = its other photos, "
                          "nearest neighbour over the fold's gallery; fold models built from the other "
                          "subjects only",
              "ellipse": C.ellipse_info(), "methods": methods,
              "headline": [m for m in HEADLINE if m in methods],
              "error": agg, "fallback_probes_per_subset": fb,
              "paper_fig9_correlation_error_pct": C.PAPER_FIG9_CORRELATION,
              "paper_fig9_mrf_error_pct": PAPER_FIG9_MRF,
              "fixed_frontal_lighting": FIXED_FRONTAL.ravel().round(5).tolist(),
              "relight_modes": {"shbmm": SHBMM_MODE, "mrf": MRF_MODE, "mrf_hybrid": MRF_HYBRID_MODE},
              "paper_note": "Fig. 9 Correlation row is Yale B (10 subjects); the paper's gamma and "
                            "delit-image recognition (Fig. 5) is on CMU-PIE",
              "folds": results}
    C.write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
