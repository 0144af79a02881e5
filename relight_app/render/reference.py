"""Numpy reference of the interactive renderer (:mod:`relight_app.render.renderer` mirrors it in GLSL).

One frame of a view (:data:`relight_app.render.views.VIEWS`) from full-size per-pixel maps
(:class:`solver.relighting.RenderMaps`). The relit face is computed by the relight formulas of
:mod:`solver.relighting` -- the same functions :func:`solver.relight` applies to the face's pixels:

* ``mode="ratio"`` -- the SHBMM ratio image of Eq. 16 with the fitted per-pixel SH basis ``b``
  (9 values a pixel): ``I (max(b . l_t, 0) + eps) / (max(b . l_s, 0) + eps)``; with ``detail=False``
  the SHBMM rendering ``b . l_t`` (Eq. 10);
* ``mode="eq22"`` -- Eq. 22 of Sec. 7.1, ``rho * sum_i h_i(n) l'_i``, optionally times the Gaussian
  ratio image ``I / G(I)`` (``detail=True``) that puts the photo's fine texture back.

Lighting: the target ``l_t`` (9,), (9, 1) or (9, 3) is turned into per-channel coefficients by
:func:`solver.relighting.target_lighting` as in :func:`solver.relight`: one column lights every channel
alike, three columns on a gray photo use their luminance; the ratio mode then multiplies by the face's
``chroma``. Eq. 22 does not, because the albedo of :func:`solver.decompose` already carries the face's
colour (``albedo = rho * chroma``).

Compositing: ``original + m (face - original)`` clipped to [0, 1], with ``m`` the *effective* mask: the
feathered mask where the normal is finite and non-zero, 0 elsewhere (:func:`solver.relighting.sanitize`).
Where ``m`` is 0 the output is the photo exactly (never black or NaN). Non-finite inputs are replaced by
0 first.

All images are H x W x 3 float32 here: a gray photo is replicated into three equal channels (its
lighting too), so the output of :func:`render` is always H x W x 3.
"""

from __future__ import annotations

import numpy as np

from solver.relighting import MODES, RenderMaps, composite, relight_maps, sanitize, target_lighting

from .views import VIEWS, display, sample_index, split_column

__all__ = ["render", "check_options"]


def check_options(mode: str, view: str) -> None:
    """ValueError unless ``mode`` is one of :data:`solver.relighting.MODES` and ``view`` one of :data:`VIEWS`."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")


def render(maps: RenderMaps, lighting, *, mode: str = "ratio", detail: bool = True, view: str = "relit",
           split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, size=None,
           detail_ratio=None) -> np.ndarray:
    """One frame, H x W x 3 float32 (or ``size = (width, height)``, nearest-sampled).

    ``view``: ``relit`` (the composited relighting), ``original`` (the photo), ``split`` (columns left of
    :func:`~relight_app.render.views.split_column` the photo, the rest relit), ``albedo``, ``normals``
    (``n / 2 + 1/2``) and ``shading`` (``b . l_t`` in the ratio mode, ``E(n; l_t)`` in eq22), composited
    into the photo through the mask like the relit face, and ``mask`` (the effective mask, gray).
    ``exposure``/``gamma``: :func:`~relight_app.render.views.display`, for every view. ``detail_ratio``:
    a precomputed :func:`solver.relighting.gaussian_detail` of the photo (for timing).
    """
    check_options(mode, view)
    mp = sanitize(maps)
    I, m = mp.image, mp.mask
    L = target_lighting(mp, lighting, mode)
    if view == "original":
        out = I
    elif view == "mask":
        out = np.repeat(m[..., None], 3, axis=2)
    elif view == "albedo":
        out = composite(I, np.clip(mp.albedo, 0.0, 1.0), m)      # Decomposition.albedo: in [0, 1]
    elif view == "normals":
        out = composite(I, mp.normals * 0.5 + 0.5, m)
    else:
        face = relight_maps(mp, L, mode=mode, detail=detail, shading=(view == "shading"),
                            detail_ratio=detail_ratio)
        out = composite(I, face, m)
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
