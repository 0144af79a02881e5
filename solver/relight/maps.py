"""The per-pixel maps every relight mode renders from, and what they share (Sec. 5.1, 7.1).

* :class:`RenderMaps` -- full-size maps of one decomposition for one mode: what the numpy relight
  (:meth:`solver.relight.mode.RelightMode.apply`) and the GL renderer (:mod:`relight_app.render.renderer`)
  draw;
* :func:`sanitize` -- non-finite values to 0 and the effective compositing mask;
* :func:`target_lighting` -- a target lighting as the per-channel coefficients a mode applies;
* :func:`composite` -- ``original + m (face - original)`` through the feathered mask;
* :func:`derived` -- a value derived from a decomposition's recovered face once (the hybrid's weights,
  the shading ratio's guard): a change of scope or of light reuses it.

A leaf of :mod:`solver.relight`: numpy, :mod:`solver.lighting` only.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, replace

import numpy as np

from ..lighting import channel_lighting

__all__ = ["RenderMaps", "sanitize", "target_lighting", "composite", "rgb", "per_channel", "derived"]


@dataclass
class RenderMaps:
    """Full-size maps a frame is rendered from (all float32, H x W x ...).

    Attributes
    ----------
    image : (H, W, 3) float32
        The photo (gray replicated).
    albedo : (H, W, 3) float32
        Eq. 22's albedo: the decomposition's unclipped reflectance (the albedo view shows it clipped).
    normals : (H, W, 3) float32
        Camera-space normals (0 outside the face; the halo's normals beyond it).
    b : (H, W, 9) float32
        SH basis values of the fitted model (0 outside).
    mask : (H, W) float32
        The compositing mask, feathered, in [0, 1].
    source_lighting : (9, 3) float
        The photo's raw per-channel lighting.
    eps : (3,) float
        Eq. 16's guard.
    chroma : (3,) float
        The face's colour (multiplies a target lighting in the modes whose formula renders raw shading).
    gray : bool
        Whether the photo has one channel.
    face_width : float or None
        The face's width in pixels (sizes the Gaussian of the detail).
    mode : str
        The relight mode (:data:`solver.relight.MODE_NAMES`) the maps were prepared for.
    ratio_weight : (H, W) float32 in [0, 1], or None
        Where the face is relit by the shading ratio on the normals instead of the mode's formula.
    normal_eps : (3,) float, or None
        That ratio's guard.
    mean_basis : (9,) float, or None
        The mean SH basis of the face's normals (that ratio's tint).
    field : solver.relight.edge_aware.RatioField, or None
        The edge-aware change of light beyond the face (:mod:`solver.relight.edge_aware`), applied after
        compositing; None: none.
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
    field: object | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """tuple of int: ``(H, W)`` of the maps."""
        return int(self.image.shape[0]), int(self.image.shape[1])


def rgb(a) -> np.ndarray:
    """``a`` as a contiguous H x W x 3 float32 array (one channel replicated).

    Parameters
    ----------
    a : (H, W) or (H, W, C) array_like
        An image or map (channels beyond three dropped).

    Returns
    -------
    (H, W, 3) float32
    """
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[..., :3])


def per_channel(v, n: int = 3) -> np.ndarray:
    """A per-channel vector of ``n`` values (one value repeated).

    Parameters
    ----------
    v : float or array_like
        One value, or the values.
    n : int, optional
        How many channels (default 3).

    Returns
    -------
    (n,) float64
        Or ``v`` flattened as it is, when it holds more than one value.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    return np.repeat(v, n) if v.size == 1 else v


def sanitize(maps: RenderMaps) -> RenderMaps:
    """Maps with non-finite values set to 0 and the mask set to 0 where the normal is unusable.

    The result's ``mask`` is the effective mask of the compositing (also what the GL renderer uploads): 0
    where the normal or SH basis is not finite or the normal is zero, clipped to [0, 1]. ``ratio_weight``
    becomes an array (0 for None), ``normal_eps`` falls back to ``eps``.

    Parameters
    ----------
    maps : RenderMaps
        The maps (not modified).

    Returns
    -------
    RenderMaps
        A new one, its images C-contiguous float32.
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
    return replace(maps, image=clean(rgb(maps.image), 3), ratio_weight=k,
                   normal_eps=per_channel(maps.eps if maps.normal_eps is None else maps.normal_eps),
                   albedo=clean(rgb(maps.albedo), 3), normals=clean(n_raw, 3), b=clean(b_raw, 9), mask=m,
                   source_lighting=np.asarray(maps.source_lighting, dtype=np.float64).reshape(9, -1),
                   eps=per_channel(maps.eps), chroma=per_channel(maps.chroma))


