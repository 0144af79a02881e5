"""From a photo to albedo, normals and lighting, and back: the public API of Sec. 3.1, 4.2 and 5.1.

``decompose`` runs the paper's pipeline on one face:

1. landmarks (:func:`solver.landmarks.detect_faces`, or given);
2. pose and shape by Eq. 3 (:func:`solver.fit.fit_pose`);
3. the posed model mesh rasterized into the photo (:func:`solver.raster.rasterize`, or a GL rasterizer
   with the same interface), giving each photo pixel its canonical coordinates and a feathered mask;
4. the SH basis images ``b_mean`` and components ``B`` sampled through those coordinates and rotated
   into camera space with the head (``H(R n) = D(R) H(n)``, :func:`solver.sh.sh_rotation`);
5. Algorithm 1 (:func:`solver.shbmm.shbmm_fit`) on the face pixels.

``relight`` then applies the ratio of Eq. 16, ``delight`` Eq. 13, both composited into the whole photo
through the feathered mask (outside the face the photo is untouched).

Colour: the model is gray, so the lighting estimated per channel also carries the face's colour. The
estimate is split into ``chroma`` (C,), the face's mean shading per channel relative to their mean, and
``lighting = raw / chroma``, treated as the light itself (white-balanced: the photo's light is taken
to be white). A target lighting is multiplied by the face's ``chroma`` before it is applied, so
``relight(d, d.lighting)`` gives back the photo and a white light keeps the skin colour.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt

from .errors import RelightError
from .fit import Pose, fit_pose, model_vertices
from .raster import CanonicalSampler, Raster, grid_triangles, rasterize
from .sh import sh_basis, sh_rotation
from .shbmm import shbmm_fit, fit_weights

#: Decomposition methods: ``"mrf"`` (Algorithm 2, the default) refines the ``"shbmm"`` fit (Algorithm 1).
METHODS = ("mrf", "shbmm")
DEFAULT_METHOD = "mrf"
#: Luminance weights (Rec. 709) for colour lighting applied to a gray photo.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Width of the feathered mask's ramp inside the face, as a fraction of the outer-eye-corner distance.
FEATHER = 0.2
#: Detection scores accepted when the default threshold (0) finds no face: any face, or a crop-filling one.
WEAK_SCORE = -0.5
CROP_SCORE = -1.0
#: At most this many photo pixels enter the SHBMM fit (a regular subsample of the face).
MAX_FIT_PIXELS = 8000
SQRT_4PI = float(np.sqrt(4.0 * np.pi))


class NoFaceError(RelightError):
    """No face was found in the image."""


@dataclass
class Decomposition:
    """What :func:`decompose` recovers from one photo. Arrays are full-size unless noted.

    ``image`` H x W or H x W x C float32 (colour channels only; ``alpha`` kept aside), ``albedo`` (same
    shape as ``image``: the delit face of Eq. 13, 0 outside the face), ``normals`` H x W x 3 camera-space
    unit normals implied by the fitted SH basis (0 outside), ``mask`` H x W float32 feathered face mask,
    ``coverage`` H x W bool (pixels the model covers), ``lighting`` (9, C) white-balanced lighting,
    ``chroma`` (C,), ``landmarks`` (68, 2), ``pose``, ``params`` (``alpha``, ``gamma``), ``shb`` the
    fitted SH basis values ``b = b_mean + B gamma`` (n, 9) at the covered pixels ``face_index`` (n,)
    (flat indices into H x W), ``timings`` seconds per stage.
    """

    image: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    coverage: np.ndarray
    lighting: np.ndarray
    chroma: np.ndarray
    landmarks: np.ndarray
    pose: Pose
    params: dict
    method: str
    shb: np.ndarray
    face_index: np.ndarray
    timings: dict = field(default_factory=dict)
    fit: dict = field(default_factory=dict)
    alpha: np.ndarray | None = None
    source: object = None          # the ImageInfo of a file input, else None
    rho: np.ndarray | None = None      # "mrf": the albedo rho (n, C) of Eq. 20 as fitted (raw, not white-balanced)
    weights: np.ndarray | None = None  # "mrf": the weights W (n, C) it used (0: shadow, saturated, occluded)

    @property
    def channels(self) -> int:
        return 1 if self.image.ndim == 2 else self.image.shape[2]

    @property
    def raw_lighting(self) -> np.ndarray:
        """The lighting as fitted per channel (``lighting * chroma``), which reproduces the photo."""
        return self.lighting * self.chroma[None, :]

    def shading(self, lighting=None) -> np.ndarray:
        """The face rendered without detail, per covered pixel (n, C), under the face's raw lighting or a
        target lighting: ``b . l`` (Eq. 10) for ``"shbmm"``, ``rho h(n) . l`` (Eq. 22) for ``"mrf"``."""
        L = self.raw_lighting if lighting is None else _target_lighting(lighting, self)
        if self.rho is not None:
            n = self.normals.reshape(-1, 3)[self.face_index]
            return self.rho * (sh_basis(n) @ L)
        return self.shb @ L


def _load(image):
    """(colour float32 array H x W or H x W x 3, alpha or None, ImageInfo or None)."""
    from .io import as_float_image, read_image

    info = None
    if isinstance(image, (str, Path)):
        arr, info = read_image(image)
    else:
        arr = as_float_image(image)
    alpha = None
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr, alpha = arr[..., :3], arr[..., 3]
        if info is not None and info.mode == "LA":
            arr = arr[..., 0]
    return np.ascontiguousarray(arr, dtype=np.float32), alpha, info


def _find_landmarks(img) -> np.ndarray:
    from .landmarks import detect_faces

    faces = detect_faces(img)
    if not faces:
        # Faces under strong side light score below dlib's default threshold. Accept a weaker detection:
        # down to WEAK_SCORE anywhere, and down to CROP_SCORE when it fills a tight crop (Yale B). False
        # detections on these photos score about -0.9 to -1.0 and are small.
        H, W = img.shape[:2]
        faces = [f for f in detect_faces(img, threshold=CROP_SCORE)
                 if f.score >= WEAK_SCORE or (f.box[2] - f.box[0]) * (f.box[3] - f.box[1]) >= 0.4 * H * W]
    if not faces:
        raise NoFaceError("no face found in the image")
    return faces[0].landmarks


def _feather(coverage, width: float) -> np.ndarray:
    """Mask rising smoothly from 0 at the coverage border to 1 at ``width`` pixels inside."""
    if width <= 0.5:
        return coverage.astype(np.float32)
    d = distance_transform_edt(coverage)
    t = np.clip(d / width, 0.0, 1.0)
    return (t * t * (3.0 - 2.0 * t)).astype(np.float32)


#: The bilinear canonical sampler (kept under its old private name for existing callers).
_Sampler = CanonicalSampler


def _triangles(model):
    cache = model.__dict__.setdefault("_cache", {})
    if "triangles" not in cache:
        cache["triangles"] = grid_triangles(model.mask)
    return cache["triangles"]


def _rotated_shb(model, R):
    """Mean (N, 9) and components (K, N, 9) of the SH basis, rotated into camera space."""
    N = model.n_pixels
    D = sh_rotation(R)
    mean = model.shb.mean.reshape(N, 9) @ D.T
    comps = model.shb.components.reshape(-1, N, 9) @ D.T
    return mean, comps


#: The stages :func:`decompose` reports to its ``progress`` callback, in order.
STAGES = ("load", "landmarks", "pose", "rasterize", "shbmm", "mrf", "composite")


def decompose(image, *, model=None, method: str = DEFAULT_METHOD, landmarks=None, rasterizer=None,
              prior: float = 1e-3, progress=None, occlusion: bool = True) -> Decomposition:
    """Recover lighting, SH basis parameters, albedo and normals of the face in ``image``.

    Parameters
    ----------
    image : path, or array (uint8, uint16, or float in [0, 1]; H x W or H x W x C with C in 1, 3, 4)
    model : a :class:`solver.model.FaceModel` (default: the shipped model)
    method : ``"mrf"`` (default: Algorithm 2, :func:`solver.mrf.mrf_refine` after Algorithm 1) or
        ``"shbmm"`` (Algorithm 1 alone)
    landmarks : (68, 2) landmarks to use instead of detecting them
    rasterizer : callable with the signature of :func:`solver.raster.rasterize` (e.g. the GL one)
    prior : weight of the Gaussian prior on gamma in Algorithm 1 (0: the paper's plain least squares)
    progress : optional callable ``progress(stage, fraction)``, called as each stage of :data:`STAGES`
        starts (``fraction`` in [0, 1), the share of the work done); it may raise
        :class:`solver.errors.Cancelled` to stop the solve, which then propagates to the caller.
    occlusion : ``"mrf"`` only: also leave out pixels the regional texture model cannot explain
        (occluders), see :mod:`solver.mrf`

    Raises :class:`NoFaceError` when no face is found, :class:`solver.errors.ImageError` for an
    unreadable image, :class:`RelightError` for an unknown method or bad landmarks.
    """
    if method not in METHODS:
        raise RelightError(f"unknown method {method!r}; available: {', '.join(METHODS)}")
    timings = {}
    report = _reporter(progress, STAGES if method == "mrf" else tuple(st for st in STAGES if st != "mrf"))
    report("load")
    t = time.perf_counter()
    img, alpha, info = _load(image)
    timings["load"] = time.perf_counter() - t
    if model is None:
        model = _shipped_model()
    H, W = img.shape[:2]
    work = img if img.ndim == 3 else img[..., None]
    C = work.shape[2]

    report("landmarks")
    t = time.perf_counter()
    if landmarks is None:
        lm = _find_landmarks(img)
    else:
        lm = np.asarray(landmarks, dtype=np.float64)
        if lm.shape != (68, 2) or not np.all(np.isfinite(lm)):
            raise RelightError(f"landmarks must be 68 finite (x, y) points, got shape {lm.shape}")
    timings["landmarks"] = time.perf_counter() - t

    report("pose")
    t = time.perf_counter()
    pf = fit_pose(lm, model)
    pose = pf.pose
    timings["pose"] = time.perf_counter() - t

    report("rasterize")
    t = time.perf_counter()
    verts = model_vertices(model, pf.alpha)
    xy, depth = pose.project(verts)
    raster: Raster = (rasterizer or rasterize)(xy, depth, _triangles(model), (H, W), model.pixel_coords())
    coverage = raster.coverage
    if coverage.sum() < 50:
        raise NoFaceError("the face is too small or outside the image (fewer than 50 face pixels)")
    iod = float(np.linalg.norm(lm[36] - lm[45]))
    mask = _feather(coverage, FEATHER * iod)
    face_index = np.flatnonzero(coverage)
    uv = raster.attributes.reshape(-1, raster.attributes.shape[-1])[face_index, :2].astype(np.float64)
    timings["rasterize"] = time.perf_counter() - t

    report("shbmm")
    t = time.perf_counter()
    R = pose.rotation
    b_mean, comps = _rotated_shb(model, R)
    # fit on a regular subsample of the face pixels inside the feather (the rim may be background)
    inner = np.flatnonzero((mask.ravel()[face_index] > 0.5))
    stride = max(1, int(np.ceil(np.sqrt(inner.size / MAX_FIT_PIXELS))))
    rows, cols = np.divmod(face_index[inner], W)
    sel = inner[(rows % stride == 0) & (cols % stride == 0)]
    samp = CanonicalSampler(model, uv[sel])
    Ifit = work.reshape(-1, C)[face_index[sel]].astype(np.float64)
    B_fit = samp(np.moveaxis(comps, 0, -1))                         # (n, 9, K)
    res = shbmm_fit(Ifit, samp(b_mean), B_fit, weights=fit_weights(Ifit), std=model.shb.std, prior=prior)
    timings["shbmm"] = time.perf_counter() - t

    gamma = res.gamma
    b_fit = b_mean + np.tensordot(gamma, comps, axes=1)            # (N, 9) in camera space
    full = CanonicalSampler(model, uv)
    shb = full(b_fit)                                               # (n, 9) at every covered pixel
    nrm = shb[:, [3, 2, 1]]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    I = work.reshape(-1, C)[face_index]
    fit = {"iterations": res.iterations, "converged": res.converged, "rms_history": res.history,
           "fit_pixels": int(sel.size), "landmark_rms_px": pf.info["rms_px"]}
    mrf = None
    if method == "mrf":
        from .mrf import mrf_refine

        report("mrf")
        t = time.perf_counter()
        mrf = mrf_refine(I, uv, model, R, res.lighting, nrm, sample=sel, occlusion=occlusion,
                         progress=lambda frac: report("mrf", frac), sampler=full)
        timings["mrf"] = time.perf_counter() - t
        fit = {**fit, "shbmm_iterations": res.iterations, "iterations": mrf.iterations,
               "converged": mrf.converged, "energy_history": mrf.energy, **mrf.info}

    report("composite")
    t = time.perf_counter()
    if mrf is None:
        raw = res.lighting                                          # (9, C)
        shading = shb @ raw                                         # (n, C)
    else:
        raw, nrm = mrf.lighting, mrf.normals.astype(np.float64)
        shading = sh_basis(nrm) @ raw                               # irradiance E(n) (n, C)
    level = np.maximum(shading, 0.0).mean(axis=0)                   # mean face shading per channel
    chroma = level / level.mean() if np.all(level > 1e-6) else np.ones(C)
    lighting = raw / chroma[None, :]
    if mrf is None:
        rho = SQRT_4PI * shb[:, 0]
        floor = _shading_floor(shading)
        face_albedo = rho[:, None] * chroma[None, :] * I / np.maximum(shading, floor)   # Eq. 13, white-balanced
    else:
        face_albedo = mrf.albedo * chroma[None, :]                  # rho of Eq. 20, white-balanced
    albedo = np.zeros((H * W, C), dtype=np.float32)
    albedo[face_index] = face_albedo
    normals = np.zeros((H * W, 3), dtype=np.float32)
    normals[face_index] = nrm
    timings["composite"] = time.perf_counter() - t
    albedo = albedo.reshape(H, W, C)
    params = {"alpha": pf.alpha, "gamma": gamma}
    if mrf is not None:
        params.update(lam=mrf.lam, beta=mrf.beta)
    return Decomposition(
        image=img, albedo=albedo if img.ndim == 3 else albedo[..., 0], normals=normals.reshape(H, W, 3),
        mask=mask, coverage=coverage, lighting=lighting, chroma=chroma, landmarks=lm, pose=pose,
        params=params, method=method, shb=shb.astype(np.float32),
        face_index=face_index, timings=timings, alpha=alpha, source=info, fit=fit,
        rho=None if mrf is None else mrf.albedo, weights=None if mrf is None else mrf.weights)


def _reporter(progress, stages):
    """``report(stage, within)``: calls ``progress(stage, fraction)`` if given (it may raise Cancelled);
    ``within`` in [0, 1) is how far the stage has got."""
    weights = {"load": 0.02, "landmarks": 0.25, "pose": 0.05, "rasterize": 0.08, "shbmm": 0.3,
               "mrf": 0.25, "composite": 0.05}
    total = sum(weights.get(s, 0.05) for s in stages)
    start, acc = {}, 0.0
    for s in stages:
        start[s] = acc / total
        acc += weights.get(s, 0.05)

    def report(stage, within: float = 0.0):
        if progress is not None:
            share = weights.get(stage, 0.05) / total
            progress(stage, float(start[stage] + min(max(within, 0.0), 0.99) * share))
    return report


@functools.lru_cache(maxsize=1)
def _shipped_model():
    from .model import load_model

    return load_model()


def _shading_floor(shading, fraction: float = 0.05) -> np.ndarray:
    """``fraction`` of a shading's 95th percentile per channel (1, C): keeps denominators away from 0."""
    s = np.asarray(shading)
    return np.maximum(fraction * np.percentile(s, 95, axis=0), 1e-4)[None, :]


def _target_lighting(lighting, d: Decomposition) -> np.ndarray:
    """A target lighting as raw per-channel coefficients (9, C) for the face of ``d``.

    (9,) and (9, 1) light every channel alike; (9, 3) on a gray photo uses its luminance. The face's
    ``chroma`` is applied (see the module docstring).
    """
    L = np.asarray(lighting, dtype=np.float64)
    if L.ndim == 1:
        L = L[:, None]
    if L.ndim != 2 or L.shape[0] != 9 or not np.all(np.isfinite(L)):
        raise RelightError(f"lighting must have shape (9,), (9, 1) or (9, 3), got {np.shape(lighting)}")
    C = d.channels
    if L.shape[1] == 1:
        L = np.repeat(L, C, axis=1)
    elif L.shape[1] == 3 and C == 1:
        L = L @ LUMINANCE[:, None]
    elif L.shape[1] != C:
        raise RelightError(f"lighting has {L.shape[1]} channels but the photo has {C}")
    return L * d.chroma[None, :]


def _composite(d: Decomposition, face_values) -> np.ndarray:
    """The photo with ``face_values`` (n, C) blended in through the feathered mask; input's shape."""
    C = d.channels
    out = d.image.reshape(-1, C).astype(np.float32).copy()
    m = d.mask.ravel()[d.face_index][:, None]
    out[d.face_index] = np.clip(out[d.face_index] + m * (face_values - out[d.face_index]), 0.0, 1.0)
    out = out.reshape(d.image.shape)
    if d.alpha is not None:                  # RGBA, or gray + alpha (read as RGBA with equal R, G, B)
        rgb = out if out.ndim == 3 else np.repeat(out[..., None], 3, axis=2)
        out = np.dstack([rgb, d.alpha])
    return out


def relight(decomposition: Decomposition, lighting, *, detail: bool = True) -> np.ndarray:
    """The photo relit to ``lighting`` (shape (9,), (9, 1) or (9, 3)), same shape as the input.

    ``"mrf"`` decompositions: Eq. 22, ``rho sum_i h_i(n) l'_i`` with the recovered albedo and normals,
    times (``detail``) the ratio of the photo to its Gaussian-smoothed self (Sec. 7.1; the kernel scales
    with the face: :func:`solver.render_ref.detail_kernel`), exactly what the renderer's ``eq22`` mode
    draws. ``"shbmm"``: with ``detail`` the face is the ratio image of Eq. 16, ``I_r = I_s (b . l_t) / (b . l_s)``, which
    keeps every detail of the photo; without it, the SHBMM rendering ``b . l_t`` (Eq. 10) itself.
    Both shadings get ``eps`` = 2% of the source shading's 95th percentile added,
    ``(b . l_t + eps) / (b . l_s + eps)``, so deep shadows are not amplified into noise and the
    photo's own lighting gives the photo back exactly.
    """
    d = decomposition
    target = d.shading(lighting)
    if d.method == "mrf":                    # Eq. 22, times the Gaussian ratio image of Sec. 7.1
        face = target * _gaussian_detail(d) if detail else target
        return _composite(d, face.astype(np.float32))
    if detail:
        source = d.shading()
        I = d.image.reshape(-1, d.channels)[d.face_index]
        eps = _shading_floor(source, 0.02)
        face = I * (np.maximum(target, 0.0) + eps) / (np.maximum(source, 0.0) + eps)
    else:
        face = target
    return _composite(d, face.astype(np.float32))


def _gaussian_detail(d: Decomposition) -> np.ndarray:
    """The Gaussian ratio image ``I / G(I)`` of Sec. 7.1 at the face pixels (n, C).

    Computed on the face's bounding box plus the kernel radius, which gives the same values as blurring
    the whole photo (clamp-to-edge at the photo's borders), as :func:`solver.render_ref.render` does.
    """
    from .render_ref import detail_kernel, gaussian_detail

    H, W = d.image.shape[:2]
    rows, cols = np.divmod(d.face_index, W)
    sigma, radius = detail_kernel(float(cols.max() - cols.min() + 1))
    y0, y1 = max(int(rows.min()) - radius, 0), min(int(rows.max()) + radius + 1, H)
    x0, x1 = max(int(cols.min()) - radius, 0), min(int(cols.max()) + radius + 1, W)
    crop = d.image[y0:y1, x0:x1]
    ratio = gaussian_detail(crop if crop.ndim == 3 else crop[..., None], sigma, radius)
    return ratio[rows - y0, cols - x0]


def delight(decomposition: Decomposition) -> np.ndarray:
    """The delit photo composited into the photo: the face's albedo ``rho`` for ``"mrf"`` (Eq. 20), the
    delit face of Eq. 13 (the albedo with the photo's detail) for ``"shbmm"``."""
    d = decomposition
    face = d.albedo.reshape(-1, d.channels)[d.face_index]
    return _composite(d, face)


def estimate_lighting(image, **kwargs) -> np.ndarray:
    """The white-balanced lighting (9, C) of the face in ``image`` (see :func:`decompose`)."""
    return decompose(image, **kwargs).lighting
