"""OpenGL plumbing shared by the renderer: shader sources and an offscreen (EGL) context."""

from __future__ import annotations

import threading
from importlib.resources import files

from solver.errors import RelightError, one_line

_local = threading.local()
_available: bool | None = None
_available_lock = threading.Lock()


def load_shader(name: str) -> str:
    """The GLSL source ``shaders/<name>`` (installed as the ``relight_app.shaders`` package data)."""
    try:
        return files("relight_app.shaders").joinpath(name).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RelightError(f"shader not found: {name} (looked in the relight_app.shaders package)") from None


def standalone_context():
    """This thread's offscreen OpenGL 3.3+ context (EGL, no display needed), made on first use.

    A GL context is current in one thread at a time, so each thread gets its own. The context lives
    on the EGL display of the first device, which other EGL users in the process share: one that calls
    ``eglTerminate`` on it (pyrender's ``OffscreenRenderer.delete()`` does) kills this context too.
    Raises :class:`~solver.errors.RelightError` when none can be made (no EGL/Mesa driver, ...).
    """
    ctx = getattr(_local, "ctx", None)
    if ctx is not None:
        return ctx
    try:
        import moderngl
    except ImportError as exc:
        raise RelightError(f"OpenGL rendering needs the moderngl package ({exc})") from None
    try:
        ctx = moderngl.create_standalone_context(require=330, backend="egl")
    except Exception as exc:  # moderngl/glcontext raise plain Exceptions with multi-line text
        detail = one_line(exc)
        raise RelightError(
            f"no offscreen OpenGL 3.3 context could be made with EGL ({detail}); "
            "install an EGL driver such as Mesa's (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)"
        ) from None
    _local.ctx = ctx
    return ctx


def gl_available() -> bool:
    """Whether an offscreen GL context can be made here (tried once per process, then cached)."""
    global _available
    with _available_lock:
        if _available is None:
            try:
                standalone_context()
                _available = True
            except RelightError:
                _available = False
        return _available
