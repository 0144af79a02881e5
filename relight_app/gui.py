"""The relight desktop app: open a photo, correct its 68 landmarks, solve in the background, relight, export.

``relight-app [IMAGE|PROJECT.relight.json] [--relight-mode M] [--screenshot OUT.png [--preset NAME]]``.
Without IMAGE the bundled sample portrait (scikit-image's astronaut) is opened. ``--screenshot`` waits for
detection, the solve and the first frame, writes the window as a PNG and exits (no dialogs; works with
``QT_QPA_PLATFORM=offscreen``). ``--relight-mode`` starts in that relight mode (View > Relight mode:
``hybrid``, the default for mrf, ``eq22``, the paper's Eq. 22, or ``ratio``, Eq. 16 of shbmm).

Layout (state apart from Qt, as in napari; each widget subscribes to the state's change events):

* :class:`relight_app.state.viewer.ViewerState` and :class:`relight_app.state.lighting.LightingState` --
  plain Python: the image, faces, the landmarks being solved with their undo history, the solve's status
  and result, the lighting and the view; they emit an event on each change.
* :class:`relight_app.widgets.solve_controller.SolveController` -- detection and the solve in the background
  (:mod:`relight_app.widgets.workers`), the debounce after landmark edits, Cancel, stale results dropped.
* :class:`relight_app.widgets.frames.FrameView` -- the photo with draggable landmark dots
  (:class:`relight_app.widgets.landmark_editor.ImageView`) and the relit frames: the GL
  :class:`relight_app.render.qt_view.RelightView` on a real windowing platform, numpy frames rendered on
  a worker thread otherwise (the ``offscreen`` platform: tests, ``--screenshot``).
* :class:`relight_app.widgets.lighting_panel.LightingPanel` -- the Relight dock;
  :mod:`relight_app.widgets.status` -- the banner and the status line.
* :class:`MainWindow` -- menus, toolbar, file dialogs, recent files (``QSettings``), project files, export.

Lighting changes only re-render, never re-solve.

Exit codes of :func:`main` follow ``relight``: 0 success, 1 anything else, 2 usage error,
4 unreadable image.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PySide6.QtCore import QBuffer, QByteArray, QEventLoop, QIODevice, QSettings, Qt, QTimer, Signal, Slot
from PySide6.QtGui import QAction, QActionGroup, QKeySequence
from PySide6.QtWidgets import (
    QApplication,
    QComboBox,
    QDockWidget,
    QFileDialog,
    QFrame,
    QLabel,
    QMainWindow,
    QMessageBox,
    QScrollArea,
    QSlider,
    QSpinBox,
    QToolBar,
    QVBoxLayout,
    QWidget,
)

from relight_app.demo import sample_portrait
from relight_app.export import write_output
from relight_app.maps import ALL_MAP_NAMES as MAP_NAMES
from relight_app.maps import save_maps
from relight_app.pipeline import render_delit, render_relit
from relight_app.state.viewer import read_photo
from relight_app.state.views import VIEWS
from solver import __version__, load_model
from solver.decompose import METHODS
from solver.errors import ImageError, ModelError, RelightError, one_line
from solver.io import atomic_write_bytes, same_file, write_image
from solver.presets import PRESETS
from solver.relight import get_mode

from .widgets.landmark_editor import (  # noqa: F401 - re-exported: the app's public names live here
    FACE_ROLE,
    INDEX_ROLE,
    LANDMARK_ROLE,
    ZOOM_STEP,
    ImageView,
    accept_file_drag,
    take_dropped_file,
    to_qimage,
)
from .project import SUFFIX as PROJECT_SUFFIX
from .project import Project, load_project, project_path, save_project
from .widgets.solve_controller import SOLVE_DELAY_MS, SolveController
from .state.lighting import ESTIMATED
from .state.viewer import (
    CANCELLED_TEXT,
    DETECTING_TEXT,
    MODE_NAMES,
    NO_FACE_TEXT,
    RELIGHT_MODES,
    SOLVING_TEXT,
    TEMPLATE_FACE,
    ViewerState,
)
from .widgets.files import EXPORT_FILTER, FILE_FILTER, IMAGE_SUFFIXES, PROJECT_FILTER
from .widgets.fit_banner import FitBanner
from .widgets.frames import FrameView
from .widgets.lighting_panel import LightingPanel
from .widgets.recent import MAX_RECENT, RecentFiles
from .widgets.status import Banner, StatusLine

__all__ = [
    "ViewerState", "ImageView", "MainWindow", "to_qimage", "main", "save_screenshot", "IMAGE_SUFFIXES",
    "FILE_FILTER", "ATTRIBUTIONS", "DEFAULT_SIZE", "LANDMARK_ROLE", "FACE_ROLE", "INDEX_ROLE", "LightingPanel",
    "ESTIMATED", "SOLVING_TEXT", "DETECTING_TEXT", "NO_FACE_TEXT", "CANCELLED_TEXT", "TEMPLATE_FACE", "VIEWS",
    "MAX_RECENT", "SOLVE_DELAY_MS", "settings", "RELIGHT_MODE_LABELS",
]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_FACE, EXIT_IMAGE, EXIT_MODEL = 0, 1, 2, 3, 4, 5

ATTRIBUTIONS = (
    "Sample portrait: NASA (public domain) via scikit-image. "
    "Face model built from the ICT Face Model Light (ICT-FaceKit, USC Institute for Creative Technologies, "
    "MIT License; Li et al. 2020) and the Extended Yale Face Database B (Georghiades, Belhumeur, Kriegman "
    "2001; Lee, Ho, Kriegman 2005). "
    "Landmarks: dlib (Kazemi & Sullivan 2014), iBUG 300-W 68-point model."
)

#: While waiting (:meth:`MainWindow.wait_until_idle` ...), how often the condition is checked besides the signals.
WAIT_POLL_MS = 50
#: Window size (width, height) on start and in ``--screenshot`` mode.
DEFAULT_SIZE = (1024, 768)
SAMPLE_NAME = "sample portrait (astronaut)"
#: View > Relight mode, in the menu's order: the relight modes' labels and tips (:data:`solver.relight.REGISTRY`).
RELIGHT_MODE_LABELS = {name: get_mode(name).label for name in RELIGHT_MODES}
RELIGHT_MODE_TIPS = {name: get_mode(name).tip for name in RELIGHT_MODES}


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
# the window

class MainWindow(QMainWindow):
    """The app window.

    Signals: ``detection_done(generation)`` when a detection run for the current image has finished
    (successfully or not); ``solve_done(generation)`` when the current solve request has ended (result,
    failure, cancel; or right after detection when there is nothing to solve); ``frame_done()`` when the
    newest frame is shown.

    Parts: ``state`` (:class:`ViewerState`), ``solver`` (:class:`SolveController`), ``frames``
    (:class:`FrameView`: ``view`` the photo view, ``gl_view`` / ``gl_box`` the GL view), ``panel`` (the
    Relight dock), ``banner``, ``status`` (:class:`StatusLine`), ``recent`` (:class:`RecentFiles`).
    """

    detection_done = Signal(int)
    solve_done = Signal(int)
    frame_done = Signal()

    def __init__(self, state: ViewerState | None = None, *, interactive: bool = True,
                 settings_store: QSettings | None = None, gl: bool | None = None):
        super().__init__()
        self.state = st = state if state is not None else ViewerState()
        self.interactive = interactive
        self.settings = settings_store if settings_store is not None else (settings() if interactive else None)
        self.recent = RecentFiles(self.settings, self.open_path)
        self.warnings: list[str] = []      # every message shown (or, non-interactive, not shown)
        self.errors: list[str] = []        # unexpected exceptions raised in slots (:func:`_slot_errors`)
        self.project_file: Path | None = None
        self._last_dir = str(Path.cwd())

        # background detection and solve
        self.solver = SolveController(st, self)
        self.solver.detection_done.connect(self.detection_done)
        self.solver.solve_done.connect(self.solve_done)
        self.solver.warning.connect(self.warn)

        # central area: banner over the photo / relit view
        self.frames = self.stack = FrameView(st, use_gl_view() if gl is None else bool(gl))
        self.frames.frame_done.connect(self.frame_done)
        self.frames.warning.connect(self.warn)
        self.view, self.gl_view, self.gl_box = self.frames.view, self.frames.gl_view, self.frames.gl_box
        self.view.fileDropped.connect(self.open_path)
        self.view.landmarkMoved.connect(self.move_landmark, Qt.ConnectionType.QueuedConnection)
        self.view.faceClicked.connect(self.pick_face, Qt.ConnectionType.QueuedConnection)
        self.view.strokePainted.connect(self.paint_stroke, Qt.ConnectionType.QueuedConnection)
        st.events.solve.connect(lambda status: status == "done" and self._show_matte())
        self._build_dock()
        self._build_menus()
        self._build_toolbar()
        self.banner = Banner(st, self.face_menu)
        self.banner.place_button.clicked.connect(self.place_template)
        self.banner.face_picked.connect(self.pick_face)
        self.fit_banner = FitBanner(st)
        central = QWidget()
        lay = QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.banner)
        lay.addWidget(self.fit_banner)
        lay.addWidget(self.frames, 1)
        self.setCentralWidget(central)
        self.setAcceptDrops(True)
        self.status = StatusLine(st, self.statusBar())
        self.status.cancel_button.clicked.connect(self.solver.cancel)
        self.faces_label, self.size_label = self.status.faces_label, self.status.size_label
        self.progress, self.cancel_button = self.status.progress, self.status.cancel_button

        ev = st.events         # the signals of what the menus, the toolbar and the title show
        for signal in (ev.image, ev.faces, ev.landmarks, ev.solve, ev.view, ev.split, ev.relight_mode, ev.scope,
                       ev.strokes):
            signal.connect(self._update_actions)
        self.resize(*DEFAULT_SIZE)
        self._update_actions()

    # building ------------------------------------------------------------------------------------------------

    def _build_dock(self) -> None:
        """The Relight dock: the lighting controls over the state's LightingState."""
        self.panel = LightingPanel(self.state.lighting)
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
        self.recent_menu.aboutToShow.connect(lambda: self.recent.fill(self.recent_menu))
        file_menu.addSeparator()
        self.save_action = self._action(file_menu, "&Save project", self.save_project_now, K.Save)
        self.save_as_action = self._action(file_menu, "Save project &as\u2026", self.save_project_dialog,
                                           K.SaveAs)
        file_menu.addSeparator()
        self.export_action = self._action(file_menu, "&Export relit image\u2026", self.export_relit_dialog,
                                          "Ctrl+E")
        self.export_delit_action = self._action(file_menu, "Export &delit image\u2026", self.export_delit_dialog)
        self.export_maps_action = self._action(file_menu, "Export &maps\u2026", self.export_maps_dialog,
                                               "Ctrl+Shift+E")
        file_menu.addSeparator()
        self.quit_action = self._action(file_menu, "&Quit", self.close, ["Ctrl+Q", K.Quit])

        edit_menu = bar.addMenu("&Edit")
        self.undo_action = self._action(edit_menu, "&Undo edit", self.undo, K.Undo)
        self.redo_action = self._action(edit_menu, "&Redo edit", self.redo, ["Ctrl+Shift+Z", K.Redo])
        edit_menu.addSeparator()
        self.reset_landmarks_action = self._action(edit_menu, "Reset landmarks to &detected",
                                                   self.reset_landmarks, "Ctrl+Shift+R")
        self.place_action = self._action(edit_menu, "&Place landmark template", self.place_template)
        self.face_menu = edit_menu.addMenu("Pick &face")
        edit_menu.addSeparator()
        self.brush_group = QActionGroup(self)
        self.brush_group.setExclusionPolicy(QActionGroup.ExclusionPolicy.ExclusiveOptional)
        self.brush_actions: dict[str, QAction] = {}
        for mode, label, key in (("add", "Matte brush: &add to the person", "B"),
                                 ("remove", "Matte brush: &remove from the person", "Shift+B")):
            act = self._action(edit_menu, label, lambda: self.set_brush(self._checked_brush()), key)
            act.setCheckable(True)
            act.setStatusTip("paint on the photo (the background is tinted red) to correct the person's matte; "
                             "Undo takes a stroke back")
            self.brush_group.addAction(act)
            self.brush_actions[mode] = act
        self.clear_strokes_action = self._action(edit_menu, "&Clear matte strokes", self.clear_strokes)
        edit_menu.addSeparator()
        self.solve_action = self._action(edit_menu, "&Solve again", lambda: self.solver.request(0), "Ctrl+R")
        self.cancel_action = self._action(edit_menu, "&Cancel solve", self.solver.cancel, "Esc")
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
        self.mode_menu = view_menu.addMenu("Relight &mode")
        self.mode_group = QActionGroup(self)
        self.mode_group.setExclusive(True)
        self.mode_actions: dict[str, QAction] = {}
        for mode, label in RELIGHT_MODE_LABELS.items():
            act = self._action(self.mode_menu, label, lambda m=mode: self.choose_relight_mode(m))
            act.setCheckable(True)
            act.setToolTip(RELIGHT_MODE_TIPS[mode])
            act.setStatusTip(RELIGHT_MODE_TIPS[mode])
            self.mode_group.addAction(act)
            self.mode_actions[mode] = act
        self.mode_menu.setToolTipsVisible(True)
        self.scope_action = self._action(view_menu, "Relight the whole &person",
                                         lambda: self.choose_scope("person" if self.scope_action.isChecked()
                                                                   else "face"))
        self.scope_action.setCheckable(True)
        self.scope_action.setStatusTip("on: the hair, ears, neck and shoulders in the person's matte take the new "
                                       "light too; off: the face only (no new solve)")
        view_menu.addSeparator()
        self.zoom_in_action = self._action(view_menu, "Zoom &in", lambda: self.frames.zoom(ZOOM_STEP), K.ZoomIn)
        self.zoom_out_action = self._action(view_menu, "Zoom &out", lambda: self.frames.zoom(1 / ZOOM_STEP),
                                           K.ZoomOut)
        self.fit_action = self._action(view_menu, "&Fit to window", self.frames.fit, "Ctrl+0")
        help_menu = bar.addMenu("&Help")
        self.about_action = self._action(help_menu, "&About relight", self.show_about)


    def _build_toolbar(self) -> None:
        tools = QToolBar("View", self)
        tools.setObjectName("view-toolbar")
        tools.setMovable(False)
        tools.addWidget(QLabel(" View "))
        self.view_combo = QComboBox()
        self.view_combo.addItems(list(VIEWS))
        self.view_combo.currentTextChanged.connect(self.choose_view)
        tools.addWidget(self.view_combo)
        tools.addWidget(QLabel(" Mode "))
        self.mode_combo = QComboBox()
        self.mode_combo.setToolTip("relight mode (View \u25b8 Relight mode)")
        for i, mode in enumerate(RELIGHT_MODE_LABELS):
            self.mode_combo.addItem(MODE_NAMES[mode], mode)
            self.mode_combo.setItemData(i, RELIGHT_MODE_LABELS[mode], Qt.ItemDataRole.ToolTipRole)
        self.mode_combo.currentIndexChanged.connect(
            lambda i: i >= 0 and self.choose_relight_mode(self.mode_combo.itemData(i)))
        tools.addWidget(self.mode_combo)
        self.split_slider = QSlider(Qt.Orientation.Horizontal)
        self.split_slider.setRange(0, 100)
        self.split_slider.setValue(50)
        self.split_slider.setMaximumWidth(160)
        self.split_slider.setToolTip("split view: photo on the left, relit on the right of this position")
        self.split_slider.valueChanged.connect(lambda v: self.state.set_split(v / 100.0))
        self.split_action = tools.addWidget(self.split_slider)
        tools.addSeparator()
        self.undo_action.setIconText("Undo")
        self.redo_action.setIconText("Redo")
        self.reset_landmarks_action.setIconText("Reset landmarks")
        tools.addAction(self.undo_action)
        tools.addAction(self.redo_action)
        tools.addAction(self.reset_landmarks_action)
        tools.addSeparator()
        self.brush_actions["add"].setIconText("Brush +")
        self.brush_actions["remove"].setIconText("Brush −")
        tools.addAction(self.brush_actions["add"])
        tools.addAction(self.brush_actions["remove"])
        self.brush_size = QSpinBox()
        self.brush_size.setRange(1, 2000)
        self.brush_size.setValue(12)
        self.brush_size.setSuffix(" px")
        self.brush_size.setToolTip("matte brush radius, in the photo's pixels (of the view's working copy for a "
                                   "large photo)")
        self.brush_size.valueChanged.connect(lambda v: self.view.set_brush(self.view.brush_mode, v))
        tools.addWidget(self.brush_size)
        self.addToolBar(tools)

    def about_text(self) -> str:
        working = self.state.working_text()
        shown = f"This photo is shown as a {working}.\n\n" if working else ""
        return (f"relight {__version__}\n\nRelight a human face from a single photograph.\n\n{shown}"
                f"{ATTRIBUTIONS}")

    def show_about(self) -> None:
        QMessageBox.about(self, "About relight", self.about_text())

    # messages ------------------------------------------------------------------------------------------------

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        if self.interactive:
            QMessageBox.warning(self, "relight", message)

    def unexpected(self, exc: BaseException) -> None:
        """An exception no handler took (raised in a Qt slot, :func:`_slot_errors`): recorded in ``errors``
        and shown once as a one-line dialog."""
        message = f"unexpected error: {one_line(exc)}"
        self.errors.append(message)
        if message not in self.warnings:          # a slot failing on every paint: one dialog
            self.warn(message)

    def confirm(self, message: str) -> bool:
        """Ask a yes/no question (interactive only; otherwise no)."""
        if not self.interactive:
            return False
        answer = QMessageBox.question(self, "relight", message)
        return answer == QMessageBox.StandardButton.Yes

    def _update_actions(self, event=None) -> None:
        """After any change of the state: the menus' and toolbar's enabled and checked states, the title."""
        st = self.state
        title = st.name if self.project_file is None else f"{self.project_file.name} ({st.name})"
        self.setWindowTitle(f"{title} \u2014 relight" if st.has_image and st.name else "relight")
        self.cancel_action.setEnabled(st.solving)
        self.scope_action.setChecked(st.scope == "person")
        self.clear_strokes_action.setEnabled(bool(st.matte_strokes))
        for act in self.brush_actions.values():
            act.setEnabled(st.has_image)
        self.view_combo.blockSignals(True)
        self.view_combo.setCurrentText(st.view)
        self.view_combo.blockSignals(False)
        self.view_actions[st.view].setChecked(True)
        self.split_action.setVisible(st.view == "split")
        self.split_slider.blockSignals(True)
        self.split_slider.setValue(round(st.split * 100))
        self.split_slider.blockSignals(False)
        mode, offered = st.effective_relight_mode, st.offered_relight_modes
        self.mode_combo.blockSignals(True)
        for i, (m, act) in enumerate(self.mode_actions.items()):
            act.setEnabled(m in offered or m == mode)
            self.mode_combo.model().item(i).setEnabled(m in offered or m == mode)
        self.mode_actions[mode].setChecked(True)
        self.mode_combo.setCurrentIndex(list(self.mode_actions).index(mode))
        self.mode_combo.blockSignals(False)
        self.undo_action.setEnabled(st.can_undo)
        self.redo_action.setEnabled(st.can_redo)
        self.reset_landmarks_action.setEnabled(st.edited)
        self.place_action.setEnabled(st.has_image and st.faces is not None)
        for act in (self.solve_action, self.save_action, self.save_as_action):
            act.setEnabled(st.landmarks is not None)
        for act in (self.export_action, self.export_delit_action, self.export_maps_action, self.reset_lighting_action):
            act.setEnabled(st.solved)

    def status_text(self) -> str:
        return self.faces_label.text()

    def inputs(self) -> list[Path]:
        """The files the window has read: the photo, the project file and the photos whose lighting was
        matched (what no output may replace)."""
        return [p for p in (self.state.path, self.project_file, *self.panel.references) if p is not None]

    def refuse_input(self, path) -> None:
        """Raise :class:`RelightError` (one line) when ``path`` is one of :meth:`inputs`."""
        for p in self.inputs():
            if same_file(path, p):
                raise RelightError(f"cannot write {path}: it is the input {p}; refusing to overwrite an input")

    # loading -------------------------------------------------------------------------------------------------

    def load(self, path) -> None:
        """Read ``path`` and show it, starting detection. Raises :class:`ImageError`; on error the
        previous image stays."""
        path = Path(path)
        image, info, working = read_photo(path)
        self._last_dir = str(path.parent)
        self.project_file = None
        self.set_image(image, path, info, working=working)

    def set_image(self, image: np.ndarray, path=None, info=None, name: str | None = None, *, working=None) -> int:
        """Show an in-memory image (float [0, 1]) and start detecting its faces; returns the generation.
        ``working``: ``image`` is that working copy of a large photo (:func:`relight_app.state.viewer.read_photo`:
        the whole photo scaled down; the views, landmarks and solve are in its pixels, exports at full size)."""
        return self.state.set_image(image, path, info, name, working=working)

    def load_sample(self) -> int:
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
        self.recent.add(path)
        return True

    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open image or project", self._last_dir, FILE_FILTER)
        if path:
            self.open_path(path)

    # landmark editing (each edit re-solves: the SolveController subscribes to the state) ---------------------

    @Slot(int, float, float)
    def move_landmark(self, index: int, x: float, y: float) -> bool:
        """Landmark ``index`` of the solved set dragged to ``(x, y)`` (image pixels)."""
        return self.state.move_landmark(index, x, y)

    def undo(self) -> bool:
        return self.state.undo()

    def redo(self) -> bool:
        return self.state.redo()

    def reset_landmarks(self) -> bool:
        return self.state.reset_landmarks()

    @Slot(int)
    def pick_face(self, i: int) -> bool:
        """Solve detected face ``i`` (0-based) instead."""
        try:
            return self.state.pick_face(i)
        except RelightError as exc:
            self.warn(str(exc))
            return False

    def place_template(self) -> bool:
        """Put the face model's mean landmarks on the photo's centre (40 % of its width) to drag into place."""
        if not self.state.has_image:
            return False
        changed = self.state.place_template(load_model().template)
        if changed and self.state.view != "original":
            self.choose_view("original")          # where the landmarks can be dragged
        return changed

    # lighting and view ---------------------------------------------------------------------------------------

    def reset_lighting(self) -> None:
        """Back to the lighting estimated from the photo."""
        if self.state.lighting.solved:
            self.state.lighting.reset()

    def choose_view(self, view: str) -> None:
        self.state.set_view(view)

    def choose_relight_mode(self, mode: str | None) -> bool:
        """Relight in ``mode`` (View > Relight mode; :meth:`ViewerState.set_relight_mode`): the relit views
        and the export use it once its maps are built (in the background). A mode the decomposition cannot
        relight in is a one-line warning, and nothing changes."""
        try:
            return self.state.set_relight_mode(mode)
        except RelightError as exc:
            self.warn(one_line(exc))
            self._update_actions()            # the menu and combo back to the mode in use
            return False

    def _checked_brush(self) -> str | None:
        act = self.brush_group.checkedAction()
        return next((m for m, a in self.brush_actions.items() if a is act), None)

    def set_brush(self, mode: str | None) -> None:
        """The matte brush (Edit ▸ Matte brush, B / Shift+B): ``"add"`` or ``"remove"`` paints strokes on the
        photo view over the person's matte (shown tinted; the view switches to the original photo), None
        ends it."""
        for m, act in self.brush_actions.items():
            act.setChecked(m == mode)
        self.view.set_brush(mode, self.brush_size.value())
        if mode is not None:
            self.choose_view("original")
            self._show_matte()

    def _show_matte(self) -> None:
        d = self.state.decomposition
        alpha = None if d is None else d.person_alpha
        self.view.set_matte(alpha if alpha is not None and alpha.shape == self.state.image.shape[:2] else None)

    def paint_stroke(self, mode: str, radius: float, points: list) -> bool:
        """One brush stroke on the matte (:meth:`ViewerState.add_stroke`; one undo step): the person is relit
        with it (no new solve). A bad stroke is a one-line warning."""
        try:
            return self.state.add_stroke({"mode": mode, "radius": float(radius), "points": points})
        except ValueError as exc:
            self.warn(one_line(exc))
            return False

    def clear_strokes(self) -> bool:
        """Edit ▸ Clear matte strokes: the automatic matte again (one undo step)."""
        return self.state.clear_strokes()

    def choose_scope(self, scope: str) -> bool:
        """Relight ``scope`` (View > Relight the whole person: ``"person"`` or ``"face"``;
        :meth:`ViewerState.set_scope`): the decomposition in hand is re-scoped (no new solve)."""
        try:
            return self.state.set_scope(scope)
        except ValueError as exc:
            self.warn(one_line(exc))
            return False
        finally:
            self._update_actions()

    # waiting (tests, --screenshot) ---------------------------------------------------------------------------

    def wait_for_detection(self, timeout_ms: int = 120_000) -> bool:
        """Run the event loop until the current image's detection is done; False on timeout."""
        return self._wait((self.detection_done,), lambda: self.state.detecting, timeout_ms)

    def wait_until_idle(self, timeout_ms: int = 180_000) -> bool:
        """Run the event loop until detection, the solve and the frame of the current image are done;
        False on timeout."""
        return self._wait((self.solve_done, self.frame_done), lambda: self.state.busy or self.frames.pending,
                          timeout_ms)

    def wait_for_frame(self, timeout_ms: int = 60_000) -> bool:
        """Run the event loop until the newest frame is shown; False on timeout."""
        return self._wait((self.frame_done,), lambda: self.frames.pending, timeout_ms)

    def _wait(self, signals, pending, timeout_ms: int) -> bool:
        """Run the event loop while ``pending()``, waking on any of ``signals``; False if still pending at
        the timeout. ``pending()`` is also polled every :data:`WAIT_POLL_MS`: a signal that never comes (a
        slot that raised before emitting it) cannot keep the wait going once nothing is pending."""
        if not pending():
            return True
        loop = QEventLoop()
        for s in signals:
            s.connect(loop.quit)
        timer = QTimer()
        timer.setSingleShot(True)
        timer.timeout.connect(loop.quit)
        timer.start(timeout_ms)
        poll = QTimer()
        poll.timeout.connect(lambda: pending() or loop.quit())
        poll.start(WAIT_POLL_MS)
        try:
            while pending() and timer.isActive():
                loop.exec()
        finally:
            for s in signals:
                s.disconnect(loop.quit)
            timer.stop()
            poll.stop()
        return not pending()

    # project files -------------------------------------------------------------------------------------------

    def project(self) -> Project:
        """The project of the window (landmarks in the photo's own pixels, also for a large photo shown as a
        working copy: ``relight run --landmarks PROJECT`` reads them)."""
        st = self.state
        return Project(image=st.path, landmarks=st.full_landmarks, face=st.face_index,
                       lighting=st.lighting_dict() or {}, view=st.view, split=st.split,
                       relight_mode=st.relight_mode, scope=st.scope,
                       matte_strokes=st.strokes_between(st.matte_strokes, "full"))

    def save_project(self, path) -> Path:
        """Write the project (image path, landmarks, lighting, view, relight mode) to ``path`` (``.relight.json``).
        Raises :class:`RelightError` (nothing written) when there is nothing to save or it would
        overwrite the photo."""
        if self.state.landmarks is None:
            raise RelightError("nothing to save: no landmarks yet")
        out = save_project(path, self.project())
        self.project_file = out
        self._last_dir = str(out.parent)
        self.recent.add(out)
        self._update_actions()            # the title names the project
        return out

    def _attempt(self, action, *args, done: str = "wrote {}") -> bool:
        """Run a file action of a menu; a failure is a one-line warning, success a status message."""
        try:
            out = action(*args)
        except (RelightError, ImageError, OSError, MemoryError) as exc:     # out of memory: a dialog too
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
            self.show_project(load_project(path), path)
        except (RelightError, ImageError, OSError) as exc:
            self.warn(one_line(exc))
            return False
        return True

    def show_project(self, proj: Project, path) -> None:
        """Show a project read from ``path`` (:func:`relight_app.project.load_project`): read its photo
        (:class:`ImageError` when it cannot be, and nothing changes), then landmarks, lighting, view and
        relight mode (absent: the default; one the solve cannot relight in falls back to the default)."""
        if proj.image is None:
            image, info, name, working = sample_portrait(), None, SAMPLE_NAME, None
        else:
            image, info, working = read_photo(proj.image)
            name = None
        self.set_image(image, proj.image, info, name, working=working)
        st = self.state
        st.pending_landmarks = st.to_view(proj.landmarks)      # saved in the photo's pixels
        st.pending_face = proj.face
        st.pending_lighting = proj.lighting or None
        st.set_view(proj.view)
        st.set_split(proj.split)
        st.set_relight_mode(proj.relight_mode)
        st.set_scope(proj.scope, st.strokes_between(proj.matte_strokes, "view"))
        self.project_file = Path(path)
        self._last_dir = str(Path(path).parent)
        self.recent.add(path)
        self._update_actions()

    # export --------------------------------------------------------------------------------------------------

    def export_relit(self, path) -> Path:
        """Write the relit photo at full resolution: the pixels ``relight run --relight-mode M`` writes for
        this lighting, these landmarks and the relight mode in use (:attr:`ViewerState.effective_relight_mode`;
        :func:`relight_app.pipeline.render_relit`, the input's layout and bit depth via
        :func:`relight_app.export.write_output`). Refuses to overwrite the photo or the project file
        (:meth:`inputs`). A large photo shown as a working copy is exported at its full size (the working copy's
        relit frame carried to the photo band by band, :func:`solver.working.full_resolution`). Raises
        :class:`RelightError`."""
        st = self.state
        if not st.solved:
            raise RelightError("nothing to export: no face has been solved yet")
        path = Path(path)
        self.refuse_input(path)
        image = render_relit(st.decomposition, st.coefficients, renderer="auto", mode=st.effective_relight_mode)
        return self._write_export(path, image)

    def export_delit(self, path) -> Path:
        """Write the delit photo at full resolution: what ``relight delight`` writes for these landmarks
        (:func:`relight_app.pipeline.render_delit`; a large photo's working copy carried to the full photo),
        atomically, in the input's layout and bit depth; never over an input (:meth:`inputs`). Raises
        :class:`RelightError`."""
        st = self.state
        if not st.solved:
            raise RelightError("nothing to export: no face has been solved yet")
        path = Path(path)
        self.refuse_input(path)
        return self._write_export(path, render_delit(st.decomposition))

    def _write_export(self, path: Path, image) -> Path:
        if self.state.info is not None:
            for note in write_output(path, image, self.state.info, quality=95, overwrite=True,
                                     protect=self.inputs()):
                self.statusBar().showMessage(note, 6000)
        else:
            write_image(path, image, overwrite=True, protect=self.inputs())
        return path

    def export_maps(self, folder, overwrite: bool = False) -> list[Path]:
        """Write what ``relight run --save-maps`` writes (:func:`relight_app.maps.save_maps`) into ``folder``;
        never over the photo or the project file (:meth:`inputs`)."""
        st = self.state
        if not st.solved:
            raise RelightError("nothing to export: no face has been solved yet")
        name = st.path.name if st.path is not None else "sample.png"
        return save_maps(st.decomposition, load_model(), Path(folder), overwrite=overwrite, image_name=name,
                         protect=self.inputs())

    def export_relit_dialog(self) -> bool:
        st = self.state
        stem = st.path.stem if st.path is not None else "sample"
        suffix = st.path.suffix if st.path is not None else ".png"
        start = str(Path(self._last_dir) / f"{stem}_relit{suffix}")
        path, _ = QFileDialog.getSaveFileName(self, "Export relit image", start, EXPORT_FILTER)
        return bool(path) and self._attempt(self.export_relit, path)

    def export_delit_dialog(self) -> bool:
        st = self.state
        stem = st.path.stem if st.path is not None else "sample"
        suffix = st.path.suffix if st.path is not None else ".png"
        start = str(Path(self._last_dir) / f"{stem}_delit{suffix}")
        path, _ = QFileDialog.getSaveFileName(self, "Export delit image", start, EXPORT_FILTER)
        return bool(path) and self._attempt(self.export_delit, path)

    def export_maps_dialog(self) -> bool:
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
        self.solver.shutdown()     # a running solve stops at its next stage, its result ignored
        self.frames.shutdown()
        super().closeEvent(event)


