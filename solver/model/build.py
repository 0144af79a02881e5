"""Build the face model from the cropped Extended Yale B by photometric stereo (Sec. 3-4 of the paper).

Pipeline (``relight model build``):

1. per subject, robust photometric stereo on its single-light photos, registered to each other by
   translation -> albedo and normals (:mod:`solver.model.photometric_stereo`);
2. 68 landmarks on the frontally lit photo (:func:`solver.landmarks.detect_faces`);
3. a canonical frame: the generalized-Procrustes mean of the inner landmarks (17-67; the jaw line lies
   outside these tight crops and is only extrapolated by the predictor), scaled by ``scale``; dense
   correspondence by a piecewise-affine warp on the landmarks plus ten forehead points; the face mask is
   where every subject's warp stays inside its photo;
4. depth per subject by a masked Poisson solve of its normals (:mod:`solver.model.depth`);
5. PCA in the canonical frame of shape (dense X, Y, Z plus the 3D landmarks), normals, albedo and SH
   basis images ``b = rho H(n)`` (Eq. 7-9), per-region albedo PCA and neighbour deviations (Eq. 17-18).

Everything is deterministic: the same photos give the same model, bit for bit.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.ndimage import binary_dilation, distance_transform_edt
from scipy.spatial import Delaunay

from .._version import __version__
from ..errors import ModelError
from ..sh import sh_basis
from . import yale
from .depth import depth_from_normals
from .face_model import FORMAT_VERSION, FaceModel
from .pca import pca
from .photometric_stereo import HIGH, LOW, aligned_photometric_stereo, render_lambertian
from .regions import grid_labels, grid_pairs, region_statistics
from .warp import PiecewiseAffine, generalized_procrustes, sample, similarity_fit, apply_similarity

INNER = np.arange(17, 68)          # landmarks used for alignment (brows, nose, eyes, mouth)
BROWS = np.arange(17, 27)
NOSE_TIP = 30
FOREHEAD_FACTOR = 0.6              # forehead points: brow + 0.6 (brow - nose tip)
FRONTAL_TAG = "A+000E+00"


def forehead_points(landmarks) -> np.ndarray:
    """Ten points above the brows, extrapolated away from the nose tip (the same rule for every face)."""
    lm = np.asarray(landmarks, dtype=np.float64)
    return lm[BROWS] + FOREHEAD_FACTOR * (lm[BROWS] - lm[NOSE_TIP])


def control_points(landmarks) -> np.ndarray:
    return np.concatenate([np.asarray(landmarks, dtype=np.float64), forehead_points(landmarks)])


@dataclass
class SubjectScan:
    name: str
    images: np.ndarray       # (K, H, W), registered to each other
    shifts: np.ndarray       # (K, 2) translation (dx, dy) applied to each photo
    photos: list
    albedo: np.ndarray       # (H, W)
    normals: np.ndarray      # (H, W, 3)
    valid: np.ndarray        # (H, W)
    landmarks: np.ndarray    # (68, 2)


def _frontal_landmarks(scan_images, photos, albedo, normals, name):
    from ..landmarks import detect_faces

    order = sorted(range(len(photos)), key=lambda i: (photos[i].tag != FRONTAL_TAG, photos[i].angle))
    candidates = [scan_images[i] for i in order[:3]]
    candidates.append(np.clip(albedo * np.clip(normals[..., 2], 0, 1) / max(albedo.max(), 1e-6), 0, 1))
    for img in candidates:
        faces = detect_faces(img.astype(np.float32))
        if faces:
            return faces[0].landmarks.astype(np.float64)
    raise ModelError(f"{name}: no face found by the landmark detector")


def scan_subject(folder, *, min_photos: int = 12) -> SubjectScan:
    """Photometric stereo and landmarks of one Yale B subject folder."""
    folder = Path(folder)
    images, lights, photos = yale.load_subject(folder, min_photos=min_photos)
    albedo, normals, valid, _, aligned, shifts = aligned_photometric_stereo(images, lights)
    if valid.mean() < 0.5:
        raise ModelError(f"{folder.name}: photometric stereo failed on most pixels")
    lm = _frontal_landmarks(aligned, photos, albedo, normals, folder.name)
    return SubjectScan(folder.name, aligned, shifts, photos, albedo, normals, valid, lm)


def _fill_invalid(values, valid):
    """Replace invalid pixels by their nearest valid neighbour."""
    if valid.all():
        return values
    idx = distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _camera_rotation(R_img):
    """In-plane rotation of a similarity in (col, row) coordinates, expressed in camera (x, y-up)."""
    F = np.diag([1.0, -1.0])
    return F @ R_img @ F


@dataclass
class Registration:
    mask: np.ndarray            # canonical (Hc, Wc)
    template: np.ndarray        # (68, 2) canonical
    control: np.ndarray         # (78, 2) canonical
    triangles: np.ndarray       # (T, 3)
    scale: float


def register(scans: list[SubjectScan], scale: float) -> Registration:
    """Canonical frame and face mask common to all subjects."""
    H, W = scans[0].albedo.shape
    Hc, Wc = int(round(H * scale)), int(round(168 * scale * W / 168))
    shapes = np.stack([s.landmarks for s in scans])
    mean_inner, _ = generalized_procrustes(shapes[:, INNER])
    # template of all 68 points: every subject aligned on its inner points, then averaged
    aligned = []
    for s in scans:
        sim = similarity_fit(s.landmarks[INNER], mean_inner)
        aligned.append(apply_similarity(s.landmarks, *sim))
    template_crop = np.mean(aligned, axis=0)
    template = (template_crop + 0.5) * scale - 0.5          # crop pixels -> canonical pixels
    control = control_points(template)
    triangles = Delaunay(control).simplices
    triangles = triangles[np.lexsort(triangles.T[::-1])]    # deterministic order
    yy, xx = np.mgrid[0:Hc, 0:Wc]
    grid = np.stack([xx, yy], axis=-1).astype(np.float64)
    mask = np.ones((Hc, Wc), dtype=bool)
    for s in scans:
        warp = PiecewiseAffine(control, control_points(s.landmarks), triangles)
        xy, inside = warp(grid)
        ok = inside & (xy[..., 0] >= 1) & (xy[..., 0] <= W - 2) & (xy[..., 1] >= 1) & (xy[..., 1] <= H - 2)
        mask &= ok
    if mask.sum() < 100:
        raise ModelError("the subjects' landmarks do not overlap in a common face region")
    return Registration(mask, template, control, triangles, scale)


@dataclass
class Exemplar:
    albedo: np.ndarray      # (N,)
    normals: np.ndarray     # (N, 3)
    shape: np.ndarray       # (3N + 204,)
    ps_mae: dict            # subset -> MAE in gray levels
    region_px: int


def exemplar_from_scan(scan: SubjectScan, reg: Registration) -> Exemplar:
    """Sample one subject into the canonical frame: albedo, normals, dense 3D shape, 3D landmarks."""
    H, W = scan.albedo.shape
    Hc, Wc = reg.mask.shape
    cp_subject = control_points(scan.landmarks)
    fwd = PiecewiseAffine(reg.control, cp_subject, reg.triangles)       # canonical -> subject
    rows, cols = np.nonzero(reg.mask)
    can_xy = np.stack([cols, rows], axis=1).astype(np.float64)
    sub_xy, _ = fwd(can_xy)
    # subject-frame face region: subject pixels whose canonical position is in the mask
    inv = PiecewiseAffine(cp_subject, reg.control, reg.triangles)
    yy, xx = np.mgrid[0:H, 0:W]
    cxy, inside = inv(np.stack([xx, yy], axis=-1).astype(np.float64))
    ci = np.rint(np.nan_to_num(cxy, nan=-1)).astype(int)
    ok = inside & (ci[..., 0] >= 0) & (ci[..., 0] < Wc) & (ci[..., 1] >= 0) & (ci[..., 1] < Hc)
    region = np.zeros((H, W), dtype=bool)
    region[ok] = reg.mask[ci[..., 1][ok], ci[..., 0][ok]]
    # photometric-stereo fit in the face region, by subset (all pixels, shadows included)
    maes: dict[int, list] = {}
    for img, ph in zip(scan.images, scan.photos):
        if ph.subset <= 3:
            r = render_lambertian(scan.albedo, scan.normals, ph.light)
            maes.setdefault(ph.subset, []).append(float(np.abs(img - r)[region].mean() * 255.0))
    ps_mae = {k: float(np.mean(v)) for k, v in sorted(maes.items())}
    # depth over the (slightly dilated) face region
    normals = _fill_invalid(scan.normals, scan.valid)
    albedo = _fill_invalid(scan.albedo, scan.valid)
    dmask = binary_dilation(region, iterations=3)
    depth = depth_from_normals(normals, dmask)
    depth = _fill_invalid(depth, dmask)
    # similarity subject -> canonical (inner landmarks), for positions, depth scale and normal rotation
    s, R, t = similarity_fit(scan.landmarks[INNER], reg.template[INNER])
    Rc = _camera_rotation(R)
    alb = sample(albedo, sub_xy, cval=0.0)
    nrm = sample(normals, sub_xy, cval=0.0)
    nrm[:, :2] = nrm[:, :2] @ Rc.T
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    Z = sample(depth, sub_xy, cval=0.0) * s
    P = apply_similarity(sub_xy, s, R, t)
    lm_xy = apply_similarity(scan.landmarks, s, R, t)
    lm_src = np.clip(scan.landmarks, 0, [W - 1, H - 1])        # outside the crop: nearest border depth
    lm_z = sample(depth, lm_src, cval=0.0) * s
    z0 = Z.mean()
    Z, lm_z = Z - z0, lm_z - z0
    cx, cy = (Wc - 1) / 2.0, (Hc - 1) / 2.0
    dense = np.stack([P[:, 0] - cx, cy - P[:, 1], Z], axis=1)
    lm3 = np.stack([lm_xy[:, 0] - cx, cy - lm_xy[:, 1], lm_z], axis=1)
    shape = np.concatenate([dense.ravel(), lm3.ravel()])
    return Exemplar(alb, nrm, shape, ps_mae, int(region.sum()))


def _angular_error_deg(a, b):
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def leave_one_out(albedo, normals) -> dict:
    """Leave-one-subject-out reconstruction of albedo and normals by the PCA of the other subjects.

    ``albedo`` (M, N), ``normals`` (M, N, 3). Returns per-subject figures and their means, next to the
    mean-face baseline (no PCA coefficients).
    """
    M = albedo.shape[0]
    rows = []
    for i in range(M):
        rest = np.delete(np.arange(M), i)
        pa = pca(albedo[rest])
        rec_a = pa.reconstruct(pa.project(albedo[i]))
        pn = pca(normals[rest].reshape(M - 1, -1))
        rec_n = pn.reconstruct(pn.project(normals[i].ravel())).reshape(-1, 3)
        rows.append({
            "albedo_rmse": float(np.sqrt(np.mean((rec_a - albedo[i]) ** 2)) * 255.0),
            "albedo_rmse_mean_face": float(np.sqrt(np.mean((pa.mean - albedo[i]) ** 2)) * 255.0),
            "normal_deg": float(_angular_error_deg(rec_n, normals[i]).mean()),
            "normal_deg_mean_face": float(_angular_error_deg(pn.mean.reshape(-1, 3), normals[i]).mean()),
        })
    keys = rows[0].keys()
    return {"per_subject": rows, **{k: float(np.mean([r[k] for r in rows])) for k in keys}}


def build_model(data_dir, *, subjects=None, scale: float = 2.0 / 3.0, region_size: int = 12,
                min_photos: int = 12, loso: bool = True,
                progress: Callable[[str], None] | None = None) -> FaceModel:
    """Build a :class:`FaceModel` from a CroppedYale folder (all subjects, or the named ones).

    Subjects that cannot be used (too few readable photos, no face found) are skipped with a warning;
    at least two must remain. ``meta["figures"]`` holds the figures measured on the way.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    folders = yale.list_subjects(data_dir)
    if subjects is not None:
        wanted = list(subjects)
        by_name = {f.name: f for f in folders}
        missing = [s for s in wanted if s not in by_name]
        if missing:
            raise ModelError(f"subjects not found in {data_dir}: {', '.join(missing)}")
        folders = [by_name[s] for s in wanted]
    scans: list[SubjectScan] = []
    skipped_bad = 0
    for f in folders:
        skipped_bad += len(list(f.glob("*.pgm.bad")))
        try:
            t = time.perf_counter()
            scans.append(scan_subject(f, min_photos=min_photos))
            say(f"  {f.name}: {len(scans[-1].photos)} photos, photometric stereo + landmarks "
                f"{time.perf_counter() - t:.1f} s")
        except ModelError as exc:
            warnings.warn(f"skipping subject {exc}", stacklevel=2)
            say(f"  skipped: {exc}")
    if len(scans) < 2:
        raise ModelError(f"need at least 2 usable subjects to build a model, found {len(scans)}")
    reg = register(scans, scale)
    say(f"  canonical frame {reg.mask.shape[1]}x{reg.mask.shape[0]}, {int(reg.mask.sum())} face pixels")
    ex = [exemplar_from_scan(s, reg) for s in scans]
    A = np.stack([e.albedo for e in ex])                      # (M, N)
    Nn = np.stack([e.normals for e in ex])                    # (M, N, 3)
    S = np.stack([e.shape for e in ex])                       # (M, 3N + 204)
    B = np.stack([(sh_basis(e.normals) * e.albedo[:, None]).ravel() for e in ex])   # (M, 9N)
    blocks = {"shape": pca(S), "normals": pca(Nn.reshape(len(ex), -1)), "albedo": pca(A), "shb": pca(B)}
    labels, cells = grid_labels(reg.mask, region_size)
    pairs = grid_pairs(cells)
    rcomp, rsigma, _ = region_statistics(A, labels, pairs)
    figures = {}
    subsets = sorted({k for e in ex for k in e.ps_mae})
    figures["photometric_stereo_mae_gray_levels"] = {
        f"subset_{k}": round(float(np.mean([e.ps_mae[k] for e in ex if k in e.ps_mae])), 2) for k in subsets}
    figures["photometric_stereo_mae_gray_levels"]["subsets_1_3"] = round(float(np.mean(
        [np.mean(list(e.ps_mae.values())) for e in ex])), 2)
    if loso and len(ex) >= 3:
        lo = leave_one_out(A, Nn)
        figures["loso_albedo_rmse_gray_levels"] = round(lo["albedo_rmse"], 2)
        figures["loso_albedo_rmse_mean_face_gray_levels"] = round(lo["albedo_rmse_mean_face"], 2)
        figures["loso_normal_error_deg"] = round(lo["normal_deg"], 2)
        figures["loso_normal_error_mean_face_deg"] = round(lo["normal_deg_mean_face"], 2)
    for name, p in blocks.items():
        figures[f"explained_variance_{name}"] = [round(float(v), 4) for v in p.explained]
    meta = {
        "format_version": FORMAT_VERSION,
        "source": "Extended Yale Face Database B, cropped (CroppedYale), photometric stereo",
        "subjects": [s.name for s in scans],
        "photos_per_subject": [len(s.photos) for s in scans],
        "registration_max_shift_px": [round(float(np.abs(s.shifts).max()), 2) for s in scans],
        "skipped_bad_files": skipped_bad,
        "canonical_scale": scale,
        "crop_size": list(scans[0].albedo.shape),
        "thresholds": [LOW * 255.0, HIGH * 255.0],
        "forehead_factor": FOREHEAD_FACTOR,
        "model_frame": "X = col - (W-1)/2 right, Y = (H-1)/2 - row up, Z toward viewer; canonical pixels",
        "light_convention": "w = (-cos E sin A, sin E, cos E cos A)",
        "relight_version": __version__,
        "figures": figures,
        "build_seconds": round(time.perf_counter() - t0, 2),
    }
    return FaceModel(mask=reg.mask, template=reg.template, control_points=reg.control,
                     triangles=reg.triangles, exemplar_albedo=A, region_size=region_size,
                     region_labels=labels, region_components=rcomp, region_pairs=pairs,
                     region_sigma=rsigma, meta=meta, **blocks)
