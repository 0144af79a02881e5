"""The relight desktop app: open a photo, correct its 68 landmarks, solve in the background, relight, export.

``relight-app [IMAGE|PROJECT.relight.json] [--screenshot OUT.png [--preset NAME]]``. Without IMAGE the
bundled sample portrait (scikit-image's astronaut) is opened. ``--screenshot`` waits for detection, the
solve and the first frame, writes the window as a PNG and exits (no dialogs; works with
``QT_QPA_PLATFORM=offscreen``).

Layout (state separate from views, as in napari):

* :class:`relight_app.app_state.ViewerState` — plain Python: the image, faces, the landmarks being solved
  with their undo history, the solve's status and result, the lighting and the view.
* :class:`relight_app.landmark_editor.ImageView` — the photo with draggable landmark dots; zoom, pan, drop.
* :class:`relight_app.render.qt_view.RelightView` — the GL view of the relit photo, used when Qt runs on a
  real windowing platform; under the ``offscreen`` platform (tests, ``--screenshot``) frames are rendered
  by the numpy reference on a worker thread (:class:`relight_app.workers.FrameJob`) into the ImageView.
* :class:`MainWindow` — menus, toolbar, the Relight dock, status bar with the solve's progress and a
  Cancel button, file dialogs, recent files (``QSettings``), project files, export.

Background work (:mod:`relight_app.workers`) runs on a one-thread ``QThreadPool``: detection
(:func:`solver.landmarks.detect_faces`), then the solve of the picked face (:func:`solver.decompose`,
the library's default method, with a progress callback that raises :class:`solver.Cancelled` when
the user cancels). Each landmark edit (end of a drag, undo, redo, reset, pick a face, place the
template) asks for a new solve after :data:`SOLVE_DELAY_MS`; the running one is cancelled and its
result, if it still arrives, dropped by its solve id. Lighting changes only re-render, never re-solve.

Exit codes of :func:`main` follow ``relight``: 0 success, 1 anything else, 2 usage error,
4 unreadable image.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from PySide6.QtCore import QEvent, QEventLoop, QSettings, Qt, QThreadPool, QTimer, Signal, Slot
from PySide6.QtGui import QAction, QActionGroup, QColor, QKeySequence, QPalette
from PySide6.QtWidgets import (
    QApplication, QComboBox, QDockWidget, QFileDialog, QFrame, QHBoxLayout, QLabel, QMainWindow, QMessageBox,
    QProgressBar, QPushButton, QScrollArea, QSlider, QStackedWidget, QToolBar, QVBoxLayout, QWidget,
)

from solver import __version__, load_model
from solver.errors import ImageError, RelightError
from solver.io import same_file
from solver.presets import PRESETS
from solver.render_ref import VIEWS

from .app_state import (  # noqa: F401 - re-exported: the app's public names live here
    CANCELLED_TEXT, DETECTING_TEXT, NO_FACE_TEXT, SOLVING_TEXT, TEMPLATE_FACE, ViewerState,
)
from .lighting import ESTIMATED, LightingPanel  # noqa: F401
from .landmark_editor import (  # noqa: F401
    FACE_ROLE, INDEX_ROLE, LANDMARK_ROLE, ZOOM_STEP, ImageView, accept_file_drag, dropped_path, take_dropped_file,
    to_qimage,
)
from .project import SUFFIX as PROJECT_SUFFIX, Project, load_project, project_path, save_project
from .workers import (  # noqa: F401
    DetectionJob, DetectionSignals, FrameJob, FrameSignals, SolveJob, SolveSignals, one_line,
)

__all__ = [
    "ViewerState", "ImageView", "MainWindow", "DetectionSignals", "DetectionJob", "to_qimage", "main",
    "save_screenshot", "IMAGE_SUFFIXES", "FILE_FILTER", "ATTRIBUTIONS", "DEFAULT_SIZE",
    "LANDMARK_ROLE", "FACE_ROLE", "INDEX_ROLE", "SolveSignals", "SolveJob", "LightingPanel", "ESTIMATED",
    "SOLVING_TEXT", "VIEWS", "MAX_RECENT", "SOLVE_DELAY_MS", "settings",
]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_IMAGE = 0, 1, 2, 4

#: File suffixes the Open dialog offers (everything :func:`solver.io.read_image` reads).
IMAGE_SUFFIXES = ("png", "jpg", "jpeg", "tif", "tiff", "bmp", "gif", "webp", "pgm", "ppm")
FILE_FILTER = ("Images and projects (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + f" *{PROJECT_SUFFIX});;"
               + "Images (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + ");;"
               + f"relight projects (*{PROJECT_SUFFIX});;All files (*)")
PROJECT_FILTER = f"relight projects (*{PROJECT_SUFFIX})"
EXPORT_FILTER = "PNG (*.png);;JPEG (*.jpg *.jpeg);;TIFF (*.tif *.tiff);;All files (*)"

ATTRIBUTIONS = (
    "Sample portrait: NASA (public domain) via scikit-image. "
    "Face model built from the Extended Yale Face Database B (Georghiades, Belhumeur, Kriegman 2001; "
    "Lee, Ho, Kriegman 2005). "
    "Landmarks: dlib (Kazemi & Sullivan 2014), iBUG 300-W 68-point model."
)

#: Window size (width, height) on start and in ``--screenshot`` mode.
DEFAULT_SIZE = (1024, 768)
SAMPLE_NAME = "sample portrait (astronaut)"

#: Delay between a landmark edit and the solve it asks for (further edits meanwhile restart it).
SOLVE_DELAY_MS = 300
#: The GL view's zoom stops where its framebuffer would pass this many device pixels a side; the
#: smallest zoom is this fraction of the photo's size (or the fitted size, if smaller).
MAX_GL_VIEW, MIN_ZOOM = 8192, 0.05
#: Entries in File > Open Recent.
MAX_RECENT = 8
RECENT_KEY = "recent_files"


def settings() -> QSettings:
    """The app's settings (recent files): INI format in the user scope, organisation "relight".
    Tests redirect it with ``QSettings.setPath(QSettings.IniFormat, QSettings.UserScope, folder)``."""
    return QSettings(QSettings.Format.IniFormat, QSettings.Scope.UserScope, "relight", "relight-app")


def use_gl_view() -> bool:
    """Whether the window shows frames in the GL :class:`RelightView`: on a real windowing platform
    (not ``offscreen``/``minimal``), unless ``RELIGHT_APP_GL=0``."""
    return (QApplication.platformName() not in ("offscreen", "minimal")
            and os.environ.get("RELIGHT_APP_GL", "1") != "0")


# --------------------------------------------------------------------------------------------------------------
# widgets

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


class Banner(QFrame):
    """A message line above the photo with an action button and the face picker (no modal dialog)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setAutoFillBackground(True)
        pal = self.palette()
        pal.setColor(QPalette.ColorRole.Window, QColor(255, 244, 200))
        pal.setColor(QPalette.ColorRole.WindowText, QColor(40, 30, 0))
        self.setPalette(pal)
        self.label = QLabel()
        self.label.setWordWrap(True)
        self.place_button = QPushButton("Place landmark template")
        self.face_combo = QComboBox()
        lay = QHBoxLayout(self)
        lay.setContentsMargins(8, 4, 8, 4)
        lay.addWidget(self.label, 1)
        lay.addWidget(self.face_combo)
        lay.addWidget(self.place_button)
        self.hide()

    def text(self) -> str:
        return self.label.text() if self.isVisibleTo(self.parentWidget()) else ""


