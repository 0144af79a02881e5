"""Qt widget showing the relit photo, drawn by :class:`relight_app.render.renderer.Renderer`.

:class:`RelightView` is a ``QOpenGLWidget``: in ``initializeGL`` it wraps Qt's current GL context with
``moderngl.create_context()`` and makes a :class:`Renderer` on it; ``paintGL`` draws one frame with
:meth:`Renderer.render_to` into the widget's own framebuffer (``defaultFramebufferObject()``, not
framebuffer 0) over the whole widget, in device pixels. The view holds the state of what to show
(maps, lighting, render options) and does no numerical work itself.

Notes: QOpenGLWidget needs a real windowing platform (xcb, wayland, ...; not ``offscreen``). The widget
asks for an OpenGL 3.3 core context (the renderer's shaders are GLSL 330); set the format before the
widget is first shown.
"""

from __future__ import annotations

import moderngl
from PySide6.QtCore import Signal
from PySide6.QtGui import QSurfaceFormat
from PySide6.QtOpenGLWidgets import QOpenGLWidget

from solver.errors import one_line

from .renderer import Renderer

#: Render options :meth:`RelightView.set_view` accepts (keyword arguments of ``Renderer.render_to``).
VIEW_OPTIONS = ("mode", "detail", "view", "split", "exposure", "gamma")


def surface_format() -> QSurfaceFormat:
    """The OpenGL 3.3 core format the view asks for."""
    fmt = QSurfaceFormat()
    fmt.setRenderableType(QSurfaceFormat.OpenGL)
    fmt.setVersion(3, 3)
    fmt.setProfile(QSurfaceFormat.CoreProfile)
    fmt.setDepthBufferSize(0)
    fmt.setStencilBufferSize(0)
    return fmt


class RelightView(QOpenGLWidget):
    """An OpenGL view of the relit photo.

    ``set_maps(maps)`` gives the :class:`solver.relight.RenderMaps` to show (uploaded at once when
    the GL context exists, otherwise in ``initializeGL``); ``set_lighting(L)`` the target SH lighting
    ((9,), (9, 1) or (9, 3)); ``set_view(**options)`` the render options (``mode``, ``detail``, ``view``,
    ``split``, ``exposure``, ``gamma``). Each schedules a repaint. After every frame drawn,
    ``frameRendered`` is emitted.

    ``renderer`` is the :class:`Renderer` (None before ``initializeGL``); ``frames`` counts frames drawn;
    ``gl_error`` holds the message of the last failure of ``initializeGL``/``paintGL`` (None if none),
    which then draw nothing rather than raising inside Qt's paint event.
    """

    frameRendered = Signal()

    def __init__(self, parent=None, *, maps=None, lighting=None, **options):
        super().__init__(parent)
        self.setFormat(surface_format())
        self.ctx = None
        self.renderer = None
        self.frames = 0
        self.gl_error: str | None = None
        self._maps = None
        self._uploaded = None
        self._lighting = None
        self._options: dict = {}
        if options:
            self.set_view(**options)
        if lighting is not None:
            self.set_lighting(lighting)
        if maps is not None:
            self.set_maps(maps)

    # ------------------------------------------------------------------ state
    @property
    def maps(self):
        return self._maps

    @property
    def lighting(self):
        return self._lighting

    @property
    def options(self) -> dict:
        return dict(self._options)

    def set_maps(self, maps) -> None:
        """Show ``maps``: upload now when the GL context exists, else when it is made."""
        self._maps = maps
        if self.renderer is not None:
            self._upload()
        self.update()

    def set_lighting(self, lighting) -> None:
        """Relight with ``lighting`` (SH coefficients); repaints."""
        self._lighting = lighting
        self.update()

    def set_view(self, **options) -> None:
        """Set render options (``mode``, ``detail``, ``view``, ``split``, ``exposure``, ``gamma``); repaints."""
        bad = sorted(set(options) - set(VIEW_OPTIONS))
        if bad:
            raise TypeError(f"unknown view option(s) {', '.join(bad)}; expected some of {', '.join(VIEW_OPTIONS)}")
        self._options.update(options)
        self.update()

    # ------------------------------------------------------------------ GL
    def _upload(self) -> None:
        self.makeCurrent()
        try:
            self.renderer.upload(self._maps)
            self._uploaded = self._maps
        finally:
            self.doneCurrent()

    def initializeGL(self) -> None:
        try:
            self.ctx = moderngl.create_context()
            self.renderer = Renderer(self.ctx)
            if self._maps is not None:
                self.renderer.upload(self._maps)     # the context is current in initializeGL
                self._uploaded = self._maps
            self.gl_error = None
        except Exception as exc:  # noqa: BLE001 - moderngl raises plain Exceptions; keep Qt's loop alive
            self.gl_error = f"OpenGL initialisation failed: {one_line(exc)}"
            self.renderer = None

    def device_size(self) -> tuple[int, int]:
        """The widget's size in device pixels (the framebuffer's size)."""
        r = self.devicePixelRatioF()
        return max(1, round(self.width() * r)), max(1, round(self.height() * r))

    def paintGL(self) -> None:
        if self.renderer is None or self.ctx is None:
            return
        fbo = self.ctx.detect_framebuffer(self.defaultFramebufferObject())
        if self._maps is None or self._lighting is None:
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 1.0)        # nothing to show yet
            return
        try:
            if self._uploaded is not self._maps:
                self.renderer.upload(self._maps)
                self._uploaded = self._maps
            w, h = self.device_size()
            self.renderer.render_to(fbo, self._lighting, viewport=(0, 0, w, h), **self._options)
            self.gl_error = None
        except Exception as exc:  # noqa: BLE001 - an exception must not escape Qt's paint event
            self.gl_error = f"rendering failed: {one_line(exc)}"
            return
        self.frames += 1
        self.frameRendered.emit()

    def release(self) -> None:
        """Free the renderer's GL objects (call before the widget is destroyed)."""
        if self.renderer is not None:
            self.makeCurrent()
            try:
                self.renderer.release()
            finally:
                self.doneCurrent()
            self.renderer = None
