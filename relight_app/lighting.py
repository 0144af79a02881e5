"""The lighting editor of the desktop app: :class:`LightingState` (plain Python) and :class:`LightingPanel`.

The target lighting a frame is rendered with is ``coefficients``: (9, 3) float64 white-balanced SH
lighting in the paper's order h1 ... h9 (Eq. 4-5, :mod:`solver.sh`), what :func:`solver.relight` and the
renderer take. A gray photo's (9, 1) estimate is broadcast to three equal channels (the renderer uses
their luminance on a gray photo, which is the same light).

**The lighting model.** The state keeps a *base* light ``B`` (9, 3) and four modifiers, and the target is

    coefficients = (intensity * color) * D(R) B  +  ambient * U

* ``B``: the photo's estimated lighting (``Decomposition.lighting``), a preset exposure-matched to the
  photo (:func:`solver.presets.match_exposure` of :func:`solver.presets.preset_lighting`), a lighting
  set as a whole (:meth:`LightingState.set_coefficients`, e.g. another photo's), or any of these after
  edits of single coefficients.
* ``R`` (3 x 3 rotation) turns the light: ``D(R) = solver.sh.sh_rotation(R)``, i.e.
  :func:`solver.sh.rotate_lighting`, exact per SH band. ``direction = R d(B)`` where ``d(B)`` is the
  base's dominant direction: its band-1 coefficients (h4, h3, h2) = (x, y, z), luminance-weighted over
  the channels and normalised (the camera axis (0, 0, 1) when the base has no band-1 part). For one
  directional light ``lighting_from_direction(w)`` that is exactly ``w``, and ``D(R)`` of it is
  exactly the same light from ``R w``. :meth:`~LightingState.set_direction` sets ``R`` to the smallest
  rotation taking ``d(B)`` to the new direction (computed afresh each time, so a drag does not drift
  or accumulate roll), so reading ``direction`` back gives the vector that was set.
* ``intensity`` (>= 0, 1 = as estimated / as the preset) and ``color`` (three numbers in [0, 1],
  white = as estimated) scale the base light as a whole, per channel.
* ``ambient`` (>= 0) adds a uniform white light ``U = match_exposure(d, ambient_lighting(1))``: ambient
  1 alone gives the face the photo's mean exposure. ``U`` has only h1, so the ambient never moves the
  light's direction.

The controls are independent: each setter changes its own value and no other control's reading.
:meth:`~LightingState.set_coefficient` edits one of the 27 *target* coefficients (all three channels by
the same amount in linked mode); the edit is folded back into ``B`` (``B = D(R)^-1 (C - ambient U) /
(intensity color)``), so intensity, colour, ambient and ``R`` keep their values while ``direction``
follows the edited band 1. (With intensity or a colour channel at 0 that inverse does not exist; then
intensity and colour are folded into ``B`` too and read 1 / white afterwards.) A preset, a reset, or
:meth:`~LightingState.set_coefficients` start afresh from their light with the modifiers at their
defaults, so ``set_preset(name)`` gives exactly ``match_exposure(d, preset_lighting(name))`` broadcast to
(9, 3) and ``reset()`` exactly the estimate.

``preset`` names the preset the base light comes from; it stays while the modifiers change (the light
is still that preset, turned, dimmed or tinted) and becomes None when the base is replaced or a
coefficient is edited. ``label`` says "estimated", the preset's name or "custom".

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

Changes made through the panel emit ``changed``; the state's listeners (:meth:`LightingState.add_listener`)
hear every change from anywhere. A window should render on one of the two, not both.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, QPointF, QRectF, QRunnable, Qt, QThreadPool, Signal
from PySide6.QtGui import QBrush, QColor, QIcon, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (
    QCheckBox, QColorDialog, QComboBox, QFileDialog, QFormLayout, QGridLayout, QHBoxLayout, QLabel,
    QPushButton, QScrollArea, QSizePolicy, QSlider, QToolButton, QVBoxLayout, QWidget,
)

from solver import ambient_lighting, irradiance, sh_rotation
from solver.decompose import LUMINANCE
from solver.errors import RelightError
from solver.presets import PRESETS, direction_from_angles, get_preset, match_exposure, preset_lighting

__all__ = [
    "LightingError", "LightingState", "LightingPanel", "LightGizmo", "ESTIMATED", "CUSTOM",
    "dominant_direction", "rotation_between", "angles_from_direction", "direction_from_disc",
    "disc_from_direction", "INTENSITY_RANGE", "AMBIENT_RANGE", "SH_RANGE_FACTOR", "SH_STEPS", "GIZMO_RIM",
    "GIZMO_KEY_STEP", "FORMAT", "CHANNEL_NAMES",
]

#: The preset combo's first entry and :attr:`LightingState.label` of the photo's own lighting.
ESTIMATED = "estimated"
#: :attr:`LightingState.label` of a lighting that is neither the estimate nor a preset.
CUSTOM = "custom"
#: ``to_dict()["format"]``.
FORMAT = "relight-lighting"
CHANNEL_NAMES = ("R", "G", "B")
#: Slider ranges in percent.
INTENSITY_RANGE, AMBIENT_RANGE = (0, 300), (0, 100)
#: Coefficient sliders span +- SH_RANGE_FACTOR * max|estimated| in 2 * SH_STEPS steps.
SH_RANGE_FACTOR, SH_STEPS = 2.0, 1000
#: Width of the gizmo's back-hemisphere ring, in sphere radii; the arrow keys' step in degrees.
GIZMO_RIM, GIZMO_KEY_STEP = 0.3, 5.0
#: Below this, a band-1 vector has no direction and ``intensity * color`` cannot be divided out.
_TINY = 1e-9
_CAMERA_AXIS = np.array([0.0, 0.0, 1.0])


class LightingError(RelightError, ValueError):
    """Bad input to the lighting editor (wrong shape, non-finite, out of range, unknown preset, no solve)."""


# --------------------------------------------------------------------------------------------------------------
# lighting math (numpy; no Qt)

def dominant_direction(lighting) -> np.ndarray | None:
    """Unit direction (x, y, z) of the band-1 part of ``lighting`` (9, C), or None if it has none.

    Band 1 of the SH basis is ``(h2, h3, h4) ~ (z, y, x)`` (Eq. 5), so for each channel ``(l4, l3, l2)``
    points toward the light; the channels are weighted by luminance (Rec. 709; one channel: itself).
    """
    L = np.asarray(lighting, dtype=np.float64).reshape(9, -1)
    w = LUMINANCE if L.shape[1] == 3 else np.full(L.shape[1], 1.0 / L.shape[1])
    v = L[[3, 2, 1], :] @ w
    n = float(np.linalg.norm(v))
    scale = float(np.abs(L).max()) if L.size else 0.0
    if not np.isfinite(n) or n <= _TINY * max(scale, 1e-300) or n == 0.0:
        return None
    return v / n


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation (3 x 3) taking unit vector ``a`` to unit vector ``b`` (Rodrigues).

    Opposite vectors: a half turn about an axis perpendicular to ``a`` (the one closest to the
    coordinate axis least aligned with ``a``).
    """
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    s = float(np.linalg.norm(v))
    c = float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        e = np.eye(3)[int(np.argmin(np.abs(a)))]
        u = e - np.dot(e, a) * a
        u /= np.linalg.norm(u)
        return 2.0 * np.outer(u, u) - np.eye(3)
    k = v / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    theta = math.atan2(s, c)
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def angles_from_direction(direction) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a camera-space direction; inverse of
    :func:`solver.presets.direction_from_angles` (azimuth + = picture right, elevation + = up)."""
    x, y, z = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    return math.degrees(math.atan2(x, z)), math.degrees(math.asin(max(-1.0, min(1.0, y))))


def direction_from_disc(u, v, rim: float = GIZMO_RIM) -> np.ndarray:
    """Unit directions (..., 3) for gizmo points ``(u, v)`` in sphere radii (u right, v up); see the module
    text: the disc is the front hemisphere, the ring of width ``rim`` around it the back one."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    rho = np.hypot(u, v)
    front = rho <= 1.0
    z_front = np.sqrt(np.clip(1.0 - rho * rho, 0.0, 1.0))
    t = np.clip((rho - 1.0) / rim, 0.0, 1.0)
    theta = 0.5 * np.pi * (1.0 + t)
    safe = np.where(rho > 0, rho, 1.0)
    out = np.stack([np.where(front, u, np.sin(theta) * u / safe),
                    np.where(front, v, np.sin(theta) * v / safe),
                    np.where(front, z_front, np.cos(theta))], axis=-1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def disc_from_direction(direction, rim: float = GIZMO_RIM) -> tuple[float, float]:
    """The gizmo point ``(u, v)`` (sphere radii) of a direction: inverse of :func:`direction_from_disc`."""
    x, y, z = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    if z >= 0.0:
        return float(x), float(y)
    r = math.hypot(x, y)
    t = math.acos(max(-1.0, min(1.0, z))) / (0.5 * math.pi) - 1.0
    rho = 1.0 + rim * t
    if r == 0.0:
        return 0.0, rho
    return float(rho * x / r), float(rho * y / r)


def _finite(value, name: str) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise LightingError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(f):
        raise LightingError(f"{name} must be finite, got {f}")
    return f


def _nonnegative(value, name: str) -> float:
    v = _finite(value, name)
    if v < 0:
        raise LightingError(f"{name} must be >= 0, got {v}")
    return v


def _as_lighting(L, name: str = "lighting") -> np.ndarray:
    """(9,), (9, 1) or (9, 3) finite -> (9, 3) float64 (one channel broadcast to three)."""
    try:
        a = np.array(L, dtype=np.float64)
    except (TypeError, ValueError):
        raise LightingError(f"{name} must be an array of numbers of shape (9,), (9, 1) or (9, 3)") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != 9 or a.shape[1] not in (1, 3):
        raise LightingError(f"{name} must have shape (9,), (9, 1) or (9, 3), got {np.shape(L)}")
    if not np.all(np.isfinite(a)):
        raise LightingError(f"{name} must be finite")
    return np.ascontiguousarray(np.repeat(a, 3, axis=1) if a.shape[1] == 1 else a)


def _as_color(rgb) -> np.ndarray:
    try:
        c = np.array(rgb, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise LightingError(f"color must be three numbers in [0, 1], got {rgb!r}") from None
    if c.shape != (3,) or not np.all(np.isfinite(c)) or np.any(c < 0.0) or np.any(c > 1.0):
        raise LightingError(f"color must be three numbers in [0, 1], got {rgb!r}")
    return c


def _as_rotation(R) -> np.ndarray:
    try:
        m = np.array(R, dtype=np.float64)
    except (TypeError, ValueError):
        raise LightingError("rotation must be a 3 x 3 rotation matrix") from None
    if (m.shape != (3, 3) or not np.all(np.isfinite(m)) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6)
            or np.linalg.det(m) < 0):
        raise LightingError("rotation must be a 3 x 3 rotation matrix")
    U, _, Vt = np.linalg.svd(m)          # the nearest exact rotation
    return U @ Vt


# --------------------------------------------------------------------------------------------------------------
# state (plain Python: no Qt in its logic)

class LightingState:
    """The target lighting of the app and the values its controls show (see the module text).

    Before :meth:`set_source` (or after ``set_source(None)``) there is no lighting: ``coefficients`` and
    ``estimated`` are None and the setters raise :class:`LightingError`. ``generation`` grows with each
    source, so a background result for a replaced photo can be recognised.
    """

    def __init__(self) -> None:
        self._listeners: list = []
        self._linked = True
        self.generation = 0
        self._clear()

    def _clear(self) -> None:
        self._source = None
        self._estimated: np.ndarray | None = None
        self._unit_ambient: np.ndarray | None = None
        self._base: np.ndarray | None = None
        self._scale = 0.0
        self._kind = ESTIMATED
        self.preset: str | None = None
        self._rotation = np.eye(3)
        self._D = np.eye(9)
        self._intensity = 1.0
        self._color = np.ones(3)
        self._ambient = 0.0

    # listeners ---------------------------------------------------------------------------------------------

    def add_listener(self, callback) -> None:
        """``callback()`` is called with no arguments after every change of the state."""
        if not callable(callback):
            raise TypeError("listener must be callable")
        self._listeners.append(callback)

    def remove_listener(self, callback) -> None:
        self._listeners.remove(callback)

    def _changed(self) -> None:
        for cb in list(self._listeners):
            cb()

    # source ------------------------------------------------------------------------------------------------

    def set_source(self, decomposition, *, keep: bool = False) -> None:
        """The solved face (a :class:`solver.Decomposition`, or None): its estimated lighting becomes the
        estimate (broadcast to three channels on a gray photo), presets and the ambient are exposure-matched
        to it, and the lighting resets to the estimate.

        ``keep=True`` (a re-solve of the same photo, e.g. after a landmark edit) keeps the editing instead:
        an estimated base becomes the new estimate, a preset is matched to the new face again, a custom
        base stays as it is; direction (when turned), intensity, colour and ambient keep their values.
        """
        self.generation += 1
        if decomposition is None:
            self._clear()
            self._changed()
            return
        est = _as_lighting(decomposition.lighting, "the decomposition's lighting")
        try:
            unit = match_exposure(decomposition, ambient_lighting(1.0))
        except RelightError:           # a face with (almost) no albedo: fall back to unit irradiance
            unit = ambient_lighting(1.0)
        old = None
        if keep and self._base is not None:
            turned = not np.array_equal(self._rotation, np.eye(3))
            old = (self._kind, self.preset, self._base, self.direction, turned, self._intensity, self._color,
                   self._ambient)
        self._clear()
        self._source = decomposition
        self._estimated = est
        self._unit_ambient = _as_lighting(unit)
        self._set_base(est.copy(), ESTIMATED, None)
        if old is not None:
            kind, preset, base, direction, turned, intensity, color, ambient = old
            if kind == "preset":
                try:
                    self._set_base(_as_lighting(match_exposure(decomposition, preset_lighting(preset))),
                                   "preset", preset)
                except RelightError:   # cannot be matched to this face: its estimate
                    pass
            elif kind == CUSTOM:
                self._set_base(base, CUSTOM, None)
            if turned:
                d0 = dominant_direction(self._base)
                self._rotation = rotation_between(_CAMERA_AXIS if d0 is None else d0, direction)
                self._D = sh_rotation(self._rotation)
            self._intensity, self._color, self._ambient = intensity, color, ambient
        self._changed()

    @property
    def source(self):
        return self._source

    @property
    def solved(self) -> bool:
        return self._base is not None

    def _require(self) -> None:
        if self._base is None:
            raise LightingError("no face has been solved yet")

    # values ------------------------------------------------------------------------------------------------

    @property
    def estimated(self) -> np.ndarray | None:
        """(9, 3) the photo's own white-balanced lighting (a copy), None before a solve."""
        return None if self._estimated is None else self._estimated.copy()

    @property
    def unit_ambient(self) -> np.ndarray | None:
        """(9, 3) the light ``ambient = 1`` adds: uniform, the photo's mean exposure (only h1 nonzero)."""
        return None if self._unit_ambient is None else self._unit_ambient.copy()

    @property
    def base(self) -> np.ndarray | None:
        """(9, 3) the base light ``B`` before the modifiers (a copy)."""
        return None if self._base is None else self._base.copy()

    @property
    def scale(self) -> float:
        """The largest |coefficient| of the base light when it was last set (estimate, preset, whole
        lighting, restored record); coefficient edits leave it: a steady scale for the editor's sliders."""
        return self._scale

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) the rotation ``R`` applied to the base light."""
        return self._rotation.copy()

    @property
    def coefficients(self) -> np.ndarray | None:
        """(9, 3) the target lighting ``(intensity * color) D(R) B + ambient U``; None before a solve."""
        if self._base is None:
            return None
        gain = self._intensity * self._color
        return gain[None, :] * (self._D @ self._base) + self._ambient * self._unit_ambient

    @property
    def direction(self) -> np.ndarray | None:
        """Unit camera-space direction from the face toward the light, ``R d(B)``; None before a solve."""
        if self._base is None:
            return None
        d0 = dominant_direction(self._base)
        d = self._rotation @ (_CAMERA_AXIS if d0 is None else d0)
        return d / np.linalg.norm(d)

    @property
    def intensity(self) -> float:
        return self._intensity

    @property
    def color(self) -> np.ndarray:
        return self._color.copy()

    @property
    def ambient(self) -> float:
        return self._ambient

    @property
    def linked(self) -> bool:
        """Linked-channels mode: a coefficient edit changes all three channels by the same amount."""
        return self._linked

    @linked.setter
    def linked(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise LightingError(f"linked must be True or False, got {value!r}")
        if bool(value) != self._linked:
            self._linked = bool(value)
            self._changed()

    @property
    def label(self) -> str:
        """"estimated", the preset's name, or "custom": where the base light comes from."""
        if self._kind == "preset":
            return self.preset
        return self._kind

    @property
    def modified(self) -> bool:
        """Whether direction, intensity, colour or ambient differ from the base light as it came."""
        return (not np.array_equal(self._rotation, np.eye(3)) or self._intensity != 1.0
                or not np.all(self._color == 1.0) or self._ambient != 0.0)

    # setters -----------------------------------------------------------------------------------------------

    def _set_base(self, base: np.ndarray, kind: str, preset: str | None) -> None:
        self._base = base
        self._scale = float(np.abs(base).max())
        self._kind = kind
        self.preset = preset
        self._rotation = np.eye(3)
        self._D = np.eye(9)
        self._intensity = 1.0
        self._color = np.ones(3)
        self._ambient = 0.0

    def reset(self) -> None:
        """Back to the estimated lighting (``coefficients == estimated``)."""
        self._require()
        self._set_base(self._estimated.copy(), ESTIMATED, None)
        self._changed()

    def set_preset(self, name: str | None) -> None:
        """Preset ``name``, exposure-matched: ``match_exposure(d, preset_lighting(name))`` on three channels.
        None or "estimated": :meth:`reset`. Raises :class:`LightingError` (state unchanged) for an unknown
        preset or one that cannot be matched."""
        self._require()
        if name is None or name == ESTIMATED:
            self.reset()
            return
        try:
            get_preset(name)
            base = _as_lighting(match_exposure(self._source, preset_lighting(name)))
        except LightingError:
            raise
        except RelightError as exc:
            raise LightingError(str(exc)) from None
        self._set_base(base, "preset", name)
        self._changed()

    def set_direction(self, direction) -> None:
        """Turn the light so that it comes from ``direction`` (3-vector, camera space, from the face toward
        the light; normalised here), keeping intensity, colour and ambient."""
        self._require()
        try:
            w = np.array(direction, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise LightingError(f"direction must be three numbers (x, y, z), got {direction!r}") from None
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise LightingError(f"direction must be three finite numbers (x, y, z), got {direction!r}")
        n = float(np.linalg.norm(w))
        if n == 0.0:
            raise LightingError("direction must not be the zero vector")
        d0 = dominant_direction(self._base)
        R = rotation_between(_CAMERA_AXIS if d0 is None else d0, w / n)
        self._rotation = R
        self._D = sh_rotation(R)
        self._changed()

    def set_intensity(self, value: float) -> None:
        """Scale of the base light (1 = as estimated / as the preset), >= 0."""
        self._require()
        self._intensity = _nonnegative(value, "intensity")
        self._changed()

    def set_color(self, rgb) -> None:
        """Colour of the base light, three numbers in [0, 1] (white = as estimated)."""
        self._require()
        self._color = _as_color(rgb)
        self._changed()

    def set_ambient(self, value: float) -> None:
        """Extra uniform white light, >= 0; 1 alone gives the face the photo's mean exposure."""
        self._require()
        self._ambient = _nonnegative(value, "ambient")
        self._changed()

    def set_coefficient(self, index: int, channel: int, value: float) -> None:
        """Set target coefficient ``coefficients[index, channel]`` (index 0..8 = h1..h9, channel 0..2 = R, G,
        B) to ``value``; in linked mode the other two channels of that row change by the same amount."""
        self._require()
        i = self._index(index, 9, "index")
        c = self._index(channel, 3, "channel")
        v = _finite(value, "coefficient")
        C = self.coefficients
        if self._linked:
            C[i, :] += v - C[i, c]
        C[i, c] = v
        self._fold(C)
        self._kind, self.preset = CUSTOM, None
        self._changed()

    @staticmethod
    def _index(value, n: int, name: str) -> int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= value < n:
            raise LightingError(f"{name} must be an integer in 0..{n - 1}, got {value!r}")
        return int(value)

    def _fold(self, C: np.ndarray) -> None:
        """Make the target ``C``, keeping R and ambient (and intensity and colour where invertible)."""
        X = C - self._ambient * self._unit_ambient
        gain = self._intensity * self._color
        if np.all(gain > _TINY):
            X = X / gain[None, :]
        else:
            self._intensity, self._color = 1.0, np.ones(3)
        self._base = np.linalg.solve(self._D, X)

    def set_coefficients(self, L) -> None:
        """A whole lighting, (9,), (9, 1) or (9, 3) white-balanced: ``coefficients`` becomes it (one channel
        broadcast), as is (no exposure matching), with the modifiers at their defaults."""
        self._require()
        self._set_base(_as_lighting(L, "coefficients"), CUSTOM, None)
        self._changed()

    # persistence -------------------------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """JSON-safe description. ``coefficients`` (9 rows of 3) is the target lighting, the key the
        ``relight run --light FILE.json`` lighting files use; the rest restores the controls."""
        self._require()
        return {
            "format": FORMAT, "version": 1,
            "order": "h1..h9 of Wang et al. 2009, Eq. 5 (solver.sh); white-balanced, one column per channel",
            "coefficients": self.coefficients.tolist(),
            "label": self.label, "kind": self._kind, "preset": self.preset,
            "base": self._base.tolist(), "rotation": self._rotation.tolist(),
            "direction": self.direction.tolist(), "intensity": self._intensity,
            "color": self._color.tolist(), "ambient": self._ambient, "linked": self._linked,
        }

    def from_dict(self, d) -> None:
        """Restore :meth:`to_dict`'s output (after :meth:`set_source` of the photo). A dict with only
        ``coefficients`` (a ``relight estimate --json`` / ``lighting.json`` record) is applied with
        :meth:`set_coefficients`. Everything is checked before anything changes."""
        self._require()
        if not isinstance(d, dict):
            raise LightingError("lighting settings must be a JSON object")
        if "base" not in d:
            if "coefficients" not in d:
                raise LightingError("lighting settings have neither \"base\" nor \"coefficients\"")
            L = _as_lighting(d["coefficients"], "coefficients")
            linked = d.get("linked", self._linked)
            if not isinstance(linked, bool):
                raise LightingError(f"linked must be true or false, got {linked!r}")
            self._linked = linked
            self.set_coefficients(L)
            return
        if d.get("format", FORMAT) != FORMAT:
            raise LightingError(f"not a relight lighting record (format {d.get('format')!r})")
        base = _as_lighting(d["base"], "base")
        R = _as_rotation(d.get("rotation", np.eye(3).tolist()))
        intensity = _nonnegative(d.get("intensity", 1.0), "intensity")
        ambient = _nonnegative(d.get("ambient", 0.0), "ambient")
        color = _as_color(d.get("color", (1.0, 1.0, 1.0)))
        kind = d.get("kind", CUSTOM)
        preset = d.get("preset")
        if kind not in (ESTIMATED, CUSTOM, "preset"):
            raise LightingError(f"unknown lighting kind {kind!r}")
        if kind == "preset":
            if preset not in PRESETS:
                raise LightingError(f"unknown lighting preset {preset!r}; known presets: {', '.join(PRESETS)}")
        else:
            preset = None
        linked = d.get("linked", self._linked)
        if not isinstance(linked, bool):
            raise LightingError(f"linked must be true or false, got {linked!r}")
        self._set_base(base, kind, preset)
        self._rotation, self._D = R, sh_rotation(R)
        self._intensity, self._color, self._ambient = intensity, color, ambient
        self._linked = linked
        self._changed()


# --------------------------------------------------------------------------------------------------------------
# Qt views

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
        """Show ``coefficients`` (9, 3) or None, the handle at ``direction``; irradiance ``reference`` shows
        at 80 % of white."""
        self._coefficients = None if coefficients is None else np.asarray(coefficients, dtype=np.float64)
        self._direction = None if direction is None else np.asarray(direction, dtype=np.float64)
        self._reference = float(reference) if reference and np.isfinite(reference) and reference > 0 else 1.0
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


class _MatchSignals(QObject):
    finished = Signal(int, object)     # generation, lighting (9, C)
    failed = Signal(int, str, str)     # generation, file name, one-line message


class _MatchJob(QRunnable):
    """:func:`solver.estimate_lighting` of one photo in a pool thread."""

    def __init__(self, generation: int, path: str, signals: _MatchSignals):
        super().__init__()
        self.generation, self.path, self.signals = generation, path, signals

    def run(self) -> None:  # pool thread
        try:
            from solver import estimate_lighting

            L = estimate_lighting(self.path, method="shbmm")
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as one line
            msg = " ".join(str(exc).split()) or type(exc).__name__
            self.signals.failed.emit(self.generation, Path(self.path).name, msg)
        else:
            self.signals.finished.emit(self.generation, L)


class LightingPanel(QWidget):
    """The lighting controls over a :class:`LightingState` (see the module text). ``changed`` is emitted
    after every change made through the panel (also during drags); ``failed`` with a one-line message
    when a control's action fails (e.g. a photo to match is unreadable or has no face); ``match_done``
    when a match job has been handled (either way)."""

    changed = Signal()
    failed = Signal(str)
    match_done = Signal()

    def __init__(self, state: LightingState, parent=None):
        super().__init__(parent)
        self.state = state
        self._pool = QThreadPool(self)
        self._pool.setMaxThreadCount(1)
        self._matching = 0
        self._match_signals = _MatchSignals(self)      # after the pool: the pool waits for its jobs first
        self._match_signals.finished.connect(self._on_matched)
        self._match_signals.failed.connect(self._on_match_failed)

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

        form = QFormLayout()
        form.addRow("Preset", self.preset_combo)
        form.addRow("Intensity", self._with_label(self.intensity_slider, self.intensity_label))
        form.addRow("Ambient", self._with_label(self.ambient_slider, self.ambient_label))
        form.addRow("Colour", self.color_button)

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

        self.controls = QWidget()
        cl = QVBoxLayout(self.controls)
        cl.setContentsMargins(0, 0, 0, 0)
        cl.addWidget(self.gizmo)
        cl.addWidget(self.direction_label)
        cl.addLayout(form)
        cl.addWidget(self.reset_button)
        cl.addWidget(self.match_button)
        cl.addWidget(self.linked_check)
        cl.addWidget(self.sh_toggle)
        cl.addWidget(self.sh_area, 1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(self.controls)
        layout.addStretch(0)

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
        self.refresh()
        self.set_enabled_for(state.solved)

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

    # state -> widgets

    def _widgets(self):
        yield from (self.preset_combo, self.intensity_slider, self.ambient_slider, self.linked_check)
        for row in self.sh_sliders:
            yield from row

    def refresh(self) -> None:
        """Re-read the state into the widgets without emitting ``changed``."""
        st = self.state
        widgets = list(self._widgets())
        for w in widgets:
            w.blockSignals(True)
        try:
            self.linked_check.setChecked(st.linked)
            if not st.solved:
                self.preset_combo.setCurrentIndex(0)
                self.intensity_slider.setValue(100)
                self.ambient_slider.setValue(0)
                C = None
            else:
                self.preset_combo.setCurrentIndex(self.preset_combo.findText(st.label))  # -1: "custom"
                self.intensity_slider.setValue(round(st.intensity * 100))
                self.ambient_slider.setValue(round(st.ambient * 100))
                C = st.coefficients
            for i in range(9):
                for c in range(3):
                    shown = c == 0 or not st.linked
                    self.sh_sliders[i][c].setVisible(shown)
                    self.sh_labels[i][c].setVisible(shown)
                    self.sh_names[i][c].setVisible(shown)
                    self.sh_names[i][c].setText(f"h{i + 1}" if st.linked else f"h{i + 1} {CHANNEL_NAMES[c]}")
                    if C is None:
                        value = 0.0
                    else:
                        value = float(C[i].mean()) if st.linked else float(C[i, c])
                    self.sh_sliders[i][c].setValue(self.sh_position(value))
                    self.sh_labels[i][c].setText(f"{value:+.4f}")
        finally:
            for w in widgets:
                w.blockSignals(False)
        self.intensity_label.setText(f"{st.intensity * 100:.0f} %")
        self.ambient_label.setText(f"{st.ambient * 100:.0f} %")
        pm = QPixmap(16, 16)
        pm.fill(QColor.fromRgbF(*[float(x) for x in st.color]))
        self.color_button.setIcon(QIcon(pm))
        d = st.direction
        if d is None:
            self.direction_label.setText("")
        else:
            az, el = angles_from_direction(d)
            self.direction_label.setText(f"azimuth {az:+.0f}\u00b0, elevation {el:+.0f}\u00b0"
                                         + ("" if d[2] >= 0 else " (behind)"))
        self.gizmo.set_lighting(C, d, self._reference())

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
        try:
            action(*args)
        except RelightError as exc:
            self.refresh()
            self.failed.emit(" ".join(str(exc).split()))
            return False
        self.refresh()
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
        self.refresh()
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
        from relight_app.gui import IMAGE_SUFFIXES

        images = "Images (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + ");;All files (*)"
        path, _ = QFileDialog.getOpenFileName(self, "Match lighting of another photo", "", images)
        if path:
            self.match_photo(path)

    def match_photo(self, path) -> None:
        """Estimate the lighting of the photo at ``path`` (:func:`solver.estimate_lighting`, method shbmm) in a
        worker thread and apply it with :meth:`LightingState.set_coefficients`; then ``changed``. Failures
        (unreadable photo, no face, nothing solved here) emit ``failed``. A result that arrives after the
        state got another source is dropped."""
        if not self.state.solved:
            self.failed.emit("cannot match lighting: no face has been solved yet")
            self.match_done.emit()
            return
        self._matching += 1
        self.match_button.setEnabled(False)
        self._pool.start(_MatchJob(self.state.generation, str(path), self._match_signals))

    def _match_finished(self) -> None:
        self._matching = max(0, self._matching - 1)
        if not self._matching:
            self.match_button.setEnabled(self.state.solved)
        self.match_done.emit()

    def _on_matched(self, generation: int, lighting) -> None:
        try:
            if generation == self.state.generation and self.state.solved:
                self._apply(self.state.set_coefficients, lighting)
        finally:
            self._match_finished()

    def _on_match_failed(self, generation: int, name: str, message: str) -> None:
        try:
            if generation == self.state.generation:
                self.failed.emit(f"cannot match the lighting of {name}: {message}")
        finally:
            self._match_finished()

    def wait_for_match(self, timeout_ms: int = 60_000) -> bool:
        """Block (processing events) until no match job runs; False on timeout. For scripts and tests."""
        from PySide6.QtCore import QDeadlineTimer, QEventLoop
        from PySide6.QtWidgets import QApplication

        deadline = QDeadlineTimer(timeout_ms)
        while self._matching:
            if deadline.hasExpired():
                return False
            QApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 50)
            self._pool.waitForDone(10)
        return True
