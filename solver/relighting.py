"""Relighting formulas: the one place where a decomposition's face is relit (Sec. 5.1 and 7.1).

Every relight in relight goes through these functions: :func:`solver.relight` (on the face's pixels),
the numpy reference renderer of :mod:`relight_app.render.reference` (on full per-pixel maps) and the
export of :mod:`relight_app.export`; the GLSL shader ``shaders/relight_frame.frag`` mirrors them.

* :func:`relight_ratio` -- the SHBMM ratio image of Eq. 16, ``I (max(b . l_t, 0) + eps) /
  (max(b . l_s, 0) + eps)`` (``eps``: :func:`shading_floor` at 2 %, so deep shadows are not amplified
  into noise and the photo's own lighting gives the photo back exactly);
* :func:`relight_eq22` -- Eq. 22, ``rho sum_i h_i(n) l'_i``, times the Gaussian ratio image
  ``I / G(I)`` of Sec. 7.1 (:func:`gaussian_detail`) that puts the photo's fine texture back;
* :func:`composite` -- ``original + m (face - original)`` through the feathered mask.

Also here, so that no module writes them again: the shadow and saturation thresholds of Algorithms 1-2
(:data:`SHADOW_LEVEL`, :data:`SATURATION_LEVEL`), the Rec. 709 :data:`LUMINANCE` weights, and the one
validator of lighting coefficients (:func:`as_lighting`).

This module is a leaf: it imports numpy, scipy and :mod:`solver.sh` / :mod:`solver.errors` only.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .errors import LightingError
from .sh import sh_basis

__all__ = ["LUMINANCE", "SHADOW_LEVEL", "SATURATION_LEVEL", "MODES", "DETAIL_EPS", "DETAIL_MAX", "MAX_RADIUS",
           "MAX_COEFFICIENT", "as_lighting", "channel_lighting", "shading_floor", "detail_kernel", "gaussian_kernel",
           "gaussian_blur", "gaussian_detail", "face_detail", "relight_ratio", "relight_eq22",
           "relight_normal_ratio", "ratio_tint", "blend_ratio", "composite",
           "RenderMaps", "maps_from_decomposition", "sanitize", "target_lighting", "relight_maps"]

#: Luminance weights (Rec. 709) for colour lighting applied to a gray photo.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Below this (on [0, 1]) a sample is taken as shadowed: weight W = 0 in Algorithms 1 and 2.
SHADOW_LEVEL = 15.0 / 255.0
#: Above this a sample is taken as saturated: W = 0 in Algorithms 1 and 2.
SATURATION_LEVEL = 240.0 / 255.0
#: Relighting modes: ``"ratio"`` (Eq. 16, what an SHBMM decomposition relights by) and ``"eq22"`` (Eq. 22
#: with the Gaussian ratio detail, what an MRF decomposition relights by).
MODES = ("ratio", "eq22")
#: Guard of the Gaussian ratio image ``(I + eps) / (G + eps)`` for dark pixels: the shadow threshold,
#: below which Eq. 20 gives pixels no weight, so former cast shadows are not relit as amplified noise.
DETAIL_EPS = SHADOW_LEVEL
#: Upper clamp of the Gaussian ratio image.
DETAIL_MAX = 4.0
#: Upper cap of the shading ratio on the normals (:func:`relight_normal_ratio`).
RATIO_MAX = 4.0
#: Largest Gaussian kernel radius (the GL shader's weight array has MAX_RADIUS + 1 entries).
MAX_RADIUS = 32

_SHAPES = "(9,), (9, 1) or (9, 3)"


#: Largest magnitude :func:`as_lighting` accepts: far beyond any light (an exposure-matched preset is about
#: 1, a photo's estimate a few units), and small enough that the shading of any normal stays a finite
#: float32 (1e300 overflowed to infinity and rendered the photo unchanged, reported as a success).
MAX_COEFFICIENT = 1e6


def as_lighting(lighting, *, name: str = "lighting") -> np.ndarray:
    """Validated lighting coefficients as a (9, C) float64 array with C in (1, 3).

    Accepts (9,) (one channel for all), (9, 1) and (9, 3) arrays of finite real numbers (not booleans,
    not strings) of magnitude at most :data:`MAX_COEFFICIENT`. Raises :class:`solver.errors.LightingError`
    with a one-line message naming ``name``.
    """
    try:
        a = np.array(lighting)
    except (TypeError, ValueError):
        raise LightingError(f"{name} must be an array of numbers of shape {_SHAPES}") from None
    if a.dtype == object:
        if a.size and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in a.ravel()):
            a = a.astype(np.float64)
        else:
            raise LightingError(f"{name} must be an array of numbers of shape {_SHAPES}")
    if a.dtype.kind not in "iuf":
        raise LightingError(f"{name} must be an array of numbers of shape {_SHAPES}, got {a.dtype.name} values")
    a = a.astype(np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != 9 or a.shape[1] not in (1, 3):
        raise LightingError(f"{name} must have shape {_SHAPES}, got {np.shape(lighting)}")
    if not np.all(np.isfinite(a)):
        raise LightingError(f"{name} must be finite (it holds NaN or infinity)")
    big = float(np.abs(a).max())
    if big > MAX_COEFFICIENT:
        raise LightingError(f"{name} must be at most {MAX_COEFFICIENT:g} in magnitude, got {big:g} "
                            f"(an exposure-matched light is about 1)")
    return np.ascontiguousarray(a)


def channel_lighting(lighting, channels: int, *, name: str = "lighting") -> np.ndarray:
    """:func:`as_lighting`, then one column per image channel (9, ``channels``): one column lights every
    channel alike; three columns on a gray photo (``channels == 1``) are mixed by :data:`LUMINANCE`."""
    L = as_lighting(lighting, name=name)
    if L.shape[1] == 3 and channels == 1:
        return L @ LUMINANCE[:, None]
    if L.shape[1] == 1 and channels != 1:
        return np.repeat(L, channels, axis=1)
    if L.shape[1] != channels:
        raise LightingError(f"{name} has {L.shape[1]} channels but the photo has {channels}")
    return L


def shading_floor(shading, fraction: float = 0.05) -> np.ndarray:
    """``fraction`` of a shading's 95th percentile per channel (1, C), at least 1e-4: keeps the
    denominators of Eq. 13 and Eq. 16 away from 0."""
    s = np.asarray(shading)
    return np.maximum(fraction * np.percentile(s, 95, axis=0), 1e-4)[None, :]


# --------------------------------------------------------------------------------------------------------------
# the Gaussian ratio detail of Sec. 7.1

def detail_kernel(face_width_px: float | None) -> tuple[float, int]:
    """``(sigma, radius)`` of the detail Gaussian for a face ``face_width_px`` pixels wide.

    The paper uses 11 x 11, sigma = 2 for a 640 x 480 photo, whose face is about 300 px wide; the
    kernel scales with the face: ``sigma = 2 * face_width / 300`` (at least 0.5), ``radius =
    ceil(2.5 sigma)`` (5 at sigma = 2, i.e. 11 x 11), at most :data:`MAX_RADIUS`. Unknown width: sigma 2.
    """
    if face_width_px is None or not np.isfinite(face_width_px) or face_width_px <= 0:
        sigma = 2.0
    else:
        sigma = max(0.5, 2.0 * float(face_width_px) / 300.0)
    radius = int(np.ceil(2.5 * sigma))
    if radius > MAX_RADIUS:
        radius = MAX_RADIUS
        sigma = radius / 2.5
    return float(sigma), radius


def gaussian_kernel(sigma: float, radius: int) -> np.ndarray:
    """Normalised 1-D Gaussian weights for offsets 0 ... radius (float32; symmetric kernel): the weights
    :func:`gaussian_blur` applies, uploaded as uniforms by the GL blur shader."""
    k = np.arange(radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    w /= w[0] + 2.0 * w[1:].sum()
    return w.astype(np.float32)


def gaussian_blur(image, sigma: float, radius: int) -> np.ndarray:
    """Separable Gaussian blur (rows then columns) truncated at ``radius``, clamp-to-edge
    (``scipy.ndimage.gaussian_filter1d``, ``mode="nearest"``); float32, the input's shape."""
    a = np.asarray(image, dtype=np.float32)
    a = gaussian_filter1d(a, sigma, axis=1, mode="nearest", radius=radius)
    return gaussian_filter1d(a, sigma, axis=0, mode="nearest", radius=radius)


