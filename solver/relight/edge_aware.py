"""The change of light beyond the face made edge-aware: its edges only where the photo has edges (issue 21).

Beyond the face's skin -- the ears, neck, scalp and hair of the person scope, the face's fading halo, the
face's own border -- the relight is the shading ratio on approximate normals (the posed head mesh's,
the matte's inflated surface), which have edges the photo does not show: the outline of an ear under hair,
the line where the jaw's normals meet the neck's, the end of the mesh on a hat. There the change of light
is smoothed by a weighted-least-squares filter guided by the photo (OpenCV-contrib's fast global smoother,
``cv2.ximgproc.createFastGlobalSmootherFilter``; Min et al. 2014): smooth across the photo's flat areas,
stopping at its edges, so every edge the change keeps is an edge of the photo, and a true silhouette (the
face against the background) keeps its edge because the photo has it.

The change is linear in the light, so it is smoothed once per decomposition, not per light. With the
shading ratio ``r = (max(E(n; l_t), 0) + e) / (max(E(n; l_s), 0) + e)`` (:mod:`.shading_ratio`, one ratio
for the luminance light, ``E(n; l) = h(n) . l``), and ``D = max(h . l_s, 0) + e``, write ``r - 1 ~ h .
(l_t - l_s) / D`` (the same where neither irradiance is clamped). A pixel of the shading-ratio relight
under a tint ``t`` (:func:`.shading_ratio.ratio_tint`) and mask ``M`` is ``I (1 + M (t r - 1))``, so its
change ``f - 1 = (t - 1) M + t sum_i dl_i P_i`` with ``P_i = M h_i / D`` and ``dl = l_t - l_s`` -- ten
per-pixel coefficients (``P``, ``M``) independent of the light. :func:`ratio_field` smooths them (at a
working scale, :data:`FIELD_FACE_PX`), and each light only combines them (:func:`field_change`; the GL
renderer does the same in ``shaders/relight_frame.frag``): the photo's own light (``dl = 0``, ``t = 1``)
gives the photo back exactly.

Where it applies (:attr:`RatioField.weight`): outside the face and on the face model's pixels beyond the
jaw line and the forehead (:func:`inner_face`: its ears, temples and the jaw's underside, where the model's
geometry is least the photo's -- an ear of the face mesh drawn on hair), ramping into the inner face (a
Gaussian of :data:`FIELD_FEATHER` eye distances) so the face's own relight meets it without a line, not on
the damage the hybrid relight re-synthesizes. It is confined to the scope's support
(:attr:`RatioField.support`: the person's matte, or the face's fading halo), so no background pixel
beyond the matte's feather changes.

References
----------
Min, Choi, Lu, Ham, Sohn & Do, "Fast global image smoothing based on weighted least squares", IEEE TIP
2014 (``cv2.ximgproc.createFastGlobalSmootherFilter``).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from ..lighting import LUMINANCE
from ..sh import sh_basis
from .shading_ratio import RATIO_MAX, ratio_tint

__all__ = ["FIELD_FACE_PX", "FIELD_SMOOTHING", "FIELD_COLOR", "FIELD_FEATHER", "FIELD_CHANNELS", "FOREHEAD_RAISE",
           "RatioField", "inner_face", "ratio_field", "field_change", "upsampled", "apply_field"]

#: The coefficients are computed and smoothed on a copy of the photo scaled so that the face is about
#: this many pixels wide (never enlarged): the change is smooth at that scale by construction, and the
#: cost is bounded whatever the photo's size.
FIELD_FACE_PX = 160
#: The smoother's reach: ``lambda = (FIELD_SMOOTHING * face width)^2`` at the working scale (the length
#: over which a weighted-least-squares smoother spreads a value is about ``sqrt(lambda)`` pixels).
FIELD_SMOOTHING = 0.15
#: The smoother's colour scale (``sigma_color``, 8-bit levels of the guide): photo edges of more than
#: about this contrast stop the smoothing.
FIELD_COLOR = 5.0
#: Sigma of the ramp of the edge-aware change into the face's border, in eye distances (outer corners).
FIELD_FEATHER = 0.1
#: :func:`inner_face`: the forehead line is the brows raised by this many eye distances.
FOREHEAD_RAISE = 0.6
#: Coefficients per pixel: ``P_1 ... P_9`` and ``M`` (:func:`ratio_field`).
FIELD_CHANNELS = 10
#: The smoother's rounding depends on how many threads OpenCV splits it into (1e-6 apart: a batch on a
#: cluster wrote other bytes than one run here), so it runs on one (12 ms at the working scale), one call at
#: a time.
_LOCK = threading.Lock()
#: The ramp into the face is 1 at its border (where the Gaussian of the coverage is 1/2) and 0 from two
#: sigma inside (where it is this).
_RAMP_END = 0.97725


@dataclass(frozen=True)
class RatioField:
    """The edge-aware change of light of one decomposition (:func:`ratio_field`).

    Attributes
    ----------
    coefficients : (h, w, 10) float32
        The smoothed ``P_1 ... P_9, M`` over :attr:`box`, at the working scale.
    box : tuple of int
        ``(y0, y1, x0, x1)``: the photo's pixels the coefficients cover (bilinear, pixel centres aligned as
        ``cv2.resize`` and GL's texture sampling do).
    weight : (H, W) float32
        Where the relight is the edge-aware change, in [0, 1] (0 outside :attr:`box`).
    support : (H, W) float32
        How much of the change each pixel takes, in [0, 1]: 1 on the face, the scope's mask beyond it.
    """

    coefficients: np.ndarray
    box: tuple
    weight: np.ndarray
    support: np.ndarray


def _bbox(a: np.ndarray, margin: int):
    rows, cols = np.flatnonzero(a.any(axis=1)), np.flatnonzero(a.any(axis=0))
    if rows.size == 0:
        return None
    H, W = a.shape
    return (max(int(rows[0]) - margin, 0), min(int(rows[-1]) + margin + 1, H),
            max(int(cols[0]) - margin, 0), min(int(cols[-1]) + margin + 1, W))


def inner_face(landmarks, shape) -> np.ndarray:
    """(H, W) bool: the face inside its jaw line and below a forehead line (the face's own relight keeps it).

    The polygon of the jaw's landmarks 0-16 closed over the brows (17-26) raised by
    :data:`FOREHEAD_RAISE` eye distances. The face model's region reaches beyond it -- its ears, temples and
    the jaw's underside, often under hair or in the neck's shadow -- and there the photo decides, so the
    edge-aware change of light takes those pixels whole (:func:`ratio_field`).

    Parameters
    ----------
    landmarks : (68, 2) float
        The face's landmarks, in pixels.
    shape : tuple of int
        ``(H, W)``.

    Returns
    -------
    (H, W) bool
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    up = FOREHEAD_RAISE * float(np.linalg.norm(lm[36] - lm[45]))
    brows = lm[26:16:-1] - np.array([0.0, up])
    poly = np.round(np.concatenate([lm[0:17], brows]) * 4).astype(np.int32)      # 2 bits of subpixel
    out = np.zeros(tuple(int(v) for v in shape[:2]), np.uint8)
    cv2.fillPoly(out, [poly], 1, lineType=cv2.LINE_8, shift=2)
    return out.astype(bool)


def ratio_field(image, normals, mask, coverage, keep, *, source_lighting, eps, eye_distance: float,
                face_width: float, inner=None) -> RatioField | None:
    """The edge-aware change of light of a decomposition's maps (see the module's docstring).

    Parameters
    ----------
    image : (H, W, 3) float32
        The photo (the guide), in [0, 1].
    normals : (H, W, 3) float32
        The maps' normals (the face's, the halo's beyond it).
    mask : (H, W) float32
        The compositing mask in [0, 1] (the face's, the halo's weight beyond it).
    coverage : (H, W) bool
        The face's pixels.
    keep : (H, W) float32
        Where the face's relight must stay its own (the re-synthesized damage: 1 - the shading-ratio weight
        on the face; 0 beyond it).
    source_lighting : (9, 3) float
        The photo's raw per-channel lighting.
    eps : (3,) float
        The shading ratio's guard (:func:`solver.relight.shading_ratio.normal_ratio_eps`).
    eye_distance : float
        Outer-eye-corner distance in pixels (the feather into the face).
    face_width : float
        The face's width in pixels (the working scale, the smoother's reach).
    inner : (H, W) bool, optional
        The part of the face that keeps its own relight (:func:`inner_face`; default: all of
        ``coverage``); the ramp runs into it from its border, and the rest of the face takes the edge-aware
        change whole.

    Returns
    -------
    RatioField or None
        None when no pixel beyond the face changes.
    """
    H, W = mask.shape
    cov = np.asarray(coverage, dtype=bool)
    if inner is not None:
        cov = cov & np.asarray(inner, dtype=bool)
    sigma = FIELD_FEATHER * float(eye_distance)
    m = np.asarray(mask, dtype=np.float32)
    outside = (m > 0) & ~cov
    if not outside.any() or not cov.any() or sigma <= 0.3:
        return None
    reach = int(np.ceil(3 * sigma))
    box = _bbox(outside | cov, reach)
    y0, y1, x0, x1 = box
    h, w = y1 - y0, x1 - x0
    # the working scale
    s = min(1.0, FIELD_FACE_PX / max(float(face_width), 1.0))
    hs, ws = max(2, int(round(h * s))), max(2, int(round(w * s)))
    area = cv2.INTER_AREA

    def small(a):
        return cv2.resize(np.ascontiguousarray(a, dtype=np.float32), (ws, hs), interpolation=area)

    # where it applies: outside the face, a Gaussian ramp into its border (smooth: at the working scale)
    ss = sigma * ws / float(w)
    k = 2 * int(np.ceil(3 * ss)) + 1
    blur = cv2.GaussianBlur(small(cov[y0:y1, x0:x1]), (k, k), ss, borderType=cv2.BORDER_REPLICATE)
    end = _RAMP_END                              # G at 2 sigma inside a straight border: the ramp's end
    ramp = cv2.resize(np.clip((end - blur) / (end - 0.5), 0.0, 1.0), (w, h), interpolation=cv2.INTER_LINEAR)
    ramp[~cov[y0:y1, x0:x1]] = 1.0
    weight = np.zeros((H, W), np.float32)
    inside = m[y0:y1, x0:x1] > 0
    weight[y0:y1, x0:x1] = np.where(inside, ramp * (1.0 - np.asarray(keep, np.float32)[y0:y1, x0:x1]), 0.0)
    support = np.where(cov, 1.0, m).astype(np.float32)
    ms = small(m[y0:y1, x0:x1])
    n = small(normals[y0:y1, x0:x1])
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    wl = LUMINANCE
    ls = np.asarray(source_lighting, dtype=np.float64) @ wl
    e = float(np.dot(np.asarray(eps, dtype=np.float64).reshape(-1)[-3:], wl))
    hb = sh_basis(n.astype(np.float64))
    D = np.maximum(hb @ ls, 0.0) + e
    coef = np.empty((hs, ws, FIELD_CHANNELS), np.float32)
    coef[..., :9] = hb * (ms / D)[..., None]
    coef[..., 9] = ms
    guide = np.clip(small(image[y0:y1, x0:x1]) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    lam = (FIELD_SMOOTHING * float(face_width) * s) ** 2
    out = np.empty_like(coef)
    with _LOCK:                                 # one thread: the same bits on every machine (see below)
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            fgs = cv2.ximgproc.createFastGlobalSmootherFilter(guide, lam, FIELD_COLOR)
            for c in range(0, FIELD_CHANNELS, 4):
                part = np.ascontiguousarray(coef[..., c:c + 4])
                if part.shape[2] == 2:          # the filter takes 1, 3 or 4 channels
                    res = np.dstack([fgs.filter(np.ascontiguousarray(part[..., i])) for i in range(2)])
                else:
                    res = fgs.filter(part)
                out[..., c:c + 4] = res.reshape(hs, ws, -1)
        finally:
            cv2.setNumThreads(threads)
    return RatioField(coefficients=out, box=box, weight=weight, support=support)


def upsampled(field: RatioField) -> np.ndarray:
    """The coefficients at the photo's size over :attr:`RatioField.box`, (y1 - y0, x1 - x0, 10) float32,
    bilinear (``cv2.resize``, what the GL renderer's texture sampling does)."""
    y0, y1, x0, x1 = field.box
    c = field.coefficients
    out = np.empty((y1 - y0, x1 - x0, FIELD_CHANNELS), np.float32)
    for k in range(0, FIELD_CHANNELS, 4):
        out[..., k:k + 4] = cv2.resize(np.ascontiguousarray(c[..., k:k + 4]), (x1 - x0, y1 - y0),
                                       interpolation=cv2.INTER_LINEAR).reshape(y1 - y0, x1 - x0, -1)
    return out


def field_change(coefficients, delta, tint) -> np.ndarray:
    """``(t - 1) M + t sum_i dl_i P_i`` per channel: the change ``f - 1`` of a light.

    Parameters
    ----------
    coefficients : (..., 10) array_like
        ``P_1 ... P_9, M`` (:attr:`RatioField.coefficients`, or :func:`upsampled`).
    delta : (9,) array_like
        ``dl = w . l_t - w . l_s``, the change of the luminance light.
    tint : (3,) array_like
        The light's colour change ``t``.

    Returns
    -------
    (..., 3) float32
    """
    c = np.asarray(coefficients, dtype=np.float32)
    t = np.asarray(tint, dtype=np.float32)
    pr = c[..., :9] @ np.asarray(delta, dtype=np.float32)
    return (c[..., 9:10] * (t - 1.0) + pr[..., None] * t).astype(np.float32)


def apply_field(relit, maps, raw) -> np.ndarray:
    """``relit`` with the edge-aware change of light where ``maps.field`` applies.

    ``relit + g (I clip(1 + a (f - 1), 0, RATIO_MAX) - relit)``, clipped to [0, 1], with ``g``
    :attr:`RatioField.weight`, ``a`` :attr:`RatioField.support` and ``f - 1`` :func:`field_change` of the
    light (the luminance light of ``raw`` less the source's, the tint :func:`.shading_ratio.ratio_tint`).

    Parameters
    ----------
    relit : (H, W, 3) float32
        The composited relight of the maps.
    maps : solver.relight.maps.RenderMaps
        Sanitized maps.
    raw : (9, 3) float
        The raw per-channel target of the shading ratio.

    Returns
    -------
    (H, W, 3) float32
        A new array (``relit`` itself when the maps have no field).
    """
    field = maps.field
    if field is None:
        return relit
    y0, y1, x0, x1 = field.box
    src = np.asarray(maps.source_lighting, dtype=np.float64)
    raw = np.asarray(raw, dtype=np.float64)
    delta = (raw - src) @ LUMINANCE
    tint = ratio_tint(maps.mean_basis, raw, src)
    change = field_change(upsampled(field), delta, tint)
    I = maps.image[y0:y1, x0:x1]
    factor = np.clip(1.0 + field.support[y0:y1, x0:x1, None] * change, 0.0, RATIO_MAX)
    g = field.weight[y0:y1, x0:x1, None]
    out = np.array(relit, dtype=np.float32, copy=True)
    r = out[y0:y1, x0:x1]
    out[y0:y1, x0:x1] = np.clip(r + g * (I * factor - r), 0.0, 1.0)
    return out
