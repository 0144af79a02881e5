"""The relight desktop app: a photo, its detected 68 facial landmarks, and the face relit.

``relight-app [IMAGE] [--screenshot OUT.png]``. Without IMAGE the bundled sample portrait
(scikit-image's astronaut) is shown. ``--screenshot`` renders the window once detection has finished,
writes it as a PNG and exits (no dialogs; works with ``QT_QPA_PLATFORM=offscreen``).

Layout (state separate from views, as in napari):

* :class:`ViewerState` — a plain Python object holding the image, its path, the detected faces and which
  detection run is current. No Qt in it.
* :class:`ImageView` — a ``QGraphicsView`` that shows a photo and landmark dots; wheel zoom, drag pan.
* :class:`MainWindow` — menus, status bar, file dialogs, drag and drop, and the background detection.

Landmark detection (:func:`solver.landmarks.detect_faces`) runs on a ``QThreadPool`` worker; its result
comes back through the queued signals of :class:`DetectionSignals` and is dropped if another image was
opened meanwhile. Then the largest face is solved (:func:`solver.decompose` with its landmarks, plus
:func:`solver.render_ref.maps_from_decomposition`) in the same pool (:class:`SolveJob`,
:class:`SolveSignals`, the same generation check). The "Relight" dock (:class:`RelightPanel`) sets the
state's preset (exposure-matched, :func:`solver.presets.match_exposure`), intensity, ambient and view;
each change renders one frame on the GUI thread (:func:`relight_app.render.renderer.render_image`, the
numpy reference under the offscreen platform) into the graphics view. Landmarks show on the original
view only (and before the solve). ``--screenshot`` waits for detection and the solve.

Exit codes of :func:`main` follow ``relight``: 0 success, 1 anything else, 2 usage error,
4 unreadable image.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PySide6.QtCore import QEventLoop, QObject, QRectF, QRunnable, Qt, QThreadPool, QTimer, Signal, Slot
from PySide6.QtGui import QAction, QBrush, QColor, QImage, QKeySequence, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (
    QApplication, QComboBox, QDockWidget, QFileDialog, QFormLayout, QGraphicsEllipseItem, QGraphicsItem,
    QGraphicsPixmapItem, QGraphicsRectItem, QGraphicsScene, QGraphicsView, QLabel, QMainWindow, QMessageBox,
    QPushButton, QSlider, QVBoxLayout, QWidget,
)

from solver import __version__, ambient_lighting, decompose
from solver.errors import ImageError, RelightError
from solver.io import same_file
from solver.presets import PRESETS, match_exposure, preset_lighting
from solver.render_ref import VIEWS, maps_from_decomposition

__all__ = [
    "ViewerState", "ImageView", "MainWindow", "DetectionSignals", "DetectionJob", "to_qimage", "main",
    "save_screenshot", "IMAGE_SUFFIXES", "FILE_FILTER", "ATTRIBUTIONS", "DEFAULT_SIZE",
    "LANDMARK_ROLE", "FACE_ROLE", "INDEX_ROLE", "SolveSignals", "SolveJob", "RelightPanel", "ESTIMATED",
    "SOLVING_TEXT", "VIEWS",
]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_IMAGE = 0, 1, 2, 4

#: File suffixes the Open dialog offers (everything :func:`solver.io.read_image` reads).
IMAGE_SUFFIXES = ("png", "jpg", "jpeg", "tif", "tiff", "bmp", "gif", "webp", "pgm", "ppm")
FILE_FILTER = "Images (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + ");;All files (*)"

ATTRIBUTIONS = (
    "Sample portrait: NASA (public domain) via scikit-image. "
    "Face model built from the Extended Yale Face Database B (Georghiades, Belhumeur, Kriegman 2001; "
    "Lee, Ho, Kriegman 2005). "
    "Landmarks: dlib (Kazemi & Sullivan 2014), iBUG 300-W 68-point model."
)

#: Window size (width, height) on start and in ``--screenshot`` mode.
DEFAULT_SIZE = (1024, 768)

SAMPLE_NAME = "sample portrait (astronaut)"
NO_FACE_TEXT = "no face found \u2014 the solver needs a face"
DETECTING_TEXT = "detecting\u2026"
SOLVING_TEXT = "solving\u2026"

#: The preset combo's first entry: the lighting estimated from the photo (relighting gives the photo).
ESTIMATED = "estimated"
#: Slider ranges in percent: intensity scales the chosen lighting, ambient adds a uniform light whose
#: 100 % alone would give the face the photo's mean exposure.
INTENSITY_RANGE, AMBIENT_RANGE = (0, 200), (0, 100)

#: ``QGraphicsItem.data`` keys on landmark dots: LANDMARK_ROLE -> True, FACE_ROLE -> face index
#: (0 = the largest face), INDEX_ROLE -> landmark index 0..67.
LANDMARK_ROLE, FACE_ROLE, INDEX_ROLE = 0, 1, 2

#: Dot radius in screen pixels (dots keep their size when zooming).
DOT_RADIUS = 3.0
PRIMARY_COLOUR = QColor(40, 255, 80)      # landmarks of the largest face
OTHER_COLOUR = QColor(255, 170, 0)        # landmarks of the other faces

ZOOM_STEP = 1.25
MIN_SCALE, MAX_SCALE = 1e-3, 64.0


# --------------------------------------------------------------------------------------------------------------
# state (plain Python, no Qt)

class ViewerState:
    """What the window shows: one image, where it came from, and its faces.

    ``faces`` is ``None`` while detection is running (or before any), otherwise the list from
    :func:`solver.landmarks.detect_faces` (largest first; possibly empty). ``generation`` grows with each
    image so that a detection result for an image that was replaced since is recognised and dropped.
    """

    def __init__(self) -> None:
        self.image: np.ndarray | None = None
        self.info = None
        self.path: Path | None = None
        self.name: str = ""
        self.faces: list | None = None
        self.detection_error: str | None = None
        self.generation = 0
        self._clear_solve()

    def _clear_solve(self) -> None:
        self.decomposition = None          # solver.decompose.Decomposition of the largest face
        self.maps = None                   # solver.render_ref.RenderMaps of it
        self.solve_error: str | None = None
        self.solve_started = False
        self.preset: str | None = None     # None: the estimated lighting
        self.intensity = 1.0
        self.ambient = 0.0
        self.view = "relit"
        self._base_lighting = None
        self._unit_ambient = None

    @property
    def has_image(self) -> bool:
        return self.image is not None

    @property
    def detecting(self) -> bool:
        return self.image is not None and self.faces is None and self.detection_error is None

    @property
    def size(self) -> tuple[int, int] | None:
        """``(width, height)`` of the image, or None."""
        if self.image is None:
            return None
        return int(self.image.shape[1]), int(self.image.shape[0])

    def set_image(self, image: np.ndarray, path: Path | None, info=None, name: str | None = None) -> int:
        """Replace the image; faces are unknown until :meth:`set_faces`. Returns the new generation."""
        self.image = image
        self.info = info
        self.path = None if path is None else Path(path)
        self.name = name if name is not None else (self.path.name if self.path is not None else "")
        self.faces = None
        self.detection_error = None
        self.generation += 1
        self._clear_solve()
        return self.generation

    def set_faces(self, generation: int, faces: list) -> bool:
        """Record a detection result; False (and nothing changes) when it is for a replaced image."""
        if generation != self.generation:
            return False
        self.faces = list(faces)
        self.detection_error = None
        return True

    def set_detection_error(self, generation: int, message: str) -> bool:
        if generation != self.generation:
            return False
        self.faces = None
        self.detection_error = message
        return True

    # solve and lighting -----------------------------------------------------------------------------------

    @property
    def solving(self) -> bool:
        return self.solve_started and self.decomposition is None and self.solve_error is None

    @property
    def busy(self) -> bool:
        """Detection or the solve of the current image still running."""
        return self.detecting or self.solving

    @property
    def solved(self) -> bool:
        return self.decomposition is not None

    def start_solve(self, generation: int) -> bool:
        if generation != self.generation or not self.faces:
            return False
        self.solve_started = True
        return True

    def set_decomposition(self, generation: int, decomposition, maps) -> bool:
        """Record a solve result (lighting back to the estimate); False when it is for a replaced image."""
        if generation != self.generation:
            return False
        self.decomposition = decomposition
        self.maps = maps
        self.solve_error = None
        try:
            self._unit_ambient = match_exposure(decomposition, ambient_lighting(1.0))
        except RelightError:
            self._unit_ambient = None
        self.reset_lighting()
        return True

    def set_solve_error(self, generation: int, message: str) -> bool:
        if generation != self.generation:
            return False
        self.decomposition = self.maps = None
        self.solve_error = message
        return True

    def reset_lighting(self) -> None:
        """Back to the estimated lighting at intensity 1 and no extra ambient (relit = the photo)."""
        self.preset = None
        self.intensity = 1.0
        self.ambient = 0.0
        self._base_lighting = None if self.decomposition is None else np.asarray(self.decomposition.lighting)

    def set_preset(self, name: str | None) -> None:
        """Use preset ``name`` (None or :data:`ESTIMATED`: the estimate), exposure-matched to the photo.
        Raises :class:`RelightError` (state unchanged) when it cannot be matched."""
        if self.decomposition is None:
            raise RelightError("no face has been solved yet")
        if name is None or name == ESTIMATED:
            self.preset, self._base_lighting = None, np.asarray(self.decomposition.lighting)
            return
        base = match_exposure(self.decomposition, preset_lighting(name))
        self.preset, self._base_lighting = name, base

    def set_intensity(self, value: float) -> None:
        self.intensity = float(value)

    def set_ambient(self, value: float) -> None:
        self.ambient = float(value)

    def set_view(self, view: str) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        self.view = view

    @property
    def lighting(self) -> np.ndarray | None:
        """The target lighting: ``intensity * base + ambient * unit ambient`` (white-balanced SH, (9, C))."""
        if self._base_lighting is None:
            return None
        L = self.intensity * self._base_lighting
        if self.ambient != 0.0 and self._unit_ambient is not None:
            L = L + self.ambient * self._unit_ambient
        return L

    def frame(self, renderer: str = "auto") -> np.ndarray | None:
        """The current view rendered (H x W x 3 float32), or None before the solve."""
        if self.maps is None:
            return None
        from relight_app.render.renderer import render_image

        return render_image(self.maps, self.lighting, renderer=renderer, mode="ratio", view=self.view)

    def size_text(self) -> str:
        if self.image is None:
            return ""
        w, h = self.size
        kind = {2: "gray"}.get(self.image.ndim) or {3: "RGB", 4: "RGBA"}.get(self.image.shape[2], "")
        return f"{w} \u00d7 {h} px {kind}".rstrip()

    def faces_text(self) -> str:
        if self.image is None:
            return "no image \u2014 File \u25b8 Open\u2026 or drop an image here"
        if self.detection_error is not None:
            return "landmark detection failed"
        if self.faces is None:
            return DETECTING_TEXT
        n = len(self.faces)
        if n == 0:
            return NO_FACE_TEXT
        found = "1 face found" if n == 1 else f"{n} faces found"
        if self.solve_error is not None:
            return f"{found} \u2014 solving failed"
        if self.solving:
            return f"{found} \u2014 {SOLVING_TEXT}"
        if self.solved:
            lit = self.preset or "estimated lighting"
            return f"{found} \u2014 relit: {lit}"
        return found


# --------------------------------------------------------------------------------------------------------------
# float image -> QImage

def to_qimage(image: np.ndarray) -> tuple[QImage, np.ndarray]:
    """A QImage of a float [0, 1] image (H x W gray, H x W x 3 RGB, H x W x 4 RGBA) and the uint8 buffer
    it points into. The QImage does not copy: keep the buffer alive as long as the QImage is used."""
    from solver.io import from_float_image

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


# --------------------------------------------------------------------------------------------------------------
# background detection

class DetectionSignals(QObject):
    """Signals of the detection worker; lives in the GUI thread, emitted from the pool's thread."""

    finished = Signal(int, object)     # generation, list[Face]
    failed = Signal(int, str)          # generation, one-line message