def gaussian_detail(image, sigma: float, radius: int) -> np.ndarray:
    """The ratio image ``I / G(I)`` of Sec. 7.1: ``clip((I + eps) / (G + eps), 0, DETAIL_MAX)``."""
    I = np.asarray(image, dtype=np.float32)
    G = gaussian_blur(I, sigma, radius)
    return np.clip((I + DETAIL_EPS) / (G + DETAIL_EPS), 0.0, DETAIL_MAX).astype(np.float32)


def face_detail(image, face_index) -> np.ndarray:
    """:func:`gaussian_detail` of ``image`` (H x W or H x W x C) at the face pixels ``face_index`` (flat
    indices into H x W), (n, C), with the kernel of :func:`detail_kernel` for the face's width.

    Computed on the face's bounding box plus the kernel radius, which gives the values of blurring the
    whole photo (clamp-to-edge at the photo's borders) at a fraction of the cost.
    """
    img = np.asarray(image)
    H, W = img.shape[:2]
    rows, cols = np.divmod(np.asarray(face_index), W)
    sigma, radius = detail_kernel(float(cols.max() - cols.min() + 1))
    y0, y1 = max(int(rows.min()) - radius, 0), min(int(rows.max()) + radius + 1, H)
    x0, x1 = max(int(cols.min()) - radius, 0), min(int(cols.max()) + radius + 1, W)
    crop = img[y0:y1, x0:x1]
    ratio = gaussian_detail(crop if crop.ndim == 3 else crop[..., None], sigma, radius)
    return ratio[rows - y0, cols - x0]


