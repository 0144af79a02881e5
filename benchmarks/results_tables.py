"""Write the results page (docs/results.md) and the README's headline figures from benchmarks/results/*.json.

The tables are generated, never typed: the page is ``benchmarks/results_template.md`` with every
``<!-- table: NAME -->`` line replaced by the table NAME, built from the JSON files that the benchmarks
write (``make bench``). The README's headline block, between ``<!-- headline:begin -->`` and
``<!-- headline:end -->``, is rewritten the same way. Standard library only: no numpy, no solver.

    python benchmarks/results_tables.py           # rewrite docs/results.md and the README's block
    python benchmarks/results_tables.py --check   # exit 1 if either is out of date (CI)
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
TEMPLATE = ROOT / "benchmarks" / "results_template.md"
PAGE = ROOT / "docs" / "results.md"
README = ROOT / "README.md"

DASH = "–"


def load(name: str) -> dict:
    with open(RESULTS / f"{name}.json", encoding="utf-8") as f:
        return json.load(f)


def num(x, nd: int = 1, unit: str = "") -> str:
    """``x`` with ``nd`` decimals (a dash for None)."""
    if x is None:
        return DASH
    # half up on the shortest decimal form, as a person rounds the printed figure (10.35 -> 10.4)
    q = Decimal(repr(float(x))).quantize(Decimal(1).scaleb(-nd), rounding=ROUND_HALF_UP)
    return f"{q:,.{nd}f}{unit}"


def pct(x, nd: int = 1) -> str:
    """A fraction as a percentage."""
    return DASH if x is None else num(100.0 * x, nd, " %")


def pair(a, b, nd: int = 2) -> str:
    """``a / b``, or one value when both round alike."""
    sa, sb = num(a, nd), num(b, nd)
    return sa if sa == sb else f"{sa} / {sb}"


def span(lo, hi, nd: int = 1) -> str:
    return f"{num(lo, nd)}–{num(hi, nd)}"


def table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def source(*names: str) -> str:
    return "*Source: " + ", ".join(f"`benchmarks/results/{n}.json`" for n in names) + ".*"


# --- the tables ------------------------------------------------------------------------------------------


def t_model() -> str:
    m, f, lm = load("model_build"), load("fit_synthetic"), load("landmarks")
    g = m["figures"]

    def first5(key):
        ev = g[f"explained_variance_{key}"]
        cum, k90 = 0.0, None
        for i, v in enumerate(ev, 1):
            cum += v
            if k90 is None and cum >= 0.9:
                k90 = i
        return ", ".join(f"{100 * v:.1f}" for v in ev[:5]) + f" % ({k90})"

    iod = statistics.mean(x["iod_px"] for x in m["fits"])
    d, a53, nc = (f["results"][k] for k in ("default", "all_53_expressions", "no_contour"))
    imgs = lm["images"]
    yale = lm["yale_A+000E+00"]
    rows = [
        ["leave-one-subject-out albedo RMSE (held-out subject's observed texels, by the PCA of the others)",
         f"**{num(g['loso_albedo_rmse_gray_levels'], 2)} gray levels** (mean face alone "
         f"{num(g['loso_albedo_rmse_mean_face_gray_levels'], 2)}; the Yale-crop model v1: "
         f"{num(m['v1']['loso_albedo_rmse_gray_levels'], 2)})", "`python benchmarks/model_build.py`"],
        ["leave-one-subject-out normal error",
         f"**{num(g['loso_normal_error_deg'], 2)}°** absolute normals (v1: {num(m['v1']['loso_normal_error_deg'], 2)}°, "
         f"mean face {num(g['loso_normal_mean_face_error_deg'], 2)}°); **{num(g['loso_normal_detail_error_deg'], 2)}°** "
         f"fitted mesh + detail (mesh alone {num(g['loso_normal_mesh_only_error_deg'], 2)}°)", "same"],
        ["face texels / observed by any subject / per subject (median)",
         f"{g['face_texels']:,} / {g['observed_texels_any_subject']:,} / {g['observed_texels_per_subject']:,}", "same"],
        ["3D fit of the Yale scans",
         f"landmark rms {num(g['fit_landmark_rms_px'], 2)} px (eye distance ≈ {iod:.0f} px), depth rms "
         f"{num(g['fit_depth_rms_px'], 2)} px, median normal error {num(g['fit_normal_median_deg'], 1)}°; "
         f"{g['fit_identity_modes_supported']} identity modes supported by the scans (posterior std < 1/√2), "
         f"{m['identity_modes_kept']} kept", "same"],
        ["explained variance, first 5 components (components reaching 90 %)",
         f"albedo {first5('albedo')}; normals {first5('normals')}; normal detail {first5('normal_detail')}; "
         f"SH basis {first5('shb')}; {len(g['explained_variance_albedo'])} per block", "`relight model info`"],
        ["albedo fill of unobserved texels: RMSE on hidden forehead bands",
         f"membrane fill **{num(m['fill_check']['membrane'], 1)}** gray levels (`cv2.inpaint` Telea "
         f"{num(m['fill_check']['cv2_telea'], 1)}, Navier–Stokes {num(m['fill_check']['cv2_ns'], 1)})",
         "`python benchmarks/model_build.py`"],
        [f"model build time ({len(m['subjects'])} subjects) / size / load time",
         f"**{num(m['build_seconds'], 1)} s** (goal ≤ 10 min) / **{num(m['model_mb'], 1)} MB** (goal ≤ 40 MB) / "
         f"**{num(m['load_seconds_best_of_3'], 2)} s** (best of 3; goal ≤ 0.5 s)", "same"],
        [f"`fit_face` on {f['n']} synthetic renders (mean abs. error)",
         f"landmarks **{num(d['landmark_error_px']['mean'], 2)} px**, yaw {num(d['pose_error_deg']['yaw']['mean'], 2)}°, "
         f"jawOpen {num(d['expression_mae']['jawOpen']['mae'], 3)}, smile_L "
         f"{num(d['expression_mae']['mouthSmile_L']['mae'], 3)}; all 53 expressions: "
         f"{num(a53['landmark_error_px']['mean'], 2)} px; without the contour step: "
         f"{num(nc['landmark_error_px']['mean'], 2)} px", "`python benchmarks/fit_synthetic.py`"],
        ["landmark normalized mean error (outer-eye-corner distance; the tests assert ≤ 0.08 each)",
         ", ".join(f"{k} **{num(v['nme'], 3)}**" for k, v in imgs.items())
         + f", lenna upscaled 3× ({lm['lenna_x3']['size'][0]} px) {num(lm['lenna_x3']['nme'], 3)}",
         "`python benchmarks/landmarks.py`"],
        ["landmark detection time",
         ", ".join(f"{1000 * v['detect_s']:.0f} ms ({v['size'][0]}×{v['size'][1]})" for v in imgs.values())
         + f"; {num(lm['model_load_s'], 2)} s one-off model load", "same"],
        ["Yale B frontal crops with landmarks",
         f"{yale['one_plausible_face']} / {yale['n']} ({yale['needed_pad_retry']} through the padded retry)", "same"],
    ]
    return table(["figure", "value", "command"], rows) + "\n\n" + source("model_build", "fit_synthetic", "landmarks")


RECOGNITION_ROWS = [
    ("raw_ellipse", "(a) raw photo correlation, face ellipse"),
    ("raw_full", "raw photo correlation, whole 192×168 crop"),
    ("gamma_euclid", "(b) SHB parameters γ (Sec. 5.2), Euclidean on γ/σ"),
    ("gamma_cosine", "(b') γ, cosine"),
    ("delit_ellipse", "(c) SHBMM delit-image correlation (Eq. 13), face ellipse"),
    ("delit_coverage", "SHBMM delit-image correlation, pixels both cover"),
    ("relit_ellipse", "SHBMM relit to the gallery's mean lighting (Eq. 16), correlation"),
    ("relit_fixed_ellipse", "SHBMM relit to one fixed frontal light (0, 0, 1)"),
    ("mrf_hybrid_relit_ellipse", "**MRF relit to the gallery's mean lighting, `hybrid` (the default)**"),
    ("mrf_hybrid_relit_fixed_ellipse", "MRF `hybrid`, to one fixed frontal light (0, 0, 1)"),
    ("mrf_relit_ellipse", "(d) MRF relit to the gallery's mean lighting, `eq22` (Eq. 22 + Gaussian detail)"),
    ("mrf_relit_fixed_ellipse", "(d') MRF `eq22`, to one fixed frontal light"),
    ("mrf_delit_ellipse", "MRF delit (ρ) correlation"),
]
SUBSETS = ["1", "2", "3", "4", "5", "1,2", "1,2,3,4,5"]


def t_recognition() -> str:
    r = load("recognition")
    err = r["error"]
    rows = []
    for key, label in RECOGNITION_ROWS:
        if key in err:
            rows.append([label] + [num(err[key][s]["error_pct"], 1) for s in SUBSETS])
    for key, label in (("paper_fig9_correlation_error_pct", 'paper, Fig. 9 "Correlation" (raw photos)'),
                       ("paper_fig9_mrf_error_pct", "paper, Fig. 9, MRF-based method")):
        p = r.get(key, {})
        rows.append([label] + [num(p.get(s), 1) if s in p else DASH for s in SUBSETS])
    probes = [str(err["raw_ellipse"][s]["probes"]) for s in SUBSETS]
    head = ["error % (probes)"] + [f"{'subsets ' if ',' in s else 'subset '}{s} ({n})" for s, n in zip(SUBSETS, probes)]
    fb = r["fallback_probes_per_subset"]
    note = (f"\n\nProbes without a detectable face (they use the subject's frontal landmarks), by subset 1–5: "
            f"{' / '.join(str(fb[k]) for k in sorted(fb))}. Decompositions of solver "
            f"{r['code'].get('decompositions_from', r['code']['commit'])}, relighting of {r['code']['commit']}.")
    return table(head, rows) + note + "\n\n" + source("recognition")


def t_transfer() -> str:
    t = load("transfer")
    s = t["summary"]["registered"]
    labels = [("shbmm", "SHBMM relit (Eq. 16)"), ("mrf_hybrid", "MRF `hybrid` (the default)"),
              ("mrf", "MRF `eq22`"), ("identity", "identity (no relighting)")]
    keys = ["1", "2", "3", "4", "5"]
    rows = []
    for k, label in labels:
        v = s[k]
        rows.append([label,
                     " / ".join(num(v[i]["rmse"], 1) for i in keys), num(v["all"]["rmse"], 2),
                     " / ".join(num(v[i]["psnr"], 1) for i in keys), num(v["all"]["psnr"], 2),
                     " / ".join(f"{v[i]['ssim']:.3f}".lstrip("0") for i in keys), f"{v['all']['ssim']:.3f}".lstrip("0")])
    n = s["shbmm"]["all"]["n"]
    head = ["target subset 1 / 2 / 3 / 4 / 5", "RMSE (gray levels)", f"all {n} pairs", "PSNR (dB)", "all",
            "SSIM", "all"]
    return table(head, rows) + "\n\n" + source("transfer")


def t_invariance() -> str:
    v = load("invariance")["summary"]
    rows = []
    for key, label in (("all", "subsets 1–5"), ("subsets_1_3", "subsets 1–3")):
        g = v[key]
        for suffix, where in (("", "ellipse"), ("_skin", "skin")):
            def c(name):
                return f"{num(g[f'{name}_std{suffix}'], 2)} ({num(g[f'{name}_ratio{suffix}'], 2)})"
            rows.append([f"{label}, {where} ({g['photos']} photos)", num(g[f"photo_std{suffix}"], 2),
                         c("shbmm_raw"), c("shbmm_normalised"), c("mrf_raw"), c("mrf_normalised")])
    paper = load("invariance")["paper_sec_8_2"]
    head = ["", "photos", "SHBMM delit (Eq. 13) raw", "normalised", "MRF delit (ρ) raw", "normalised"]
    return (table(head, rows) + f"\n\nThe paper (Sec. 8.2, CMU-PIE, one subject): {paper['delit']} against "
            f"{paper['photos']} gray levels (ratio {paper['ratio']:.2f}).\n\n" + source("invariance"))


def t_photos() -> str:
    p = load("photos")
    secs = [x["seconds"] for x in p["photos"] if x.get("ok")]
    return (f"{p['ok']} / {p['total']} photos decomposed and relit, median {statistics.median(secs):.2f} s a photo "
            f"({p['cores']} cores).\n\n" + source("photos"))


def t_timing() -> str:
    t = load("timing")
    photos = None
    rows = []
    for method in ("mrf", "shbmm"):
        for size, per in t["results"][method].items():
            photos = list(per)
            a, b = (per[k] for k in photos)
            sa, sb = a["stages_s"], b["stages_s"]
            mrf = DASH if method == "shbmm" else (f"{pair(sa['mrf'], sb['mrf'])} "
                                                  f"({a['iterations'][0]} / {b['iterations'][0]})")
            rows.append([size, method, pair(sa["landmarks"], sb["landmarks"]), pair(sa["pose"], sb["pose"]),
                         pair(sa["rasterize"], sb["rasterize"]), pair(sa["shbmm"], sb["shbmm"]), mrf,
                         pair(sa["composite"], sb["composite"]), pair(a["decompose_s"], b["decompose_s"]),
                         pair(a["relight_s"], b["relight_s"])])
    head = ["photo", "method", "landmarks", "pose", "rasterize (numpy)", "SHBMM", "MRF (iterations)", "composite",
            "`decompose` total", "`relight`"]
    o = t["one_off_s"]
    la = t.get("load_average_start_end")
    note = (f"\n\nSeconds, warm, median of {t['runs']}, {t['blas_threads']} BLAS thread, for "
            f"{' / '.join(p.replace('.png', '') for p in photos)} resized"
            + (f"; load average {la[0]}–{la[1]}" if la else "") +
            f". One-off loads: model {o['model_load']} s, dlib models {o['landmark_models_load']} s, first decompose "
            f"{o['first_decompose']} s. Goals: the MRF stage at 1 MP under {t['mrf_goal']['mrf_stage_1mp_under_s']} s "
            f"({'met' if t['mrf_goal']['met'] else 'not met'}); `decompose --method shbmm` at 1 MP under "
            f"{t['goal']['decompose_1mp_under_s']} s ({'met' if t['goal']['met'] else 'not met'}).")
    return table(head, rows) + note + "\n\n" + source("timing")


DAMAGES = [("none", "none"), ("shadow", "cast shadow"), ("saturation", "saturation"),
           ("occluder", "gray occluder"), ("occluder_black", "black occluder")]


def t_stress() -> str:
    s = load("stress")["summary"]
    rows = []
    for key, label in DAMAGES:
        a, b = s[key]["shbmm"], s[key]["mrf"]

        def sm(f, nd=1):
            if a[f] is None and b[f] is None:
                return DASH
            return f"{num(a[f], nd)} / {num(b[f], nd)}"
        rows.append([label, sm("inside_albedo_rmse"), sm("outside_albedo_rmse"), sm("inside_normal_deg"),
                     sm("outside_normal_deg"),
                     f"{100 * a['lighting_rel_error']:.1f} / {100 * b['lighting_rel_error']:.1f} %",
                     s[key].get("mrf_wins_inside", DASH).replace("/", " / "),
                     pct(b["w0_inside"], 0) if b["w0_inside"] is not None else DASH, pct(b["w0_outside"], 0),
                     f"{num(b['iterations_mean'], 1)} (≤ {b['iterations_max']})"])
    head = ["damage", "albedo inside", "albedo outside", "normals inside (°)", "normals outside (°)",
            "lighting error", "mrf better inside", "mrf W = 0 inside", "outside", "mrf iterations"]
    return ("shbmm / mrf; albedo RMSE in gray levels, means over the faces (n = "
            f"{s['none']['mrf']['n']}).\n\n" + table(head, rows) + "\n\n" + source("stress"))


def t_stress_relight() -> str:
    s = load("stress_relight")["summary"]
    rows = []
    for key, label in DAMAGES:
        v = s[key]

        def io(m):
            return f"{num(v[m]['inside'], 1)} / {num(v[m]['outside'], 1)}"
        faces = v["faces"]
        rows.append([label, io("hybrid"), io("eq22"), io("ratio"), io("shbmm"),
                     DASH if key == "none" else f"{v['hybrid_within_10pct_of_eq22_inside']} / {faces}",
                     DASH if key == "none" else f"{v['hybrid_beats_shbmm_inside']} / {faces}",
                     f"{num(v['hybrid']['self_outside'], 2)} / {num(v['eq22']['self_outside'], 2)}"])
    head = ["damage", "`hybrid` (default)", "`eq22`", "shading ratio everywhere", "shbmm (Eq. 16)",
            "hybrid within 10 % of eq22 inside", "hybrid better than shbmm inside",
            "self-relight, rest of the skin: hybrid / eq22"]
    return ("RMSE in gray levels inside the damage's skin / on the rest of the skin, means over the faces.\n\n"
            + table(head, rows) + "\n\n" + source("stress_relight"))


def t_portraits() -> str:
    h, e = load("portraits"), load("portraits_eq22")

    def summ(p, key, f, unit):
        s = p["summary"][key]
        return f"{f(s['median'])}{unit} ({f(s['min'])}–{f(s['max'])}{unit})"

    def psnr(p):
        rows = [x["self_relight"]["mrf"] for x in p["photos"]]
        exact = sum(1 for r in rows if r["max_error_255"] == 0)
        vals = sorted(r["psnr_db"] for r in rows if r["psnr_db"] is not None)
        worst = max(r["max_error_255"] for r in rows)
        text = f"identical on {exact} of {len(rows)}" if exact else ""
        if vals:
            text += ("; " if text else "") + ", ".join(f"{v:.1f}" for v in vals) + " dB"
        return text + f"; largest error {worst:.0f} gray levels"

    def frac(x):
        return num(100.0 * x, 1)

    def secs(x):
        return num(x, 2)

    g = h["goals"]
    rows = [
        ["coverage of the face mask", summ(h, "coverage", frac, " %"), summ(e, "coverage", frac, " %"),
         f"≥ {100 * g['coverage']:.0f} %"],
        ["spill outside the mask", summ(h, "spill", frac, " %"), summ(e, "spill", frac, " %"), "reported"],
        ["self-relight", psnr(h), psnr(e), f"≥ {g['self_psnr_db']:.0f} dB"],
        ["self-relight, `shbmm` (Eq. 16): largest error",
         f"{h['summary']['self_max_error_255_shbmm']['max']:.0f} gray levels",
         f"{e['summary']['self_max_error_255_shbmm']['max']:.0f} gray levels", ""],
        ["`decompose` time (median of the photos' medians)", summ(h, "decompose_s", secs, " s"),
         summ(e, "decompose_s", secs, " s"), "≤ 1.5 s at 1 MP"],
        ["load average (1 min, start → end)",
         f"{h['load_average_1min']['start']} → {h['load_average_1min']['end']}",
         f"{e['load_average_1min']['start']} → {e['load_average_1min']['end']}", ""],
        ["commit", f"`{h['provenance']['commit']}`", f"`{e['provenance']['commit']}`", ""],
    ]
    per = [[x["photo"].replace(".png", ""), pct(x["coverage"]), pct(x["spill"]),
            "identical" if x["self_relight"]["mrf"]["max_error_255"] == 0 else f"{x['self_relight']['mrf']['psnr_db']:.1f} dB",
            f"{x['decompose_s']:.2f} s", f"{x['shbmm_decompose_s']:.2f} s"] for x in h["photos"]]
    return (table(["figure", "`hybrid` (default)", "`eq22`", "goal"], rows) + "\n\nPer photo (`hybrid`):\n\n"
            + table(["photo", "coverage", "spill", "self-relight", "decompose (mrf)", "decompose (shbmm)"], per)
            + "\n\n" + source("portraits", "portraits_eq22"))


def t_person() -> str:
    p = load("person")
    rows = [[x["photo"].replace(".png", ""), pct(x["face_in_matte"]), pct(x["skin_in_matte"]), pct(x["matte_share"], 0),
             "identical" if x["self_relight_psnr_db"] is None else f"{x['self_relight_psnr_db']:.1f} dB",
             f"{x['person_s']:.2f} s"] for x in p["rows"]]
    s = p["summary"]["person_s"]
    la = p["machine"].get("load_average_1_5_15")
    goals = p["summary"]["goals"]
    note = (f"\n\nPerson scope time, median of the six: **{s['median']:.2f} s** ({s['min']:.2f}–{s['max']:.2f}; "
            f"goal ≤ 0.3 s: {'met' if goals['person_le_0_3s'] else 'not met'}); face in matte ≥ 99 %: "
            f"{'met' if goals['face_in_matte_ge_99pct'] else 'not met'}. Median of {p['runs']} runs, load average "
            f"{la[0]}." if la else "")
    return (table(["photo", "face in matte", "skin mask in matte", "matte share of the frame",
                   "self-relight (over the matte)", "person scope time"], rows) + note + "\n\n" + source("person"))


def t_seams() -> str:
    p = load("seams")
    cases = list(p["photos"][0]["shares"])
    rows = [[x["photo"], *(pct(x["shares"][c], 2) for c in cases), pct(x.get("reference"), 2),
             num((x.get("reach") or {}).get("skin"), 2),
             num((x.get("reach") or {}).get("hair_over_skin"), 2), num((x.get("reach") or {}).get("neck_over_skin"), 2)]
            for x in p["photos"]]
    s = p["summary"]
    rows.append(["**mean**", *(f"**{pct(s['by_case'][c], 2)}**" for c in cases), pct(s["reference_mean"], 2), "", "",
                 ""])
    note = (f"\n\nMean {pct(s['mean'], 2)} ({pct(s['min'], 2)}–{pct(s['max'], 2)}); goal ≤ 1.0 % mean and ≤ 2.0 % "
            f"for every photo and light: {'met' if s['met'] else 'not met'}.")
    return (table(["photo", *(c.replace("/", " ") for c in cases), "reference (its own light)",
                   "skin mean abs(log ratio)", "hair / skin", "neck / skin"], rows) + note + "\n\n" + source("seams"))


def t_profile() -> str:
    p = load("profile")
    rows = [[k, f"{v * 1000:.0f} ms"] for k, v in p["warm_s"].items()]
    rows.append(["**total** (the GL relight)", f"**{p['warm_total_s'] * 1000:.0f} ms**"])
    cold = [[k, f"{v * 1000:.0f} ms"] for k, v in p["cold_s"].items()]
    la = p.get("load_average")
    note = f"Median of {p['runs']} warm runs of {p['photo']}" + (f", load average {la[0]:.2f}." if la else ".")
    return (table(["stage (warm)", "time"], rows) + "\n\n" + table(["cold load (a fresh process)", "time"], cold)
            + "\n\n" + note + "\n\n" + source("profile"))


def t_structure() -> str:
    p = load("structure")
    rows = [["import circles", str(len(p["circles"]))], ["private names imported across modules",
             str(len(p["private_imports"]))], ["imports inside functions", str(p["imports_inside_functions"])],
            ["lines (solver, relight_app)", f"{p['lines']:,}"], ["of which code", f"{p['code_lines']:,}"]]
    rows += [[f"`{f['file']}`", f"{f['lines']} lines"] for f in p["largest_files"][:4]]
    return table(["measure", "value"], rows) + "\n\n" + source("structure")


def t_render() -> str:
    r = load("render")
    modes = [("ratio", "GL ratio (Eq. 16)"), ("eq22", "GL Eq. 22 + detail"), ("hybrid", "GL `hybrid` (the mrf default)"),
             ("person", "GL hybrid, person scope")]
    rows = []
    for x in r["results"]:
        nd = 1 if x["size"] <= 1024 else 0
        cells = [f"{x['size']}²"]
        for m, _ in modes:
            v = x[m]
            cells.append(f"{num(v['gl_ms'], nd)} ms ({span(v['gl_ms_min'], v['gl_ms_max'], nd)})")
        cells += [f"{num(x['hybrid']['gl_read_ms'], nd)} ms", f"{x['hybrid']['numpy_ms']:.0f} ms",
                  f"≤ {x['hybrid']['goal_ms']:.0f} ms"]
        rows.append(cells)
    m = r["machine"]
    la = m.get("load_average_1_5_15")
    head = ["size"] + [label for _, label in modes] + ["GL hybrid + read-back", "numpy hybrid", "goal"]
    note = (f"\n\nRelit view, detail on; median over {r['rounds']} rounds of the median of {r['frames']} GL frames "
            f"(range over the rounds in brackets), numpy {r['numpy_frames']} frames; {m['gl_renderer']}, "
            f"{m['cpus']} cores" + (f", load average {la[0]}" if la else "") + f"; speed-up goal ≥ {r['goals']['speedup']:.0f}×.")
    return table(head, rows) + note + "\n\n" + source("render")


def t_large() -> str:
    L = load("large_photos")
    rows = [[f"{x['megapixels']:g} MP ({x['size'][0]} × {x['size'][1]})", f"{x['wall_s']:.1f} s",
             f"{x['peak_rss_mb'] / 1000:.2f} GB", f"{x['load_before'][0]}"] for x in L["rows"]]
    g = L["goal"]
    note = (f"\n\n`{L['command']}`, {L['date']}; source {L['source']}. Goal at {g['megapixels']} MP: ≤ {g['peak_gb']} GB "
            f"and ≤ {g['wall_s']:.0f} s ({'met' if L['goal_met'] else 'not met'}).")
    return table(["photo", "wall", "peak memory", "load average before"], rows) + note + "\n\n" + source("large_photos")


def t_batch() -> str:
    b = load("batch")
    r = b["results"]
    base = r["jobs1"]["photos_per_s"]
    labels = {"jobs1": "`--jobs 1`", "jobs2": "`--jobs 2`", "dask": "`--dask` (two-worker `LocalCluster`"
              + (f", started in {r['dask']['cluster_start_s']:.1f} s" if "cluster_start_s" in r.get("dask", {}) else "")
              + ")"}
    rows = []
    for k, v in r.items():
        speed = f"{v['photos_per_s']:.3f}" + ("" if k == "jobs1" else f" ({v['photos_per_s'] / base:.2f}×)")
        same = DASH if k == "jobs1" else ("yes" if v.get("outputs_identical_to_jobs1") else "no")
        rows.append([labels.get(k, k), f"{v['wall_s']:.1f} s", speed, f"{v['s_per_photo']:.2f}",
                     f"{v['load_average_before'][0]} → {v['load_average_after'][0]}", same])
    return (table(["backend", f"{b['photos']} photos", "photos/s", "s/photo", "load average (1 min, before → after)",
                     "same bytes as `--jobs 1`"], rows) + "\n\n" + source("batch"))


def t_startup() -> str:
    s = load("startup")
    r = s["results"]
    rows = []
    for k, v in r.items():
        cmd = v.get("command", f"relight {k}")
        goal = DASH if "goal_s" not in v else f"{v['goal_s']} s ({'met' if v['goal_met'] else 'not met'})"
        rows.append([f"`{cmd}`", f"{v['median_s']:.2f} s", span(v["min_s"], v["max_s"], 2), v["runs"], goal])
    run = r.get("run 1 MP", {})
    costs = run.get("one_off_costs_s", {})
    note = ""
    if run:
        note = (f"\n\nThe 1 MP photo: solve stages {run['solve_stages_median_s']:.2f} s, the rest "
                f"{run['rest_median_s']:.2f} s. One-off costs of a fresh process: "
                + ", ".join(f"{k} {v:.2f} s" for k, v in costs.items()) + ".")
    la = s["load_average_before"][0]
    return (table(["command", "median", "range", "runs", "goal"], rows) + note
            + f" Load average before: {la}; {s['note']}.\n\n" + source("startup"))


def t_plausibility() -> str:
    p = load("plausibility")["summary"]
    fa = p["false_alarms"]
    per = p["fitted_per_group"]
    rows = [["ordinary photos fitted", f"{p['ordinary_fitted']} (" + ", ".join(f"{k} {v}" for k, v in per.items())
             + f"); {p['ordinary_no_face']} with no face found"],
            ["false alarms on them", ", ".join(f"{k} {v}" for k, v in fa.items())]]
    rows += [[f"hostile case: {k.replace('_', ' ')}", f"warned on {v}"] for k, v in p["hostile_warned"].items()]
    rows += [[f"photo {k.replace('photo_', '').replace('_', ' ')}", f"warned or no face on {v}"]
             for k, v in p["photos_turned_warned_or_no_face"].items()]
    return table(["check", "result"], rows) + "\n\n" + source("plausibility")


TABLES = {
    "model": t_model, "recognition": t_recognition, "transfer": t_transfer, "invariance": t_invariance,
    "photos": t_photos, "timing": t_timing, "stress": t_stress, "stress_relight": t_stress_relight,
    "portraits": t_portraits, "person": t_person, "render": t_render, "large_photos": t_large,
    "batch": t_batch, "startup": t_startup, "plausibility": t_plausibility, "seams": t_seams,
    "structure": t_structure, "profile": t_profile,
}


# --- the README's headline block ---------------------------------------------------------------------------


def headline() -> str:
    """The README's few key figures, one line each, from the same JSON files."""
    rec, tr, st = load("recognition")["error"], load("transfer")["summary"]["registered"], load("stress")["summary"]
    po, rd, lp = load("portraits"), load("render")["results"], load("large_photos")
    pe, mb, se = load("person")["summary"], load("model_build"), load("seams")["summary"]
    hy = rec["mrf_hybrid_relit_ellipse"]
    paper = load("recognition")["paper_fig9_mrf_error_pct"]
    raw = rec["raw_ellipse"]
    big = lp["rows"][-1]
    r1k = next(x for x in rd if x["size"] == 1024)["hybrid"]
    sh_mrf = [(st[k]["shbmm"]["inside_albedo_rmse"], st[k]["mrf"]["inside_albedo_rmse"]) for k, _ in DAMAGES[1:]]
    pe_exact = sum(1 for x in po["photos"] if x["self_relight"]["mrf"]["max_error_255"] == 0)
    lines = [
        f"- **Recognition on Yale B** (leave-subjects-out, nearest neighbour): error on subsets 3 / 4 "
        f"**{hy['3']['error_pct']:.1f} / {hy['4']['error_pct']:.1f} %** with the default MRF `hybrid` relighting, "
        f"against {raw['3']['error_pct']:.1f} / {raw['4']['error_pct']:.1f} % for raw photo correlation "
        f"(the paper: {paper['3']:.1f} / {paper['4']:.1f} % for its MRF).",
        f"- **Lighting transfer** on {tr['mrf_hybrid']['all']['n']} Yale B pairs (a frontal photo relit to the "
        f"lighting estimated on another subject's photo, against the real photo under that light): RMSE "
        f"{tr['mrf_hybrid']['all']['rmse']:.1f} gray levels, SSIM {tr['mrf_hybrid']['all']['ssim']:.3f} "
        f"(no relighting: {tr['identity']['all']['rmse']:.1f}, {tr['identity']['all']['ssim']:.3f}).",
        f"- **Cast shadows, saturation, occluders** (synthetic, with ground truth): albedo error inside the damage "
        f"{min(b for _, b in sh_mrf):.0f}–{max(b for _, b in sh_mrf):.0f} gray levels with the MRF against "
        f"{min(a for a, _ in sh_mrf):.0f}–{max(a for a, _ in sh_mrf):.0f} with SHBMM alone.",
        f"- **Real portraits** (six FFHQ photos): the relit region covers {pct(po['summary']['coverage']['median'])} "
        f"of their skin masks (median); "
        f"relit under its own lighting a photo comes back identical on {pe_exact} of {len(po['photos'])}; "
        f"edges of the change of light that the photo does not have (phantom ears, lines at the jaw, halos) on "
        f"{pct(se['mean'], 2)} of the pixels beyond the skin (mean; worst photo and light {pct(se['max'], 2)}; "
        f"a learned relighter's own results: {pct(se['reference_mean'], 2)}).",
        f"- **Speed** (2 CPU cores, no GPU): a relit GL frame (Mesa llvmpipe) {r1k['gl_ms']:.1f} ms at 1024²; person matte "
        f"{pe['person_s']['median']:.2f} s at 1 MP; a {big['megapixels']:g} MP photo end to end {big['wall_s']:.1f} s "
        f"in {big['peak_rss_mb'] / 1000:.2f} GB; model build {mb['build_seconds']:.0f} s, "
        f"{mb['model_mb']:.1f} MB, loads in {mb['load_seconds_best_of_3']:.2f} s.",
    ]
    return "\n".join(lines)


