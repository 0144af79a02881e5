"""Benchmark: the v2 landmark fit (solver.fit.fit_face) on synthetic renders of the ICT model, and on
real portraits.

    python benchmarks/fit_synthetic.py [--n N] [--seed S] [--json OUT] [--overlays DIR]

Synthetic faces (N, default 50): identity ~ N(0, 1) over all 100 modes, a random sparse expression (0 to 3
of the default expressions of fit_face, weights uniform in [0.2, 0.9]), pose scale 8-14 px/cm (an
outer-eye-corner distance of ~70-125 px), yaw uniform in +-40 deg, pitch +-15, roll +-10; the landmarks
are those a detector would mark on the render (solver.fit.rendered_landmarks: the far side's jaw on the
outline) plus 1 px Gaussian noise. Each is fitted with several settings (default; all 53 expressions;
100 identity modes; contour step off). Reported: landmark error (px, fitted projection vs. the
noise-free landmarks), residual rms, pose error, expression error per fitted expression (mean absolute
error, and the mean weight given to expressions that were 0), time per fit.

Real portraits: obama.jpg and ffhq_00104.png (smiling, open mouth) from ../shared/data/portraits,
landmarks by solver.landmarks.detect_faces: residual rms and the recovered jawOpen / smile weights; an
overlay (photo, detected landmarks in red, fitted model points in green, the fitted face mesh's
outline) is written to DIR (default /tmp).

Writes benchmarks/results/fit_synthetic.json unless --json names another file.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")      # one BLAS thread: small matrices, a shared 2-core machine

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solver.fit import DEFAULT_EXPRESSIONS, Pose, fit_face, rendered_landmarks  # noqa: E402
from solver.model.ict import load_ict  # noqa: E402

PORTRAITS = ROOT.parent / "shared" / "data" / "portraits"
PHOTOS = ("obama.jpg", "ffhq_00104.png")
SETTINGS = {
    "default": {},
    "all_53_expressions": {"expressions": "all"},
    "identity_100": {"n_identity": 100},
    "no_contour": {"contour": False},
}


def synthetic_faces(mesh, n: int, seed: int):
    rng = np.random.default_rng(seed)
    names = list(mesh.expression_names)
    faces = []
    for _ in range(n):
        w = rng.normal(0.0, 1.0, mesh.identity.shape[0])
        e = np.zeros(len(names))
        for name in rng.choice(DEFAULT_EXPRESSIONS, int(rng.integers(0, 4)), replace=False):
            e[names.index(name)] = rng.uniform(0.2, 0.9)
        pose = Pose(float(rng.uniform(8, 14)), float(rng.uniform(-15, 15)), float(rng.uniform(-40, 40)),
                    float(rng.uniform(-10, 10)), (400.0, 400.0))
        clean = rendered_landmarks(mesh, pose, w, e)
        faces.append({"w": w, "e": e, "pose": pose, "clean": clean,
                      "obs": clean + rng.normal(0.0, 1.0, clean.shape)})
    return faces


def run_setting(mesh, faces, kwargs):
    names = list(mesh.expression_names)
    rows = []
    for face in faces:
        t = time.perf_counter()
        fit = fit_face(face["obs"], mesh, **kwargs)
        dt = time.perf_counter() - t
        proj, _ = fit.pose.project(fit.landmark_points(mesh))
        p, q = fit.pose, face["pose"]
        rows.append({"lm_err": float(np.sqrt(np.mean(np.sum((proj - face["clean"]) ** 2, 1)))),
                     "rms": fit.info["rms_px"], "time": dt, "nfev": fit.info["nfev"],
                     "yaw": abs(p.yaw - q.yaw), "pitch": abs(p.pitch - q.pitch), "roll": abs(p.roll - q.roll),
                     "scale_rel": abs(p.scale / q.scale - 1.0),
                     "e_err": np.abs(fit.expression - face["e"]), "e_true": face["e"],
                     "fitted": [names.index(nm) for nm in fit.info["expressions"]]})
    per_expr = {}
    for name in DEFAULT_EXPRESSIONS:
        k = names.index(name)
        errs = np.array([r["e_err"][k] for r in rows])
        active = np.array([r["e_true"][k] > 0 for r in rows])
        per_expr[name] = {"mae": float(errs.mean()),
                          "mae_when_active": float(errs[active].mean()) if active.any() else None,
                          "n_active": int(active.sum())}
    spurious = [r["e_err"][[k for k in r["fitted"] if r["e_true"][k] == 0]].mean() for r in rows]
    col = lambda key: np.array([r[key] for r in rows])   # noqa: E731
    return {
        "landmark_error_px": {"mean": float(col("lm_err").mean()), "median": float(np.median(col("lm_err"))),
                              "max": float(col("lm_err").max())},
        "residual_rms_px": {"mean": float(col("rms").mean()), "max": float(col("rms").max())},
        "pose_error_deg": {a: {"mean": float(col(a).mean()), "max": float(col(a).max())}
                           for a in ("yaw", "pitch", "roll")},
        "scale_rel_error": {"mean": float(col("scale_rel").mean()), "max": float(col("scale_rel").max())},
        "expression_mae": per_expr,
        "inactive_expression_mean_weight": float(np.mean(spurious)),
        "time_s": {"mean": float(col("time").mean()), "median": float(np.median(col("time"))),
                   "max": float(col("time").max())},
        "nfev": {"mean": float(col("nfev").mean()), "max": int(col("nfev").max())},
    }


def overlay(path: Path, image, obs, fit, mesh, out: Path):
    import cv2

    img = (np.clip(image[..., :3], 0, 1) * 255).astype(np.uint8)[..., ::-1].copy()
    xy, _ = fit.pose.project(fit.mesh_vertices(mesh))
    tri = mesh.triangles[mesh.part_mask("face")]
    # the face part's border edges (edges of one triangle): the mesh outline, eye and mouth openings
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    for a, b in uniq[count == 1]:
        cv2.line(img, tuple(map(int, np.round(xy[a]))), tuple(map(int, np.round(xy[b]))), (255, 200, 0), 1,
                 cv2.LINE_AA)
    pts, _ = fit.pose.project(fit.landmark_points(mesh))
    r = max(2, int(round(img.shape[1] / 300)))
    for p, q in zip(obs, pts):
        cv2.circle(img, tuple(map(int, np.round(p))), r, (0, 0, 255), -1, cv2.LINE_AA)
        cv2.circle(img, tuple(map(int, np.round(q))), r + 2, (0, 200, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(out), img)


def run_photos(mesh, out_dir: Path):
    from solver.io import read_image
    from solver.landmarks import detect_faces

    results = {}
    for name in PHOTOS:
        path = PORTRAITS / name
        image, _ = read_image(path)
        faces = detect_faces(image)
        if not faces:
            results[name] = {"error": "no face found"}
            continue
        obs = faces[0].landmarks
        fit = fit_face(obs, mesh)
        weights = fit.expression_weights(mesh)
        iod = float(np.linalg.norm(obs[36] - obs[45]))
        target = out_dir / f"fit_overlay_{Path(name).stem}.png"
        overlay(path, image, obs, fit, mesh, target)
        results[name] = {
            "size": [int(image.shape[1]), int(image.shape[0])], "iod_px": iod,
            "rms_px": fit.info["rms_px"], "rms_inner_px": fit.info["rms_inner_px"],
            "rms_jaw_px": float(np.sqrt(np.mean(fit.residual_px[np.r_[0:17]] ** 2))),
            "pose": fit.pose.as_dict(), "time_s": fit.info["time_s"],
            "jawOpen": weights["jawOpen"], "mouthSmile_L": weights["mouthSmile_L"],
            "mouthSmile_R": weights["mouthSmile_R"],
            "nonzero_expressions": {k: round(v, 3) for k, v in weights.items() if v > 0.02},
            "overlay": str(target)}
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "fit_synthetic.json")
    ap.add_argument("--overlays", type=Path, default=Path("/tmp"))
    args = ap.parse_args(argv)

    t = time.perf_counter()
    mesh = load_ict()
    load_s = time.perf_counter() - t
    t = time.perf_counter()
    fit_face(np.asarray(rendered_landmarks(mesh, Pose(10.0, 0.0, 0.0, 0.0, (0.0, 0.0)))), mesh)
    first_s = time.perf_counter() - t            # includes building the cached landmark basis
    faces = synthetic_faces(mesh, args.n, args.seed)
    settings = {name: run_setting(mesh, faces, kw) for name, kw in SETTINGS.items()}
    photos = run_photos(mesh, args.overlays)

    print(f"{args.n} synthetic faces (identity ~ N(0,1), 0-3 expressions, yaw +-40, 1 px noise); "
          f"load_ict {load_s:.2f} s, first fit (with the basis) {first_s:.3f} s")
    print(f"{'setting':<20} {'lm err px':>10} {'resid px':>9} {'yaw deg':>8} {'pitch':>6} {'roll':>6} "
          f"{'jawOpen':>8} {'smile L':>8} {'inactive':>9} {'time s':>7} {'max s':>6}")
    for name, r in settings.items():
        ex = r["expression_mae"]
        print(f"{name:<20} {r['landmark_error_px']['mean']:>10.2f} {r['residual_rms_px']['mean']:>9.2f} "
              f"{r['pose_error_deg']['yaw']['mean']:>8.2f} {r['pose_error_deg']['pitch']['mean']:>6.2f} "
              f"{r['pose_error_deg']['roll']['mean']:>6.2f} {ex['jawOpen']['mae']:>8.3f} "
              f"{ex['mouthSmile_L']['mae']:>8.3f} {r['inactive_expression_mean_weight']:>9.3f} "
              f"{r['time_s']['mean']:>7.3f} {r['time_s']['max']:>6.3f}")
    print("expression mean abs error (default setting; when active):")
    for name, v in settings["default"]["expression_mae"].items():
        act = "-" if v["mae_when_active"] is None else f"{v['mae_when_active']:.3f} (n={v['n_active']})"
        print(f"  {name:<16} {v['mae']:.3f}   {act}")
    for name, r in photos.items():
        if "error" in r:
            print(f"{name}: {r['error']}")
            continue
        print(f"{name}: rms {r['rms_px']:.2f} px (inner {r['rms_inner_px']:.2f}, jaw {r['rms_jaw_px']:.2f}; "
              f"iod {r['iod_px']:.0f} px), yaw {r['pose']['yaw_deg']:.1f}, jawOpen {r['jawOpen']:.2f}, "
              f"smile L/R {r['mouthSmile_L']:.2f}/{r['mouthSmile_R']:.2f}, {r['time_s']:.3f} s -> {r['overlay']}")

    out = {"benchmark": "fit_synthetic", "n": args.n, "seed": args.seed,
           "machine": {"platform": platform.platform(), "python": platform.python_version(),
                       "cpus": os.cpu_count()},
           "load_ict_s": load_s, "first_fit_s": first_s, "settings": SETTINGS_DOC, "results": settings,
           "photos": photos}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


SETTINGS_DOC = {name: {k: v for k, v in kw.items()} for name, kw in SETTINGS.items()}

if __name__ == "__main__":
    raise SystemExit(main())
