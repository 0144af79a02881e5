"""Benchmark: how relighting covers, keeps and looks on real portraits (issues 11 and 12).

    python benchmarks/portraits.py [--data DIR] [--json OUT] [--sheet OUT.png] [--method NAME] [--runs N]

Photos: the six FFHQ portraits of ``../shared/data/portraits`` that have a ``ffhq_*_skinmask.png``
(1024 x 1024 photos; 256 x 256 masks of the face, hairline to jaw line, cheek to cheek, eyes and mouth
included, ears, neck and hair excluded; their few anti-aliased edge pixels are 64 or 128). The mask is
thresholded at 128 (>= 0.5) at 256 px and brought to the photo's size by nearest-neighbour upsampling
(``cv2.INTER_NEAREST``: each mask pixel becomes a 4 x 4 block, so no new edge values are invented).

Per photo, for ``--method`` (default: the library's default, ``solver.decompose.DEFAULT_METHOD``):

- **coverage**: share of the mask's pixels inside the relit region, ``Decomposition.mask > 0.5``
  (issue 11's goal: >= 97 %);
- **spill**: share of the relit region outside the mask;
- **self-relight PSNR** (dB, peak 1, all channels) over the relit region of ``relight(d, d.lighting)``
  against the photo: a photo relit to its own estimated lighting should come back unchanged (issue 12's
  goal for the default: >= 40 dB). The same figure for ``method="shbmm"`` (Algorithm 1 and the ratio image
  of Eq. 16, decomposed from the same landmarks) is reported beside it;
- **decompose time**, warm (the model and the dlib models loaded and one untimed decompose first), one
  BLAS thread (set before numpy loads, as in benchmarks/common.py), the median of ``--runs`` runs.

``--sheet`` (default ``docs/portraits.png``) writes a contact sheet, one row per photo: the photo | relit
with the presets ``front``, ``left``, ``rembrandt-left`` (``solver.presets.preset_lighting`` scaled by
``match_exposure``, as ``relight run --light PRESET`` does) | the ``reference_relit/`` image (Hou et al.,
CVPR 2022, a learned relighter: for looking at only, its lighting is not published), each 256 px
(``cv2.INTER_AREA``), with column titles drawn by Pillow's ImageDraw. Results go to
``benchmarks/results/portraits.json``. Only the public API is used (``solver.decompose``,
``solver.relight``, ``Decomposition.mask``, ``solver.presets``), so the benchmark runs unchanged on
another face model.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common as C  # noqa: E402  (sets one BLAS thread before numpy loads)

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

import solver  # noqa: E402
from solver.decompose import DEFAULT_METHOD, METHODS  # noqa: E402
from solver.errors import one_line  # noqa: E402
from solver.io import read_image  # noqa: E402
from solver.presets import match_exposure, preset_lighting  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
PRESETS = ("front", "left", "rembrandt-left")
THUMB = 256
COVERAGE_GOAL = 0.97
PSNR_GOAL_DB = 40.0
SHEET_MAX_BYTES = 1_500_000


def portraits(data: Path) -> list[tuple[Path, Path, Path]]:
    """(photo, skin mask, reference relit) of every ``ffhq_*`` photo with a skin mask, sorted."""
    folder = Path(data) / "portraits"
    out = []
    for m in sorted(folder.glob("ffhq_*_skinmask.png")):
        stem = m.name[: -len("_skinmask.png")]
        out.append((folder / f"{stem}.png", m, folder / "reference_relit" / f"{stem}_geomconsistentfr.png"))
    if not out:
        raise SystemExit(f"no ffhq_*_skinmask.png in {folder}")
    return out


def skin_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """The skin mask (>= 128 of 255) brought to ``shape`` (H, W) by nearest-neighbour upsampling."""
    m, _ = read_image(path)
    m = m if m.ndim == 2 else m[..., 0]
    binary = (m >= 0.5).astype(np.uint8)
    return cv2.resize(binary, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST).astype(bool)


def self_relight(d) -> dict:
    """``relight(d, d.lighting)`` against the photo over the relit region (``d.mask > 0.5``), all channels:
    ``psnr_db`` (peak 1; None when the two are identical, an infinite PSNR) and ``max_error_255`` (the
    largest absolute difference, in 8-bit gray levels)."""
    region = np.asarray(d.mask) > 0.5
    diff = (np.asarray(solver.relight(d, d.lighting, mode=MODE if d.mrf is not None else None), np.float64)[region]
            - np.asarray(d.image, np.float64)[region])
    mse = float(np.mean(diff ** 2))
    return {"psnr_db": None if mse == 0 else float(10 * np.log10(1.0 / mse)),
            "max_error_255": float(np.abs(diff).max() * 255)}


#: The face model measured (``--model``; None: the shipped one) and the relight mode (``--relight-mode``;
#: None: the method's own).
MODEL = None
MODE = None


def timed_decompose(photo: Path, method: str, runs: int):
    """(last Decomposition, median seconds, all seconds) of ``runs`` warm decompositions."""
    seconds, d = [], None
    for _ in range(max(1, runs)):
        t = time.perf_counter()
        d = solver.decompose(photo, method=method, model=MODEL)
        seconds.append(time.perf_counter() - t)
    return d, statistics.median(seconds), seconds


def measure(photo: Path, mask_path: Path, method: str, runs: int) -> tuple[dict, object]:
    """The figures of one photo (see the module text) and its decomposition with ``method``."""
    d, median_s, runs_s = timed_decompose(photo, method, runs)
    skin = skin_mask(mask_path, d.image.shape[:2])
    relit = np.asarray(d.mask) > 0.5
    inside = int((skin & relit).sum())
    row = {"photo": photo.name, "shape": list(d.image.shape), "method": method,
           "skin_pixels": int(skin.sum()), "relit_pixels": int(relit.sum()),
           "coverage": inside / max(int(skin.sum()), 1),
           "spill": (int(relit.sum()) - inside) / max(int(relit.sum()), 1),
           "self_relight": {method: self_relight(d)},
           "decompose_s": round(median_s, 4), "runs_decompose_s": [round(s, 4) for s in runs_s]}
    if method != "shbmm":
        t = time.perf_counter()
        s = solver.decompose(photo, method="shbmm", landmarks=d.landmarks, model=MODEL)
        row["shbmm_decompose_s"] = round(time.perf_counter() - t, 4)
        row["self_relight"]["shbmm"] = self_relight(s)
    return row, d


def thumb(image: np.ndarray) -> np.ndarray:
    """RGB uint8 THUMB x THUMB (INTER_AREA) of a float image in [0, 1] (gray repeated, alpha dropped)."""
    a = np.asarray(image, np.float32)
    a = np.repeat(a[..., None], 3, 2) if a.ndim == 2 else a[..., :3]
    a = cv2.resize(a, (THUMB, THUMB), interpolation=cv2.INTER_AREA)
    return (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)


def sheet_row(d, reference: Path) -> list[np.ndarray]:
    """photo | relit under each of PRESETS (exposure matched) | the reference relit image."""
    cells = [thumb(d.image)]
    cells += [thumb(solver.relight(d, match_exposure(d, preset_lighting(p)), mode=MODE)) for p in PRESETS]
    cells.append(thumb(read_image(reference)[0]) if reference.is_file() else np.zeros((THUMB, THUMB, 3), np.uint8))
    return cells


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)      # Pillow >= 10.1: the scalable default font
    except TypeError:
        return ImageFont.load_default()


def write_sheet(path: Path, rows: list[tuple[str, list[np.ndarray]]], method: str, titles=None) -> int:
    """The contact sheet: a title bar with the column names (``titles``; default: this benchmark's), each
    row labelled with its photo; the cells are square, all the size of the first (:data:`THUMB` for this
    benchmark's own); returns the bits per channel it was stored with."""
    if titles is None:
        titles = ["photo", *(f"{p} ({method}{', ' + MODE if MODE else ''})" for p in PRESETS),
                  "reference (Hou et al. 2022)"]
    head, label = 28, 20
    cell_px = rows[0][1][0].shape[0] if rows and rows[0][1] else THUMB      # square cells, all of one size
    W = cell_px * len(titles)
    canvas = Image.new("RGB", (W, head + len(rows) * (cell_px + label)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    font = _font(16)
    for j, t in enumerate(titles):
        draw.text((j * cell_px + cell_px // 2, head // 2), t, fill=(0, 0, 0), font=font, anchor="mm")
    for i, (name, cells) in enumerate(rows):
        y = head + i * (cell_px + label)
        draw.text((4, y + label // 2), name, fill=(0, 0, 0), font=_font(14), anchor="lm")
        for j, cell in enumerate(cells):
            canvas.paste(Image.fromarray(cell), (j * cell_px, y + label))
    # Size: the lossless 8-bit PNG of these 30 photos is ~1.7 MB; a 256-colour palette bands on smooth skin,
    # so instead the fewest low bits are dropped that keep the file under SHEET_MAX_BYTES (7 bits per
    # channel, +-1 gray level, on the v1 sheet), each value put at the middle of its step.
    pixels = np.asarray(canvas)
    for dropped in range(4):
        step = 1 << dropped
        data = io.BytesIO()
        Image.fromarray((pixels // step * step + step // 2).astype(np.uint8)).save(data, "PNG", optimize=True)
        if data.tell() <= SHEET_MAX_BYTES:
            break
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.getvalue())
    os.replace(tmp, path)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {8 - dropped} bits per channel)")
    return 8 - dropped


def _stats(values) -> dict:
    v = [float(x) for x in values]
    return {"median": statistics.median(v), "min": min(v), "max": max(v)}


def _db(v) -> float:
    """A PSNR for comparing and sorting: None (identical images) is +inf."""
    return float("inf") if v is None else float(v)


def _psnr_stats(values) -> dict:
    """Median and range of PSNRs; None (identical) counts as +inf and is written back as None."""
    out = _stats(_db(v) for v in values)
    return {k: (None if np.isinf(x) else x) for k, x in out.items()}


def summarize(rows: list[dict], method: str) -> dict:
    out = {"coverage": _stats(r["coverage"] for r in rows), "spill": _stats(r["spill"] for r in rows),
           "decompose_s": _stats(r["decompose_s"] for r in rows)}
    for m in rows[0]["self_relight"]:
        out[f"self_psnr_db_{m}"] = _psnr_stats(r["self_relight"][m]["psnr_db"] for r in rows)
        out[f"self_max_error_255_{m}"] = _stats(r["self_relight"][m]["max_error_255"] for r in rows)
    out["goals"] = {"coverage_ge_97pct": all(r["coverage"] >= COVERAGE_GOAL for r in rows),
                    f"self_psnr_{method}_ge_40db": all(_db(r["self_relight"][method]["psnr_db"]) >= PSNR_GOAL_DB
                                                      for r in rows)}
    return out


def _fmt_db(v) -> str:
    return f"{'exact':>8s}   " if v is None else f"{v:8.1f} dB"


def print_table(rows: list[dict], summary: dict, method: str) -> None:
    methods = list(rows[0]["self_relight"])
    print(f"{'photo':16s} {'coverage':>9s} {'spill':>7s}" + "".join(f" {'PSNR ' + m:>11s}" for m in methods)
          + f" {'decompose':>10s}")
    for r in rows:
        print(f"{r['photo']:16s} {100 * r['coverage']:8.1f}% {100 * r['spill']:6.1f}% "
              + " ".join(_fmt_db(r["self_relight"][m]["psnr_db"]) for m in methods)
              + f" {r['decompose_s']:8.2f} s")
    s = summary
    for k in ("median", "min", "max"):
        print(f"{k:16s} {100 * s['coverage'][k]:8.1f}% {100 * s['spill'][k]:6.1f}% "
              + " ".join(_fmt_db(s[f"self_psnr_db_{m}"][k]) for m in methods)
              + f" {s['decompose_s'][k]:8.2f} s")
    print(f"goals: coverage >= 97 % on every photo: {s['goals']['coverage_ge_97pct']}; "
          f"self-relight PSNR ({method}) >= 40 dB on every photo: {s['goals'][f'self_psnr_{method}_ge_40db']}")


def _shown(path: Path) -> str:
    """``path`` relative to the repository when inside it."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder (holds portraits/)")
    ap.add_argument("--json", type=Path, default=C.RESULTS / "portraits.json")
    ap.add_argument("--sheet", type=Path, default=ROOT / "docs" / "portraits.png",
                    help="contact sheet PNG (default docs/portraits.png)")
    ap.add_argument("--no-sheet", action="store_true", help="do not write the contact sheet")
    ap.add_argument("--method", default=DEFAULT_METHOD, choices=METHODS,
                    help=f"decomposition method measured and shown (default {DEFAULT_METHOD})")
    ap.add_argument("--runs", type=int, default=3, help="timed decompositions per photo (median; default 3)")
    ap.add_argument("--model", type=Path, default=None, help="face model file (default: the shipped model)")
    ap.add_argument("--relight-mode", choices=("eq22", "ratio", "hybrid"), default=None,
                    help="relight mode of the measured method (default: its own)")
    args = ap.parse_args(argv)
    global MODEL, MODE
    MODEL = None if args.model is None else solver.load_model(args.model)
    MODE = args.relight_mode

    photos = portraits(args.data)
    load_start = os.getloadavg()[0]
    t = time.perf_counter()
    solver.decompose(photos[0][0], method=args.method, model=MODEL)   # warm: model, dlib models, caches
    warm_s = time.perf_counter() - t
    rows, cells = [], []
    failed = []
    for photo, mask, reference in photos:
        try:
            row, d = measure(photo, mask, args.method, args.runs)
        except solver.RelightError as exc:                  # reported and left out of the summary
            failed.append({"photo": photo.name, "error": one_line(exc)})
            print(f"{photo.name}: FAILED {failed[-1]['error']}", flush=True)
            continue
        rows.append(row)
        psnrs = ", ".join(f"{m} {_fmt_db(v['psnr_db']).strip()}" for m, v in row["self_relight"].items())
        print(f"{photo.name}: coverage {100 * row['coverage']:.1f} %, spill {100 * row['spill']:.1f} %, "
              f"self-relight {psnrs}, {row['decompose_s']:.2f} s", flush=True)
        if not args.no_sheet:
            cells.append((photo.stem, sheet_row(d, reference)))
    if not rows:
        raise SystemExit("no portrait could be decomposed")
    summary = summarize(rows, args.method)
    print()
    print_table(rows, summary, args.method)
    sheet_bits = None if args.no_sheet else write_sheet(args.sheet, cells, args.method)
    C.write_json(args.json, {
        "benchmark": "portraits", "command": C.command(), "machine": C.machine(), "provenance": C.provenance(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "method": args.method, "runs": args.runs,
        "model": _shown(args.model) if args.model is not None else "shipped", "relight_mode": args.relight_mode,
        "first_decompose_s": round(warm_s, 4),
        "load_average_1min": {"start": round(load_start, 2), "end": round(os.getloadavg()[0], 2),
                              "note": "the machine is shared; above its core count the times are inflated"},
        "mask": "skin mask >= 128 at 256 px, upsampled to the photo by nearest neighbour (cv2.INTER_NEAREST)",
        "relit_region": "Decomposition.mask > 0.5",
        "goals": {"coverage": COVERAGE_GOAL, "self_psnr_db": PSNR_GOAL_DB},
        "summary": summary, "photos": rows, "failed": failed,
        "sheet": None if args.no_sheet else {"path": _shown(args.sheet), "bits_per_channel": sheet_bits,
                                             "columns": ["photo", *PRESETS, "reference_relit"], "cell_px": THUMB}})
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