# --- writing -----------------------------------------------------------------------------------------------

BANNER = ("<!-- Generated by benchmarks/results_tables.py from benchmarks/results/*.json and "
          "benchmarks/results_template.md: edit those, then run `make docs`. -->\n\n")
TABLE_LINE = re.compile(r"^<!-- table: ([a-z_]+) -->$", re.M)
HEADLINE = re.compile(r"(<!-- headline:begin -->\n)(?:.*?\n)?(<!-- headline:end -->)", re.S)


def render_page() -> str:
    text = TEMPLATE.read_text(encoding="utf-8")

    def sub(m):
        name = m.group(1)
        if name not in TABLES:
            raise SystemExit(f"results_tables: unknown table {name!r} in {TEMPLATE.name}")
        return TABLES[name]()
    return BANNER + TABLE_LINE.sub(sub, text)


def render_readme() -> str | None:
    if not README.exists():
        return None
    text = README.read_text(encoding="utf-8")
    if not HEADLINE.search(text):
        return text
    return HEADLINE.sub(lambda m: m.group(1) + headline() + "\n" + m.group(2), text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/results.md or the README block is stale")
    args = ap.parse_args(argv)
    outputs = [(PAGE, render_page()), (README, render_readme())]
    stale = []
    for path, text in outputs:
        if text is None:
            continue
        old = path.read_text(encoding="utf-8") if path.exists() else None
        if old != text:
            stale.append(path.relative_to(ROOT))
            if not args.check:
                path.write_text(text, encoding="utf-8")
    if args.check:
        if stale:
            print("results_tables: out of date: " + ", ".join(map(str, stale)) + " (run `make docs`)", file=sys.stderr)
            return 1
        return 0
    for p in stale:
        print(f"results_tables: wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
