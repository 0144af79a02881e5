"""Writing results the way ``relight run`` does: one implementation for the command line and the app.

* :func:`render_relit` -- the relit photo at full resolution, in the input's layout;
* :func:`render_delit` -- the delit photo, the same way;
* :func:`write_output` -- the input's format, bit depth and metadata (:func:`solver.io.write_like`),
  atomically, never over a protected input;
* :func:`make_rasterizer` -- the rasterizer a ``--renderer`` choice gives :func:`solver.decompose`.

Errors are :class:`solver.errors.RelightError` / :class:`solver.errors.ImageError` with one-line
messages; the command line turns them into its exit codes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from solver.errors import RelightError, one_line

__all__ = ["ALPHA_SUFFIXES", "RENDERERS", "render_relit", "render_delit", "write_output", "make_rasterizer"]

#: Output suffixes that can store an alpha channel.
ALPHA_SUFFIXES = (".png", ".tif", ".tiff", ".webp")
RENDERERS = ("auto", "gl", "numpy")


def render_relit(d, lighting, *, renderer: str = "auto", detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The relit photo of a :class:`solver.decompose.Decomposition` under ``lighting``.

    Rendered by :func:`relight_app.render.renderer.render_image` (``renderer``: ``"gl"``, ``"numpy"``,
    or ``"auto"``: GL when it can) in the decomposition's relight mode: for ``mrf`` by default the hybrid of
    the shading ratio and Eq. 22 with the Gaussian ratio detail; for ``shbmm`` Eq. 16 (the SHBMM rendering
    ``b . l``, Eq. 10, without ``detail``) -- :func:`solver.relight` within 1/255. Returned in
    the input's layout: gray stays gray, the alpha channel is re-attached. ``mode``: the relight mode of
    :func:`solver.relight` (None: the method's own). Raises RelightError (e.g.
    ``renderer="gl"`` without a GL context), :class:`solver.working.OutOfMemory` (a one-line RelightError)
    when memory runs out.

    A decomposition of a large photo's working copy (``d.working``, :mod:`solver.working`) is rendered at the
    working copy's size and carried to the full photo band by band (:func:`solver.working.full_resolution`):
    the result is then the photo's own samples (uint8 / uint16, same shape), relit, ready for
    :func:`write_output`.
    """
    from relight_app.render.renderer import render_image
    from solver.decompose import with_alpha
    from solver.relighting import maps_from_decomposition
    from solver.working import full_resolution, out_of_memory

    try:
        maps = maps_from_decomposition(d, mode)
        rgb = render_image(maps, lighting, renderer=renderer, mode=maps.mode, detail=detail)
        del maps
        out = rgb[..., 0] if d.channels == 1 else rgb
        out = np.ascontiguousarray(out, dtype=np.float32).reshape(d.image.shape)
        if d.working is not None:
            return full_resolution(d, out)
        return with_alpha(out, d.alpha)
    except MemoryError as exc:
        raise out_of_memory(exc, "to relight this photo") from None


def render_delit(d) -> np.ndarray:
    """The delit photo of a decomposition (:func:`solver.delight`), carried to the full photo for a working
    copy as :func:`render_relit` does (the full photo's detail then stays above the working copy's
    resolution). Raises :class:`solver.working.OutOfMemory` when memory runs out."""
    from solver.decompose import delight
    from solver.working import full_resolution, out_of_memory

    try:
        out = delight(d)
        return out if d.working is None else full_resolution(d, out)
    except MemoryError as exc:
        raise out_of_memory(exc, "to delight this photo") from None


def write_output(path, image, info, *, quality: int = 95, overwrite: bool = False, protect=()) -> list[str]:
    """Write ``image`` like the input described by ``info`` (an :class:`solver.io.ImageInfo`).

    Returns notes for the user (e.g. an alpha channel the output format cannot store was dropped).
    Raises :class:`solver.errors.ImageError` (one line) when it cannot be written, the file exists
    without ``overwrite``, or ``path`` is one of ``protect``.
    """
    from solver.io import write_like

    path = Path(path)
    notes = []
    if image.ndim == 3 and image.shape[2] == 4 and path.suffix.lower() not in ALPHA_SUFFIXES:
        image = image[..., :3]
        notes.append(f"warning: {path.suffix} cannot store the alpha channel of {info.path.name}; "
                     f"dropped it in {path}")
    write_like(path, image, info, quality=quality, overwrite=overwrite, protect=list(protect))
    return notes


def make_rasterizer(renderer: str = "auto"):
    """The rasterizer :func:`solver.decompose` should use for a renderer choice (None: numpy).

    ``"auto"`` gives the GL rasterizer when an OpenGL context can be made, else None; ``"gl"`` raises
    RelightError when it cannot.
    """
    if renderer not in RENDERERS:
        raise RelightError(f"unknown renderer {renderer!r}; available: {', '.join(RENDERERS)}")
    if renderer == "numpy":
        return None
    from relight_app.render.gl import gl_available

    if renderer == "auto" and not gl_available():
        return None
    from relight_app.render.raster_gl import GLRasterizer

    try:
        return GLRasterizer()
    except Exception as exc:        # no EGL/Mesa here
        if renderer == "gl":
            raise RelightError(f"no OpenGL context ({one_line(exc)})") from None
        return None