# --------------------------------------------------------------------------------------------------------------
# the relight formulas, on arrays of any leading shape (..., C)

def relight_ratio(image, b, target, source, eps) -> np.ndarray:
    """Eq. 16, the ratio image: ``I (max(b . l_t, 0) + eps) / (max(b . l_s, 0) + eps)``.

    ``image`` (..., C), ``b`` (..., 9) the fitted SH basis values, ``target``/``source`` (9, C) raw
    per-channel lighting, ``eps`` (C,) or (1, C) the guard (:func:`shading_floor` of the source shading at
    2 %). ``target == source`` gives the photo back exactly.
    """
    t = np.maximum(b @ target, 0.0) + eps
    s = np.maximum(b @ source, 0.0) + eps
    return image * t / s


def relight_eq22(albedo, normals, lighting, detail=None) -> np.ndarray:
    """Eq. 22: ``rho sum_i h_i(n) l'_i`` per channel, times the Gaussian ratio ``detail`` (Sec. 7.1) when
    given. ``albedo`` (..., C), ``normals`` (..., 3), ``lighting`` (9, C); computed in float64."""
    L = np.asarray(lighting, dtype=np.float64)
    if L.ndim == 1:
        L = L[:, None]
    face = np.asarray(albedo) * (sh_basis(np.asarray(normals, dtype=np.float64)) @ L)
    return face if detail is None else face * detail


