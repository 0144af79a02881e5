"""The shading ratio on the recovered geometry: the photo's own texture under the new shading.

``I r(n) t`` with ``r`` the ratio of the target's to the source's irradiance on the normals ``n`` and ``t``
the light's colour change (:func:`relight_normal_ratio`, :func:`ratio_tint`). Every mode relights the face's
parts without a statistical albedo (eyes, teeth, the inner mouth) by it, ``"hybrid"`` most of the face, and
the halo beyond the face -- the face's fading one, or the whole person's in the person scope
(:mod:`solver.person`) -- is relit by it on approximate normals (:func:`blend`).
"""

from __future__ import annotations

import numpy as np

from ..lighting import LUMINANCE, shading_floor
from ..sh import sh_basis
from .maps import RenderMaps, derived

__all__ = ["RATIO_MAX", "NORMAL_RATIO_GUARD", "relight_normal_ratio", "ratio_tint", "blend_ratio", "blend", "mean_basis",
           "normal_ratio_eps"]

#: Upper cap of the shading ratio on the normals (:func:`relight_normal_ratio`).
RATIO_MAX = 4.0
#: The guard of the shading ratio on the normals, a share of the 95th percentile of the face's source
#: irradiance (:func:`normal_ratio_eps`): where the photo's light and the new one both leave a surface dark
#: (an eye socket, the underside of the chin, a neck in the chin's shadow, a surface turned away) the ratio
#: tends to 1, so the photo keeps its own darkness there unless the light really changes; measured on the
#: six FFHQ portraits (``benchmarks/seams.py``): 2 % drew the chin's underside as a dark band on the neck.
NORMAL_RATIO_GUARD = 0.1


def relight_normal_ratio(image, normals, target, source, eps, tint=None) -> np.ndarray:
    """The shading ratio on the recovered geometry: ``I r(n) t``.

    With the luminance ratio

        r(n) = (max(E(n; w . l_t), 0) + w . eps) / (max(E(n; w . l_s), 0) + w . eps),

    ``E(n; l) = sum_i h_i(n) l_i`` (Eq. 4) of the luminance light ``w . l`` (9,), ``w`` = :data:`LUMINANCE`
    (1 for one channel), and the per-channel tint ``t`` (:func:`ratio_tint`). It keeps the photo's own texture
    and changes only its shading, which is how parts without a statistical albedo (eyes, teeth, the inner
    mouth) are relit; the photo's own lighting gives the photo back exactly.

    One ratio for all channels: the per-channel lighting fits trade the constant band against the one
    facing the camera differently in each channel (over a face's normals h1 and h3 are nearly
    collinear), so per-channel ratios agree on the face but part where the geometry turns away (ears,
    the halo, grazing edges), where they tinted the relit photo blue or red. The light's colour change is
    the tint. The irradiance is that of the luminance light, clamped once (for a light of one shape in
    every channel, a preset's, the same as the luminance of the clamped channels; one SH sum a pixel
    instead of three in the renderer). The ratio is capped at :data:`RATIO_MAX`: where the recovered
    geometry faces away from the photo's light the source shading is small and would turn sensor noise into
    specks.

    Parameters
    ----------
    image : (..., C) array_like
        The photo ``I``.
    normals : (..., 3) array_like
        Camera-space unit normals.
    target, source : (9, C) array_like
        Raw per-channel lighting.
    eps : (C,) array_like
        The guard.
    tint : (C,) array_like, optional
        The tint ``t`` (None: 1).

    Returns
    -------
    (..., C) float
        The relit photo.

    References
    ----------
    Wang et al. 2009, Eq. 4-5.
    """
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
    """The colour change of the light for :func:`relight_normal_ratio`.

    Each channel's mean irradiance over the face under the target relative to the source, ``(e . l_t) /
    (e . l_s)`` with ``e`` the mean SH basis of the face's normals, divided by the same ratio of their
    luminances. 1 for a target of the photo's own colour (its own lighting, or white light on a white-balanced
    face).

    Parameters
    ----------
    mean_basis : (9,) array_like or None
        ``e`` (:func:`mean_basis`); None: no tint.
    target, source : (9, C) array_like
        Raw per-channel lighting.

    Returns
    -------
    (C,) float64
    """
    C = np.asarray(target).shape[1]
    if mean_basis is None:
        return np.ones(C)
    e = np.asarray(mean_basis, dtype=np.float64)
    et, es = np.maximum(e @ target, 1e-12), np.maximum(e @ source, 1e-12)
    w = LUMINANCE if C == 3 else np.full(C, 1.0 / C)
    return (et / es) / float((et @ w) / (es @ w))


def blend_ratio(face, ratio, weight) -> np.ndarray:
    """``face (1 - w) + ratio w`` (GLSL ``mix``).

    The shading ratio :func:`relight_normal_ratio` where the per-pixel ``weight`` is 1, the mode's formula
    where it is 0.

    Parameters
    ----------
    face : (..., C) array_like
        The mode's formula.
    ratio : (..., C) array_like
        The shading ratio.
    weight : (...) array_like
        In [0, 1].

    Returns
    -------
    (..., C) float
    """
    w = np.asarray(weight)[..., None]
    return face * (1.0 - w) + ratio * w


def blend(face, maps: RenderMaps, raw) -> np.ndarray:
    """``face`` blended toward the shading ratio on the normals where ``maps.ratio_weight`` > 0.

    By :func:`blend_ratio`, with :func:`relight_normal_ratio` and its tint :func:`ratio_tint`; ``face`` itself
    where the weight is 0 everywhere.

    Parameters
    ----------
    face : (H, W, 3) array_like
        A mode's formula.
    maps : solver.relight.maps.RenderMaps
        Sanitized maps.
    raw : (9, 3) float
        The raw per-channel target.

    Returns
    -------
    (H, W, 3) float
    """
    k = maps.ratio_weight
    if k is not None and np.any(k > 0):
        face = blend_ratio(face, relight_normal_ratio(maps.image, maps.normals, raw, maps.source_lighting,
                                                      maps.normal_eps[None, None, :],
                                                      ratio_tint(maps.mean_basis, raw, maps.source_lighting)), k)
    return face


def mean_basis(d) -> np.ndarray:
    """The mean SH basis ``h(n)`` of decomposition ``d``'s face normals (the tint of :func:`ratio_tint`).

    Computed once per recovered face (:func:`solver.relight.maps.derived`).

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.

    Returns
    -------
    (9,) float64
    """
    return derived(d, "mean_basis", lambda: sh_basis(d.face_normals()).mean(axis=0))


def normal_ratio_eps(d) -> np.ndarray:
    """Guard of the shading ratio on ``d``'s normals.

    :data:`NORMAL_RATIO_GUARD` of the 95th percentile of the source irradiance ``E(n; l_s)`` over the face
    (the rule of Eq. 16's guard, :func:`solver.lighting.shading_floor`, at a larger share); computed once per
    recovered face.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.

    Returns
    -------
    (C,) float64
    """
    return derived(d, "normal_ratio_eps",
                   lambda: shading_floor(sh_basis(d.face_normals()) @ d.raw_lighting, NORMAL_RATIO_GUARD)[0])