class DetectionJob(QRunnable):
    """Runs :func:`solver.landmarks.detect_faces` on one image and reports through ``signals``."""

    def __init__(self, generation: int, image: np.ndarray, signals: DetectionSignals):
        super().__init__()
        self.generation = generation
        self.image = image
        self.signals = signals

    def run(self) -> None:  # runs in a pool thread
        try:
            from solver.landmarks import detect_faces

            faces = detect_faces(self.image)
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as a message
            msg = " ".join(str(exc).split()) or type(exc).__name__
            self.signals.failed.emit(self.generation, msg)
        else:
            self.signals.finished.emit(self.generation, faces)


class SolveSignals(QObject):
    """Signals of the solve worker; lives in the GUI thread, emitted from the pool's thread."""

    finished = Signal(int, object, object)   # generation, Decomposition, RenderMaps
    failed = Signal(int, str)                # generation, one-line message


class SolveJob(QRunnable):
    """Runs :func:`solver.decompose` with given landmarks and builds the render maps; reports through
    ``signals``."""

    def __init__(self, generation: int, image: np.ndarray, landmarks, signals: SolveSignals):
        super().__init__()
        self.generation = generation
        self.image = image
        self.landmarks = landmarks
        self.signals = signals

    def run(self) -> None:  # runs in a pool thread
        try:
            d = decompose(self.image, landmarks=self.landmarks)
            maps = maps_from_decomposition(d)
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as a message
            msg = " ".join(str(exc).split()) or type(exc).__name__
            self.signals.failed.emit(self.generation, msg)
        else:
            self.signals.finished.emit(self.generation, d, maps)


