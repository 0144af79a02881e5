"""Numpy reference of the interactive renderer (:mod:`relight_app.render.renderer` mirrors it in GLSL).

One frame of a view (:data:`relight_app.state.views.VIEWS`) from full-size per-pixel maps
(:class:`solver.relight.RenderMaps`). The relit face is the relight mode's own
:meth:`~solver.relight.mode.RelightMode.apply` (:mod:`solver.relight`: Eq. 16, Eq. 22 with the Gaussian
ratio detail, the hybrid), the function :func:`solver.relight` composites, so the ``relit`` view of
:func:`solver.relight.prepare`'s maps is the pixels of :func:`solver.relight`.

Lighting: the target ``l_t`` (9,), (9, 1) or (9, 3) is turned into per-channel coefficients by the mode
(:meth:`~solver.relight.mode.RelightMode.target`): one column lights every channel alike, three columns on
a gray photo use their luminance; Eq. 16 then multiplies by the face's ``chroma``.

Compositing: ``original + m (face - original)`` clipped to [0, 1], with ``m`` the *effective* mask: the
feathered mask where the normal is finite and non-zero, 0 elsewhere (:func:`solver.relight.maps.sanitize`).
Where ``m`` is 0 the output is the photo exactly (never black or NaN). Non-finite inputs are replaced by
0 first.

All images are H x W x 3 float32 here: a gray photo is replicated into three equal channels (its
lighting too), so the output of :func:`render` is always H x W x 3.
"""

from __future__ import annotations

import numpy as np

from relight_app.state.views import VIEWS, display, sample_index, split_column
from solver.errors import RelightError
from solver.relight import MODE_NAMES, RelightMode, RenderMaps, get_mode
from solver.relight.maps import composite, sanitize

__all__ = ["render", "check_options"]


def check_options(mode: str, view: str) -> RelightMode:
    """The relight mode ``mode`` (:data:`solver.relight.MODES`); ValueError unless it is one and ``view`` is one
    of :data:`VIEWS`."""
    try:
        m = get_mode(mode)
    except RelightError:
        raise ValueError(f"mode must be one of {MODE_NAMES}, got {mode!r}") from None
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    return m


def render(maps: RenderMaps, lighting, *, mode: str | None = None, detail: bool = True, view: str = "relit",
           split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, size=None,
           detail_ratio=None) -> np.ndarray:
    """One frame, H x W x 3 float32 (or ``size = (width, height)``, nearest-sampled).

    ``mode``: the relight mode (None: the one the maps were prepared for, ``maps.mode``).
    ``view``: ``relit`` (the composited relighting), ``original`` (the photo), ``split`` (columns left of
    :func:`~relight_app.state.views.split_column` the photo, the rest relit), ``albedo``, ``normals``
    (``n / 2 + 1/2``) and ``shading`` (``b . l_t`` in the ratio mode, ``E(n; l_t)`` in eq22), composited
    into the photo through the mask like the relit face, and ``mask`` (the effective mask, gray).
    ``exposure``/``gamma``: :func:`~relight_app.state.views.display`, for every view. ``detail_ratio``:
    a precomputed :func:`solver.relight.eq22.gaussian_detail` of the photo (for timing).
    """
    relight_mode = check_options(maps.mode if mode is None else mode, view)
    mp = sanitize(maps)
    I, m = mp.image, mp.mask
    L = relight_mode.target(mp, lighting)
    if view == "original":
        out = I
    elif view == "mask":
        out = np.repeat(m[..., None], 3, axis=2)
    elif view == "albedo":
        out = composite(I, np.clip(mp.albedo, 0.0, 1.0), m)      # Decomposition.albedo: in [0, 1]
    elif view == "normals":
        out = composite(I, mp.normals * 0.5 + 0.5, m)
    else:
        face = relight_mode.apply(mp, L, detail=detail, shading=(view == "shading"), detail_ratio=detail_ratio)
        out = composite(I, face, m)
        if view != "shading":
            out = relight_mode.finish(out, mp, L)
        if view == "split" and size is None:
            out[:, :split_column(split, I.shape[1])] = I[:, :split_column(split, I.shape[1])]
    if size is not None:
        w, h = int(size[0]), int(size[1])
        rows, cols = sample_index(h, I.shape[0]), sample_index(w, I.shape[1])
        out = out[rows][:, cols]
        if view == "split":
            s = split_column(split, w)
            out[:, :s] = I[rows][:, cols][:, :s]
    return display(out, exposure, gamma)
