"""The photo view of the desktop app: a ``QGraphicsView`` with the 68 landmarks as draggable dots.

Scene coordinates are the package's pixel coordinates: the pixmap is offset by half a pixel so that
pixel (col, row)'s centre is at scene point (col, row), and a landmark (x, y) is drawn at (x, y).
The landmarks being solved (the picked face's, or the placed template) are movable; when a drag ends
the view emits ``landmarkMoved(index, x, y)`` (image pixels) once. The other detected faces' landmarks
are drawn in another colour; clicking one emits ``faceClicked(face)``. The view holds no state of its
own beyond what it draws: the window applies the edit to :class:`relight_app.state.viewer.ViewerState`,
whose ``landmarks`` event makes the frame view redraw.

The matte brush (:meth:`ImageView.set_brush`): while a brush mode is on (``"add"`` or ``"remove"``), the
left button paints a stroke (drawn as it goes) instead of panning and the landmarks are hidden; when the
button is released the view emits ``strokePainted(mode, radius, points)`` (image pixels) once. The
person's matte is shown over the photo (:meth:`ImageView.set_matte`: the background tinted) while brushing.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QImage, QPainter, QPainterPath, QPen, QPixmap
from PySide6.QtWidgets import (
    QGraphicsEllipseItem,
    QGraphicsItem,
    QGraphicsPathItem,
    QGraphicsPixmapItem,
    QGraphicsRectItem,
    QGraphicsScene,
    QGraphicsView,
)

from solver.io import from_float_image

__all__ = ["ImageView", "LandmarkItem", "to_qimage", "dropped_path", "accept_file_drag", "take_dropped_file",
           "LANDMARK_ROLE", "FACE_ROLE", "INDEX_ROLE", "DOT_RADIUS", "ZOOM_STEP", "MIN_SCALE", "MAX_SCALE"]

#: ``QGraphicsItem.data`` keys on landmark dots: LANDMARK_ROLE -> True, FACE_ROLE -> face index
#: (0 = the largest face; -1 = placed by hand), INDEX_ROLE -> landmark index 0..67.
LANDMARK_ROLE, FACE_ROLE, INDEX_ROLE = 0, 1, 2

#: Dot radius in screen pixels (dots keep their size when zooming).
DOT_RADIUS = 3.5
PRIMARY_COLOUR = QColor(40, 255, 80)      # the landmarks being solved
OTHER_COLOUR = QColor(255, 170, 0)        # landmarks of the other faces (click to pick)

ZOOM_STEP = 1.25
MIN_SCALE, MAX_SCALE = 1e-3, 64.0


def to_qimage(image: np.ndarray) -> tuple[QImage, np.ndarray]:
    """A QImage of a float [0, 1] image (H x W gray, H x W x 3 RGB, H x W x 4 RGBA) and the uint8 buffer
    it points into. The QImage does not copy: keep the buffer alive as long as the QImage is used."""
    buf = np.ascontiguousarray(from_float_image(image, 8))
    h, w = buf.shape[:2]
    if buf.ndim == 2:
        fmt = QImage.Format.Format_Grayscale8
    elif buf.shape[2] == 3:
        fmt = QImage.Format.Format_RGB888
    else:
        fmt = QImage.Format.Format_RGBA8888
    qimg = QImage(buf.data, w, h, int(buf.strides[0]), fmt)
    return qimg, buf


def dropped_path(mime) -> str | None:
    """The first local file of a drag's mime data, or None."""
    if mime is None or not mime.hasUrls():
        return None
    for url in mime.urls():
        if url.isLocalFile() and url.toLocalFile():
            return url.toLocalFile()
    return None


def accept_file_drag(event) -> None:
    """Accept a drag (enter/move event) that carries a local file, ignore any other."""
    if dropped_path(event.mimeData()):
        event.acceptProposedAction()
    else:
        event.ignore()


def take_dropped_file(event) -> str | None:
    """The local file a drop event carries (the drop accepted), or None (ignored)."""
    path = dropped_path(event.mimeData())
    if path:
        event.acceptProposedAction()
    else:
        event.ignore()
    return path