# --------------------------------------------------------------------------------------------------------------
# views

def _dropped_path(mime) -> str | None:
    """The first local file of a drag's mime data, or None."""
    if mime is None or not mime.hasUrls():
        return None
    for url in mime.urls():
        if url.isLocalFile() and url.toLocalFile():
            return url.toLocalFile()
    return None


class ImageView(QGraphicsView):
    """A photo with landmark dots. Wheel zooms (about the cursor), dragging pans.

    Scene coordinates are the package's pixel coordinates: the pixmap is offset by half a pixel so that
    pixel (col, row)'s centre is at scene point (col, row), and a landmark (x, y) is drawn at (x, y).
    Until the user zooms, the view keeps the photo fitted to the window.
    """

    fileDropped = Signal(str)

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
        self.landmark_items: list[QGraphicsEllipseItem] = []
        self.box_items: list[QGraphicsRectItem] = []
        self._qimage: QImage | None = None
        self._buffer: np.ndarray | None = None
        self._auto_fit = True

    # content -------------------------------------------------------------------------------------------------

    def set_image(self, image: np.ndarray | None) -> None:
        """Show ``image`` (float [0, 1]) without landmarks and fit it to the window."""
        self.clear_faces()
        if self.pixmap_item is not None:
            self.scene().removeItem(self.pixmap_item)
            self.pixmap_item = None
        self._qimage = self._buffer = None
        if image is None:
            self.scene().setSceneRect(QRectF())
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
        self.fit()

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

    def set_faces(self, faces) -> None:
        """Draw each face's box and 68 landmarks; face 0 (the largest) in the primary colour."""
        self.clear_faces()
        scene = self.scene()
        r = DOT_RADIUS
        for fi, face in enumerate(faces):
            colour = PRIMARY_COLOUR if fi == 0 else OTHER_COLOUR
            z = 3 if fi == 0 else 2
            box_pen = QPen(colour, 1.5, Qt.PenStyle.DashLine)
            box_pen.setCosmetic(True)
            left, top, right, bottom = (float(v) for v in face.box)
            box = QGraphicsRectItem(QRectF(left, top, right - left, bottom - top))
            box.setPen(box_pen)
            box.setZValue(z - 0.5)
            scene.addItem(box)
            self.box_items.append(box)
            dot_pen = QPen(QColor(0, 0, 0, 200), 1.0)
            dot_pen.setCosmetic(True)
            brush = QBrush(colour)
            for li, (x, y) in enumerate(np.asarray(face.landmarks, dtype=np.float64)):
                dot = QGraphicsEllipseItem(QRectF(-r, -r, 2 * r, 2 * r))
                dot.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations, True)
                dot.setPos(float(x), float(y))
                dot.setPen(dot_pen)
                dot.setBrush(brush)
                dot.setZValue(z)
                dot.setData(LANDMARK_ROLE, True)
                dot.setData(FACE_ROLE, fi)
                dot.setData(INDEX_ROLE, li)
                dot.setToolTip(f"face {fi + 1}, landmark {li}: ({x:.1f}, {y:.1f})")
                scene.addItem(dot)
                self.landmark_items.append(dot)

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
        if _dropped_path(event.mimeData()):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dragMoveEvent(self, event) -> None:
        self.dragEnterEvent(event)

    def dropEvent(self, event) -> None:
        path = _dropped_path(event.mimeData())
        if path:
            event.acceptProposedAction()
            self.fileDropped.emit(path)
        else:
            event.ignore()