def relight_normal_ratio(image, normals, target, source, eps, tint=None) -> np.ndarray:
    """The shading ratio on the recovered geometry: ``I r(n) t`` with the luminance ratio

        r(n) = (max(E(n; w . l_t), 0) + w . eps) / (max(E(n; w . l_s), 0) + w . eps),

    ``E(n; l) = sum_i h_i(n) l_i`` (Eq. 4) of the luminance light ``w . l`` (9,), ``w`` = :data:`LUMINANCE`
    (1 for one channel),
    and the per-channel tint ``t`` (:func:`ratio_tint`; None: 1). ``image`` (..., C), ``normals`` (..., 3),
    ``target`` and ``source`` (9, C) raw per-channel lighting, ``eps`` (C,) the guard. It keeps the photo's
    own texture and changes only its shading, which is how parts without a statistical albedo (eyes,
    teeth, the inner mouth) are relit; the photo's own lighting gives the photo back exactly.

    One ratio for all channels: the per-channel lighting fits trade the constant band against the one
    facing the camera differently in each channel (over a face's normals h1 and h3 are nearly
    collinear), so per-channel ratios agree on the face but part where the geometry turns away (ears,
    the halo, grazing edges), where they tinted the relit photo blue or red. The light's colour change is
    the tint. The irradiance is that of the luminance light, clamped once (for a light of one shape in
    every channel, a preset's, the same as the luminance of the clamped channels; one SH sum a pixel
    instead of three in the renderer). The ratio is capped at :data:`RATIO_MAX`: where the recovered geometry faces away from the
    photo's light the source shading is small and would turn sensor noise into specks."""
    I = np.asarray(image)
    C = I.shape[-1]
    h = sh_basis(np.asarray(normals, dtype=np.float64))
    w = LUMINANCE if C == 3 else np.full(C, 1.0 / C)
    ew = float((np.asarray(eps, dtype=np.float64).reshape(-1)[-C:] * w).sum())
    lt = np.asarray(target, dtype=np.float64) @ w
    ls = np.asarray(source, dtype=np.float64) @ w
    r = ((np.maximum(h @ lt, 0.0) + ew) / (np.maximum(h @ ls, 0.0) + ew))[..., None]
    t = np.ones(C) if tint is None else np.asarray(tint, dtype=np.float64)
    return I * np.minimum(r * t, RATIO_MAX)


def ratio_tint(mean_basis, target, source) -> np.ndarray:
    """(C,) the colour change of the light for :func:`relight_normal_ratio`: each channel's mean irradiance
    over the face under the target relative to the source, ``(e . l_t) / (e . l_s)`` with ``e`` the mean
    SH basis of the face's normals (9,), divided by the same ratio of their luminances. 1 for a target of
    the photo's own colour (its own lighting, or white light on a white-balanced face)."""
    C = np.asarray(target).shape[1]
    if mean_basis is None:
        return np.ones(C)
    e = np.asarray(mean_basis, dtype=np.float64)
    et, es = np.maximum(e @ target, 1e-12), np.maximum(e @ source, 1e-12)
    w = LUMINANCE if C == 3 else np.full(C, 1.0 / C)
    return (et / es) / float((et @ w) / (es @ w))


def blend_ratio(face, ratio, weight) -> np.ndarray:
    """``face (1 - w) + ratio w`` (GLSL ``mix``): the shading ratio :func:`relight_normal_ratio` where
    the per-pixel ``weight`` (..., in [0, 1]) is 1, the mode's formula where it is 0."""
    w = np.asarray(weight)[..., None]
    return face * (1.0 - w) + ratio * w


def composite(original, face, mask) -> np.ndarray:
    """``original + mask (face - original)`` clipped to [0, 1]; the original where mask <= 0 or face is not finite."""
    o = np.asarray(original, dtype=np.float32)
    f = np.asarray(face, dtype=np.float32)
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim == o.ndim - 1:
        m = m[..., None]
    use = (m > 0) & np.isfinite(f)
    blended = np.clip(o + m * (np.where(use, f, o) - o), 0.0, 1.0)
    return np.where(use, blended, o).astype(np.float32)


# --------------------------------------------------------------------------------------------------------------
# full-size per-pixel maps, as the renderers draw them

@dataclass
class RenderMaps:
    """Full-size maps a frame is rendered from (all float32, H x W x ...).

    image H x W x 3 (gray replicated), albedo H x W x 3 (Eq. 22's albedo: the decomposition's unclipped
    ``reflectance``; the albedo view shows it clipped to [0, 1]), normals H x W x 3 camera space (0 outside the
    face), b H x W x 9 (SH basis values of the fitted model, 0 outside), mask H x W (feathered, in
    [0, 1]), source_lighting (9, 3) the photo's raw per-channel lighting, eps (3,) the ratio's guard,
    chroma (3,) the face's colour (multiplies a target lighting in the ratio mode), gray whether the
    photo has one channel, face_width the face's width in pixels (sizes the Gaussian of the detail),
    mode the relighting mode that matches the decomposition (``"ratio"`` for SHBMM, ``"eq22"`` for MRF:
    what :func:`solver.relight` computes; pass ``mode=maps.mode`` to render the same pixels),
    ratio_weight H x W in [0, 1] (or None: 0) where the face is relit by the shading ratio on the normals
    (:func:`relight_normal_ratio`) instead of the mode's formula, normal_eps (3,) that ratio's guard,
    mean_basis (9,) the mean SH basis of the face's normals (that ratio's tint, :func:`ratio_tint`).
    """

    image: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    b: np.ndarray
    mask: np.ndarray
    source_lighting: np.ndarray
    eps: np.ndarray
    chroma: np.ndarray
    gray: bool = False
    face_width: float | None = None
    mode: str = "ratio"
    ratio_weight: np.ndarray | None = None
    normal_eps: np.ndarray | None = None
    mean_basis: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


