"""The desktop app's message widgets over a :class:`relight_app.state.viewer.ViewerState`, each subscribed
to the state's events: :class:`Banner` (no face found / several faces, with the face picker) and
:class:`StatusLine` (what is going on, the solve's stage with Cancel, the photo's size)."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QComboBox, QFrame, QHBoxLayout, QLabel, QProgressBar, QPushButton, QStatusBar

from relight_app.state.viewer import ViewerState

__all__ = ["Banner", "StatusLine"]


class Banner(QFrame):
    """A message line above the photo with an action button and the face picker (no modal dialog).

    Shown when no face was found ("Place landmark template") or several were (a combo of the faces). It
    also fills ``face_menu`` (Edit > Pick face) when given. ``face_picked(i)`` when the user picks face
    ``i`` in the combo or the menu."""

    face_picked = Signal(int)

    def __init__(self, state: ViewerState, face_menu=None, parent=None):
        super().__init__(parent)
        self.state = state
        self.face_menu = face_menu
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
        self.face_combo.activated.connect(self.face_picked)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(8, 4, 8, 4)
        lay.addWidget(self.label, 1)
        lay.addWidget(self.face_combo)
        lay.addWidget(self.place_button)
        self.hide()
        self._key = None
        for name in ("image", "faces", "landmarks"):
            getattr(state.events, name).connect(self.update_faces)
        self.update_faces()

    def text(self) -> str:
        return self.label.text() if self.isVisibleTo(self.parentWidget()) else ""

    def update_faces(self) -> None:
        """Show the state's faces: the picker's entries and the message, if any."""
        st = self.state
        faces = st.faces or []
        key = (st.generation, len(faces), st.face_index, st.has_image and st.faces == [])
        if key == self._key:
            return                      # unchanged (e.g. a landmark moved)
        self._key = key
        self._fill_menu(len(faces))
        self.face_combo.blockSignals(True)
        self.face_combo.clear()
        self.face_combo.addItems([f"Face {i + 1}" for i in range(len(faces))])
        self.face_combo.setCurrentIndex(st.face_index if st.face_index is not None and st.face_index >= 0 else -1)
        self.face_combo.blockSignals(False)
        if st.has_image and st.faces == [] and st.face_index is None:
            self.label.setText(f"No face was found in {st.name or 'this image'}. Place the face model's mean "
                               "landmarks and drag them onto the face to solve it.")
            self.place_button.show()
            self.face_combo.hide()
            self.show()
        elif len(faces) > 1:
            picked = st.face_index is not None and st.face_index >= 0
            who = f"face {st.face_index + 1}" if picked else "edited landmarks"
            self.label.setText(f"{len(faces)} faces found; solving {who}. Click another face's orange "
                               "landmarks (View \u25b8 Original) or pick it here:")
            self.place_button.hide()
            self.face_combo.show()
            self.show()
        else:
            self.hide()

    def _fill_menu(self, n: int) -> None:
        if self.face_menu is None:
            return
        self.face_menu.clear()
        for i in range(n):
            act = self.face_menu.addAction(f"Face {i + 1}")
            act.setCheckable(True)
            act.setChecked(i == self.state.face_index)
            act.triggered.connect(lambda checked=False, i=i: self.face_picked.emit(i))
        self.face_menu.setEnabled(n > 1)


class StatusLine:
    """The status bar's widgets: ``faces_label`` (:meth:`ViewerState.faces_text`), the solve's ``progress``
    ("stage NN %") and ``cancel_button`` while a solve is wanted, ``mode_label`` (the relight mode frames and
    exports use, :meth:`ViewerState.relight_mode_text`, once solved) and ``size_label``. The texts follow the
    signals of what they show (the photo, faces, landmarks, solve, relight mode and maps, and the lighting's
    label and modifiers, which the faces text names); the progress bar follows ``progress`` and ``solve``."""

    def __init__(self, state: ViewerState, bar: QStatusBar):
        self.state = state
        self.faces_label = QLabel()
        self.size_label = QLabel()
        self.mode_label = QLabel()
        self.mode_label.setToolTip("View \u25b8 Relight mode")
        self.progress = QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setMaximumWidth(220)
        self.progress.setTextVisible(True)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop the solve (Esc)")
        bar.addWidget(self.faces_label, 1)
        bar.addPermanentWidget(self.progress)
        bar.addPermanentWidget(self.cancel_button)
        bar.addPermanentWidget(self.mode_label)
        bar.addPermanentWidget(self.size_label)
        ev, lev = state.events, state.lighting.events
        for signal in (ev.image, ev.faces, ev.landmarks, ev.solve, ev.relight_mode, ev.maps, lev.preset,
                       lev.direction, lev.intensity, lev.color, lev.ambient):
            signal.connect(self.update_texts)
        for signal in (ev.image, ev.solve, ev.progress):
            signal.connect(self.update_progress)
        self.update()

    def update(self) -> None:
        """Show the state: the texts and the progress."""
        self.update_texts()
        self.update_progress()

    def update_texts(self) -> None:
        st = self.state
        self.faces_label.setText(st.faces_text())
        self.size_label.setText(st.size_text())
        self.mode_label.setText(st.relight_mode_text() if st.solved else "")

    def update_progress(self) -> None:
        st = self.state
        running = st.solving
        self.progress.setVisible(running)
        self.cancel_button.setVisible(running)
        if running:
            stage = st.solve_stage or "waiting"
            pct = round(100 * st.solve_fraction)
            self.progress.setValue(pct)
            self.progress.setFormat(f"{stage} {pct} %")