class LandmarkItem(QGraphicsEllipseItem):
    """One landmark dot. Movable ones report the end of a drag to the view (``on_release``)."""

    def __init__(self, view: "ImageView", face: int, index: int, x: float, y: float, movable: bool):
        r = DOT_RADIUS
        super().__init__(QRectF(-r, -r, 2 * r, 2 * r))
        self._view = view
        self._press_pos: QPointF | None = None
        self.setData(LANDMARK_ROLE, True)
        self.setData(FACE_ROLE, face)
        self.setData(INDEX_ROLE, index)
        self.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations, True)
        self.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIsMovable, movable)
        self.setFlag(QGraphicsItem.GraphicsItemFlag.ItemSendsGeometryChanges, movable)
        self.setPos(float(x), float(y))
        self.setCursor(Qt.CursorShape.SizeAllCursor if movable else Qt.CursorShape.PointingHandCursor)
        self._update_tip()

    @property
    def movable(self) -> bool:
        return bool(self.flags() & QGraphicsItem.GraphicsItemFlag.ItemIsMovable)

    def _update_tip(self) -> None:
        p = self.pos()
        face = self.data(FACE_ROLE)
        who = "placed" if face < 0 else f"face {face + 1}"
        hint = "drag to move" if self.movable else "click to solve this face"
        self.setToolTip(f"{who}, landmark {self.data(INDEX_ROLE)}: ({p.x():.1f}, {p.y():.1f}) \u2014 {hint}")

    def itemChange(self, change, value):
        if (change == QGraphicsItem.GraphicsItemChange.ItemPositionChange and self._press_pos is not None
                and self._view.bounds is not None):
            b = self._view.bounds                     # a dragged point stays on the photo
            value = QPointF(min(max(value.x(), b.left()), b.right()), min(max(value.y(), b.top()), b.bottom()))
            return value
        if change == QGraphicsItem.GraphicsItemChange.ItemPositionHasChanged:
            self._update_tip()
        return super().itemChange(change, value)

    def mousePressEvent(self, event) -> None:
        self._press_pos = QPointF(self.pos())
        if not self.movable and event.button() == Qt.MouseButton.LeftButton:
            self._view.faceClicked.emit(int(self.data(FACE_ROLE)))
            event.accept()
            return
        super().mousePressEvent(event)

    def mouseReleaseEvent(self, event) -> None:
        super().mouseReleaseEvent(event)
        start, self._press_pos = self._press_pos, None
        if self.movable and start is not None and self.pos() != start:
            self._view.landmarkMoved.emit(int(self.data(INDEX_ROLE)), float(self.pos().x()), float(self.pos().y()))