class RelightPanel(QWidget):
    """Lighting controls: preset, intensity, ambient, reset, view. Holds no state of its own: the window
    reads the widgets' values into :class:`ViewerState` and back (:meth:`show_state`)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        form = QFormLayout()
        self.preset_combo = QComboBox()
        self.preset_combo.addItem(ESTIMATED)
        for name, preset in PRESETS.items():
            self.preset_combo.addItem(name)
            self.preset_combo.setItemData(self.preset_combo.count() - 1, preset.description,
                                          Qt.ItemDataRole.ToolTipRole)
        form.addRow("Preset", self.preset_combo)
        self.intensity_slider = self._slider(*INTENSITY_RANGE, 100)
        self.intensity_label = QLabel()
        form.addRow("Intensity", self.intensity_slider)
        form.addRow("", self.intensity_label)
        self.ambient_slider = self._slider(*AMBIENT_RANGE, 0)
        self.ambient_label = QLabel()
        form.addRow("Ambient", self.ambient_slider)
        form.addRow("", self.ambient_label)
        self.view_combo = QComboBox()
        self.view_combo.addItems(list(VIEWS))
        form.addRow("View", self.view_combo)
        self.reset_button = QPushButton("Reset to estimated lighting")
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(self.reset_button)
        layout.addStretch(1)

    @staticmethod
    def _slider(lo: int, hi: int, value: int) -> QSlider:
        sl = QSlider(Qt.Orientation.Horizontal)
        sl.setRange(lo, hi)
        sl.setValue(value)
        sl.setTracking(False)       # re-render on release, not on every step of a drag
        return sl

    def show_state(self, state: ViewerState) -> None:
        """Set the widgets to ``state`` without emitting their change signals."""
        widgets = (self.preset_combo, self.intensity_slider, self.ambient_slider, self.view_combo)
        for w in widgets:
            w.blockSignals(True)
        try:
            self.preset_combo.setCurrentText(state.preset or ESTIMATED)
            self.intensity_slider.setValue(round(state.intensity * 100))
            self.ambient_slider.setValue(round(state.ambient * 100))
            self.view_combo.setCurrentText(state.view)
        finally:
            for w in widgets:
                w.blockSignals(False)
        self.intensity_label.setText(f"{self.intensity_slider.value()} %")
        self.ambient_label.setText(f"{self.ambient_slider.value()} %")
        self.setEnabled(state.solved)


class MainWindow(QMainWindow):
    """The app window. ``detection_done`` is emitted (with the generation) when a detection run for the
    current image has finished, successfully or not; ``solve_done`` when the solve of its largest face has
    (or, with no face or a failed detection, right after ``detection_done``: nothing to solve)."""

    detection_done = Signal(int)
    solve_done = Signal(int)

    def __init__(self, state: ViewerState | None = None, *, interactive: bool = True):
        super().__init__()
        self.state = state if state is not None else ViewerState()
        self.interactive = interactive
        self.view = ImageView(self)
        self.setCentralWidget(self.view)
        self.view.fileDropped.connect(self.open_path)
        self.setAcceptDrops(True)

        self.size_label = QLabel()
        self.faces_label = QLabel()
        self.statusBar().addWidget(self.faces_label, 1)
        self.statusBar().addPermanentWidget(self.size_label)

        self._signals = DetectionSignals(self)
        self._signals.finished.connect(self._on_faces)
        self._signals.failed.connect(self._on_detection_failed)
        self._solve_signals = SolveSignals(self)
        self._solve_signals.finished.connect(self._on_solved)
        self._solve_signals.failed.connect(self._on_solve_failed)
        self.renderer = "numpy" if QApplication.platformName() == "offscreen" else "auto"

        self.panel = RelightPanel()
        self.dock = QDockWidget("Relight", self)
        self.dock.setObjectName("relight-dock")
        self.dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                              | QDockWidget.DockWidgetFeature.DockWidgetFloatable)
        self.dock.setWidget(self.panel)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)
        self.panel.preset_combo.currentTextChanged.connect(self.choose_preset)
        self.panel.intensity_slider.valueChanged.connect(lambda v: self.set_intensity(v / 100.0))
        self.panel.ambient_slider.valueChanged.connect(lambda v: self.set_ambient(v / 100.0))
        self.panel.view_combo.currentTextChanged.connect(self.choose_view)
        self.panel.reset_button.clicked.connect(self.reset_lighting)
        self._pool = QThreadPool(self)
        self._pool.setMaxThreadCount(1)    # one dlib run at a time; stale results are dropped anyway
        self._last_dir = str(Path.cwd())
        self.warnings: list[str] = []      # every message shown (or, non-interactive, not shown)

        self._build_menus()
        self.resize(*DEFAULT_SIZE)
        self._refresh()

    # menus ---------------------------------------------------------------------------------------------------

    def _action(self, menu, text, slot, shortcut=None) -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            act.setShortcut(QKeySequence(shortcut))
        act.triggered.connect(slot)
        menu.addAction(act)
        return act

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        self.open_action = self._action(file_menu, "&Open\u2026", self.open_dialog, QKeySequence.StandardKey.Open)
        self.open_action.setShortcut(QKeySequence("Ctrl+O"))
        file_menu.addSeparator()
        self.quit_action = self._action(file_menu, "&Quit", self.close, "Ctrl+Q")
        view_menu = bar.addMenu("&View")
        self.zoom_in_action = self._action(view_menu, "Zoom &in", self.view.zoom_in, QKeySequence.StandardKey.ZoomIn)
        self.zoom_out_action = self._action(view_menu, "Zoom &out", self.view.zoom_out,
                                            QKeySequence.StandardKey.ZoomOut)
        self.fit_action = self._action(view_menu, "&Fit to window", self.view.fit, "Ctrl+0")
        help_menu = bar.addMenu("&Help")
        self.about_action = self._action(help_menu, "&About relight", self.show_about)

    def about_text(self) -> str:
        return f"relight {__version__}\n\nRelight a human face from a single photograph.\n\n{ATTRIBUTIONS}"

    def show_about(self) -> None:
        QMessageBox.about(self, "About relight", self.about_text())

    # loading -------------------------------------------------------------------------------------------------

    def load(self, path) -> None:
        """Read ``path`` and show it, starting detection. Raises :class:`ImageError`; on error the
        previous image stays."""
        from solver.io import read_image

        path = Path(path)
        image, info = read_image(path)
        self._last_dir = str(path.parent)
        self.set_image(image, path, info)

    def set_image(self, image: np.ndarray, path=None, info=None, name: str | None = None) -> int:
        """Show an in-memory image (float [0, 1]) and start detecting its faces; returns the generation."""
        gen = self.state.set_image(image, path, info, name)
        self.view.set_image(image)
        self._refresh()
        self._pool.start(DetectionJob(gen, image, self._signals))
        return gen

    def load_sample(self) -> int:
        from relight_app.demo import sample_portrait

        return self.set_image(sample_portrait(), None, None, SAMPLE_NAME)

    @Slot(str)
    def open_path(self, path) -> bool:
        """Interactive open: errors become a warning dialog and the previous image stays."""
        try:
            self.load(path)
        except ImageError as exc:
            self.warn(str(exc))
            return False
        except OSError as exc:   # read_image reports its own failures as ImageError; this is a guard
            self.warn(f"cannot open {path}: {exc}")
            return False
        return True

    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open image", self._last_dir, FILE_FILTER)
        if path:
            self.open_path(path)

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        if self.interactive:
            QMessageBox.warning(self, "relight", message)

    # detection results ---------------------------------------------------------------------------------------

    @Slot(int, object)
    def _on_faces(self, generation: int, faces) -> None:
        if not self.state.set_faces(generation, faces):
            return
        self.view.set_faces(self.state.faces)
        solving = self.state.start_solve(generation)
        if solving:
            self._pool.start(SolveJob(generation, self.state.image, self.state.faces[0].landmarks,
                                      self._solve_signals))
        self._refresh()
        self.detection_done.emit(generation)
        if not solving:
            self.solve_done.emit(generation)

    @Slot(int, str)
    def _on_detection_failed(self, generation: int, message: str) -> None:
        if not self.state.set_detection_error(generation, message):
            return
        self.view.clear_faces()
        self._refresh()
        self.warn(f"landmark detection failed: {message}")
        self.detection_done.emit(generation)
        self.solve_done.emit(generation)

    # solve results and lighting ------------------------------------------------------------------------------

    @Slot(int, object, object)
    def _on_solved(self, generation: int, decomposition, maps) -> None:
        if not self.state.set_decomposition(generation, decomposition, maps):
            return              # a result for an image that was replaced meanwhile
        self._show_frame()
        self.solve_done.emit(generation)

    @Slot(int, str)
    def _on_solve_failed(self, generation: int, message: str) -> None:
        if not self.state.set_solve_error(generation, message):
            return
        self._refresh()
        self.warn(f"solving failed: {message}")
        self.solve_done.emit(generation)

    def _show_frame(self) -> None:
        """Render the state's view and lighting into the graphics view (GUI thread, for now)."""
        st = self.state
        if st.solved:
            try:
                frame = st.frame(self.renderer)
            except RelightError as exc:
                self.warn(f"rendering failed: {exc}")
            else:
                self.view.set_frame(frame)
        self.view.set_landmarks_visible(not st.solved or st.view == "original")
        self._refresh()

    def choose_preset(self, name: str) -> None:
        if not self.state.solved:
            return
        try:
            self.state.set_preset(name)
        except RelightError as exc:
            self.warn(str(exc))
        self._show_frame()

    def set_intensity(self, value: float) -> None:
        self.state.set_intensity(value)
        self._show_frame()

    def set_ambient(self, value: float) -> None:
        self.state.set_ambient(value)
        self._show_frame()

    def choose_view(self, view: str) -> None:
        self.state.set_view(view)
        self._show_frame()

    def reset_lighting(self) -> None:
        self.state.reset_lighting()
        self._show_frame()

    def _refresh(self) -> None:
        st = self.state
        self.faces_label.setText(st.faces_text())
        self.size_label.setText(st.size_text())
        self.setWindowTitle(f"{st.name} \u2014 relight" if st.has_image and st.name else "relight")
        self.panel.show_state(st)

    def status_text(self) -> str:
        return self.faces_label.text()

    def wait_for_detection(self, timeout_ms: int = 120_000) -> bool:
        """Run the event loop until the current image's detection is done; False on timeout."""
        return self._wait(self.detection_done, lambda: self.state.detecting, timeout_ms)

    def wait_until_idle(self, timeout_ms: int = 180_000) -> bool:
        """Run the event loop until detection and the solve of the current image are done; False on timeout."""
        return self._wait(self.solve_done, lambda: self.state.busy, timeout_ms)

    def _wait(self, signal, pending, timeout_ms: int) -> bool:
        """Run the event loop while ``pending()``, waking on ``signal``; False if still pending at the timeout."""
        if not pending():
            return True
        loop = QEventLoop()
        signal.connect(loop.quit)
        timer = QTimer()
        timer.setSingleShot(True)
        timer.timeout.connect(loop.quit)
        timer.start(timeout_ms)
        try:
            while pending() and timer.isActive():
                loop.exec()
        finally:
            signal.disconnect(loop.quit)
            timer.stop()
        return not pending()

    # window drag and drop (drops outside the view, e.g. on the status bar) -----------------------------------

    def dragEnterEvent(self, event) -> None:
        if _dropped_path(event.mimeData()):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dropEvent(self, event) -> None:
        path = _dropped_path(event.mimeData())
        if path:
            event.acceptProposedAction()
            self.open_path(path)
        else:
            event.ignore()

    def closeEvent(self, event) -> None:
        self._pool.clear()   # drop queued runs; a running one finishes and its result is ignored
        self._pool.waitForDone(30_000)   # ...before the signal objects it reports through go away
        super().closeEvent(event)