def _rgb(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[..., :3])


def _per_channel(v, n: int = 3) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    return np.repeat(v, n) if v.size == 1 else v


def maps_from_decomposition(d, mode: str | None = None) -> RenderMaps:
    """The :class:`RenderMaps` of a :class:`solver.decompose.Decomposition` for a relight ``mode``
    (``"eq22"``, ``"ratio"``, ``"hybrid"``; None: the method's own): rendered with ``mode=maps.mode``
    they give the pixels of ``solver.relight(d, L, mode=mode)``."""
    mode = d.check_mode(mode)
    H, W = d.image.shape[:2]
    C = d.channels
    b = np.zeros((H * W, 9), dtype=np.float32)
    b[d.face_index] = d.shb
    cov = np.zeros(H * W, dtype=bool)
    cov[d.face_index] = True
    cov = cov.reshape(H, W)
    mask = np.where(cov, d.mask, 0.0).astype(np.float32)
    src = np.asarray(d.raw_lighting, dtype=np.float64)
    eps = shading_floor(d.shading(), 0.02)[0]
    chroma = np.asarray(d.chroma, dtype=np.float64)
    if C == 1:
        src, eps, chroma = np.repeat(src, 3, axis=1), np.repeat(eps, 3), np.repeat(chroma, 3)
    cols = np.flatnonzero(cov.any(axis=0))
    fw = float(cols[-1] - cols[0] + 1) if cols.size else None
    weight = neps = None
    k = d.relight_weights(mode)
    if k is not None:
        weight = np.zeros(H * W, dtype=np.float32)
        weight[d.face_index] = k
        weight = weight.reshape(H, W)
        neps = d.normal_ratio_eps()
        if C == 1:
            neps = np.repeat(neps, 3)
    normals = _rgb(d.normals)
    halo = getattr(d, "halo", None)
    if halo is not None:                     # beyond the face: the shading ratio on extended normals
        if weight is None:
            weight, neps = np.zeros((H, W), dtype=np.float32), d.normal_ratio_eps()
            neps = np.repeat(neps, 3) if C == 1 else neps
        mask, weight, normals = mask.copy(), weight.copy(), normals.copy()
        mask.reshape(-1)[halo.index] = halo.weight
        weight.reshape(-1)[halo.index] = 1.0
        normals.reshape(-1, 3)[halo.index] = halo.normals
    # Eq. 22's albedo: the unclipped reflectance (d.albedo is clipped to [0, 1]), as solver.relight renders it
    reflectance = getattr(d, "reflectance", None)
    albedo = d.albedo if reflectance is None else reflectance
    return RenderMaps(image=_rgb(d.image), albedo=_rgb(albedo), normals=normals,
                      b=b.reshape(H, W, 9), mask=mask, source_lighting=src, eps=eps, chroma=chroma,
                      gray=(C == 1), face_width=fw, mode="ratio" if mode == "ratio" else "eq22",
                      ratio_weight=weight, normal_eps=neps, mean_basis=d.mean_basis())