# --------------------------------------------------------------------------------------------------------------
# screenshot and entry point

def save_screenshot(window: MainWindow, out) -> Path:
    """Render ``window`` and write it as PNG to ``out`` atomically (:func:`solver.io.atomic_write_bytes`).
    Raises :class:`RelightError` (nothing written) when ``out`` is one of the window's inputs."""
    out = Path(out)
    window.refuse_input(out)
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
    p.add_argument("--model", metavar="FILE.npz",
                   help="face model .npz (default: the shipped one, resources/face_model.npz)")
    p.add_argument("--relight-mode", choices=RELIGHT_MODES, default=None,
                   help="relight mode (View > Relight mode; overrides a project's): hybrid (the default for mrf), "
                        "eq22 (the paper's Eq. 22), ratio (Eq. 16, the only one of --method shbmm)")
    p.add_argument("--version", action="version", version=f"relight-app {__version__}")
    return p


def _start_mode(window: MainWindow, mode: str | None) -> None:
    """``--relight-mode``: after the photo or project was opened (a project's own mode is overridden)."""
    if mode is not None:
        window.choose_relight_mode(mode)


def _err(message: str) -> None:
    print(f"relight-app: error: {message}", file=sys.stderr)


@contextmanager
def _slot_errors(window: MainWindow):
    """While the app runs, ``sys.excepthook`` takes the exceptions raised in Qt slots (PySide6 hands them
    to it and carries on): the traceback goes to stderr and :meth:`MainWindow.unexpected` records the
    error and shows it as a one-line dialog (``--screenshot`` exits 1 with it)."""
    previous = sys.excepthook

    def hook(kind, exc, tb):
        traceback.print_exception(kind, exc, tb)
        window.unexpected(exc)

    sys.excepthook = hook
    try:
        yield
    finally:
        sys.excepthook = previous


