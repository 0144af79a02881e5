"""The Relight dock of the desktop app (PySide6): :class:`LightingPanel` and its :class:`LightGizmo`, views of
a :class:`relight_app.state.lighting.LightingState`.

**The panel.** :class:`LightingPanel` (PySide6) edits a :class:`LightingState`: a light-direction gizmo
(:class:`LightGizmo`: a sphere shaded by :func:`solver.sh.irradiance` with the *current* coefficients,
so it previews the lighting, and a handle at the direction), intensity and ambient sliders, a colour
button, the preset combo, "Reset to estimated lighting", "Match lighting of another photo..." (the
photo's lighting by :func:`solver.estimate_lighting` in a worker thread), "Linked channels" and the 27
coefficient sliders (collapsible, in a scroll area; in linked mode one slider per row moves its three
channels and shows their mean). Every slider tracks during a drag. Ranges: intensity 0-300 %, ambient
0-100 %; each coefficient slider spans ``+-SH_RANGE_FACTOR * m`` in ``2 * SH_STEPS`` steps, ``m`` the
largest of the photo's 27 estimated coefficients (normally h1) or of the base light as it was last set
(a preset, a matched photo), whichever is larger -- so the range stays put while coefficients are
dragged. A value outside its slider (e.g. at high intensity) leaves the slider at its end and the label
shows the true value.

Gizmo geometry (:func:`direction_from_disc`, :func:`disc_from_direction`): in units of the sphere's
radius, a point ``(u, v)`` (u right, v up) inside the disc is the visible front hemisphere,
``(u, v, sqrt(1 - u^2 - v^2))``; a ring of width ``GIZMO_RIM`` around it reaches the back hemisphere:
at ``rho = 1 + GIZMO_RIM t`` (t in [0, 1]) the direction is ``(u, v)/rho`` in azimuth at polar angle
``(1 + t) pi/2`` from the viewer, so the rim is ``z = 0`` and the ring's outer edge directly behind the
head (points further out clamp to it). The handle is drawn filled in front, hollow behind. With the
keyboard focus, the arrow keys move the light by ``GIZMO_KEY_STEP`` degrees in azimuth / elevation.

The panel subscribes to the state's signals (:mod:`relight_app.state.events`), one per value, and updates
only the controls of the value that changed (dragging the intensity leaves the direction, the colour and the
coefficient sliders' ranges alone; the coefficients follow through their own signal), so it shows every
change, wherever it was made. Widgets are updated with their signals blocked (``QSignalBlocker``), so
showing a value never sets it again. Changes made through the panel also emit ``changed``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSignalBlocker, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QIcon, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (
    QCheckBox, QColorDialog, QComboBox, QFileDialog, QFormLayout, QGridLayout, QHBoxLayout, QLabel,
    QPushButton, QScrollArea, QSizePolicy, QSlider, QToolButton, QVBoxLayout, QWidget,
)

from solver.errors import RelightError, one_line
from solver.presets import PRESETS, direction_from_angles
from solver.lighting import LUMINANCE
from solver.sh import irradiance

from relight_app.widgets import workers
from relight_app.state.lighting import (
    CHANNEL_NAMES, CUSTOM, ESTIMATED, GIZMO_RIM, LightingState, angles_from_direction, direction_from_disc,
    disc_from_direction,
)

from .files import IMAGE_FILTER

__all__ = ["LightingPanel", "LightGizmo", "INTENSITY_RANGE", "AMBIENT_RANGE", "SH_RANGE_FACTOR", "SH_STEPS",
           "GIZMO_KEY_STEP"]

#: Slider ranges in percent.
INTENSITY_RANGE, AMBIENT_RANGE = (0, 300), (0, 100)
#: Coefficient sliders span +- SH_RANGE_FACTOR * max|estimated| in 2 * SH_STEPS steps.
SH_RANGE_FACTOR, SH_STEPS = 2.0, 1000
#: The gizmo's arrow keys' step in degrees.
GIZMO_KEY_STEP = 5.0


class LightGizmo(QWidget):
    """The light-direction gizmo: a sphere shaded by the current lighting with a handle at the light's
    direction. Press or drag sets the direction (``dragged`` with the unit vector); the geometry is
    :func:`direction_from_disc`."""

    dragged = Signal(object)        # np.ndarray (3,) unit direction

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(120, 120)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        self.setFixedHeight(170)
        self.setCursor(Qt.CursorShape.CrossCursor)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self._coefficients: np.ndarray | None = None
        self._reference = 1.0
        self._direction: np.ndarray | None = None
        self._dragging = False
        self._image: QImage | None = None
        self._image_key = None
        self._buf = None

    # geometry

    def sphere_geometry(self) -> tuple[float, float, float]:
        """Centre (x, y) and radius of the sphere in widget pixels."""
        w, h = self.width(), self.height()
        r = max(4.0, (min(w, h) / 2.0 - 3.0) / (1.0 + GIZMO_RIM))
        return w / 2.0, h / 2.0, r

    def direction_at(self, point) -> np.ndarray:
        """The direction of a widget point (QPoint/QPointF or (x, y))."""
        x, y = (point.x(), point.y()) if hasattr(point, "x") else point
        cx, cy, r = self.sphere_geometry()
        return direction_from_disc((x - cx) / r, (cy - y) / r)

    def point_for(self, direction) -> QPointF:
        """The widget point of a direction (where the handle is drawn)."""
        u, v = disc_from_direction(direction)
        cx, cy, r = self.sphere_geometry()
        return QPointF(cx + u * r, cy - v * r)

    # content

    def set_lighting(self, coefficients, direction, reference: float = 1.0) -> None:
        """Show ``coefficients`` (9, 3) or None, the handle at ``direction`` (3,) or None; irradiance
        ``reference`` shows at 80 % of white."""
        self.set_shading(coefficients, reference)
        self.set_direction(direction)

    def set_shading(self, coefficients, reference: float = 1.0) -> None:
        """Shade the sphere with ``coefficients`` (9, 3) or None (gray); irradiance ``reference`` shows at 80 %
        of white."""
        self._coefficients = None if coefficients is None else np.asarray(coefficients, dtype=np.float64)
        self._reference = float(reference) if reference and np.isfinite(reference) and reference > 0 else 1.0
        self.update()

    def set_direction(self, direction) -> None:
        """Put the handle at ``direction`` (3,) unit vector, or hide it (None)."""
        self._direction = None if direction is None else np.asarray(direction, dtype=np.float64)
        self.update()

    def shading(self, size: int) -> np.ndarray:
        """The sphere's front as a size x size x 4 float image (RGB in [0, 1], alpha = inside the disc):
        ``0.8 * E(n) / reference`` (Eq. 4) at each visible normal, gamma 1/2.2."""
        s = (np.arange(size) + 0.5) / size * 2.0 - 1.0
        u, v = np.meshgrid(s, -s)
        inside = u * u + v * v <= 1.0
        n = np.stack([u, v, np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, 1.0))], axis=-1)
        out = np.zeros((size, size, 4))
        if self._coefficients is None:
            out[..., :3] = 0.45
        else:
            E = irradiance(n, self._coefficients)
            out[..., :3] = np.clip(0.8 * E / self._reference, 0.0, 1.0) ** (1.0 / 2.2)
        out[..., 3] = inside
        return out

    def _sphere_image(self, size: int) -> QImage:
        key = (size, None if self._coefficients is None else self._coefficients.tobytes(), self._reference)
        if key != self._image_key:
            buf = np.ascontiguousarray((self.shading(size) * 255.0 + 0.5).astype(np.uint8))
            self._buf = buf
            self._image = QImage(buf.data, size, size, size * 4, QImage.Format.Format_RGBA8888)
            self._image_key = key
        return self._image

    def paintEvent(self, event) -> None:
        cx, cy, r = self.sphere_geometry()
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        outer = r * (1.0 + GIZMO_RIM)
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(QBrush(QColor(60, 60, 60, 110)))
        p.drawEllipse(QPointF(cx, cy), outer, outer)
        size = max(8, round(2 * r))
        p.drawImage(QRectF(cx - r, cy - r, 2 * r, 2 * r), self._sphere_image(size))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.setPen(QPen(QColor(130, 130, 130), 1.0, Qt.PenStyle.DashLine))
        p.drawEllipse(QPointF(cx, cy), r, r)
        if self._direction is not None:
            q = self.point_for(self._direction)
            front = self._direction[2] >= 0
            p.setPen(QPen(QColor(20, 20, 20), 1.5))
            p.setBrush(QBrush(QColor(255, 210, 40)) if front else Qt.BrushStyle.NoBrush)
            p.drawEllipse(q, 5.0, 5.0)
            if not front:
                p.setPen(QPen(QColor(255, 210, 40), 1.5))
                p.drawEllipse(q, 3.5, 3.5)
        p.end()

    # mouse: the drag is tracked here (not through event.buttons()), so synthetic moves work too

    def mousePressEvent(self, event) -> None:
        if event.button() == Qt.MouseButton.LeftButton and self.isEnabled():
            self._dragging = True
            self.dragged.emit(self.direction_at(event.position()))
            event.accept()
        else:
            super().mousePressEvent(event)

    def mouseMoveEvent(self, event) -> None:
        if self._dragging:
            self.dragged.emit(self.direction_at(event.position()))
            event.accept()
        else:
            super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event) -> None:
        if self._dragging and event.button() == Qt.MouseButton.LeftButton:
            self._dragging = False
            event.accept()
        else:
            super().mouseReleaseEvent(event)

    def keyPressEvent(self, event) -> None:
        """Arrow keys move the light by ``GIZMO_KEY_STEP`` degrees in azimuth (left/right) or elevation
        (up/down, at most +-89 degrees)."""
        steps = {Qt.Key.Key_Left: (-1, 0), Qt.Key.Key_Right: (1, 0), Qt.Key.Key_Up: (0, 1),
                 Qt.Key.Key_Down: (0, -1)}
        step = steps.get(Qt.Key(event.key()))
        if step is None or self._direction is None:
            super().keyPressEvent(event)
            return
        az, el = angles_from_direction(self._direction)
        az += step[0] * GIZMO_KEY_STEP
        el = max(-89.0, min(89.0, el + step[1] * GIZMO_KEY_STEP))
        self.dragged.emit(np.array(direction_from_angles(az, el)))
        event.accept()


class LightingPanel(QWidget):
    """The lighting controls over a :class:`LightingState` (see the module text). ``changed`` is emitted
    after every change made through the panel (also during drags); ``failed`` with a one-line message
    when a control's action fails (e.g. a photo to match is unreadable or has no face); ``match_done``
    when a match job has been handled (either way)."""

    changed = Signal()
    failed = Signal(str)
    match_done = Signal()

    def __init__(self, state: LightingState, parent=None, *, jobs: workers.Jobs | None = None):
        super().__init__(parent)
        self.state = state
        self._matching = 0
        self.references: list[Path] = []   # photos read by "Match lighting of another photo": inputs
        # "Match lighting of another photo": a background job of relight_app.widgets.workers (its own pool, made
        # before the Jobs object so that the pool, deleted first, waits for a running job)
        self._jobs = jobs if jobs is not None else workers.Jobs(workers.thread_pool(self), self)
        self._jobs.finished.connect(self._on_matched)
        self._jobs.failed.connect(self._on_match_failed)
        self._jobs.cancelled.connect(lambda key: self._match_finished())
        self._build_controls()
        self._build_coefficients()
        self._build_layout()
        self._connect()
        ev = state.events
        ev.source.connect(self._on_source)
        ev.preset.connect(self._show_preset)
        ev.direction.connect(self._show_direction)
        ev.intensity.connect(self._show_intensity)
        ev.color.connect(self._show_color)
        ev.ambient.connect(self._show_ambient)
        ev.linked.connect(self._show_linked)
        ev.coefficients.connect(self._show_coefficients)
        self.refresh()
        self.set_enabled_for(state.solved)

    def _build_controls(self) -> None:
        self.gizmo = LightGizmo()
        self.gizmo.setToolTip("Drag to move the light; the ring around the sphere reaches behind the head")
        self.direction_label = QLabel()
        self.direction_label.setAlignment(Qt.AlignmentFlag.AlignCenter)

        self.preset_combo = QComboBox()
        self.preset_combo.setPlaceholderText(CUSTOM)
        self.preset_combo.addItem(ESTIMATED)
        self.preset_combo.setItemData(0, "the lighting estimated from the photo (relit = the photo)",
                                      Qt.ItemDataRole.ToolTipRole)
        for name, preset in PRESETS.items():
            self.preset_combo.addItem(name)
            self.preset_combo.setItemData(self.preset_combo.count() - 1, preset.description,
                                          Qt.ItemDataRole.ToolTipRole)
        self.intensity_slider = self._slider(*INTENSITY_RANGE)
        self.intensity_label = QLabel()
        self.ambient_slider = self._slider(*AMBIENT_RANGE)
        self.ambient_label = QLabel()
        self.color_button = QPushButton("Colour\u2026")
        self.color_button.setToolTip("colour of the light")
        self.linked_check = QCheckBox("Linked channels")
        self.linked_check.setToolTip("one slider per coefficient moves R, G and B together")
        self.reset_button = QPushButton("Reset to estimated lighting")
        self.match_button = QPushButton("Match lighting of another photo\u2026")

        self._form = form = QFormLayout()
        form.addRow("Preset", self.preset_combo)
        form.addRow("Intensity", self._with_label(self.intensity_slider, self.intensity_label))
        form.addRow("Ambient", self._with_label(self.ambient_slider, self.ambient_label))
        form.addRow("Colour", self.color_button)

    def _build_coefficients(self) -> None:
        # the 27 coefficient sliders: rows (h_i, channel); collapsible, in a scroll area
        self.sh_toggle = QToolButton()
        self.sh_toggle.setText("SH coefficients")
        self.sh_toggle.setCheckable(True)
        self.sh_toggle.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        self.sh_toggle.setArrowType(Qt.ArrowType.RightArrow)
        grid_widget = QWidget()
        grid = QGridLayout(grid_widget)
        grid.setContentsMargins(2, 2, 2, 2)
        grid.setVerticalSpacing(1)
        self.sh_sliders: list[list[QSlider]] = []
        self.sh_labels: list[list[QLabel]] = []
        self.sh_names: list[list[QLabel]] = []
        for i in range(9):
            sliders, labels, names = [], [], []
            for c in range(3):
                row = 3 * i + c
                name = QLabel()
                sl = self._slider(-SH_STEPS, SH_STEPS)
                sl.setToolTip(f"l{i + 1} ({CHANNEL_NAMES[c]}): coefficient of h{i + 1}")
                lab = QLabel()
                lab.setMinimumWidth(56)
                lab.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                grid.addWidget(name, row, 0)
                grid.addWidget(sl, row, 1)
                grid.addWidget(lab, row, 2)
                sl.valueChanged.connect(lambda pos, i=i, c=c: self._on_sh(i, c, pos))
                sliders.append(sl)
                labels.append(lab)
                names.append(name)
            self.sh_sliders.append(sliders)
            self.sh_labels.append(labels)
            self.sh_names.append(names)
        self.sh_area = QScrollArea()
        self.sh_area.setWidgetResizable(True)
        self.sh_area.setWidget(grid_widget)
        self.sh_area.setMinimumHeight(160)
        self.sh_area.setVisible(False)

    def _build_layout(self) -> None:
        self.controls = QWidget()
        cl = QVBoxLayout(self.controls)
        cl.setContentsMargins(0, 0, 0, 0)
        cl.addWidget(self.gizmo)
        cl.addWidget(self.direction_label)
        cl.addLayout(self._form)
        cl.addWidget(self.reset_button)
        cl.addWidget(self.match_button)
        cl.addWidget(self.linked_check)
        cl.addWidget(self.sh_toggle)
        cl.addWidget(self.sh_area, 1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(self.controls)
        layout.addStretch(0)

    def _connect(self) -> None:
        self.gizmo.dragged.connect(self._on_gizmo)
        self.preset_combo.currentIndexChanged.connect(self._on_preset_index)
        self.preset_combo.activated.connect(self._on_preset_activated)
        self.intensity_slider.valueChanged.connect(self._on_intensity)
        self.ambient_slider.valueChanged.connect(self._on_ambient)
        self.color_button.clicked.connect(self.choose_color)
        self.linked_check.toggled.connect(self._on_linked)
        self.reset_button.clicked.connect(self._on_reset)
        self.match_button.clicked.connect(self.choose_match_photo)
        self.sh_toggle.toggled.connect(self.show_coefficients)

    @staticmethod
    def _slider(lo: int, hi: int) -> QSlider:
        sl = QSlider(Qt.Orientation.Horizontal)
        sl.setRange(lo, hi)
        sl.setTracking(True)        # re-render on every step of a drag
        return sl

    @staticmethod
    def _with_label(slider, label) -> QWidget:
        w = QWidget()
        h = QHBoxLayout(w)
        h.setContentsMargins(0, 0, 0, 0)
        h.addWidget(slider, 1)
        label.setMinimumWidth(44)
        h.addWidget(label)
        return w

    # ranges

    def sh_half_range(self) -> float:
        """Half the span of every coefficient slider: ``SH_RANGE_FACTOR`` times the larger of
        ``max|estimated|`` and :attr:`LightingState.scale` (fixed while coefficients are edited)."""
        est = self.state.estimated
        m = 0.0 if est is None else max(float(np.abs(est).max()), self.state.scale)
        return SH_RANGE_FACTOR * m if m > 0 else 1.0

    def sh_value(self, position: int) -> float:
        """The coefficient value of a slider position."""
        return position * self.sh_half_range() / SH_STEPS

    def sh_position(self, value: float) -> int:
        return int(np.clip(round(value / self.sh_half_range() * SH_STEPS), -SH_STEPS, SH_STEPS))

    # state -> widgets: one view method per signal of the state, each updating only its own controls

    def refresh(self) -> None:
        """Re-read the whole state into the widgets without emitting ``changed``."""
        self._show_preset()
        self._show_direction()
        self._show_intensity()
        self._show_color()
        self._show_ambient()
        self._show_linked()

    def _show_preset(self) -> None:
        """``preset``: the combo's entry (-1, the "custom" placeholder, for a lighting that is no preset)."""
        with QSignalBlocker(self.preset_combo):
            self.preset_combo.setCurrentIndex(self.preset_combo.findText(self.state.label))

    def _show_direction(self) -> None:
        """``direction``: the gizmo's handle and the angles under it."""
        d = self.state.direction
        if d is None:
            self.direction_label.setText("")
        else:
            az, el = angles_from_direction(d)
            self.direction_label.setText(f"azimuth {az:+.0f}\u00b0, elevation {el:+.0f}\u00b0"
                                         + ("" if d[2] >= 0 else " (behind)"))
        self.gizmo.set_direction(d)

    def _show_intensity(self) -> None:
        st = self.state
        with QSignalBlocker(self.intensity_slider):
            self.intensity_slider.setValue(round(st.intensity * 100))
        self.intensity_label.setText(f"{st.intensity * 100:.0f} %")

    def _show_ambient(self) -> None:
        st = self.state
        with QSignalBlocker(self.ambient_slider):
            self.ambient_slider.setValue(round(st.ambient * 100))
        self.ambient_label.setText(f"{st.ambient * 100:.0f} %")

    def _show_color(self) -> None:
        pm = QPixmap(16, 16)
        pm.fill(QColor.fromRgbF(*[float(x) for x in self.state.color]))
        self.color_button.setIcon(QIcon(pm))

    def _show_linked(self) -> None:
        """``linked``: the check box, and one slider per row (the channels' mean) or one per coefficient."""
        linked = self.state.linked
        with QSignalBlocker(self.linked_check):
            self.linked_check.setChecked(linked)
        for i in range(9):
            for c in range(3):
                shown = c == 0 or not linked
                self.sh_sliders[i][c].setVisible(shown)
                self.sh_labels[i][c].setVisible(shown)
                self.sh_names[i][c].setVisible(shown)
                self.sh_names[i][c].setText(f"h{i + 1}" if linked else f"h{i + 1} {CHANNEL_NAMES[c]}")
        self._show_coefficients()

    def _show_coefficients(self) -> None:
        """``coefficients``: the 27 sliders and their values, and the gizmo's shading."""
        st = self.state
        C = st.coefficients
        for i in range(9):
            for c in range(3):
                if C is None:
                    value = 0.0
                else:
                    value = float(C[i].mean()) if st.linked else float(C[i, c])
                with QSignalBlocker(self.sh_sliders[i][c]):
                    self.sh_sliders[i][c].setValue(self.sh_position(value))
                self.sh_labels[i][c].setText(f"{value:+.4f}")
        self.gizmo.set_shading(C, self._reference())

    def _reference(self) -> float:
        """The estimated lighting's brightest irradiance over the front hemisphere (the gizmo's 80 %)."""
        est = self.state.estimated
        if est is None:
            return 1.0
        key = est.tobytes()
        if getattr(self, "_ref_key", None) != key:
            s = np.linspace(-1.0, 1.0, 33)
            u, v = np.meshgrid(s, s)
            ok = u * u + v * v <= 1.0
            n = np.stack([u[ok], v[ok], np.sqrt(np.clip(1.0 - u[ok] ** 2 - v[ok] ** 2, 0, 1))], axis=-1)
            self._ref_value = float((irradiance(n, est) @ LUMINANCE).max())
            self._ref_key = key
        return self._ref_value

    def _on_source(self) -> None:
        """A new source (a solve, or none): enable or disable the controls (its values come with their own
        signals)."""
        self.set_enabled_for(self.state.solved)

    def set_enabled_for(self, solved: bool) -> None:
        """Enable the controls when a face has been solved (the state has a lighting)."""
        self.controls.setEnabled(bool(solved))
        if not self._matching:
            self.match_button.setEnabled(bool(solved))

    def show_coefficients(self, visible: bool) -> None:
        """Expand or collapse the 27 coefficient sliders."""
        self.sh_toggle.blockSignals(True)
        self.sh_toggle.setChecked(bool(visible))
        self.sh_toggle.blockSignals(False)
        self.sh_toggle.setArrowType(Qt.ArrowType.DownArrow if visible else Qt.ArrowType.RightArrow)
        self.sh_area.setVisible(bool(visible))

    @property
    def matching(self) -> bool:
        """Whether a match job is running."""
        return self._matching > 0

    # widgets -> state

    def _apply(self, action, *args) -> bool:
        """Run a control's action on the state (whose event refreshes the panel), then ``changed``; a refused
        action puts the controls back and emits ``failed``."""
        try:
            action(*args)
        except RelightError as exc:
            self.refresh()
            self.failed.emit(one_line(exc))
            return False
        self.changed.emit()
        return True

    def _on_gizmo(self, direction) -> None:
        if self.state.solved:
            self._apply(self.state.set_direction, direction)

    def _on_preset_index(self, index: int) -> None:
        if index >= 0 and self.state.solved:
            self._apply(self.state.set_preset, self.preset_combo.itemText(index))

    def _on_preset_activated(self, index: int) -> None:
        # choosing the current entry again restores it (currentIndexChanged does not fire then)
        st = self.state
        if st.solved and self.preset_combo.itemText(index) == st.label and st.modified:
            self._apply(st.set_preset, st.label)

    def _on_intensity(self, pos: int) -> None:
        if self.state.solved:
            self._apply(self.state.set_intensity, pos / 100.0)

    def _on_ambient(self, pos: int) -> None:
        if self.state.solved:
            self._apply(self.state.set_ambient, pos / 100.0)

    def _on_sh(self, i: int, c: int, pos: int) -> None:
        st = self.state
        if not st.solved:
            return
        value = self.sh_value(pos)
        if st.linked:            # the linked slider shows the row's mean: move every channel to match
            C = st.coefficients
            value = float(C[i, c] + (value - C[i].mean()))
        self._apply(st.set_coefficient, i, c, value)

    def _on_linked(self, checked: bool) -> None:
        self.state.linked = bool(checked)
        self.changed.emit()

    def _on_reset(self) -> None:
        if self.state.solved:
            self._apply(self.state.reset)

    def apply_color(self, rgb) -> None:
        """Set the light's colour (what the colour dialog's choice goes through)."""
        self._apply(self.state.set_color, rgb)

    def choose_color(self) -> None:
        """The colour dialog; a chosen colour goes to :meth:`apply_color`."""
        r, g, b = (float(x) for x in self.state.color)
        col = QColorDialog.getColor(QColor.fromRgbF(r, g, b), self, "Light colour")
        if col.isValid():
            self.apply_color((col.redF(), col.greenF(), col.blueF()))

    def choose_match_photo(self) -> None:
        """The file dialog of "Match lighting of another photo..."; a chosen file goes to :meth:`match_photo`."""
        path, _ = QFileDialog.getOpenFileName(self, "Match lighting of another photo", "",
                                              IMAGE_FILTER + ";;All files (*)")
        if path:
            self.match_photo(path)

    def match_photo(self, path) -> None:
        """Estimate the lighting of the photo at ``path`` (:func:`relight_app.widgets.workers.estimate`) in a
        worker thread and apply it with :meth:`LightingState.set_coefficients`; then ``changed``. Failures
        (unreadable photo, no face, nothing solved here) emit ``failed``. A result that arrives after the
        state got another source is dropped."""
        if not self.state.solved:
            self.failed.emit("cannot match lighting: no face has been solved yet")
            self.match_done.emit()
            return
        self._matching += 1
        self.references.append(Path(path))
        self.match_button.setEnabled(False)
        self._jobs.submit((self.state.generation, Path(path).name), workers.estimate, str(path))

    def _match_finished(self) -> None:
        self._matching = max(0, self._matching - 1)
        if not self._matching:
            self.match_button.setEnabled(self.state.solved)
        self.match_done.emit()

    def _on_matched(self, key, lighting) -> None:
        generation, _ = key
        try:
            if generation == self.state.generation and self.state.solved:
                self._apply(self.state.set_coefficients, lighting)
        finally:
            self._match_finished()

    def _on_match_failed(self, key, message: str) -> None:
        generation, name = key
        try:
            if generation == self.state.generation:
                self.failed.emit(f"cannot match the lighting of {name}: {message}")
        finally:
            self._match_finished()

    def wait_for_match(self, timeout_ms: int = 60_000) -> bool:
        """Block (processing events) until no match job runs; False on timeout. For scripts and tests."""
        return self._jobs.wait(timeout_ms) and not self._matching
