"""Benchmark: face detection + 68-point landmarks (solver.landmarks) on the annotated images.

    python benchmarks/landmarks.py [--data DIR] [--json OUT] [--repeat N]

For each iBUG-annotated image in DATA/landmarks (breakingbad.jpg, takeo.ppm, lenna.png) prints the number of
faces found, the normalised mean error (NME, mean point error / outer-eye-corner distance) of the face closest
to the annotation -- with the .pts file's 1-based points shifted to 0-based pixels (as read_pts does) and,
for comparison, unshifted -- and the median time of detect_faces. Also runs lenna upscaled 3x (the
downscale-detect / full-resolution-predict path) and the 28 Extended Yale B A+000E+00 crops (tight crops:
how many give one face with plausible landmarks, and how many of those needed the padded retry).
Writes the figures to benchmarks/results/landmarks.json unless --json names another file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solver import landmarks as lm  # noqa: E402

ANNOTATED = ("breakingbad.jpg", "takeo.ppm", "lenna.png")


def load(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        if im.mode not in ("L", "RGB"):
            im = im.convert("RGB")
        return np.asarray(im, dtype=np.float32) / 255.0


def timed(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def closest(faces, gt):
    return min(faces, key=lambda f: float(np.mean(np.linalg.norm(f.landmarks - gt, axis=1))))


def plausible(p: np.ndarray, shape) -> bool:
    h, w = shape[:2]
    inner = p[27:]
    margin = 0.15 * np.array([w, h])
    return bool(np.all(inner >= -0.5) and np.all(inner[:, 0] <= w - 0.5) and np.all(inner[:, 1] <= h - 0.5)
                and np.all(p >= -margin) and np.all(p <= np.array([w, h]) + margin)
                and p[36:48, 1].mean() < p[30:36, 1].mean() < p[48:68, 1].mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "landmarks.json")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per image (median reported)")
    args = ap.parse_args(argv)
    repeat = max(1, args.repeat)

    t = time.perf_counter()
    lm._get_detector()
    lm._get_predictor()
    load_s = time.perf_counter() - t
    print(f"model load: {load_s:.2f} s")

    results = {"images": {}, "model_load_s": load_s}
    print(f"{'image':16s} {'size':>10s} {'faces':>5s} {'NME':>7s} {'NME(no -1)':>10s} {'time':>8s}")
    for name in ANNOTATED:
        image = load(args.data / "landmarks" / name)
        gt = lm.read_pts(args.data / "landmarks" / (Path(name).stem + ".pts"))
        faces, secs = timed(lambda: lm.detect_faces(image), repeat)
        row = {"size": [image.shape[1], image.shape[0]], "faces": len(faces), "detect_s": secs}
        if faces:
            face = closest(faces, gt)
            row.update(nme=lm.normalized_mean_error(face.landmarks, gt),
                       nme_unshifted=lm.normalized_mean_error(face.landmarks, gt + 1.0),
                       box=list(face.box), score=face.score, areas=[f.area for f in faces])
        results["images"][name] = row
        size = f"{image.shape[1]}x{image.shape[0]}"
        print(f"{name:16s} {size:>10s} {len(faces):5d} {row.get('nme', float('nan')):7.4f} "
              f"{row.get('nme_unshifted', float('nan')):10.4f} {secs * 1000:6.0f} ms")

    # lenna 3x: detect on an 800 px copy, predict on the 1536 px image
    image = load(args.data / "landmarks" / "lenna.png")
    gt = lm.read_pts(args.data / "landmarks" / "lenna.pts")
    big = np.asarray(Image.fromarray(np.rint(image * 255).astype(np.uint8)).resize(
        (image.shape[1] * 3, image.shape[0] * 3), Image.BICUBIC), dtype=np.float32) / 255.0
    faces, secs = timed(lambda: lm.detect_faces(big), repeat)
    nme = lm.normalized_mean_error(closest(faces, (gt + 0.5) * 3 - 0.5).landmarks, (gt + 0.5) * 3 - 0.5) \
        if faces else float("nan")
    results["lenna_x3"] = {"size": [big.shape[1], big.shape[0]], "faces": len(faces), "nme": nme, "detect_s": secs}
    print(f"{'lenna x3':16s} {f'{big.shape[1]}x{big.shape[0]}':>10s} {len(faces):5d} {nme:7.4f} "
          f"{'':10s} {secs * 1000:6.0f} ms")

    # Extended Yale B frontal-light crops
    files = sorted((args.data / "CroppedYale").glob("yaleB*/yaleB*_P00A+000E+00.pgm"))
    ok, padded, failed, times = 0, 0, [], []
    for f in files:
        crop = load(f)
        t = time.perf_counter()
        faces = lm.detect_faces(crop)
        times.append(time.perf_counter() - t)
        if len(faces) == 1 and plausible(faces[0].landmarks, crop.shape):
            ok += 1
            padded += not lm.detect_faces(crop, pad_retry=False)
        else:
            failed.append(f.parent.name)
    results["yale_A+000E+00"] = {"n": len(files), "one_plausible_face": ok, "needed_pad_retry": padded,
                                 "failed": failed, "mean_detect_s": float(np.mean(times)) if times else None,
                                 "pad_retries": [list(r) for r in lm.PAD_RETRIES]}
    print(f"Yale B A+000E+00 crops: {ok}/{len(files)} give one plausible face ({padded} via the padded retry), "
          f"{np.mean(times) * 1000 if times else float('nan'):.0f} ms each" + (f"; failed: {failed}" if failed else ""))

    results["machine"] = {"cores": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                          "python": platform.python_version()}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