def target_lighting(maps: RenderMaps, lighting, raw: bool) -> np.ndarray:
    """Per-channel target coefficients for ``maps`` as the relight applies them.

    One column lights every channel alike, three on a gray photo are mixed by
    :data:`solver.lighting.LUMINANCE`; ``raw`` (a mode whose formula renders the photo's raw shading, Eq. 16)
    multiplies by the face's ``chroma`` (Eq. 22 does not: its albedo already carries the colour).

    Parameters
    ----------
    maps : RenderMaps
        The maps relit.
    lighting : array_like
        (9,), (9, 1) or (9, 3) SH coefficients.
    raw : bool
        Multiply by ``maps.chroma``.

    Returns
    -------
    (9, 3) float64

    Raises
    ------
    solver.errors.LightingError
        For invalid coefficients.
    """
    L = channel_lighting(lighting, 1 if maps.gray else 3)
    if L.shape[1] == 1:
        L = np.repeat(L, 3, axis=1)
    if raw:
        L = L * per_channel(maps.chroma)[None, :]
    return L


def composite(original, face, mask) -> np.ndarray:
    """``original + mask (face - original)`` clipped to [0, 1].

    The original where mask <= 0 or face is not finite.

    Parameters
    ----------
    original : (H, W) or (H, W, C) array_like
        The photo.
    face : same shape as original, array_like
        The relit face.
    mask : (H, W) or original's shape, array_like
        The feathered mask in [0, 1].

    Returns
    -------
    float32, original's shape
    """
    o = np.asarray(original, dtype=np.float32)
    f = np.asarray(face, dtype=np.float32)
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim == o.ndim - 1:
        m = m[..., None]
    use = (m > 0) & np.isfinite(f)
    blended = np.clip(o + m * (np.where(use, f, o) - o), 0.0, 1.0)
    return np.where(use, blended, o).astype(np.float32)


_DERIVED: dict[int, dict] = {}


def derived(d, key, compute, *, per_scope: bool = False):
    """``compute()`` once per ``key`` and recovered face of decomposition ``d``.

    Cached on ``d``'s :class:`solver.decomposition.Recovered` part: the relight weights, the shading ratio's
    guard and tint basis depend on the face's decomposition alone, not on the lighting or the scope, so a new
    light (a slider drag, a batch of presets) or a brush stroke reuses them. A decomposition with another
    recovered part (``dataclasses.replace``) gets its own values; they go with the part.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.
    key : str
        The value's name.
    compute : callable
        ``compute()`` gives the value.
    per_scope : bool, optional
        The value depends on ``d``'s :class:`~solver.decomposition.Scope` part too (the edge-aware change of
        light): the one of the latest scope is kept, recomputed for another.

    Returns
    -------
    object
        The value computed, or the one cached.
    """
    part = d.recovered
    values = _DERIVED.get(id(part))
    if values is None:
        values = _DERIVED[id(part)] = {}
        weakref.finalize(part, _DERIVED.pop, id(part), None)
    if per_scope:
        ref, value = values.get(key, (None, None))
        if ref is None or ref() is not d.scope:
            value = compute()
            values[key] = (weakref.ref(d.scope), value)
        return value
    if key not in values:
        values[key] = compute()
    return values[key]