def _screenshot(app, args, out: Path) -> int:
    """``--screenshot``: open, wait for detection, the solve (and ``--preset``) and the frame, write the window.
    A bad project file or an output that is one of the inputs (the photo, the project, the project's
    photo) is a usage error (2), an unreadable photo 4, before anything is solved."""
    window = MainWindow(interactive=False)
    window.state.method, window.state.model = args.method, args.model
    try:
        with _slot_errors(window):
            code = _open_for_screenshot(window, args, out)
            if code is None and args.relight_mode is not None:
                window.state.set_relight_mode(args.relight_mode)     # checked against the method in main
            if code is None:
                code = _wait_and_save(app, window, args, out)
        if code == EXIT_OK and window.errors:
            _err(window.errors[0])
            code = EXIT_FAIL
        return code
    finally:
        window.close()
        window.deleteLater()


def _open_for_screenshot(window: MainWindow, args, out: Path) -> int | None:
    """Open ``args.image`` (a photo, a project, or the sample) in ``window``; an exit code on failure."""
    image = args.image
    if image is not None and image.lower().endswith(PROJECT_SUFFIX):
        try:
            proj = load_project(image)
        except RelightError as exc:
            _err(one_line(exc))
            return EXIT_USAGE
        if proj.image is not None and same_file(out, proj.image):
            _err(f"refusing to overwrite the project's photo {proj.image} with the screenshot")
            return EXIT_USAGE
        try:
            window.show_project(proj, image)
        except (ImageError, OSError) as exc:
            _err(one_line(exc))
            return EXIT_IMAGE
    elif image is not None:
        try:
            window.load(image)
        except ImageError as exc:
            _err(str(exc))
            return EXIT_IMAGE
    else:
        window.load_sample()
    return None


