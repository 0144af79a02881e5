"""Lighting coefficients and the photo's thresholds: what every stage that reads or writes a lighting shares.

* :func:`as_lighting` -- the one validator of lighting coefficients (9, C), with a one-line error;
* :func:`channel_lighting` -- a lighting given one column per image channel;
* :func:`shading_floor` -- the guard that keeps the denominators of Eq. 13 and Eq. 16 away from 0;
* :data:`SHADOW_LEVEL`, :data:`SATURATION_LEVEL` -- the shadow and saturation thresholds of Algorithms
  1-2 (a sample below or above them gets no weight), and the Rec. 709 :data:`LUMINANCE` weights.

A leaf module: numpy and :mod:`solver.errors` only.
"""

from __future__ import annotations

import numbers

import numpy as np

from .errors import LightingError

__all__ = ["LUMINANCE", "SHADOW_LEVEL", "SATURATION_LEVEL", "MAX_COEFFICIENT", "as_lighting", "channel_lighting",
           "shading_floor"]

#: Luminance weights (Rec. 709) for colour lighting applied to a gray photo.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Below this (on [0, 1]) a sample is taken as shadowed: weight W = 0 in Algorithms 1 and 2.
SHADOW_LEVEL = 15.0 / 255.0
#: Above this a sample is taken as saturated: W = 0 in Algorithms 1 and 2.
SATURATION_LEVEL = 240.0 / 255.0
_SHAPES = "(9,), (9, 1) or (9, 3)"


#: Largest magnitude :func:`as_lighting` accepts: far beyond any light (an exposure-matched preset is about
#: 1, a photo's estimate a few units), and small enough that the shading of any normal stays a finite
#: float32 (1e300 overflowed to infinity and rendered the photo unchanged, reported as a success).
MAX_COEFFICIENT = 1e6


def as_lighting(lighting, *, name: str = "lighting") -> np.ndarray:
    """Validated lighting coefficients as a (9, C) float64 array with C in (1, 3).

    Parameters
    ----------
    lighting : array_like
        (9,) (one channel for all), (9, 1) or (9, 3) finite real numbers (not booleans, not strings) of
        magnitude at most :data:`MAX_COEFFICIENT`.
    name : str, optional
        What to call the coefficients in the error message (default ``"lighting"``).

    Returns
    -------
    (9, C) float64
        C-contiguous; a (9,) input becomes (9, 1).

    Raises
    ------
    solver.errors.LightingError
        With a one-line message naming ``name``.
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
    """:func:`as_lighting`, then one column per image channel.

    One column lights every channel alike; three columns on a gray photo (``channels == 1``) are mixed by
    :data:`LUMINANCE`.

    Parameters
    ----------
    lighting : array_like
        (9,), (9, 1) or (9, 3) coefficients.
    channels : int
        The image's channels.
    name : str, optional
        As for :func:`as_lighting`.

    Returns
    -------
    (9, channels) float64

    Raises
    ------
    solver.errors.LightingError
        For invalid coefficients, or three columns for a photo of another number of channels than 1 or 3.
    """
    L = as_lighting(lighting, name=name)
    if L.shape[1] == 3 and channels == 1:
        return L @ LUMINANCE[:, None]
    if L.shape[1] == 1 and channels != 1:
        return np.repeat(L, channels, axis=1)
    if L.shape[1] != channels:
        raise LightingError(f"{name} has {L.shape[1]} channels but the photo has {channels}")
    return L


def shading_floor(shading, fraction: float = 0.05) -> np.ndarray:
    """``fraction`` of a shading's 95th percentile per channel, at least 1e-4.

    Keeps the denominators of Eq. 13 and Eq. 16 away from 0.

    Parameters
    ----------
    shading : (n, C) array_like
        Shading values, one column per channel.
    fraction : float, optional
        Default 0.05.

    Returns
    -------
    (1, C) float64

    References
    ----------
    Wang et al. 2009, Eq. 13 and Eq. 16.
    """
    s = np.asarray(shading)
    return np.maximum(fraction * np.percentile(s, 95, axis=0), 1e-4)[None, :]
