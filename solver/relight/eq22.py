"""Eq. 22: the recovered albedo and normals under the new light, ``rho sum_i h_i(n) l'_i``, times the
Gaussian ratio image ``I / G(I)`` of Sec. 7.1 that puts the photo's fine texture back (:data:`EQ22`).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..lighting import SHADOW_LEVEL
from ..sh import sh_basis
from .maps import RenderMaps
from .mode import RelightMode

__all__ = ["DETAIL_EPS", "DETAIL_MAX", "MAX_RADIUS", "detail_kernel", "gaussian_kernel", "gaussian_blur",
           "gaussian_detail", "relight_eq22", "Eq22Mode", "EQ22", "MODE"]

#: Guard of the Gaussian ratio image ``(I + eps) / (G + eps)`` for dark pixels: the shadow threshold,
#: below which Eq. 20 gives pixels no weight, so former cast shadows are not relit as amplified noise.
DETAIL_EPS = SHADOW_LEVEL
#: Upper clamp of the Gaussian ratio image.
DETAIL_MAX = 4.0
#: Largest Gaussian kernel radius (the GL shader's weight array has MAX_RADIUS + 1 entries).
MAX_RADIUS = 32


# --------------------------------------------------------------------------------------------------------------
# the Gaussian ratio detail of Sec. 7.1

def detail_kernel(face_width_px: float | None) -> tuple[float, int]:
    """``(sigma, radius)`` of the detail Gaussian for a face ``face_width_px`` pixels wide.

    The paper uses 11 x 11, sigma = 2 for a 640 x 480 photo, whose face is about 300 px wide; the
    kernel scales with the face: ``sigma = 2 * face_width / 300`` (at least 0.5), ``radius =
    ceil(2.5 sigma)`` (5 at sigma = 2, i.e. 11 x 11), at most :data:`MAX_RADIUS` (sigma then
    ``MAX_RADIUS / 2.5``).

    Parameters
    ----------
    face_width_px : float or None
        The face's width in pixels; None, not finite or <= 0: unknown, sigma 2.

    Returns
    -------
    sigma : float
    radius : int

    References
    ----------
    Wang et al. 2009, Sec. 7.1.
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
    """Normalised 1-D Gaussian weights for offsets 0 ... radius of a symmetric kernel.

    The weights :func:`gaussian_blur` applies, uploaded as uniforms by the GL blur shader.

    Parameters
    ----------
    sigma : float
        The Gaussian's sigma in pixels.
    radius : int
        The kernel's radius.

    Returns
    -------
    (radius + 1,) float32
        ``w[0] + 2 sum(w[1:]) == 1``.
    """
    k = np.arange(radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    w /= w[0] + 2.0 * w[1:].sum()
    return w.astype(np.float32)


def gaussian_blur(image, sigma: float, radius: int) -> np.ndarray:
    """Separable Gaussian blur (rows then columns) truncated at ``radius``, clamp-to-edge.

    ``scipy.ndimage.gaussian_filter1d`` with ``mode="nearest"``.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        The image.
    sigma : float
        The Gaussian's sigma in pixels.
    radius : int
        The truncation radius.

    Returns
    -------
    float32, the input's shape
    """
    a = np.asarray(image, dtype=np.float32)
    a = gaussian_filter1d(a, sigma, axis=1, mode="nearest", radius=radius)
    return gaussian_filter1d(a, sigma, axis=0, mode="nearest", radius=radius)


def gaussian_detail(image, sigma: float, radius: int) -> np.ndarray:
    """The ratio image ``I / G(I)`` of Sec. 7.1: ``clip((I + eps) / (G + eps), 0, DETAIL_MAX)``.

    ``G`` is :func:`gaussian_blur`, ``eps`` :data:`DETAIL_EPS`.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        The photo ``I``.
    sigma : float
        The Gaussian's sigma (:func:`detail_kernel`).
    radius : int
        Its radius.

    Returns
    -------
    float32, the input's shape
        In [0, :data:`DETAIL_MAX`].

    References
    ----------
    Wang et al. 2009, Sec. 7.1.
    """
    I = np.asarray(image, dtype=np.float32)
    G = gaussian_blur(I, sigma, radius)
    return np.clip((I + DETAIL_EPS) / (G + DETAIL_EPS), 0.0, DETAIL_MAX).astype(np.float32)


def relight_eq22(albedo, normals, lighting, detail=None) -> np.ndarray:
    """Eq. 22: ``rho sum_i h_i(n) l'_i`` per channel, times the Gaussian ratio ``detail`` (Sec. 7.1) when given.

    Computed in float64.

    Parameters
    ----------
    albedo : (..., C) array_like
        The albedo ``rho``.
    normals : (..., 3) array_like
        Camera-space unit normals.
    lighting : (9,) or (9, C) array_like
        The target lighting ``l'``.
    detail : (..., C) array_like, optional
        The Gaussian ratio image (:func:`gaussian_detail`).

    Returns
    -------
    (..., C) float64

    References
    ----------
    Wang et al. 2009, Eq. 5 and Eq. 22, Sec. 7.1.
    """
    L = np.asarray(lighting, dtype=np.float64)
    if L.ndim == 1:
        L = L[:, None]
    face = np.asarray(albedo) * (sh_basis(np.asarray(normals, dtype=np.float64)) @ L)
    return face if detail is None else face * detail


class Eq22Mode(RelightMode):
    """The paper's Eq. 22 with the recovered albedo and normals on all the skin.

    Times (``detail``) the ratio of the photo to its Gaussian-smoothed self (Sec. 7.1; the kernel scales with
    the face: :func:`detail_kernel`); ``shading``: ``E(n; l_t)`` alone. Attributes as
    :class:`~solver.relight.mode.RelightMode`'s.

    References
    ----------
    Wang et al. 2009, Eq. 22 and Sec. 7.1.
    """

    def formula(self, maps: RenderMaps, target, *, detail: bool, shading: bool, detail_ratio=None) -> np.ndarray:
        """Eq. 22 (:func:`relight_eq22`) over ``maps``, or the shading ``E(n; l_t)`` alone.

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            Sanitized maps.
        target : (9, 3) float
            The per-channel target.
        detail : bool
            Times the Gaussian ratio of the photo.
        shading : bool
            The shading ``E(n; l_t)`` alone.
        detail_ratio : (H, W, 3) float32, optional
            A precomputed Gaussian ratio (default: :func:`gaussian_detail` with :func:`detail_kernel` of the
            maps' face width).

        Returns
        -------
        (H, W, 3) float
            float32 for ``shading``, else float64.
        """
        if shading:
            return (sh_basis(maps.normals.astype(np.float64)) @ target).astype(np.float32)
        if detail and detail_ratio is None:
            detail_ratio = gaussian_detail(maps.image, *detail_kernel(maps.face_width))
        return relight_eq22(maps.albedo, maps.normals, target, detail_ratio if detail else None)


EQ22 = Eq22Mode(
    name="eq22", label="Eq. 22 \u2014 re-synthesize (paper)", short="Eq. 22",
    tip="the paper's Eq. 22: the recovered albedo and normals under the new light, times the photo's "
        "detail, on all the skin",
    methods=("mrf",), defines={"MODE": 1})

#: This module's relight mode (:data:`solver.relight.REGISTRY`).
MODE = EQ22
