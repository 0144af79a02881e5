"""Benchmark: lighting transfer against real photos on the cropped Extended Yale B (Sec. 5.1, Eq. 16).

    python benchmarks/transfer.py [--data DIR] [--json OUT] [--folds K] [--quick]

Leave-subjects-out folds as in recognition.py (each fold's model built from the other subjects only).
For each test subject s of a fold, the source is its frontal photo s_i (A+000E+00); for each light j of
s's other photos, a DIFFERENT subject r of the same fold (the next one in the fold's sorted list that has
a photo under light j) gives the target lighting ``L = decompose(r_j).lighting``; s_i is relit with it
(``relight(d_si, L, mode="ratio")``, Eq. 16 with the photo's detail) and compared with s's real photo
under light j.

Comparison, inside the fixed face ellipse of the 192 x 168 crop (centre (84, 100), semi-axes (60, 80)):
one global least-squares gain g (minimizing ||g relit - real|| in the ellipse) is applied first, then
RMSE (gray levels 0-255), PSNR (dB, peak 255) and SSIM (skimage, data_range 1, on the ellipse's bounding
box with the pixels outside the ellipse set to the real photo's values in both images).

Rows: ``shbmm`` (r's lighting, the transfer itself); ``shbmm_own_light`` (s's own estimated lighting of
s_j, an upper bound that separates the relighting from the cross-subject lighting estimate);
``mrf`` and ``mrf_own_light`` the same with ``method="mrf"`` (Algorithm 2) for the source and for the
lighting estimates and ``relight(..., mode="eq22")`` (the paper's Eq. 22 with the Gaussian ratio detail;
every photo decomposed from the same landmarks as its SHBMM decomposition; measured when ``"mrf"`` is
in ``solver.decompose.METHODS``, ``--no-mrf`` skips them); ``mrf_hybrid`` and ``mrf_hybrid_own_light``
the same decompositions relit with ``mode="hybrid"`` (the library's default for mrf: the shading ratio
on the MRF's normals where the photo is reliable, Eq. 22 where it lost the face); and ``identity`` (s_i
itself against s_j, same gain: doing nothing). The relight modes are explicit, so a row does not change
when the library's default mode does. Means per target subset 1-5, each row
over the same pairs (a pair is skipped when r_j or s_j cannot be decomposed, e.g. too few lit pixels).
Both comparisons are reported: ``registered`` (s_j first moved into s_i's pixel frame by the model
builder's photometric-stereo registration shifts, benchmarks/common.py) and ``unregistered`` (the crops
taken as aligned; the subject moves up to ~5 px between captures, which then dominates the error).
Writes benchmarks/results/transfer.json unless --json names another file.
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
from skimage.metrics import structural_similarity  # noqa: E402
from solver.decompose import METHODS as AVAILABLE  # noqa: E402
from solver.relight.core import relight  # noqa: E402
from solver.errors import RelightError  # noqa: E402

SHBMM_ROWS = {"shbmm": "SHBMM, lighting of another subject r_j",
              "shbmm_own_light": "SHBMM, s's own lighting of s_j"}
MRF_ROWS = {"mrf": "MRF Eq. 22, lighting of another r_j",
            "mrf_own_light": "MRF Eq. 22, s's own lighting of s_j",
            "mrf_hybrid": "MRF hybrid, lighting of another r_j",
            "mrf_hybrid_own_light": "MRF hybrid, s's own lighting of s_j"}
#: The relight mode of each row family (explicit: the library's default may change).
MODE = {"shbmm": "ratio", "mrf": "eq22", "mrf_hybrid": "hybrid"}
IDENTITY_ROW = {"identity": "identity (s_i itself)"}
ROWS = {**SHBMM_ROWS, **IDENTITY_ROW}        # the rows of a run; main() adds MRF_ROWS when mrf runs
METRICS = ("rmse", "psnr", "ssim")
MODES = {"registered": "real s_j first moved into s_i's pixel frame by the photometric-stereo "
                       "registration shifts (the subject moves up to ~5 px between captures)",
         "unregistered": "real s_j as stored (the crops taken as aligned)"}


class Scorer:
    def __init__(self):
        self.E = C.ellipse_mask()
        rows, cols = np.nonzero(self.E)
        self.box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        self.Ebox = self.E[self.box]

    def __call__(self, pred, real) -> dict:
        pred = np.asarray(pred, dtype=np.float64)
        real = np.asarray(real, dtype=np.float64)
        p, r = pred[self.E], real[self.E]
        g = float(p @ r / max(p @ p, 1e-12))
        rmse = float(np.sqrt(np.mean((g * p - r) ** 2)) * 255.0)
        psnr = float(20.0 * np.log10(255.0 / max(rmse, 1e-9)))
        a = g * pred[self.box]
        b = real[self.box]
        a = np.where(self.Ebox, a, b)
        ssim = float(structural_similarity(a, b, data_range=1.0))
        return {"rmse": rmse, "psnr": psnr, "ssim": ssim, "gain": g}


def run_fold(index, test, train, args, score, say):
    model, build_s, cached = C.fold_model(index, train, args.data, say)
    dec = C.RobustDecomposer(model, args.data, method="shbmm", store=C.decomposition_store(train))
    use_mrf = "mrf" in ROWS
    photos = {s: C.photos_of(s, args.data) for s in test}
    by_tag = {s: {p.tag: p for p in photos[s]} for s in test}
    lights = {}                # (subject, tag) -> ({method: lighting}, fallback): in memory only

    def lighting_of(p):
        key = (p.subject, p.tag)
        if key not in lights:
            d, fb = dec(p)
            ls = {"shbmm": d.lighting.copy()}
            if use_mrf:
                ls["mrf"] = dec.again(d, p, "mrf").lighting.copy()
            lights[key] = (ls, fb)
        return lights[key]

    records, failures = [], []
    t0 = time.perf_counter()
    subjects = test[:3] if args.quick else test
    shifts = {s: C.subject_shifts(s, args.data, say) for s in subjects}
    for a, s in enumerate(subjects):
        src = C.frontal_of(photos[s])
        d_si, _ = dec(src)
        d_si_mrf = dec.again(d_si, src, "mrf") if use_mrf else None
        targets = [p for p in photos[s] if p is not src]
        if args.quick:
            targets = C.spread(targets, 10)
        for pj in targets:
            pool = subjects                        # the fold's test subjects (3 with --quick)
            r = next((pool[(a + k) % len(pool)] for k in range(1, len(pool))
                      if pj.tag in by_tag[pool[(a + k) % len(pool)]]), None)
            if r is None:
                failures.append(f"{s}_{pj.tag}: no other subject under this light")
                continue
            try:
                L_r, fb_r = lighting_of(by_tag[r][pj.tag])
                L_s, fb_s = lighting_of(pj)
            except (RelightError, ValueError) as exc:   # e.g. too few lit pixels to fit
                failures.append(f"{s}_{pj.tag} (r = {r}): {exc.__class__.__name__}: {exc}")
                continue
            real = _read(pj.path)
            preds = {"shbmm": relight(d_si, L_r["shbmm"], mode=MODE["shbmm"]),
                     "shbmm_own_light": relight(d_si, L_s["shbmm"], mode=MODE["shbmm"]),
                     "identity": d_si.image}
            if use_mrf:
                for row in ("mrf", "mrf_hybrid"):
                    preds[row] = relight(d_si_mrf, L_r["mrf"], mode=MODE[row])
                    preds[f"{row}_own_light"] = relight(d_si_mrf, L_s["mrf"], mode=MODE[row])
            reals = {"unregistered": real,
                     "registered": C.register_to(real, shifts[s], pj.tag, src.tag)}
            rec = {"subject": s, "tag": pj.tag, "subset": pj.subset, "r": r,
                   "fallback_r": fb_r, "fallback_s": fb_s,
                   "shift_px": [round(float(v), 2) for v in shifts[s].get(pj.tag, np.zeros(2))
                                - shifts[s].get(src.tag, np.zeros(2))]}
            for mode, target in reals.items():
                rec[mode] = {row: score(pred, target) for row, pred in preds.items()}
            records.append(rec)
        say(f"  fold {index}: {s} done ({len(records)} pairs, {time.perf_counter() - t0:.0f} s)")
    seconds = time.perf_counter() - t0
    mrf_s = dec.method_seconds.get("mrf", 0.0) / max(dec.method_count.get("mrf", 0), 1)
    say(f"fold {index}: {len(records)} pairs in {seconds:.0f} s "
        f"({dec.seconds / max(dec.count, 1):.2f} s per shbmm decompose"
        + (f", {mrf_s:.2f} s per mrf decompose" if use_mrf else "")
        + f"), {sum(dec.fallbacks.values())} landmark fallbacks, {len(failures)} failures")
    return {"fold": index, "test_subjects": test, "train_subjects": train, "model_cached": cached,
            "model_build_seconds": round(build_s, 1), "seconds": round(seconds, 1),
            "decompose_seconds_mean": round(dec.seconds / max(dec.count, 1), 3),
            "decompositions_computed": dec.count + sum(dec.method_count.values()),
            "decompositions_reused": dec.reused,
            "mrf_decompose_seconds_mean": round(mrf_s, 3) if use_mrf else None,
            "fallbacks_per_subset": dec.fallbacks, "fallback_photos": dec.fallback_tags,
            "failures": failures, "records": records}


def _read(path):
    from solver.io import read_image

    return read_image(path)[0]


def record_columns() -> list:
    return ["subject", "tag", "subset", "r", "shift_dx", "shift_dy"] + [
        f"{mode}.{row}.{m}" for mode in MODES for row in ROWS for m in (*METRICS, "gain")]


def compact(r) -> list:
    """One pair as a flat row (:func:`record_columns`), rounded."""
    return [r["subject"], r["tag"], r["subset"], r["r"], *r["shift_px"]] + [
        round(float(r[mode][row][m]), 4) for mode in MODES for row in ROWS for m in (*METRICS, "gain")]


def summarize(records, mode) -> dict:
    out = {}
    for row in ROWS:
        per = {}
        for grp in (1, 2, 3, 4, 5, (1, 2, 3, 4, 5)):
            subs = grp if isinstance(grp, tuple) else (grp,)
            rs = [r[mode][row] for r in records if r["subset"] in subs]
            per["all" if isinstance(grp, tuple) else str(grp)] = (
                {"n": len(rs), **{m: round(float(np.mean([x[m] for x in rs])), 4) for m in METRICS},
                 "gain_median": round(float(np.median([x["gain"] for x in rs])), 4)} if rs else {"n": 0})
        out[row] = per
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=C.DATA)
    ap.add_argument("--json", type=Path, default=C.RESULTS / "transfer.json")
    ap.add_argument("--folds", type=int, default=3, help="number of leave-subjects-out folds (default 3)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: fold 0 only, its first 3 subjects, 10 target lights each")
    ap.add_argument("--no-mrf", action="store_true", help="skip the MRF rows")
    args = ap.parse_args(argv)
    global ROWS
    ROWS = {**SHBMM_ROWS, **(MRF_ROWS if "mrf" in AVAILABLE and not args.no_mrf else {}), **IDENTITY_ROW}
    t0 = time.perf_counter()
    code = C.provenance()
    score = Scorer()
    folds = C.make_folds(C.subject_names(args.data), args.folds)
    if args.quick:
        folds = folds[:1]
    results = [run_fold(i, test, train, args, score, lambda m: print(m, flush=True))
               for i, (test, train) in enumerate(folds)]
    records = [r for f in results for r in f["records"]]
    summary = {mode: summarize(records, mode) for mode in MODES}
    total_s = time.perf_counter() - t0

    keys = ["1", "2", "3", "4", "5", "all"]
    print(f"\nlighting transfer vs the real photo, frontal source, mean per target subset, "
          f"{len(results)} fold(s), {len(records)} pairs; inside the face ellipse after one LS gain")
    for mode, what in MODES.items():
        print(f"\n=== {mode}: {what}")
        summ = summary[mode]
        for metric, label, f in (("rmse", "RMSE (gray levels, lower is better)", "{:7.2f}"),
                                 ("psnr", "PSNR (dB, higher is better)", "{:7.2f}"),
                                 ("ssim", "SSIM (higher is better)", "{:7.3f}")):
            print(f"{label:42s}" + "".join(f"{k:>7s}" for k in keys))
            for row, name in ROWS.items():
                print(f"  {name:40s}" + "".join(
                    f.format(summ[row][k][metric]) if summ[row][k].get("n") else "      -" for k in keys))
    print(f"\n  {'pairs':40s}" + "".join(f"{summary['registered']['shbmm'][k]['n']:7d}" for k in keys))
    shift = {k: float(np.median([np.hypot(*r["shift_px"]) for r in records
                                 if k == "all" or str(r["subset"]) == k] or [0.0])) for k in keys}
    print(f"  {'median |shift| s_j -> s_i (px)':40s}" + "".join(f"{shift[k]:7.2f}" for k in keys))
    fb = {s: sum(f["fallbacks_per_subset"][s] for f in results) for s in C.SUBSETS}
    print(f"  {'photos needing the landmark fallback':40s}" + "".join(f"{fb[s]:7d}" for s in C.SUBSETS))
    fails = [x for f in results for x in f["failures"]]
    if fails:
        print(f"{len(fails)} pairs skipped: " + "; ".join(fails[:5]))
    print(f"total time {total_s:.0f} s")

    result = {"benchmark": "transfer", "command": C.command(), "machine": C.machine(), "code": code,
              "seconds": round(total_s, 1), "quick": args.quick, "n_folds": args.folds,
              "protocol": "source s_i = A+000E+00 of test subject s; target lighting = "
                          "decompose(r_j).lighting of the next fold subject r with light j; "
                          "relight(d_si, L) vs real s_j after one least-squares gain in the ellipse",
              "ellipse": C.ellipse_info(),
              "ssim": "skimage structural_similarity, data_range=1, on the ellipse's bounding box, "
                      "pixels outside the ellipse set to the real photo's values in both",
              "rows": ROWS, "modes": MODES, "relight_modes": MODE, "summary": summary, "fallbacks_per_subset": fb, "skipped": fails,
              "folds": [{k: v for k, v in f.items() if k != "records"} for f in results],
              "record_columns": record_columns(),
              "records": [compact(r) for r in records]}
    C.write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