class ImageView(QGraphicsView):
    """A photo with landmark dots. Wheel zooms (about the cursor), dragging the background pans,
    dragging a dot moves that landmark. Until the user zooms, the view keeps the photo fitted."""

    fileDropped = Signal(str)
    landmarkMoved = Signal(int, float, float)     # landmark index, x, y (image pixels), at the end of a drag
    faceClicked = Signal(int)                     # a dot of another detected face was clicked
    strokePainted = Signal(str, float, list)      # brush mode, radius, [[x, y], ...] (image pixels)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setScene(QGraphicsScene(self))
        self.setDragMode(QGraphicsView.DragMode.ScrollHandDrag)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        self.setResizeAnchor(QGraphicsView.ViewportAnchor.AnchorViewCenter)
        self.setRenderHints(QPainter.RenderHint.Antialiasing | QPainter.RenderHint.SmoothPixmapTransform)
        self.setBackgroundBrush(QBrush(QColor(48, 48, 48)))
        self.setAcceptDrops(True)
        self.pixmap_item: QGraphicsPixmapItem | None = None
        self.landmark_items: list[LandmarkItem] = []
        self.box_items: list[QGraphicsRectItem] = []
        self.bounds: QRectF | None = None          # where landmarks may be dragged (the photo)
        self._qimage: QImage | None = None
        self._buffer: np.ndarray | None = None
        self._auto_fit = True
        self.brush_mode: str | None = None          # None, "add" or "remove" (set_brush)
        self.brush_radius = 12.0                    # image pixels
        self._stroke: list | None = None            # the points of the stroke being painted
        self._stroke_item: QGraphicsPathItem | None = None
        self.matte_item: QGraphicsPixmapItem | None = None
        self._matte_buffer: np.ndarray | None = None

    # content -------------------------------------------------------------------------------------------------

    def set_image(self, image: np.ndarray | None) -> None:
        """Show ``image`` (float [0, 1]) without landmarks and fit it to the window."""
        self.clear_faces()
        self.set_matte(None)
        self._cancel_stroke()
        if self.pixmap_item is not None:
            self.scene().removeItem(self.pixmap_item)
            self.pixmap_item = None
        self._qimage = self._buffer = None
        if image is None:
            self.scene().setSceneRect(QRectF())
            self.bounds = None
            return
        self._qimage, self._buffer = to_qimage(image)
        item = QGraphicsPixmapItem(QPixmap.fromImage(self._qimage))
        item.setOffset(-0.5, -0.5)
        item.setTransformationMode(Qt.TransformationMode.SmoothTransformation)
        item.setZValue(0)
        self.scene().addItem(item)
        self.pixmap_item = item
        h, w = image.shape[:2]
        self.scene().setSceneRect(QRectF(-0.5, -0.5, w, h))
        self.bounds = QRectF(-0.5, -0.5, w, h)
        self.fit()

    # the matte brush ---------------------------------------------------------------------------------------

    def set_brush(self, mode: str | None, radius: float | None = None) -> None:
        """Paint strokes on the matte (``mode`` ``"add"`` / ``"remove"``) or pan again (None)."""
        if mode not in (None, "add", "remove"):
            raise ValueError(f"brush mode must be add, remove or None, got {mode!r}")
        self.brush_mode = mode
        if radius is not None:
            self.brush_radius = max(0.5, float(radius))
        self._cancel_stroke()
        self.setDragMode(QGraphicsView.DragMode.NoDrag if mode else QGraphicsView.DragMode.ScrollHandDrag)
        self.viewport().setCursor(Qt.CursorShape.CrossCursor if mode else Qt.CursorShape.OpenHandCursor)
        if self.matte_item is not None:
            self.matte_item.setVisible(mode is not None)

    def set_matte(self, alpha: np.ndarray | None) -> None:
        """Show the person's matte (H x W in [0, 1], the photo's size) over the photo while brushing: the
        background (alpha 0) tinted red, the person clear. None removes it."""
        if self.matte_item is not None:
            self.scene().removeItem(self.matte_item)
            self.matte_item = self._matte_buffer = None
        if alpha is None or self.pixmap_item is None:
            return
        a = np.clip(np.asarray(alpha, dtype=np.float32), 0.0, 1.0)
        rgba = np.zeros(a.shape + (4,), np.uint8)
        rgba[..., 0] = 255
        rgba[..., 3] = np.rint(150.0 * (1.0 - a)).astype(np.uint8)
        self._matte_buffer = np.ascontiguousarray(rgba)
        h, w = a.shape
        img = QImage(self._matte_buffer.data, w, h, 4 * w, QImage.Format.Format_RGBA8888)
        item = QGraphicsPixmapItem(QPixmap.fromImage(img))
        item.setOffset(-0.5, -0.5)
        item.setZValue(1)
        item.setVisible(self.brush_mode is not None)
        self.scene().addItem(item)
        self.matte_item = item

    def _cancel_stroke(self) -> None:
        self._stroke = None
        if self._stroke_item is not None:
            self.scene().removeItem(self._stroke_item)
            self._stroke_item = None

    def _stroke_point(self, event) -> list[float]:
        p = self.mapToScene(event.position().toPoint())
        return [float(p.x()), float(p.y())]

    def _draw_stroke(self) -> None:
        path = QPainterPath(QPointF(*self._stroke[0]))
        for x, y in self._stroke[1:]:
            path.lineTo(x, y)
        if len(self._stroke) == 1:
            path.lineTo(self._stroke[0][0] + 0.01, self._stroke[0][1])
        if self._stroke_item is None:
            colour = QColor(40, 255, 80, 120) if self.brush_mode == "add" else QColor(255, 40, 40, 120)
            pen = QPen(colour, 2.0 * self.brush_radius, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap,
                       Qt.PenJoinStyle.RoundJoin)
            self._stroke_item = QGraphicsPathItem()
            self._stroke_item.setPen(pen)
            self._stroke_item.setZValue(4)
            self.scene().addItem(self._stroke_item)
        self._stroke_item.setPath(path)

    def mousePressEvent(self, event) -> None:
        if self.brush_mode and self.pixmap_item is not None and event.button() == Qt.MouseButton.LeftButton:
            self._stroke = [self._stroke_point(event)]
            self._draw_stroke()
            event.accept()
            return
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event) -> None:
        if self._stroke is not None:
            pt = self._stroke_point(event)
            if pt != self._stroke[-1]:
                self._stroke.append(pt)
                self._draw_stroke()
            event.accept()
            return
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event) -> None:
        if self._stroke is not None and event.button() == Qt.MouseButton.LeftButton:
            points, mode = self._stroke, self.brush_mode
            self._cancel_stroke()
            self.strokePainted.emit(mode, float(self.brush_radius), points)
            event.accept()
            return
        super().mouseReleaseEvent(event)

    def set_frame(self, image: np.ndarray) -> None:
        """Replace the shown pixels by ``image`` (float [0, 1], the photo's size); keeps the landmarks,
        the zoom and the scroll position."""
        if self.pixmap_item is None:
            self.set_image(image)
            return
        self._qimage, self._buffer = to_qimage(image)
        self.pixmap_item.setPixmap(QPixmap.fromImage(self._qimage))

    def set_landmarks_visible(self, visible: bool) -> None:
        for it in self.landmark_items + self.box_items:
            it.setVisible(visible)

    def clear_faces(self) -> None:
        for it in self.landmark_items + self.box_items:
            self.scene().removeItem(it)
        self.landmark_items = []
        self.box_items = []

    def show_landmarks(self, faces, picked: int | None, landmarks) -> None:
        """Draw the detected faces' boxes, the other faces' landmarks (clickable) and the landmarks being
        solved (``landmarks`` of face ``picked``, movable; ``picked`` -1 for landmarks placed by hand)."""
        self.clear_faces()
        scene = self.scene()
        for fi, face in enumerate(faces or []):
            primary = fi == picked
            colour = PRIMARY_COLOUR if primary else OTHER_COLOUR
            box_pen = QPen(colour, 1.5, Qt.PenStyle.DashLine)
            box_pen.setCosmetic(True)
            left, top, right, bottom = (float(v) for v in face.box)
            box = QGraphicsRectItem(QRectF(left, top, right - left, bottom - top))
            box.setPen(box_pen)
            box.setZValue(2.5 if primary else 1.5)
            scene.addItem(box)
            self.box_items.append(box)
            if not primary:
                self._add_dots(fi, face.landmarks, OTHER_COLOUR, 2, movable=False)
        if landmarks is not None:
            self._add_dots(-1 if picked is None else picked, landmarks, PRIMARY_COLOUR, 3, movable=True)

    def set_faces(self, faces) -> None:
        """Draw each face's box and 68 landmarks, face 0 (the largest) as the one being solved."""
        self.show_landmarks(faces, 0 if faces else None, faces[0].landmarks if faces else None)

    def _add_dots(self, face: int, landmarks, colour: QColor, z: float, movable: bool) -> None:
        dot_pen = QPen(QColor(0, 0, 0, 200), 1.0)
        dot_pen.setCosmetic(True)
        brush = QBrush(colour)
        for li, (x, y) in enumerate(np.asarray(landmarks, dtype=np.float64)):
            dot = LandmarkItem(self, face, li, x, y, movable)
            dot.setPen(dot_pen)
            dot.setBrush(brush)
            dot.setZValue(z)
            self.scene().addItem(dot)
            self.landmark_items.append(dot)

    def movable_items(self) -> list[LandmarkItem]:
        """The dots of the landmarks being solved, by landmark index."""
        return sorted((it for it in self.landmark_items if it.movable), key=lambda it: it.data(INDEX_ROLE))

    # zoom ----------------------------------------------------------------------------------------------------

    def current_scale(self) -> float:
        return float(self.transform().m11())

    def zoom(self, factor: float) -> None:
        if self.pixmap_item is None or factor <= 0:
            return
        s = self.current_scale()
        factor = min(max(factor, MIN_SCALE / s), MAX_SCALE / s)
        self._auto_fit = False
        self.scale(factor, factor)

    def zoom_in(self) -> None:
        self.zoom(ZOOM_STEP)

    def zoom_out(self) -> None:
        self.zoom(1.0 / ZOOM_STEP)

    def fit(self) -> None:
        """Fit the whole photo into the window (and keep it fitted on resize until the next zoom)."""
        self._auto_fit = True
        if self.pixmap_item is not None:
            self.fitInView(self.scene().sceneRect(), Qt.AspectRatioMode.KeepAspectRatio)

    def wheelEvent(self, event) -> None:
        dy = event.angleDelta().y()
        if dy == 0 or self.pixmap_item is None:
            super().wheelEvent(event)
            return
        self.zoom(ZOOM_STEP ** (dy / 120.0))
        event.accept()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if self._auto_fit:
            self.fit()

    # drag and drop (handled here: the scene would otherwise swallow the drop) ---------------------------------

    def dragEnterEvent(self, event) -> None:
        accept_file_drag(event)

    def dragMoveEvent(self, event) -> None:
        accept_file_drag(event)

    def dropEvent(self, event) -> None:
        path = take_dropped_file(event)
        if path:
            self.fileDropped.emit(path)
