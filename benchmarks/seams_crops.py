"""Benchmark sheet: full-resolution crops of the relit portraits where seams show (issue 21), before and after.

    python benchmarks/seams_crops.py --save DIR [--tree CHECKOUT]      # relight with a checkout's code
    python benchmarks/seams_crops.py --before DIR [--sheet docs/seams_crops.png]

Each of the six FFHQ portraits (``../shared/data/portraits``) is solved with the default method and scope
(:func:`relight_app.pipeline.solve`, as ``relight run``) and relit by the numpy renderer under the preset
``rembrandt-left``, exposure matched. Four crops are cut at the photo's full resolution, placed from its
landmarks (``s`` = the outer-eye-corner distance), each ``1.2 s`` square: **ear** -- centred ``0.4 s``
beyond the face's outline at landmark 16, ``0.2 s`` below the eyes; **hairline** -- ``0.5 s`` above the
brows (landmarks 19-24); **jaw and neck** -- ``0.45 s`` below the chin (landmark 8); **backdrop** -- ``0.6 s``
beyond the outline at landmark 0, the background beside the head. ``--save DIR`` writes them (``.npz`` per
photo); ``--tree CHECKOUT`` imports ``solver`` and ``relight_app`` from another checkout (a ``git worktree``
of an earlier commit: the "before"). Without ``--save`` the current tree's crops are computed and the sheet
is written: per photo and crop, the photo | before (``--before DIR``) | after | the reference relighter's
image of that crop (Hou et al. 2022, 256 x 256, brought up to the crop's size; it is relit to its own
light), each cell 160 px.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _import_tree(tree: str | None):
    """Put ``tree`` (or this checkout) first on sys.path, so ``solver`` and ``relight_app`` come from it."""
    path = str(Path(tree).resolve()) if tree else str(ROOT)
    if path in sys.path:
        sys.path.remove(path)
    sys.path.insert(0, path)
    if str(ROOT) not in sys.path:
        sys.path.append(str(ROOT))


CROPS = ("ear", "hairline", "jaw and neck", "backdrop")
LIGHT = "rembrandt-left"
CELL = 160


def crop_boxes(landmarks, shape) -> list[tuple[int, int, int, int]]:
    """``(y0, y1, x0, x1)`` of each of :data:`CROPS`, from the 68 landmarks, inside an image of ``shape``."""
    import numpy as np

    lm = np.asarray(landmarks, dtype=np.float64)
    s = float(np.linalg.norm(lm[36] - lm[45]))
    half = int(round(0.6 * s))
    eye_y = float(lm[36:48, 1].mean())
    centres = [(eye_y + 0.2 * s, lm[16, 0] + 0.4 * s),          # ear
               (lm[19:25, 1].min() - 0.5 * s, lm[27, 0]),       # hairline
               (lm[8, 1] + 0.45 * s, lm[8, 0]),                 # jaw and neck
               (eye_y + 0.3 * s, lm[0, 0] - 0.6 * s)]           # backdrop
    H, W = shape
    out = []
    for cy, cx in centres:
        y0 = int(np.clip(round(cy) - half, 0, max(H - 2 * half, 0)))
        x0 = int(np.clip(round(cx) - half, 0, max(W - 2 * half, 0)))
        out.append((y0, min(y0 + 2 * half, H), x0, min(x0 + 2 * half, W)))
    return out


def relit_crops(data: Path) -> dict:
    """{photo name: (photo crops, relit crops, boxes, the photo's height)} with the code on sys.path."""
    import numpy as np

    import solver
    from benchmarks.portraits import portraits
    from relight_app.pipeline import solve
    from solver.presets import match_exposure, preset_lighting

    model = solver.load_model()
    out = {}
    for photo_path, _, _ in portraits(data):
        print(photo_path.stem, file=sys.stderr, flush=True)
        d = solve(photo_path, model=model, renderer="numpy")
        relit = solver.relight(d, match_exposure(d, preset_lighting(LIGHT)))
        boxes = crop_boxes(d.landmarks, d.image.shape[:2])
        out[photo_path.stem] = ([np.asarray(d.image[y0:y1, x0:x1]) for y0, y1, x0, x1 in boxes],
                                [np.asarray(relit[y0:y1, x0:x1]) for y0, y1, x0, x1 in boxes], boxes,
                                d.image.shape[0])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "portraits"))
    ap.add_argument("--save", default=None, help="write the relit crops into this folder (npz per photo)")
    ap.add_argument("--tree", default=None, help="import solver and relight_app from this checkout")
    ap.add_argument("--before", default=None, help="a folder of --save crops to show as 'before'")
    ap.add_argument("--sheet", default=str(ROOT / "docs" / "seams_crops.png"))
    args = ap.parse_args(argv)
    _import_tree(args.tree)
    from benchmarks import common as C  # noqa: F401  (one BLAS thread before numpy loads)

    import cv2
    import numpy as np

    data = Path(args.data).parent if Path(args.data).name == "portraits" else Path(args.data)
    crops = relit_crops(data)
    if args.save:
        folder = Path(args.save)
        folder.mkdir(parents=True, exist_ok=True)
        for name, (_, relit, boxes, _) in crops.items():
            np.savez_compressed(folder / f"{name}.npz", boxes=np.array(boxes),
                                **{f"crop{i}": c for i, c in enumerate(relit)})
        print(f"-> {folder}")
        return 0

    from benchmarks.portraits import portraits, write_sheet
    from solver.io import read_image

    def cell(a):
        a = np.asarray(a, np.float32)
        a = np.repeat(a[..., None], 3, 2) if a.ndim == 2 else a[..., :3]
        a = cv2.resize(a, (CELL, CELL), interpolation=cv2.INTER_AREA if a.shape[0] > CELL else cv2.INTER_LINEAR)
        return (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)

    blank = np.full((CELL, CELL, 3), 255, np.uint8)
    refs = {p.stem: r for p, _, r in portraits(data)}
    rows = []
    for name, (photo, relit, boxes, height) in crops.items():
        before = None
        if args.before and (Path(args.before) / f"{name}.npz").is_file():
            z = np.load(Path(args.before) / f"{name}.npz")
            if np.array_equal(z["boxes"], np.array(boxes)):
                before = [z[f"crop{i}"] for i in range(len(boxes))]
        ref = read_image(refs[name])[0] if refs[name].is_file() else None
        for i, (y0, y1, x0, x1) in enumerate(boxes):
            cells = [cell(photo[i]), cell(before[i]) if before else blank, cell(relit[i])]
            if ref is not None:
                k = ref.shape[0] / float(height)
                cells.append(cell(ref[int(y0 * k):max(int(y1 * k), int(y0 * k) + 1),
                                      int(x0 * k):max(int(x1 * k), int(x0 * k) + 1)]))
            else:
                cells.append(blank)
            rows.append((f"{name}: {CROPS[i]}", cells))
    titles = ["photo", "before", f"after ({LIGHT})", "reference (Hou et al.)"]
    write_sheet(Path(args.sheet), rows, "mrf", titles=titles)
    print(f"-> {args.sheet}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
