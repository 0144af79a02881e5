"""``relight demo``: a headless run on the bundled sample portrait (``make run`` opens the desktop app).

It takes scikit-image's astronaut portrait (Eileen Collins, NASA, public domain), detects the face and
its 68 landmarks, decomposes it with the library's default method (the MRF refinement of Algorithm 2)
and writes into the output folder the photo, the landmarks and an overlay, the delit photo (the MRF
albedo, Eq. 20), the photo relit under a few presets (Eq. 22 with the Gaussian ratio detail of Sec. 7.1,
exposure matched), and the shipped face model's mean albedo, normals and depth maps.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from skimage import data

import solver
from solver.errors import RelightError
from solver.io import atomic_write_bytes, write_image
from solver.landmarks import detect_faces
from solver.model.face_model import load_model, shipped_model_path
from solver.presets import match_exposure, preset_lighting


def sample_portrait() -> np.ndarray:
    """The bundled sample: ``skimage.data.astronaut()`` as float32 RGB in [0, 1]."""
    return data.astronaut().astype(np.float32) / 255.0


def draw_landmarks(image: np.ndarray, landmarks: np.ndarray, radius: int = 2) -> np.ndarray:
    """A copy of an RGB image with the landmarks drawn as small green discs (OpenCV's filled circles)."""
    out = np.array(image[..., :3], dtype=np.float32, copy=True)
    for x, y in np.rint(landmarks).astype(int):
        cv2.circle(out, (int(x), int(y)), radius, (0.1, 1.0, 0.2), thickness=-1)
    return out


#: Files the demo writes into its output folder.
DEMO_PRESETS = ("front", "rembrandt-left", "split-right", "butterfly", "loop-left")
OUTPUT_NAMES = ("astronaut.png", "landmarks_overlay.png", "landmarks.json", "delit.png",
                *(f"relit_{p}.png" for p in DEMO_PRESETS),
                "model_mean_albedo.png", "model_mean_normals.png", "model_mean_depth.png")


def existing_outputs(out_dir: Path) -> list[Path]:
    return [Path(out_dir) / n for n in OUTPUT_NAMES if (Path(out_dir) / n).exists()]


def run_demo(out_dir: Path, *, overwrite: bool = False) -> list[str]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = []
    photo = sample_portrait()
    faces = detect_faces(photo)
    write_image(out_dir / "astronaut.png", photo, overwrite=overwrite)
    if faces:
        f = faces[0]
        write_image(out_dir / "landmarks_overlay.png", draw_landmarks(photo, f.landmarks), overwrite=overwrite)
        _write_json(out_dir / "landmarks.json", {
            "image": "astronaut.png", "convention": "pixel (x, y), 0-based, iBUG 68-point order",
            "box": list(f.box), "landmarks": np.round(f.landmarks, 2).tolist()}, overwrite)
        lines.append(f"found {len(faces)} face(s); landmarks of the largest in landmarks.json")

        d = solver.decompose(photo, landmarks=f.landmarks)
        write_image(out_dir / "delit.png", solver.delight(d), overwrite=overwrite)
        for name in DEMO_PRESETS:
            relit = solver.relight(d, match_exposure(d, preset_lighting(name)))
            write_image(out_dir / f"relit_{name}.png", relit, overwrite=overwrite)
        lines.append(f"relit under {', '.join(DEMO_PRESETS)} (relit_<preset>.png) and delit (delit.png); "
                     f"decomposed in {sum(d.timings.values()):.2f} s")
    else:
        lines.append("no face found in the sample portrait")
    model = load_model()
    alb = model.to_image(model.albedo.mean)
    nrm = model.to_image(model.normals.mean.reshape(-1, 3))
    neutral = model.shape.mean.reshape(-1, 3)          # the ICT neutral, each texel a point on it
    z = model.to_image((neutral[model.texel_vertex, 2] * model.texel_bary).sum(axis=1))
    zn = (z - z[model.mask].min()) / max(np.ptp(z[model.mask]), 1e-9) * model.mask
    write_image(out_dir / "model_mean_albedo.png", np.clip(alb / max(alb.max(), 1e-9), 0, 1),
                overwrite=overwrite)
    write_image(out_dir / "model_mean_normals.png", np.clip((nrm + 1) / 2, 0, 1) * model.mask[..., None],
                overwrite=overwrite)
    write_image(out_dir / "model_mean_depth.png", np.clip(zn, 0, 1), overwrite=overwrite)
    lines.append(f"face model: {shipped_model_path()} ({len(model.subjects)} subjects)")
    lines.append(f"wrote results to {out_dir.resolve()}/")
    lines.append("(the desktop app, relight-app, does this interactively: edit landmarks, relight, export)")
    return lines


def _write_json(path: Path, obj, overwrite: bool) -> None:
    atomic_write_bytes(path, json.dumps(obj, indent=2).encode("utf-8"), overwrite=overwrite,
                       error=RelightError)