def sanitize(maps: RenderMaps) -> RenderMaps:
    """Maps with non-finite values set to 0 and the mask set to 0 where the normal is unusable.

    The result's ``mask`` is the effective mask of the compositing (also what the GL renderer uploads).
    """
    def clean(a, n):
        a = np.asarray(a, dtype=np.float32)
        if a.ndim == 2:
            a = a[..., None]
        if a.shape[2] < n:
            a = np.repeat(a, n, axis=2) if a.shape[2] == 1 else a
        return np.ascontiguousarray(np.where(np.isfinite(a), a, 0.0).astype(np.float32))

    n_raw = np.asarray(maps.normals, dtype=np.float32)
    ok = np.all(np.isfinite(n_raw), axis=-1) & (np.sum(np.where(np.isfinite(n_raw), n_raw, 0) ** 2, -1) > 0)
    b_raw = np.asarray(maps.b, dtype=np.float32)
    ok &= np.all(np.isfinite(b_raw), axis=-1)
    m = np.asarray(maps.mask, dtype=np.float32)
    m = np.where(ok & np.isfinite(m), np.clip(m, 0.0, 1.0), 0.0).astype(np.float32)
    k = np.zeros_like(m) if maps.ratio_weight is None else np.asarray(maps.ratio_weight, dtype=np.float32)
    k = np.where(np.isfinite(k), np.clip(k, 0.0, 1.0), 0.0).astype(np.float32)
    return replace(maps, image=clean(_rgb(maps.image), 3), ratio_weight=k,
                   normal_eps=_per_channel(maps.eps if maps.normal_eps is None else maps.normal_eps),
                   albedo=clean(_rgb(maps.albedo), 3), normals=clean(n_raw, 3), b=clean(b_raw, 9), mask=m,
                   source_lighting=np.asarray(maps.source_lighting, dtype=np.float64).reshape(9, -1),
                   eps=_per_channel(maps.eps), chroma=_per_channel(maps.chroma))


def target_lighting(maps: RenderMaps, lighting, mode: str = "ratio") -> np.ndarray:
    """Per-channel target coefficients (9, 3) for ``maps`` as :func:`solver.relight` applies them: one
    column lights every channel alike, three on a gray photo are mixed by :data:`LUMINANCE`; the ratio
    mode multiplies by the face's ``chroma`` (Eq. 22 does not: the albedo already carries the colour)."""
    L = channel_lighting(lighting, 1 if maps.gray else 3)
    if L.shape[1] == 1:
        L = np.repeat(L, 3, axis=1)
    if mode == "ratio":
        L = L * _per_channel(maps.chroma)[None, :]
    return L


def relight_maps(maps: RenderMaps, target, *, mode: str = "ratio", detail: bool = True, shading: bool = False,
                 detail_ratio=None) -> np.ndarray:
    """The relit face over full maps (H x W x 3 float32, before compositing), for a sanitized ``maps``
    and per-channel ``target`` coefficients (:func:`target_lighting`).

    ``mode="ratio"``: :func:`relight_ratio` (``detail``), or the SHBMM rendering ``b . l_t`` (Eq. 10);
    ``mode="eq22"``: :func:`relight_eq22` times the Gaussian ratio (``detail``; ``detail_ratio`` a
    precomputed :func:`gaussian_detail` of the photo). ``shading=True`` gives the shading alone:
    ``b . l_t`` or ``E(n; l_t)``. Then, where ``maps.ratio_weight`` > 0, the face is blended
    toward the shading ratio on the normals (:func:`blend_ratio`, :func:`relight_normal_ratio`), with or
    without the detail (the parts it covers have no model rendering).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    I = maps.image
    if mode == "ratio":
        if shading:
            return (maps.b.astype(np.float32) @ target).astype(np.float32)
        face = (relight_ratio(I, maps.b, target, maps.source_lighting, maps.eps[None, None, :]) if detail
                else (maps.b.astype(np.float32) @ target))
        raw = target
    else:
        if shading:
            return (sh_basis(maps.normals.astype(np.float64)) @ target).astype(np.float32)
        if detail and detail_ratio is None:
            detail_ratio = gaussian_detail(I, *detail_kernel(maps.face_width))
        face = relight_eq22(maps.albedo, maps.normals, target, detail_ratio if detail else None)
        raw = target * _per_channel(maps.chroma)[None, :]
    k = maps.ratio_weight
    if k is not None and np.any(k > 0):
        face = blend_ratio(face, relight_normal_ratio(I, maps.normals, raw, maps.source_lighting,
                                                      maps.normal_eps[None, None, :],
                                                      ratio_tint(maps.mean_basis, raw, maps.source_lighting)), k)
    return face.astype(np.float32)
