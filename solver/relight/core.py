"""The relight of a decomposition by a mode of the registry (:mod:`solver.relight`): ``apply(prepare(d))``
composited into the photo."""

from __future__ import annotations

import numpy as np

from ..errors import RelightError
from ..working import out_of_memory
from . import default_mode, get_mode, modes_for
from .maps import RenderMaps, composite, sanitize
from .mode import RelightMode

__all__ = ["check_mode", "prepare", "render", "relight", "with_alpha"]

def check_mode(d, mode: str | None) -> RelightMode:
    """The :class:`RelightMode` of ``mode``, checked against ``d``'s method.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition to relight.
    mode : str or None
        A relight mode's name; None: the default of ``d``'s method.

    Returns
    -------
    solver.relight.mode.RelightMode

    Raises
    ------
    solver.errors.RelightError
        One line, for an unknown mode or one that cannot relight ``d``'s method.
    """
    m = get_mode(default_mode(d.method) if mode is None else mode)
    if d.method not in m.methods:
        raise RelightError(f"relight mode {m.name!r} needs an {' or '.join(m.methods)} decomposition "
                           f"({d.method} relights by {', '.join(modes_for(d.method))})")
    return m


def prepare(d, mode: str | None = None) -> RenderMaps:
    """The :class:`RenderMaps` of decomposition ``d`` for relight ``mode``.

    What :func:`render` and the GL renderer draw.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.
    mode : str, optional
        A relight mode's name (None, the default: its method's default).

    Returns
    -------
    solver.relight.maps.RenderMaps

    Raises
    ------
    solver.errors.RelightError
        As for :func:`check_mode`.
    """
    return check_mode(d, mode).prepare(d)


def render(maps: RenderMaps, lighting, *, detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The relit photo of ``maps`` under ``lighting``, composited into the photo.

    The mode's :meth:`~solver.relight.mode.RelightMode.apply` composited into the photo through the
    effective mask (:func:`solver.relight.maps.sanitize`).

    Parameters
    ----------
    maps : solver.relight.maps.RenderMaps
        The maps of :func:`prepare`.
    lighting : array_like
        The target lighting, (9,), (9, 1) or (9, 3).
    detail : bool, optional
        With the photo's detail (default True).
    mode : str, optional
        The relight mode (None, the default: the maps' own).

    Returns
    -------
    (H, W, 3) float32
        In [0, 1].

    Raises
    ------
    solver.errors.RelightError
        For an unknown mode.
    solver.errors.LightingError
        For bad coefficients.
    """
    m = get_mode(maps.mode if mode is None else mode)
    mp = sanitize(maps)
    target = m.target(mp, lighting)
    face = m.apply(mp, target, detail=detail)
    return m.finish(composite(mp.image, face, mp.mask), mp, target)


def with_alpha(image, alpha) -> np.ndarray:
    """``image`` with an alpha channel re-attached, or ``image`` itself when ``alpha`` is None.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) float32
        The colour channels.
    alpha : (H, W) float32 or None
        The alpha channel.

    Returns
    -------
    (H, W, 4) float32, or image
        RGBA; gray + alpha is written as RGBA with equal R, G, B.
    """
    if alpha is None:
        return image
    rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    return np.dstack([rgb, alpha])


def relight(decomposition, lighting, *, detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The photo of ``decomposition`` relit to ``lighting``, in the input's layout.

    Gray stays gray, the alpha channel is re-attached: ``apply(prepare(d))`` of ``mode``, composited into the
    photo. ``detail=False`` leaves out the photo's detail: Eq. 22 without the Gaussian ratio, the SHBMM rendering
    ``b . l_t`` (Eq. 10) instead of Eq. 16's ratio. The photo's own lighting gives the photo back (exactly in
    ``"hybrid"`` and ``"ratio"``).

    Parameters
    ----------
    decomposition : solver.decomposition.Decomposition
        The decomposition of the photo.
    lighting : array_like
        The target lighting: (9,), (9, 1) or (9, 3) SH coefficients.
    detail : bool, optional
        With the photo's detail (default True).
    mode : str, optional
        A relight mode (:data:`solver.relight.MODE_NAMES`; None, the default: the method's default).

    Returns
    -------
    (H, W), (H, W, 3) or (H, W, 4) float32
        The relit photo, in [0, 1].

    Raises
    ------
    solver.errors.RelightError
        One line, for an unknown mode or one the method cannot relight in.
    solver.errors.LightingError
        For bad coefficients.
    solver.working.OutOfMemory
        When memory runs out.

    References
    ----------
    Wang et al. 2009, Eq. 10, Eq. 16 and Eq. 22.
    """
    d = decomposition
    try:
        out = render(prepare(d, mode), lighting, detail=detail)
        out = out[..., 0] if d.channels == 1 else out
        return with_alpha(np.ascontiguousarray(out, dtype=np.float32).reshape(d.image.shape), d.alpha)
    except MemoryError as exc:
        raise out_of_memory(exc, "to relight this photo") from None