# --------------------------------------------------------------------------------------------------------------
# the window

class MainWindow(QMainWindow):
    """The app window.

    Signals: ``detection_done(generation)`` when a detection run for the current image has finished
    (successfully or not); ``solve_done(generation)`` when the current solve request has ended (result,
    failure, cancel; or right after detection when there is nothing to solve); ``frame_done()`` when a
    frame rendered off the GUI thread has been shown.
    """

    detection_done = Signal(int)
    solve_done = Signal(int)
    frame_done = Signal()

    def __init__(self, state: ViewerState | None = None, *, interactive: bool = True,
                 settings_store: QSettings | None = None, gl: bool | None = None):
        super().__init__()
        self.state = state if state is not None else ViewerState()
        self.interactive = interactive
        self.settings = settings_store if settings_store is not None else (settings() if interactive else None)
        self.warnings: list[str] = []      # every message shown (or, non-interactive, not shown)
        self.project_file: Path | None = None
        self._last_dir = str(Path.cwd())
        self._job: SolveJob | None = None
        self._jobs: list[SolveJob] = []    # submitted solve jobs, kept alive until they have run

        # central area: banner over a stack of the photo view and (on a real display) the GL view
        self.view = ImageView(self)
        self.view.fileDropped.connect(self.open_path)
        self.view.landmarkMoved.connect(self.move_landmark, Qt.ConnectionType.QueuedConnection)
        self.view.faceClicked.connect(self.pick_face, Qt.ConnectionType.QueuedConnection)
        self.banner = Banner()
        self.banner.place_button.clicked.connect(self.place_template)
        self.banner.face_combo.activated.connect(self.pick_face)
        self.stack = QStackedWidget()
        self.stack.addWidget(self.view)
        self.gl_view = None
        self._gl_failed = False
        self.use_gl = use_gl_view() if gl is None else bool(gl)
        if self.use_gl:
            from .render.qt_view import RelightView

            self.gl_view = RelightView()
            self.gl_view.setAcceptDrops(False)
            self.gl_box = ZoomArea(self.gl_view)
            self.stack.addWidget(self.gl_box)
        central = QWidget()
        lay = QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.banner)
        lay.addWidget(self.stack, 1)
        self.setCentralWidget(central)
        self.setAcceptDrops(True)

        # status bar: what is going on, the solve's stage and Cancel, the image size
        self.faces_label = QLabel()
        self.size_label = QLabel()
        self.progress = QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setMaximumWidth(220)
        self.progress.setTextVisible(True)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop the solve (Esc)")
        self.cancel_button.clicked.connect(self.cancel_solve)
        self.statusBar().addWidget(self.faces_label, 1)
        self.statusBar().addPermanentWidget(self.progress)
        self.statusBar().addPermanentWidget(self.cancel_button)
        self.statusBar().addPermanentWidget(self.size_label)

        # background work
        self._signals = DetectionSignals(self)
        self._signals.finished.connect(self._on_faces)
        self._signals.failed.connect(self._on_detection_failed)
        self._solve_signals = SolveSignals(self)
        self._solve_signals.progress.connect(self._on_progress)
        self._solve_signals.finished.connect(self._on_solved)
        self._solve_signals.failed.connect(self._on_solve_failed)
        self._solve_signals.cancelled.connect(self._on_solve_cancelled)
        self._frame_signals = FrameSignals(self)
        self._frame_signals.finished.connect(self._on_frame)
        self._frame_signals.failed.connect(self._on_frame_failed)
        self._pool = QThreadPool(self)
        self._pool.setMaxThreadCount(1)    # detection and solves one at a time; stale results are dropped
        self._render_pool = QThreadPool(self)
        self._render_pool.setMaxThreadCount(1)
        self._frame_wanted = 0             # id of the newest frame asked for
        self._frame_running: int | None = None
        self._frame_shown = 0
        self._solve_timer = QTimer(self)
        self._solve_timer.setSingleShot(True)
        self._solve_timer.setInterval(SOLVE_DELAY_MS)
        self._solve_timer.timeout.connect(self._start_solve)

        # the Relight dock: the lighting controls of relight_app.lighting over the state's LightingState
        self.panel = LightingPanel(self.state.lighting)
        self.panel.changed.connect(self._show_frame)
        self.panel.failed.connect(self.warn)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(self.panel)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        self.dock = QDockWidget("Relight", self)
        self.dock.setObjectName("relight-dock")
        self.dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                              | QDockWidget.DockWidgetFeature.DockWidgetFloatable)
        self.dock.setWidget(scroll)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)

        self._build_menus()
        self.resize(*DEFAULT_SIZE)
        self._refresh()

    # menus ---------------------------------------------------------------------------------------------------

    def _action(self, menu, text, slot, shortcut=None) -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            keys, seen = [], set()
            for k in shortcut if isinstance(shortcut, list) else [shortcut]:
                for seq in (QKeySequence.keyBindings(k) if isinstance(k, QKeySequence.StandardKey)
                            else [k if isinstance(k, QKeySequence) else QKeySequence(k)]):
                    if not seq.isEmpty() and seq.toString() not in seen:
                        seen.add(seq.toString())
                        keys.append(seq)
            act.setShortcuts(keys)
        act.triggered.connect(lambda checked=False: slot())
        menu.addAction(act)
        return act

    def _build_menus(self) -> None:
        K = QKeySequence.StandardKey
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        self.open_action = self._action(file_menu, "&Open\u2026", self.open_dialog, K.Open)
        self.recent_menu = file_menu.addMenu("Open &Recent")
        self.recent_menu.aboutToShow.connect(self._fill_recent_menu)
        file_menu.addSeparator()
        self.save_action = self._action(file_menu, "&Save project", self.save_project_now, K.Save)
        self.save_as_action = self._action(file_menu, "Save project &as\u2026", self.save_project_dialog,
                                           K.SaveAs)
        file_menu.addSeparator()
        self.export_action = self._action(file_menu, "&Export relit image\u2026", self.export_relit_dialog,
                                          "Ctrl+E")
        self.export_maps_action = self._action(file_menu, "Export &maps\u2026", self.export_maps_dialog,
                                               "Ctrl+Shift+E")
        file_menu.addSeparator()
        self.quit_action = self._action(file_menu, "&Quit", self.close, ["Ctrl+Q", K.Quit])

        edit_menu = bar.addMenu("&Edit")
        self.undo_action = self._action(edit_menu, "&Undo landmark edit", self.undo, K.Undo)
        self.redo_action = self._action(edit_menu, "&Redo landmark edit", self.redo,
                                        ["Ctrl+Shift+Z", K.Redo])
        edit_menu.addSeparator()
        self.reset_landmarks_action = self._action(edit_menu, "Reset landmarks to &detected",
                                                   self.reset_landmarks, "Ctrl+Shift+R")
        self.place_action = self._action(edit_menu, "&Place landmark template", self.place_template)
        self.face_menu = edit_menu.addMenu("Pick &face")
        edit_menu.addSeparator()
        self.solve_action = self._action(edit_menu, "&Solve again", lambda: self.request_solve(0), "Ctrl+R")
        self.cancel_action = self._action(edit_menu, "&Cancel solve", self.cancel_solve, "Esc")
        self.reset_lighting_action = self._action(edit_menu, "Reset &lighting", self.reset_lighting)

        view_menu = bar.addMenu("&View")
        self.view_group = QActionGroup(self)
        self.view_actions: dict[str, QAction] = {}
        for i, name in enumerate(VIEWS):
            act = self._action(view_menu, name.capitalize(), lambda n=name: self.choose_view(n), f"Ctrl+{i + 1}")
            act.setCheckable(True)
            self.view_group.addAction(act)
            self.view_actions[name] = act
        view_menu.addSeparator()
        self.zoom_in_action = self._action(view_menu, "Zoom &in", lambda: self.zoom(ZOOM_STEP), K.ZoomIn)
        self.zoom_out_action = self._action(view_menu, "Zoom &out", lambda: self.zoom(1 / ZOOM_STEP), K.ZoomOut)
        self.fit_action = self._action(view_menu, "&Fit to window", self.fit, "Ctrl+0")
        help_menu = bar.addMenu("&Help")
        self.about_action = self._action(help_menu, "&About relight", self.show_about)

        tools = QToolBar("View", self)
        tools.setObjectName("view-toolbar")
        tools.setMovable(False)
        tools.addWidget(QLabel(" View "))
        self.view_combo = QComboBox()
        self.view_combo.addItems(list(VIEWS))
        self.view_combo.currentTextChanged.connect(self.choose_view)
        tools.addWidget(self.view_combo)
        self.split_slider = QSlider(Qt.Orientation.Horizontal)
        self.split_slider.setRange(0, 100)
        self.split_slider.setValue(50)
        self.split_slider.setMaximumWidth(160)
        self.split_slider.setToolTip("split view: photo on the left, relit on the right of this position")
        self.split_slider.valueChanged.connect(lambda v: self.set_split(v / 100.0))
        self.split_action = tools.addWidget(self.split_slider)
        tools.addSeparator()
        self.undo_action.setIconText("Undo")
        self.redo_action.setIconText("Redo")
        self.reset_landmarks_action.setIconText("Reset landmarks")
        tools.addAction(self.undo_action)
        tools.addAction(self.redo_action)
        tools.addAction(self.reset_landmarks_action)
        self.addToolBar(tools)

    def zoom(self, factor: float) -> None:
        """Zoom the view shown (the GL view or the photo view)."""
        if self.gl_active and self.stack.currentWidget() is self.gl_box:
            self.gl_box.zoom(factor)
        else:
            self.view.zoom(factor)

    def fit(self) -> None:
        self.view.fit()
        if self.gl_view is not None:
            self.gl_box.fit()

    def about_text(self) -> str:
        return f"relight {__version__}\n\nRelight a human face from a single photograph.\n\n{ATTRIBUTIONS}"

    def show_about(self) -> None:
        QMessageBox.about(self, "About relight", self.about_text())

    # messages ------------------------------------------------------------------------------------------------

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        if self.interactive:
            QMessageBox.warning(self, "relight", message)

    def confirm(self, message: str) -> bool:
        """Ask a yes/no question (interactive only; otherwise no)."""
        if not self.interactive:
            return False
        answer = QMessageBox.question(self, "relight", message)
        return answer == QMessageBox.StandardButton.Yes

    # recent files --------------------------------------------------------------------------------------------

    def recent_files(self) -> list[str]:
        if self.settings is None:
            return []
        value = self.settings.value(RECENT_KEY, [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])][:MAX_RECENT]

    def _set_recent(self, paths: list[str]) -> None:
        if self.settings is not None:
            self.settings.setValue(RECENT_KEY, paths[:MAX_RECENT])
            self.settings.sync()

    def add_recent(self, path) -> None:
        p = str(Path(path).resolve())
        self._set_recent([p] + [q for q in self.recent_files() if q != p])

    def _fill_recent_menu(self) -> None:
        self.recent_menu.clear()
        paths = self.recent_files()
        for i, p in enumerate(paths):
            act = self.recent_menu.addAction(f"&{i + 1} {Path(p).name}")
            act.setToolTip(p)
            act.triggered.connect(lambda checked=False, p=p: self.open_path(p))
        if not paths:
            self.recent_menu.addAction("(none)").setEnabled(False)
        else:
            self.recent_menu.addSeparator()
            self.recent_menu.addAction("Clear list").triggered.connect(lambda: self._set_recent([]))

    # loading -------------------------------------------------------------------------------------------------

    def load(self, path) -> None:
        """Read ``path`` and show it, starting detection. Raises :class:`ImageError`; on error the
        previous image stays."""
        from solver.io import read_image

        path = Path(path)
        image, info = read_image(path)
        self._last_dir = str(path.parent)
        self.set_image(image, path, info)
        self.project_file = None

    def set_image(self, image: np.ndarray, path=None, info=None, name: str | None = None) -> int:
        """Show an in-memory image (float [0, 1]) and start detecting its faces; returns the generation."""
        self._stop_solve()
        gen = self.state.set_image(image, path, info, name)
        self._frame_wanted += 1            # any frame in flight is for the old image
        self.view.set_image(image)
        self.panel.refresh()
        if self.gl_view is not None:
            self.gl_box.set_aspect(image.shape[1], image.shape[0])
        self._show_frame()
        self._pool.start(DetectionJob(gen, image, self._signals))
        return gen

    def load_sample(self) -> int:
        from relight_app.demo import sample_portrait

        self.project_file = None
        return self.set_image(sample_portrait(), None, None, SAMPLE_NAME)

    @Slot(str)
    def open_path(self, path) -> bool:
        """Interactive open of an image or a ``.relight.json`` project: errors become a warning dialog
        and the previous image stays."""
        if str(path).lower().endswith(PROJECT_SUFFIX):
            return self.open_project(path)
        try:
            self.load(path)
        except ImageError as exc:
            self.warn(str(exc))
            return False
        except OSError as exc:   # read_image reports its own failures as ImageError; this is a guard
            self.warn(f"cannot open {path}: {exc}")
            return False
        self.add_recent(path)
        return True

    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open image or project", self._last_dir, FILE_FILTER)
        if path:
            self.open_path(path)

    # detection -----------------------------------------------------------------------------------------------

    @Slot(int, object)
    def _on_faces(self, generation: int, faces) -> None:
        if not self.state.set_faces(generation, faces):
            return
        self._draw_landmarks()
        solving = self.state.landmarks is not None and self.request_solve(0)
        self._refresh()
        self.detection_done.emit(generation)
        if not solving:
            self.solve_done.emit(generation)     # nothing to solve

    @Slot(int, str)
    def _on_detection_failed(self, generation: int, message: str) -> None:
        if not self.state.set_detection_error(generation, message):
            return
        self.view.clear_faces()
        self._refresh()
        self.warn(f"landmark detection failed: {message}")
        self.detection_done.emit(generation)
        self.solve_done.emit(generation)

    # landmark editing ----------------------------------------------------------------------------------------

    def _draw_landmarks(self) -> None:
        st = self.state
        self.view.show_landmarks(st.faces, st.face_index, st.landmarks)
        self.view.set_landmarks_visible(not st.solved or st.view == "original")

    def _edited(self, changed: bool) -> bool:
        """After a landmark edit: redraw and ask for a new solve (debounced)."""
        if changed:
            self._draw_landmarks()
            self.request_solve()
        self._refresh()
        return changed

    @Slot(int, float, float)
    def move_landmark(self, index: int, x: float, y: float) -> bool:
        """Landmark ``index`` of the solved set dragged to ``(x, y)`` (image pixels)."""
        return self._edited(self.state.move_landmark(index, x, y))

    def undo(self) -> bool:
        return self._edited(self.state.undo())

    def redo(self) -> bool:
        return self._edited(self.state.redo())

    def reset_landmarks(self) -> bool:
        return self._edited(self.state.reset_landmarks())

    @Slot(int)
    def pick_face(self, i: int) -> bool:
        """Solve detected face ``i`` (0-based) instead."""
        try:
            changed = self.state.pick_face(i)
        except RelightError as exc:
            self.warn(str(exc))
            return False
        return self._edited(changed)

    def place_template(self) -> bool:
        """Put the face model's mean landmarks on the photo's centre (40 % of its width) to drag into place."""
        if not self.state.has_image:
            return False
        changed = self._edited(self.state.place_template(load_model().template))
        if changed and self.state.view != "original":
            self.choose_view("original")          # where the landmarks can be dragged
        return changed

    # the solve -----------------------------------------------------------------------------------------------

    def request_solve(self, delay_ms: int | None = None) -> bool:
        """Solve the current landmarks after ``delay_ms`` (default :data:`SOLVE_DELAY_MS`); a running solve
        is cancelled. False when there is nothing to solve."""
        self._stop_solve()
        if self.state.request_solve() is None:
            self._refresh()
            return False
        self._solve_timer.start(SOLVE_DELAY_MS if delay_ms is None else int(delay_ms))
        self._refresh()
        return True

    def _stop_solve(self) -> None:
        self._solve_timer.stop()
        if self._job is not None:
            self._job.cancel()
            self._job = None

    @Slot()
    def _start_solve(self) -> None:
        args = self.state.begin_solve(self.state.solve_id)
        if args is None:
            return
        gen, sid, image, landmarks = args
        job = SolveJob(gen, sid, image, landmarks, self._solve_signals, method=self.state.method)
        self._job = job
        self._jobs = [j for j in self._jobs if not j.done] + [job]
        self._pool.start(job)
        self._refresh()

    def cancel_solve(self) -> bool:
        """Stop the solve (the worker stops at its next stage); the window stays usable."""
        gen = self.state.generation
        self._stop_solve()
        if not self.state.cancel_solve():
            return False
        self._refresh()
        self.solve_done.emit(gen)
        return True

    @Slot(int, int, str, float)
    def _on_progress(self, generation: int, solve_id: int, stage: str, fraction: float) -> None:
        if self.state.set_progress(generation, solve_id, stage, fraction):
            self._refresh_progress()

    @Slot(int, int, object, object)
    def _on_solved(self, generation: int, solve_id: int, decomposition, maps) -> None:
        if not self.state.set_decomposition(generation, solve_id, decomposition, maps):
            return              # a result for an image or landmarks that were replaced meanwhile
        self._job = None
        if self.gl_view is not None:
            self.gl_view.set_maps(maps)
        self.panel.refresh()
        self._show_frame()
        self.solve_done.emit(generation)

    @Slot(int, int, str)
    def _on_solve_failed(self, generation: int, solve_id: int, message: str) -> None:
        if not self.state.set_solve_error(generation, solve_id, message):
            return
        self._job = None
        self._show_frame()
        self.warn(f"solving failed: {message}")
        self.solve_done.emit(generation)

    @Slot(int, int)
    def _on_solve_cancelled(self, generation: int, solve_id: int) -> None:
        if self.state.set_cancelled(generation, solve_id):
            self._job = None
            self._refresh()
            self.solve_done.emit(generation)

    # frames --------------------------------------------------------------------------------------------------

    def _frame_options(self) -> dict:
        return {"mode": self.state.maps.mode, "view": self.state.view, "split": self.state.split}

    def _show_frame(self) -> None:
        """Show the state's view and lighting: in the GL view, or rendered by the numpy reference on the
        render thread into the photo view (the photo itself before the solve and in the original view)."""
        st = self.state
        gl = self.gl_active
        if gl and st.solved and st.view != "original":
            self.gl_view.set_lighting(np.asarray(st.coefficients, dtype=np.float32))
            self.gl_view.set_view(**self._frame_options())
            if self.stack.currentWidget() is not self.gl_box:
                self.stack.setCurrentWidget(self.gl_box)
                QTimer.singleShot(500, self._check_gl)
        else:
            self.stack.setCurrentWidget(self.view)
            if st.has_image and (not st.solved or st.view == "original" or gl):
                self._frame_wanted += 1
                self._frame_shown = self._frame_wanted
                self.view.set_frame(st.image)
            elif st.solved:
                self._frame_wanted += 1
                self._render_next()
        self.view.set_landmarks_visible(not st.solved or st.view == "original")
        self._refresh()

    @property
    def gl_active(self) -> bool:
        """Whether frames go to the GL view (it exists and has not failed)."""
        return self.gl_view is not None and not self._gl_failed

    def _check_gl(self) -> None:
        """After the GL view was shown: if its context or drawing failed, fall back to numpy frames."""
        if self.gl_view is not None and not self._gl_failed and self.gl_view.gl_error is not None:
            self._gl_failed = True
            self.warn(f"{self.gl_view.gl_error}; showing frames rendered without OpenGL")
            self._show_frame()

    def _render_next(self) -> None:
        """Start the newest wanted frame unless one is being rendered (then it follows that one)."""
        st = self.state
        if self._frame_running is not None or self._frame_shown >= self._frame_wanted or not st.solved:
            return
        fid = self._frame_wanted
        self._frame_running = fid
        self._render_pool.start(FrameJob(fid, st.maps, st.coefficients, self._frame_options(),
                                         self._frame_signals))

    @Slot(int, object)
    def _on_frame(self, frame_id: int, frame) -> None:
        self._frame_running = None
        if frame_id == self._frame_wanted:
            self._frame_shown = frame_id
            self.view.set_frame(frame)
            self.frame_done.emit()
        else:
            self._render_next()

    @Slot(int, str)
    def _on_frame_failed(self, frame_id: int, message: str) -> None:
        self._frame_running = None
        if frame_id == self._frame_wanted:
            self._frame_shown = frame_id
            self.warn(f"rendering failed: {message}")
            self.frame_done.emit()
        else:
            self._render_next()

    @property
    def frame_pending(self) -> bool:
        return self._frame_shown < self._frame_wanted

    # lighting and view ---------------------------------------------------------------------------------------

    def reset_lighting(self) -> None:
        """Back to the lighting estimated from the photo."""
        if self.state.lighting.solved:
            self.state.lighting.reset()
            self.panel.refresh()
            self._show_frame()

    def choose_view(self, view: str) -> None:
        self.state.set_view(view)
        self._show_frame()

    def set_split(self, fraction: float) -> None:
        """Move the split view's divider (fraction of the width showing the photo)."""
        self.state.set_split(fraction)
        if self.state.view == "split":
            self._show_frame()

    # status --------------------------------------------------------------------------------------------------

    def _refresh_progress(self) -> None:
        st = self.state
        running = st.solving
        self.progress.setVisible(running)
        self.cancel_button.setVisible(running)
        self.cancel_action.setEnabled(running)
        if running:
            stage = st.solve_stage or "waiting"
            pct = round(100 * st.solve_fraction)
            self.progress.setValue(pct)
            self.progress.setFormat(f"{stage} {pct} %")

    def _refresh(self) -> None:
        st = self.state
        self.faces_label.setText(st.faces_text())
        self.size_label.setText(st.size_text())
        title = st.name if self.project_file is None else f"{self.project_file.name} ({st.name})"
        self.setWindowTitle(f"{title} \u2014 relight" if st.has_image and st.name else "relight")
        self.panel.set_enabled_for(st.solved)
        self._refresh_progress()
        for w in (self.view_combo,):
            w.blockSignals(True)
            w.setCurrentText(st.view)
            w.blockSignals(False)
        self.view_actions[st.view].setChecked(True)
        self.split_action.setVisible(st.view == "split")
        self.split_slider.blockSignals(True)
        self.split_slider.setValue(round(st.split * 100))
        self.split_slider.blockSignals(False)
        self.undo_action.setEnabled(st.can_undo)
        self.redo_action.setEnabled(st.can_redo)
        self.reset_landmarks_action.setEnabled(st.edited)
        self.place_action.setEnabled(st.has_image and st.faces is not None)
        self.solve_action.setEnabled(st.landmarks is not None)
        self.export_action.setEnabled(st.solved)
        self.export_maps_action.setEnabled(st.solved)
        self.save_action.setEnabled(st.landmarks is not None)
        self.save_as_action.setEnabled(st.landmarks is not None)
        self.reset_lighting_action.setEnabled(st.solved)
        self._refresh_faces()

    def _refresh_faces(self) -> None:
        st, b = self.state, self.banner
        faces = st.faces or []
        key = (st.generation, len(faces), st.face_index, st.has_image and st.faces == [])
        if key == getattr(self, "_faces_key", None):
            return                      # unchanged (this runs after every frame)
        self._faces_key = key
        self.face_menu.clear()
        for i in range(len(faces)):
            act = self.face_menu.addAction(f"Face {i + 1}")
            act.setCheckable(True)
            act.setChecked(i == st.face_index)
            act.triggered.connect(lambda checked=False, i=i: self.pick_face(i))
        self.face_menu.setEnabled(len(faces) > 1)
        b.face_combo.blockSignals(True)
        b.face_combo.clear()
        b.face_combo.addItems([f"Face {i + 1}" for i in range(len(faces))])
        b.face_combo.setCurrentIndex(st.face_index if st.face_index is not None and st.face_index >= 0 else -1)
        b.face_combo.blockSignals(False)
        if st.has_image and st.faces == [] and st.face_index is None:
            b.label.setText(f"No face was found in {st.name or 'this image'}. Place the face model's mean "
                            "landmarks and drag them onto the face to solve it.")
            b.place_button.show()
            b.face_combo.hide()
            b.show()
        elif len(faces) > 1:
            picked = st.face_index is not None and st.face_index >= 0
            who = f"face {st.face_index + 1}" if picked else "edited landmarks"
            b.label.setText(f"{len(faces)} faces found; solving {who}. Click another face's orange landmarks "
                            "(View \u25b8 Original) or pick it here:")
            b.place_button.hide()
            b.face_combo.show()
            b.show()
        else:
            b.hide()

    def status_text(self) -> str:
        return self.faces_label.text()

    # waiting (tests, --screenshot) ---------------------------------------------------------------------------

    def wait_for_detection(self, timeout_ms: int = 120_000) -> bool:
        """Run the event loop until the current image's detection is done; False on timeout."""
        return self._wait((self.detection_done,), lambda: self.state.detecting, timeout_ms)

    def wait_until_idle(self, timeout_ms: int = 180_000) -> bool:
        """Run the event loop until detection, the solve and the frame of the current image are done;
        False on timeout."""
        return self._wait((self.solve_done, self.frame_done), lambda: self.state.busy or self.frame_pending,
                          timeout_ms)

    def wait_for_frame(self, timeout_ms: int = 60_000) -> bool:
        """Run the event loop until the newest frame is shown; False on timeout."""
        return self._wait((self.frame_done,), lambda: self.frame_pending, timeout_ms)

    def _wait(self, signals, pending, timeout_ms: int) -> bool:
        """Run the event loop while ``pending()``, waking on any of ``signals``; False if still pending at
        the timeout."""
        if not pending():
            return True
        loop = QEventLoop()
        for s in signals:
            s.connect(loop.quit)
        timer = QTimer()
        timer.setSingleShot(True)
        timer.timeout.connect(loop.quit)
        timer.start(timeout_ms)
        try:
            while pending() and timer.isActive():
                loop.exec()
        finally:
            for s in signals:
                s.disconnect(loop.quit)
            timer.stop()
        return not pending()

    # project files -------------------------------------------------------------------------------------------

    def project(self) -> Project:
        st = self.state
        return Project(image=st.path, landmarks=st.landmarks, face=st.face_index,
                       lighting=st.lighting_dict() or {}, view=st.view, split=st.split)

    def save_project(self, path) -> Path:
        """Write the project (image path, landmarks, lighting, view) to ``path`` (``.relight.json``).
        Raises :class:`RelightError` (nothing written) when there is nothing to save or it would
        overwrite the photo."""
        if self.state.landmarks is None:
            raise RelightError("nothing to save: no landmarks yet")
        out = save_project(path, self.project())
        self.project_file = out
        self._last_dir = str(out.parent)
        self.add_recent(out)
        self._refresh()
        return out

    def _attempt(self, action, *args, done: str = "wrote {}") -> bool:
        """Run a file action of a menu; a failure is a one-line warning, success a status message."""
        try:
            out = action(*args)
        except (RelightError, ImageError, OSError) as exc:
            self.warn(one_line(exc))
            return False
        self.statusBar().showMessage(done.format(out), 4000)
        return True

    def _save_or_warn(self, path) -> bool:
        return self._attempt(self.save_project, path, done="saved {}")

    def save_project_now(self) -> bool:
        if self.project_file is not None:
            return self._save_or_warn(self.project_file)
        return self.save_project_dialog()

    def save_project_dialog(self) -> bool:
        st = self.state
        stem = st.path.stem if st.path is not None else "sample"
        start = str(Path(self._last_dir) / f"{stem}{PROJECT_SUFFIX}")
        path, _ = QFileDialog.getSaveFileName(self, "Save project", start, PROJECT_FILTER)
        return bool(path) and self._save_or_warn(project_path(path))

    def open_project(self, path) -> bool:
        """Open a ``.relight.json`` project: its image, landmarks (solved without waiting for an edit),
        lighting (applied after the solve) and view. A bad file: a one-line warning, nothing changes."""
        try:
            proj = load_project(path)
            if proj.image is None:
                from relight_app.demo import sample_portrait

                image, info, name = sample_portrait(), None, SAMPLE_NAME
            else:
                from solver.io import read_image

                image, info = read_image(proj.image)
                name = None
        except (RelightError, ImageError, OSError) as exc:
            self.warn(one_line(exc))
            return False
        self.set_image(image, proj.image, info, name)
        st = self.state
        st.pending_landmarks = proj.landmarks
        st.pending_face = proj.face
        st.pending_lighting = proj.lighting or None
        st.set_view(proj.view)
        st.set_split(proj.split)
        self.project_file = Path(path)
        self._last_dir = str(Path(path).parent)
        self.add_recent(path)
        self._show_frame()
        return True

    # export --------------------------------------------------------------------------------------------------

    def export_relit(self, path) -> Path:
        """Write the relit photo at full resolution: the pixels ``relight run`` writes for this lighting and
        these landmarks (:func:`relight_app.export.render_relit`, the input's layout and bit depth via
        :func:`relight_app.export.write_output`). Refuses to overwrite the photo. Raises :class:`RelightError`."""
        from relight_app.export import render_relit, write_output
        from solver.io import write_image

        st = self.state
        if not st.solved:
            raise RelightError("nothing to export: no face has been solved yet")
        path = Path(path)
        if st.path is not None and same_file(path, st.path):
            raise RelightError(f"cannot write {path}: it is the input image; refusing to overwrite an input")
        image = render_relit(st.decomposition, st.coefficients, renderer="auto")
        if st.info is not None:
            for note in write_output(path, image, st.info, quality=95, overwrite=True, protect=[st.path]):
                self.statusBar().showMessage(note, 6000)
        else:
            write_image(path, image, overwrite=True)
        return path

    def export_maps(self, folder, overwrite: bool = False) -> list[Path]:
        """Write what ``relight run --save-maps`` writes (:func:`relight_app.maps.save_maps`) into ``folder``."""
        from relight_app.maps import save_maps

        st = self.state
        if not st.solved:
            raise RelightError("nothing to export: no face has been solved yet")
        name = st.path.name if st.path is not None else "sample.png"
        protect = [st.path] if st.path is not None else []
        return save_maps(st.decomposition, load_model(), Path(folder), overwrite=overwrite, image_name=name,
                         protect=protect)

    def export_relit_dialog(self) -> bool:
        st = self.state
        stem = st.path.stem if st.path is not None else "sample"
        suffix = st.path.suffix if st.path is not None else ".png"
        start = str(Path(self._last_dir) / f"{stem}_relit{suffix}")
        path, _ = QFileDialog.getSaveFileName(self, "Export relit image", start, EXPORT_FILTER)
        return bool(path) and self._attempt(self.export_relit, path)

    def export_maps_dialog(self) -> bool:
        from relight_app.maps import MAP_NAMES

        folder = QFileDialog.getExistingDirectory(self, "Export maps into folder", self._last_dir)
        if not folder:
            return False
        existing = [n for n in MAP_NAMES if (Path(folder) / n).exists()]
        overwrite = bool(existing) and self.confirm(f"{folder} already has {', '.join(existing[:3])}"
                                                    f"{'…' if len(existing) > 3 else ''}. Overwrite?")
        if existing and not overwrite:
            return False
        return self._attempt(self.export_maps, folder, overwrite, done=f"wrote the maps into {folder}")

    # window drag and drop (drops outside the view, e.g. on the status bar) -----------------------------------

    def dragEnterEvent(self, event) -> None:
        accept_file_drag(event)

    def dropEvent(self, event) -> None:
        path = take_dropped_file(event)
        if path:
            self.open_path(path)

    def closeEvent(self, event) -> None:
        self._stop_solve()
        self._pool.clear()   # drop queued runs; a running one stops at its next stage, its result ignored
        self._pool.waitForDone(30_000)   # ...before the signal objects it reports through go away
        self._render_pool.clear()
        self._render_pool.waitForDone(30_000)
        if self.gl_view is not None:
            self.gl_view.release()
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
        description="relight desktop app: open a photo, correct its landmarks, relight the face, export.")
    p.add_argument("image", nargs="?",
                   help=f"image or project (*{PROJECT_SUFFIX}) to open (default: the bundled sample portrait)")
    p.add_argument("--screenshot", metavar="OUT.png",
                   help="render the window after landmark detection and the solve, write it as PNG and exit")
    p.add_argument("--preset", metavar="NAME",
                   help="with --screenshot: relight with this lighting preset (relight presets) first")
    p.add_argument("--method", metavar="NAME",
                   help="fitting method of solver.decompose (default: the library's default)")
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
    if args.method is not None:
        from solver.decompose import METHODS

        if args.method not in METHODS:
            _err(f"unknown method {args.method!r}; available: {', '.join(METHODS)}")
            return EXIT_USAGE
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
        window.state.method = args.method
        try:
            if args.image is not None and args.image.lower().endswith(PROJECT_SUFFIX):
                if not window.open_project(args.image):
                    _err(window.warnings[-1])
                    return EXIT_IMAGE
            elif args.image is not None:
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
                if window.state.lighting.preset != args.preset:
                    _err(f"could not apply the preset {args.preset}")
                    return EXIT_FAIL
            if not window.wait_until_idle():
                _err("rendering timed out")
                return EXIT_FAIL
            app.processEvents()
            window.fit()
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
    window.state.method = args.method
    window.show()
    if args.image is not None:
        image_arg = args.image
        QTimer.singleShot(0, lambda: window.open_path(image_arg))
    else:
        window.load_sample()
    return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