# --------------------------------------------------------------------------------------------------------------
# screenshot and entry point

def save_screenshot(window: MainWindow, out) -> Path:
    """Render ``window`` and write it as PNG to ``out`` atomically (:func:`solver.io.atomic_write_bytes`)."""
    from PySide6.QtCore import QBuffer, QByteArray, QIODevice

    from solver.io import atomic_write_bytes

    out = Path(out)
    pixmap = window.grab()
    if pixmap.isNull():
        raise ImageError(f"cannot render the window for {out}")
    data = QByteArray()
    buf = QBuffer(data)
    buf.open(QIODevice.OpenModeFlag.WriteOnly)
    if not pixmap.save(buf, "PNG"):
        raise ImageError(f"cannot encode the screenshot for {out}")
    buf.close()
    atomic_write_bytes(out, bytes(data.data()), overwrite=True)
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="relight-app",
        description="relight desktop app: show a photo with its detected 68 facial landmarks.")
    p.add_argument("image", nargs="?", help="image to open (default: the bundled sample portrait)")
    p.add_argument("--screenshot", metavar="OUT.png",
                   help="render the window after landmark detection and the solve, write it as PNG and exit")
    p.add_argument("--preset", metavar="NAME",
                   help="with --screenshot: relight with this lighting preset (relight presets) first")
    p.add_argument("--version", action="version", version=f"relight-app {__version__}")
    return p


