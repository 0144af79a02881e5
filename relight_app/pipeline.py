"""The one pipeline from a photo to its relit result: decompose -> scope -> relight, each a named stage.

The command line (``relight run / delight / estimate``, a folder's batch through it) and the app's background
worker (:mod:`relight_app.widgets.workers`) solve and render through these functions only:

* :func:`solve` -- :func:`solver.decompose` with the rasterizer a ``--renderer`` choice gives
  (:func:`make_rasterizer`), the person's ``scope`` as its last stage, on the photo or on a working copy;
* :func:`rescope` -- a decomposition set to another scope or brush strokes, without a new solve;
* :func:`render_relit` -- the relit photo at full resolution in the input's layout, by the GL renderer or the
  numpy relight (:func:`solver.relight`) of the mode's maps (:func:`solver.relight.prepare`);
* :func:`render_delit` -- the delit photo the same way.

Errors are :class:`solver.errors.RelightError` / :class:`solver.errors.ImageError` with one-line messages.
"""

from __future__ import annotations

import numpy as np

from relight_app.render.gl import gl_available
from relight_app.render.raster_gl import GLRasterizer
from relight_app.render.renderer import RENDERERS, render_image
from solver.decompose import decompose, delight
from solver.errors import RelightError, one_line
from solver.person import with_scope
from solver.relight import prepare, with_alpha
from solver.working import DIRECT_PIXELS, WORK_PIXELS, full_resolution, out_of_memory

__all__ = ["RENDERERS", "RendererError", "make_rasterizer", "solve", "rescope", "render_relit", "render_delit"]



class RendererError(RelightError):
    """The renderer asked for cannot be had (``renderer="gl"`` without an OpenGL context)."""


def make_rasterizer(renderer: str = "auto"):
    """The rasterizer :func:`solver.decompose` should use for a renderer choice (None: numpy).

    ``"auto"`` gives the GL rasterizer when an OpenGL context can be made, else None; ``"gl"`` raises
    :class:`RendererError` when it cannot.
    """
    if renderer not in RENDERERS:
        raise RelightError(f"unknown renderer {renderer!r}; available: {', '.join(RENDERERS)}")
    if renderer == "numpy" or (renderer == "auto" and not gl_available()):
        return None
    try:
        return GLRasterizer()
    except Exception as exc:        # no EGL/Mesa here
        if renderer == "gl":
            raise RendererError(f"no OpenGL context ({one_line(exc)})") from None
        return None


def solve(image, *, renderer: str = "auto", scope: str = "face", strokes=(), working=None, crop: bool | None = None,
          direct_pixels: int | None = DIRECT_PIXELS, work_pixels: int = WORK_PIXELS, **options):
    """The :class:`solver.decomposition.Decomposition` of ``image`` (a path or an array), scoped.

    Parameters
    ----------
    image : path or array
    renderer : ``"auto"``, ``"gl"`` or ``"numpy"``: which rasterizer the solve uses (:func:`make_rasterizer`;
        released afterwards)
    scope, strokes : the ``scope`` stage of :func:`solver.decompose` (``"person"``: the whole person, with the
        matte's brush ``strokes``)
    working : a :class:`solver.working.WorkingCopy` that ``image`` is (the app's view of a large photo): the
        photo's samples are then solved on that same working copy (the whole photo scaled down), landmarks
        given in its pixels, so the decomposition is in ``image``'s pixels and ``d.working`` carries exports
        to the full photo
    crop : for a large photo's working copy, the face's crop (True) or the whole photo scaled down (False);
        None: the whole photo for the person scope (the person's edge would show at the crop), else the crop
    direct_pixels, work_pixels : a photo of more than ``direct_pixels`` pixels (None: never) is solved on a
        working copy of at most ``work_pixels`` (:mod:`solver.working`; with ``working``, the size it was made
        with)
    options : the other keywords of :func:`solver.decompose` (``landmarks``, ``method``, ``model``,
        ``progress``, ``face`` ...)

    Raises what :func:`solver.decompose` raises.
    """
    if crop is None:
        crop = scope != "person"
    rasterizer = make_rasterizer(renderer)
    try:
        if working is None:
            return decompose(image, rasterizer=rasterizer, scope=scope, strokes=strokes, crop=crop,
                             direct_pixels=direct_pixels, work_pixels=work_pixels, **options)
        landmarks = options.pop("landmarks")
        d = decompose(working.photo, landmarks=working.to_full(landmarks), rasterizer=rasterizer, scope=scope,
                      strokes=strokes, direct_pixels=DIRECT_PIXELS, work_pixels=work_pixels, crop=False, **options)
        if d.working is None or tuple(d.working.size) != tuple(working.size) or d.working.box != working.box:
            raise RuntimeError(f"the solve's working copy {None if d.working is None else d.working.size} "
                               f"is not the view's {working.size}")
        return d
    finally:
        if rasterizer is not None:
            rasterizer.release()


def rescope(decomposition, scope: str, strokes=(), *, model=None):
    """``decomposition`` set to ``scope`` with the matte's brush ``strokes`` (:func:`solver.person.with_scope`;
    its matte is kept, so a stroke costs the person's geometry, not a solve)."""
    return with_scope(decomposition, scope, model=model, strokes=list(strokes))


def render_relit(d, lighting, *, renderer: str = "auto", detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The relit photo of a decomposition under ``lighting``, in relight ``mode`` (None: its method's default).

    The mode's maps (:func:`solver.relight.prepare`) drawn by :func:`relight_app.render.renderer.render_image`:
    ``renderer`` ``"numpy"`` (the mode's own ``apply``: the pixels of :func:`solver.relight`), ``"gl"`` (the GL
    renderer, within 1/255 of them) or ``"auto"`` (GL when it can).
    Returned in the input's layout: gray stays gray, the alpha channel is re-attached. Raises RelightError
    (e.g. ``renderer="gl"`` without a GL context, a mode the method cannot relight in) and
    :class:`solver.working.OutOfMemory` (a one-line RelightError) when memory runs out.

    A decomposition of a large photo's working copy (``d.working``, :mod:`solver.working`) is rendered at the
    working copy's size and carried to the full photo band by band (:func:`solver.working.full_resolution`):
    the result is then the photo's own samples (uint8 / uint16, same shape), relit, ready for
    :func:`relight_app.export.write_output`.
    """
    try:
        maps = prepare(d, mode)
        rgb = render_image(maps, lighting, renderer=renderer, detail=detail)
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
    try:
        out = delight(d)
        return out if d.working is None else full_resolution(d, out)
    except MemoryError as exc:
        raise out_of_memory(exc, "to delight this photo") from None