def _wait_and_save(app, window: MainWindow, args, out: Path) -> int:
    """Wait for detection, the solve, ``--preset`` and the frame; write the screenshot."""
    window.show()
    if not window.wait_for_detection():
        _err("landmark detection timed out")
        return EXIT_FAIL
    if window.state.detection_error is not None:
        _err(f"landmark detection failed: {window.state.detection_error}")
        return EXIT_FAIL
    if window.state.face_error is not None:      # the project's face is not in the photo: as `relight --face`
        _err(window.state.face_error)
        return EXIT_USAGE
    if window.state.landmarks is None:           # no face found and none placed: as `relight` (exit 3)
        _err("no face found in the image")
        return EXIT_NO_FACE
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
    if window.errors:
        _err(window.errors[0])
        return EXIT_FAIL
    app.processEvents()
    window.frames.fit()
    app.processEvents()
    try:
        save_screenshot(window, out)
    except (ImageError, OSError) as exc:
        _err(one_line(exc))
        return EXIT_FAIL
    except RelightError as exc:      # one of the inputs (refuse_input)
        _err(one_line(exc))
        return EXIT_USAGE
    print(f"wrote {out} ({window.state.faces_text()})")
    return EXIT_OK


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:       # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)

    out = None
    if args.method is not None:
        if args.method not in METHODS:
            _err(f"unknown method {args.method!r}; available: {', '.join(METHODS)}")
            return EXIT_USAGE
    if args.relight_mode is not None and args.method == "shbmm" and args.relight_mode != "ratio":
        _err(f"--relight-mode {args.relight_mode} needs --method mrf (shbmm relights by its ratio, Eq. 16)")
        return EXIT_USAGE
    if args.model is not None:
        try:
            args.model = load_model(args.model)
        except ModelError as exc:
            _err(one_line(exc))
            return EXIT_MODEL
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
        return _screenshot(app, args, out)

    window = MainWindow(interactive=True)
    window.state.method, window.state.model = args.method, args.model
    window.show()
    if args.image is not None:
        image_arg = args.image
        QTimer.singleShot(0, lambda: window.open_path(image_arg) and _start_mode(window, args.relight_mode))
    else:
        window.load_sample()
        _start_mode(window, args.relight_mode)
    with _slot_errors(window):
        return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
