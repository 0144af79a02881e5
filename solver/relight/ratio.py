"""Eq. 16, the SHBMM ratio image: the photo times the ratio of the fitted model's shading under the target
and the source lighting (Sec. 5.1). The relight mode of an SHBMM decomposition (:data:`RATIO`).
"""

from __future__ import annotations

import numpy as np

from .maps import RenderMaps
from .mode import RelightMode

__all__ = ["relight_ratio", "RatioMode", "RATIO", "MODE"]


def relight_ratio(image, b, target, source, eps) -> np.ndarray:
    """Eq. 16, the ratio image: ``I (max(b . l_t, 0) + eps) / (max(b . l_s, 0) + eps)``.

    ``target == source`` gives the photo back exactly.

    Parameters
    ----------
    image : (..., C) array_like
        The photo.
    b : (..., 9) array_like
        The fitted SH basis values.
    target, source : (9, C) array_like
        Raw per-channel lighting.
    eps : (C,) or (1, C) array_like
        The guard (:func:`solver.lighting.shading_floor` of the source shading at 2 %).

    Returns
    -------
    (..., C) float
        The relit photo.

    References
    ----------
    Wang et al. 2009, Eq. 16 (Sec. 5.1).
    """
    t = np.maximum(b @ target, 0.0) + eps
    s = np.maximum(b @ source, 0.0) + eps
    return image * t / s


class RatioMode(RelightMode):
    """Eq. 16 with ``detail``, the SHBMM rendering ``b . l_t`` (Eq. 10) without it.

    With ``detail`` the ratio image keeps every detail of the photo. Both shadings get ``eps`` = 2 % of
    the source shading's 95th percentile added, so deep shadows are not amplified into noise and the
    photo's own lighting gives the photo back exactly. Attributes as
    :class:`~solver.relight.mode.RelightMode`'s.

    References
    ----------
    Wang et al. 2009, Eq. 10 and Eq. 16.
    """

    def formula(self, maps: RenderMaps, target, *, detail: bool, shading: bool, detail_ratio=None) -> np.ndarray:
        """Eq. 16 (:func:`relight_ratio`) over ``maps``, or ``b . l_t`` (Eq. 10) without ``detail`` or for ``shading``.

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            Sanitized maps.
        target : (9, 3) float
            The raw per-channel target.
        detail : bool
            With the photo's detail (Eq. 16).
        shading : bool
            The shading ``b . l_t`` alone.
        detail_ratio : optional
            Not used (Eq. 16 keeps the detail itself).

        Returns
        -------
        (H, W, 3) float
        """
        if shading or not detail:
            return (maps.b.astype(np.float32) @ target).astype(np.float32)
        return relight_ratio(maps.image, maps.b, target, maps.source_lighting, maps.eps[None, None, :])


RATIO = RatioMode(
    name="ratio", label="Eq. 16 \u2014 SHBMM ratio", short="Eq. 16 ratio",
    tip="the ratio image of Eq. 16 (the only mode of --method shbmm)",
    methods=("shbmm", "mrf"), defines={"MODE": 0}, raw_target=True)

#: This module's relight mode (:data:`solver.relight.REGISTRY`).
MODE = RATIO
