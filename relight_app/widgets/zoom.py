"""The zoomable holder of the GL view (:class:`ZoomArea`)."""

from __future__ import annotations

from PySide6.QtCore import QEvent, Qt
from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QFrame, QScrollArea, QWidget

from relight_app.widgets.landmark_editor import ZOOM_STEP

__all__ = ["ZoomArea", "MAX_GL_VIEW", "MIN_ZOOM"]

#: The GL view's zoom stops where its framebuffer would pass this many device pixels a side; the
#: smallest zoom is this fraction of the photo's size (or the fitted size, if smaller).
MAX_GL_VIEW, MIN_ZOOM = 8192, 0.05


class ZoomArea(QScrollArea):
    """Holds the GL view at the photo's aspect ratio: fitted to the area (centred) until zoomed; the wheel
    or :meth:`zoom` scales it (scroll bars appear), dragging it pans. The framebuffer grows with the zoom,
    so the zoom stops where the view would pass :data:`MAX_GL_VIEW` device pixels."""

    def __init__(self, child: QWidget, parent=None):
        super().__init__(parent)
        self.child = child
        self.setWidgetResizable(False)
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.setFrameShape(QFrame.Shape.NoFrame)
        pal = self.palette()
        pal.setColor(QPalette.ColorRole.Window, QColor(48, 48, 48))
        self.setPalette(pal)
        self.setBackgroundRole(QPalette.ColorRole.Window)
        self.setWidget(child)
        self._aspect = (4, 3)
        self._scale: float | None = None      # view pixels per photo pixel; None: fitted
        self._drag = None
        child.installEventFilter(self)

    def set_aspect(self, width: int, height: int) -> None:
        """The photo's size; back to fitted."""
        self._aspect = (max(1, int(width)), max(1, int(height)))
        self._scale = None
        self._place()

    def fit_size(self) -> tuple[int, int]:
        vp = self.maximumViewportSize()
        W, H = max(1, vp.width()), max(1, vp.height())
        aw, ah = self._aspect
        s = min(W / aw, H / ah)
        return max(1, int(aw * s)), max(1, int(ah * s))

    def current_scale(self) -> float:
        return self.child.width() / self._aspect[0]

    def _place(self) -> None:
        if self._scale is None:
            w, h = self.fit_size()
        else:
            w, h = round(self._aspect[0] * self._scale), round(self._aspect[1] * self._scale)
        self.child.resize(max(1, w), max(1, h))

    def zoom(self, factor: float) -> None:
        """Scale the view by ``factor`` about the centre of what is shown."""
        if factor <= 0:
            return
        old = self.current_scale()
        ratio = self.child.devicePixelRatioF()
        top = MAX_GL_VIEW / (max(self._aspect) * ratio)
        fit = self.fit_size()[0] / self._aspect[0]
        new = min(max(old * factor, min(fit, MIN_ZOOM)), top)
        hs, vs = self.horizontalScrollBar(), self.verticalScrollBar()
        cx = (hs.value() + self.viewport().width() / 2) / max(1, self.child.width())
        cy = (vs.value() + self.viewport().height() / 2) / max(1, self.child.height())
        self._scale = new
        self._place()
        hs.setValue(round(cx * self.child.width() - self.viewport().width() / 2))
        vs.setValue(round(cy * self.child.height() - self.viewport().height() / 2))

    def fit(self) -> None:
        self._scale = None
        self._place()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if self._scale is None:
            self._place()

    def eventFilter(self, obj, event) -> bool:
        if obj is self.child:
            t = event.type()
            if t == QEvent.Type.Wheel and event.angleDelta().y():
                self.zoom(ZOOM_STEP ** (event.angleDelta().y() / 120.0))
                return True
            if t == QEvent.Type.MouseButtonPress and event.button() == Qt.MouseButton.LeftButton:
                self._drag = event.globalPosition()
                self.child.setCursor(Qt.CursorShape.ClosedHandCursor)
                return True
            if t == QEvent.Type.MouseMove and self._drag is not None:
                d = event.globalPosition() - self._drag
                self._drag = event.globalPosition()
                self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - round(d.x()))
                self.verticalScrollBar().setValue(self.verticalScrollBar().value() - round(d.y()))
                return True
            if t == QEvent.Type.MouseButtonRelease and self._drag is not None:
                self._drag = None
                self.child.unsetCursor()
                return True
        return super().eventFilter(obj, event)
