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

import numpy as np

from .errors import LightingError

__all__ = ["LUMINANCE", "SHADOW_LEVEL", "SATURATION_LEVEL", "as_lighting", "channel_lighting"]

#: Luminance weights (Rec. 709) for colour lighting applied to a gray photo.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Below this (on [0, 1]) a sample is taken as shadowed: weight W = 0 in Algorithms 1 and 2.
SHADOW_LEVEL = 15.0 / 255.0
#: Above this a sample is taken as saturated: W = 0 in Algorithms 1 and 2.
SATURATION_LEVEL = 240.0 / 255.0

_SHAPES = "(9,), (9, 1) or (9, 3)"


def as_lighting(lighting, *, name: str = "lighting") -> np.ndarray:
    """Validated lighting coefficients as a (9, C) float64 array with C in (1, 3).

    Accepts (9,) (one channel for all), (9, 1) and (9, 3) arrays of finite real numbers (not booleans,
    not strings). Raises :class:`solver.errors.LightingError` with a one-line message naming ``name``.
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