def _err(message: str) -> None:
    print(f"relight-app: error: {message}", file=sys.stderr)


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:       # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)

    out = None
    if args.preset is not None:
        if args.screenshot is None:
            _err("--preset is used with --screenshot")
            return EXIT_USAGE
        if args.preset not in PRESETS:
            _err(f"unknown preset {args.preset!r}; known: {', '.join(PRESETS)}")
            return EXIT_USAGE
    if args.screenshot is not None:
        out = Path(args.screenshot)
        if out.suffix.lower() != ".png":
            _err(f"screenshot must be a .png file: {out}")
            return EXIT_USAGE
        if not out.parent.is_dir():
            _err(f"output folder does not exist: {out.parent}")
            return EXIT_USAGE
        if args.image is not None and same_file(out, Path(args.image)):
            _err(f"refusing to overwrite the input image {args.image}")
            return EXIT_USAGE

    app = QApplication.instance()
    if app is None:
        app = QApplication([sys.argv[0] if sys.argv else "relight-app"])
        app.setApplicationName("relight")
        app.setApplicationVersion(__version__)

    if out is not None:
        window = MainWindow(interactive=False)
        try:
            if args.image is not None:
                try:
                    window.load(args.image)
                except ImageError as exc:
                    _err(str(exc))
                    return EXIT_IMAGE
            else:
                window.load_sample()
            window.show()
            if not window.wait_for_detection():
                _err("landmark detection timed out")
                return EXIT_FAIL
            if window.state.detection_error is not None:
                _err(f"landmark detection failed: {window.state.detection_error}")
                return EXIT_FAIL
            if not window.wait_until_idle():
                _err("solving timed out")
                return EXIT_FAIL
            if window.state.solve_error is not None:
                _err(f"solving failed: {window.state.solve_error}")
                return EXIT_FAIL
            if args.preset is not None:
                window.panel.preset_combo.setCurrentText(args.preset)     # the user's way: the panel
                if window.state.preset != args.preset:
                    _err(f"could not apply the preset {args.preset}")
                    return EXIT_FAIL
            app.processEvents()
            window.view.fit()
            app.processEvents()
            try:
                save_screenshot(window, out)
            except (ImageError, OSError) as exc:
                _err(str(exc))
                return EXIT_FAIL
            print(f"wrote {out} ({window.state.faces_text()})")
            return EXIT_OK
        finally:
            window.close()
            window.deleteLater()

    window = MainWindow(interactive=True)
    window.show()
    if args.image is not None:
        image_arg = args.image
        QTimer.singleShot(0, lambda: window.open_path(image_arg))
    else:
        window.load_sample()
    return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
