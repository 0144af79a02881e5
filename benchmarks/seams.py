"""Benchmark: edges the relight adds that the photo does not have (issue 21) -- the "unexplained edges of the
change of light", and whether the light still reaches the person.

    python benchmarks/seams.py [--data DIR] [--json OUT] [--sheet OUT.png] [--maps DIR]

Photos: the six FFHQ portraits with a skin mask (1024 x 1024; ``../shared/data/portraits``), each solved once
with the default method and the person scope (:func:`relight_app.pipeline.solve`, as ``relight run``), then
relit by the numpy renderer (:func:`solver.relight`, the pixels ``relight run --renderer numpy`` writes) under
the presets ``left`` and ``rembrandt-left``, exposure matched, in both scopes (``person``; ``face``: the same
decomposition set to the face scope by :func:`solver.person.with_scope`).

**Unexplained edges** (:func:`unexplained_edges`): with ``s`` = a Gaussian of sigma = 0.6 % of the image width,
``r = s * log(relit / photo)`` and ``p = s * log(photo)`` (luminances, Rec. 709, floored at 1/255), a pixel is an
unexplained edge when the change of light changes fast, ``|grad r| * sigma > 0.08``, where the photo itself
barely does, ``|grad p| * sigma < 0.04``. The figure is their share of the pixels outside the skin mask
(``*_skinmask.png``, upsampled nearest): an edge of the relight that no edge of the photo explains -- a
phantom ear, a line across a hat or the jaw, a band on the backdrop. The reference relit images (Hou et al.
2022, 256 x 256, ``reference_relit/``) are scored against the photo brought to their size the same way.
Goal (issue 21): <= 1.0 % mean, <= 2.0 % for every photo and light.

**The light reaches the person** (person scope, side light ``left``): the mean ``|log(relit / photo)|`` (luminance)
of the hair above the face -- matte pixels (alpha >= 0.5) above the skin mask, over its columns -- and of the
neck -- matte pixels below the skin mask, over its middle half of columns, down to half the mask's height --
each over the same of the skin (goal: >= 0.5).

``--sheet`` (default ``docs/seams.png``): per photo, the unexplained-edge pixels outside the skin mask (the ones
counted) in magenta over the relit photo
(256 px): reference | face left | face rembrandt-left | person left | person rembrandt-left. ``--maps DIR``
also writes each full-resolution overlay. Results: ``benchmarks/results/seams.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (sets one BLAS thread before numpy loads)
from benchmarks.portraits import DATA, portraits, skin_mask, thumb, write_sheet  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import solver  # noqa: E402
from relight_app.pipeline import solve  # noqa: E402
from solver.io import read_image, write_image  # noqa: E402
from solver.lighting import LUMINANCE  # noqa: E402
from solver.person import with_scope  # noqa: E402
from solver.presets import match_exposure, preset_lighting  # noqa: E402

LIGHTS = ("left", "rembrandt-left")
SCOPES = ("face", "person")
SIGMA_FRACTION = 0.006
CHANGE = 0.08
PHOTO_EDGE = CHANGE / 2
FLOOR = 1.0 / 255.0
MEAN_GOAL, EACH_GOAL = 0.010, 0.020
REACH_GOAL = 0.5
MAGENTA = np.array([1.0, 0.0, 1.0], np.float32)


def luminance(image) -> np.ndarray:
    a = np.asarray(image, np.float64)
    if a.ndim == 2:
        return a
    return a[..., :3] @ LUMINANCE


def _blurred_gradient(a: np.ndarray, sigma: float) -> np.ndarray:
    """``|grad (G_sigma * a)| * sigma``: the change of the blurred ``a`` over one sigma."""
    k = 2 * int(np.ceil(3 * sigma)) + 1
    b = cv2.GaussianBlur(a.astype(np.float64), (k, k), sigma, borderType=cv2.BORDER_REPLICATE)
    gy, gx = np.gradient(b)
    return np.hypot(gx, gy) * sigma


def unexplained_edges(relit, photo) -> np.ndarray:
    """(H, W) bool: where the change of light ``log(relit / photo)`` changes by more than :data:`CHANGE` per
    sigma while the photo's own log-luminance changes by less than :data:`PHOTO_EDGE` (both blurred by a
    Gaussian of sigma = :data:`SIGMA_FRACTION` of the width)."""
    Lr, Lp = np.maximum(luminance(relit), FLOOR), np.maximum(luminance(photo), FLOOR)
    sigma = SIGMA_FRACTION * Lp.shape[1]
    change = _blurred_gradient(np.log(Lr / Lp), sigma)
    edges = _blurred_gradient(np.log(Lp), sigma)
    return (change > CHANGE) & (edges < PHOTO_EDGE)


def reach(relit, photo, alpha, skin) -> dict:
    """The mean ``|log(relit / photo)|`` of the hair above the face and of the neck, over that of the skin."""
    r = np.abs(np.log(np.maximum(luminance(relit), FLOOR) / np.maximum(luminance(photo), FLOOR)))
    H, W = skin.shape
    rows, cols = np.nonzero(skin)
    top, bottom, left, right = rows.min(), rows.max(), cols.min(), cols.max()
    person = np.asarray(alpha) >= 0.5
    yy, xx = np.mgrid[0:H, 0:W]
    hair = person & ~skin & (yy < top) & (xx >= left) & (xx <= right)
    q = (right - left) // 4
    neck = person & ~skin & (yy > bottom) & (yy <= bottom + (bottom - top) // 2) & (xx >= left + q) & (xx <= right - q)
    face = float(r[skin].mean())
    out = {"skin": round(face, 4)}
    for name, region in (("hair", hair), ("neck", neck)):
        out[name] = round(float(r[region].mean()), 4) if region.any() else None
        out[f"{name}_over_skin"] = round(float(r[region].mean()) / face, 3) if region.any() and face > 0 else None
        out[f"{name}_pixels"] = int(region.sum())
    return out


def overlay(relit, edges) -> np.ndarray:
    a = np.asarray(relit, np.float32)
    a = np.repeat(a[..., None], 3, 2) if a.ndim == 2 else a[..., :3].copy()
    a[edges] = MAGENTA
    return a


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "seams.json"))
    ap.add_argument("--sheet", default=str(ROOT / "docs" / "seams.png"))
    ap.add_argument("--maps", default=None, help="also write every full-resolution overlay into this folder")
    args = ap.parse_args(argv)
    maps = Path(args.maps) if args.maps else None
    if maps is not None:
        maps.mkdir(parents=True, exist_ok=True)
    model = solver.load_model()
    rows, results = [], []
    for photo_path, mask_path, ref_path in portraits(Path(args.data)):
        name = photo_path.stem
        print(name, file=sys.stderr, flush=True)
        dp = solve(photo_path, model=model, scope="person", renderer="numpy")
        photo = dp.image
        skin = skin_mask(mask_path, photo.shape[:2])
        outside = ~skin
        entry = {"photo": name, "shares": {}}
        cells = []
        if ref_path.is_file():
            ref = read_image(ref_path)[0]
            small = cv2.resize(np.asarray(photo, np.float32), ref.shape[1::-1], interpolation=cv2.INTER_AREA)
            ref_skin = skin_mask(mask_path, ref.shape[:2])
            e = unexplained_edges(ref, small)
            entry["reference"] = round(float(e[~ref_skin].mean()), 5)
            cells.append(thumb(overlay(ref, e & ~ref_skin)))
        else:
            cells.append(np.zeros((256, 256, 3), np.uint8))
        for scope in SCOPES:
            d = dp if scope == "person" else with_scope(dp, "face", model=model)
            for light in LIGHTS:
                relit = solver.relight(d, match_exposure(d, preset_lighting(light)))
                e = unexplained_edges(relit, photo)
                share = float(e[outside].mean())
                entry["shares"][f"{scope}/{light}"] = round(share, 5)
                cells.append(thumb(overlay(relit, e & outside)))
                if maps is not None:
                    write_image(maps / f"{name}_{scope}_{light}.png", overlay(relit, e & outside), overwrite=True)
                if scope == "person" and light == "left":
                    entry["reach"] = reach(relit, photo, dp.person_alpha, skin)
        print(f"  {name}: " + ", ".join(f"{k} {v * 100:.2f} %" for k, v in entry["shares"].items())
              + (f"; reference {entry['reference'] * 100:.2f} %" if "reference" in entry else ""), file=sys.stderr)
        results.append(entry)
        rows.append((name, cells))
    shares = [v for r in results for v in r["shares"].values()]
    by_case = {k: round(float(np.mean([r["shares"][k] for r in results])), 5) for k in results[0]["shares"]}
    refs = [r["reference"] for r in results if "reference" in r]
    summary = {"mean": round(float(np.mean(shares)), 5), "min": round(float(np.min(shares)), 5),
               "max": round(float(np.max(shares)), 5), "by_case": by_case,
               "reference_mean": round(float(np.mean(refs)), 5) if refs else None,
               "goal": {"mean": MEAN_GOAL, "each": EACH_GOAL, "reach": REACH_GOAL},
               "met": bool(np.mean(shares) <= MEAN_GOAL and np.max(shares) <= EACH_GOAL)}
    print(f"unexplained edges outside the skin: mean {summary['mean'] * 100:.2f} % "
          f"({summary['min'] * 100:.2f}-{summary['max'] * 100:.2f} %); reference "
          f"{(summary['reference_mean'] or 0) * 100:.2f} %; goal <= 1.0 % mean, <= 2.0 % each: "
          f"{'met' if summary['met'] else 'not met'}")
    for r in results:
        g = r.get("reach", {})
        print(f"  {r['photo']}: hair/skin {g.get('hair_over_skin')}, neck/skin {g.get('neck_over_skin')}")
    titles = ["reference (Hou et al.)", *(f"{s} {l}" for s in SCOPES for l in LIGHTS)]
    write_sheet(Path(args.sheet), rows, "mrf", titles=titles)
    out = {"summary": summary, "photos": results, "sigma_fraction": SIGMA_FRACTION, "change": CHANGE,
           "photo_edge": PHOTO_EDGE, "machine": C.machine(), "provenance": C.provenance(), "command": C.command()}
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    print(f"-> {args.json}, {args.sheet}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
