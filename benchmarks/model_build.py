"""Benchmark: build the face model (ICT geometry + Yale photometric-stereo appearance in UV) and report it.

    python benchmarks/model_build.py [--data DIR] [--ict DIR] [--out NPZ] [--json OUT] [--picture PNG]

Builds from all 28 CroppedYale subjects into ``resources/face_model.npz`` (``--out``), then prints and
writes to ``benchmarks/results/model_build.json``: the build time (goal <= 10 min on the 2-core machine),
the model file's size (goal <= 40 MB) and load time (best of 3, goal <= 0.5 s), the texel counts, the
3D-fit figures, the leave-one-subject-out albedo RMSE and normal errors on each held-out subject's observed
texels (goal: no worse than the Yale-crop model v1's 16.84 gray levels / 8.99 degrees), and a check of the albedo fill: the
observed texels of the forehead band (the top quarter of each subject's observed rows) hidden, completed by
the membrane fill of the builder and by OpenCV's two inpainting methods, and compared with what was measured
there. The picture (``docs/model.png``) shows the mean albedo, the mean observed weight, the mean normals,
the region labels, three exemplar albedos and the mean normal detail in the UV frame.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import RESULTS, command, machine, provenance, write_json  # noqa: E402  (BLAS: 1 thread)

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from solver.model.build import build_model, membrane_fill  # noqa: E402
from solver.model.face_model import DEFAULT_MODEL_NAME, FaceModel, load_model, save_model  # noqa: E402
from solver.model.uv import REGION_NAMES  # noqa: E402

V1 = {"loso_albedo_rmse_gray_levels": 16.84, "loso_normal_error_deg": 8.99}


def fill_check(model: FaceModel, band: float = 0.25) -> dict:
    """Hide each subject's top ``band`` of observed texel rows (the forehead) and complete them by the
    membrane fill (as the builder does) and by cv2.inpaint (Telea, Navier-Stokes; radius 5 texels):
    RMSE in gray levels on the hidden texels, mean over the subjects."""
    mask = model.mask
    rows = np.nonzero(mask)[0]
    skin = model.texel_region == REGION_NAMES.index("skin")
    errs = {"membrane": [], "cv2_telea": [], "cv2_ns": []}
    for a, w in zip(model.exemplar_albedo, model.exemplar_observed):
        seen = w > 0.5
        top, bottom = rows[seen].min(), rows[seen].max()
        hide = seen & (rows < top + band * (bottom - top))
        w2 = np.where(hide, 0.0, w)
        far = float(np.median(a[(w2 > 0.5) & skin]))
        fills = {"membrane": membrane_fill(mask, a, w2, far_value=far)}
        # on the 0-255 scale: OpenCV 4's Telea inpainting overshoots (values -1.2 .. 2.4) on float32 in [0, 1]
        img = model.to_image(np.where(w2 > 0.5, a, 0.0) * 255.0).astype(np.float32)
        holes = (~model.to_image(w2 > 0.5, fill=False).astype(bool)).astype(np.uint8)
        for name, flag in (("cv2_telea", cv2.INPAINT_TELEA), ("cv2_ns", cv2.INPAINT_NS)):
            fills[name] = cv2.inpaint(img, holes, 5, flag)[mask] / 255.0
        for name, f in fills.items():
            errs[name].append(float(np.sqrt(np.mean((f[hide] - a[hide]) ** 2)) * 255.0))
    return {"hidden_band": band, **{k: round(float(np.mean(v)), 2) for k, v in errs.items()}}


def _gray(model, values, lo=0.0, hi=1.0):
    g = np.clip((np.asarray(values, float) - lo) / (hi - lo), 0, 1) * 255
    return cv2.cvtColor(model.to_image(g).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def picture(model: FaceModel, path: Path, scale: int = 2) -> None:
    """Two rows in the UV frame: mean albedo | mean observed weight | mean normals ((n + 1) / 2 as RGB) |
    regions, and three exemplar albedos | the mean normal detail's length (0 to 0.3)."""
    N = model.n_texels
    n = model.normals.mean.reshape(N, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    normals = model.to_image((n + 1) / 2 * 255).astype(np.uint8)[..., ::-1]
    colours = np.array([[90, 90, 90], [40, 160, 240], [240, 160, 40], [90, 60, 220]], np.uint8)   # BGR
    regions = model.to_image(colours[model.texel_region]).astype(np.uint8)
    detail = np.linalg.norm(model.normal_detail.mean.reshape(N, 3), axis=1)
    picks = np.linspace(0, len(model.subjects) - 1, 3).round().astype(int)
    tiles = [(_gray(model, model.albedo.mean), "mean albedo"), (_gray(model, model.observed), "observed"),
             (normals, "mean normals"), (regions, "regions: " + ", ".join(REGION_NAMES[1:]))]
    tiles += [(_gray(model, model.exemplar_albedo[i]), f"albedo {model.subjects[i]}") for i in picks]
    tiles += [(_gray(model, detail, 0.0, 0.3), "|mean normal detail|")]
    cells = []
    for img, label in tiles:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        bar = np.full((26, img.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, label, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        cells.append(np.vstack([bar, img]))
    sheet = np.vstack([np.hstack(cells[:4]), np.hstack(cells[4:])])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "CroppedYale")
    ap.add_argument("--ict", type=Path, default=None, help="ICT-FaceKit folder (default: $RELIGHT_ICT or "
                                                               "../shared/data/ict-facekit)")
    ap.add_argument("--out", type=Path, default=ROOT / "resources" / DEFAULT_MODEL_NAME)
    ap.add_argument("--json", type=Path, default=RESULTS / "model_build.json")
    ap.add_argument("--picture", type=Path, default=ROOT / "docs" / "model.png")
    ap.add_argument("--subjects", nargs="*", default=None)
    args = ap.parse_args(argv)
    prov = provenance()
    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = build_model(args.data, args.ict, subjects=args.subjects, progress=lambda m: print(m, flush=True))
    build_s = time.perf_counter() - t
    save_model(model, args.out, overwrite=True)
    size_mb = args.out.stat().st_size / 1e6
    loads = []
    for _ in range(3):
        t = time.perf_counter()
        load_model(args.out)
        loads.append(time.perf_counter() - t)
    fig = model.meta["figures"]
    fills = fill_check(model)
    print(f"\nbuild {build_s:.1f} s for {len(model.subjects)} subjects (stages {model.meta['stage_seconds']}); "
          f"{args.out.name} {size_mb:.1f} MB, load {min(loads):.3f} s (best of 3)")
    print(f"texels: {fig['face_texels']} face, {fig['observed_texels_per_subject']} observed per subject "
          f"(median), {fig['observed_texels_mean_weight']} with mean weight > 0.5, "
          f"{fig['observed_texels_any_subject']} by any subject")
    print(f"3D fit: landmark rms {fig['fit_landmark_rms_px']} px, depth rms {fig['fit_depth_rms_px']} px, "
          f"normals {fig['fit_normal_median_deg']} deg (median), identity modes supported "
          f"{fig['fit_identity_modes_supported']} of {len(fig['fit_identity_posterior_std'])}")
    print(f"LOSO albedo RMSE {fig['loso_albedo_rmse_gray_levels']} gray levels (mean face "
          f"{fig['loso_albedo_rmse_mean_face_gray_levels']}; v1 {V1['loso_albedo_rmse_gray_levels']})")
    print(f"LOSO normal error {fig['loso_normal_error_deg']} deg absolute PCA (mean face "
          f"{fig['loso_normal_mean_face_error_deg']}; v1 {V1['loso_normal_error_deg']}), "
          f"{fig['loso_normal_detail_error_deg']} deg fitted mesh + detail PCA "
          f"(mesh alone {fig['loso_normal_mesh_only_error_deg']})")
    print(f"fill check (forehead band hidden, RMSE gray levels): {fills}")
    for w in caught:
        print(f"warning: {w.message}")
    picture(model, args.picture)
    write_json(args.json, {
        "benchmark": "model_build", "command": command(), "machine": machine(), "provenance": prov,
        "build_seconds": round(build_s, 1), "stage_seconds": model.meta["stage_seconds"],
        "model_file": str(args.out.relative_to(ROOT)) if args.out.is_relative_to(ROOT) else str(args.out),
        "model_mb": round(size_mb, 2), "load_seconds_best_of_3": round(min(loads), 3),
        "subjects": model.subjects, "resolution": model.resolution, "identity_modes_kept": model.n_identity,
        "v1": V1, "fill_check": fills, "figures": fig, "fits": model.meta["fits"],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
