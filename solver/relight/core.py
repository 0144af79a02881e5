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
    """The :class:`RelightMode` of ``mode`` (None: the default of ``d``'s method), checked against ``d``'s
    method; a one-line :class:`~solver.errors.RelightError` otherwise."""
    m = get_mode(default_mode(d.method) if mode is None else mode)
    if d.method not in m.methods:
        raise RelightError(f"relight mode {m.name!r} needs an {' or '.join(m.methods)} decomposition "
                           f"({d.method} relights by {', '.join(modes_for(d.method))})")
    return m


def prepare(d, mode: str | None = None) -> RenderMaps:
    """The :class:`RenderMaps` of decomposition ``d`` for relight ``mode`` (None: its method's default):
    what :func:`render` and the GL renderer draw."""
    return check_mode(d, mode).prepare(d)


def render(maps: RenderMaps, lighting, *, detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The relit photo of ``maps`` under ``lighting`` (H x W x 3 float32): the mode's
    :meth:`~solver.relight.mode.RelightMode.apply` (``mode``: None, the maps' own) composited into the photo
    through the effective mask (:func:`solver.relight.maps.sanitize`)."""
    m = get_mode(maps.mode if mode is None else mode)
    mp = sanitize(maps)
    face = m.apply(mp, m.target(mp, lighting), detail=detail)
    return composite(mp.image, face, mp.mask)


def with_alpha(image, alpha) -> np.ndarray:
    """``image`` (H x W or H x W x 3) with an alpha channel re-attached (RGBA; gray + alpha is written as
    RGBA with equal R, G, B), or ``image`` itself when ``alpha`` is None."""
    if alpha is None:
        return image
    rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    return np.dstack([rgb, alpha])


def relight(decomposition, lighting, *, detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The photo of ``decomposition`` relit to ``lighting`` ((9,), (9, 1) or (9, 3)), in the input's layout
    (gray stays gray, the alpha channel is re-attached): ``apply(prepare(d))`` of ``mode`` (:data:`MODES`;
    None: the method's default), composited into the photo.

    ``detail=False`` leaves out the photo's detail: Eq. 22 without the Gaussian ratio, the SHBMM rendering
    ``b . l_t`` (Eq. 10) instead of Eq. 16's ratio. The photo's own lighting gives the photo back (exactly in
    ``"hybrid"`` and ``"ratio"``). Raises :class:`~solver.errors.RelightError` (one line) for an unknown mode
    or one the method cannot relight in, :class:`~solver.errors.LightingError` for bad coefficients and
    :class:`solver.working.OutOfMemory` when memory runs out.
    """
    d = decomposition
    try:
        out = render(prepare(d, mode), lighting, detail=detail)
        out = out[..., 0] if d.channels == 1 else out
        return with_alpha(np.ascontiguousarray(out, dtype=np.float32).reshape(d.image.shape), d.alpha)
    except MemoryError as exc:
        raise out_of_memory(exc, "to relight this photo") from None
