"""relight's rendering layer: moderngl programs over the GLSL sources in ``shaders/``.

Usable offscreen (an EGL standalone context, :func:`standalone_context`) and inside Qt (pass the
moderngl context made from Qt's current GL context). Depends on :mod:`solver` for the data types and
the numpy reference implementations it must agree with; :mod:`solver` never imports this package.
"""

from .gl import gl_available, load_shader, standalone_context
from .raster_gl import GLRasterizer

__all__ = ["GLRasterizer", "gl_available", "load_shader", "standalone_context"]
