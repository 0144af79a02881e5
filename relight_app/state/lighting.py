"""The app's target lighting as plain Python (no Qt): :class:`LightingState` and the direction math of
its controls (the light-direction gizmo's disc mapping included).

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

**Events** (:mod:`relight_app.state.events`, psygnal): one signal per value a control shows, each emitted
once per real change with the new value, after the change is complete, never for a refused or no-op one:
``source`` (the decomposition, :meth:`LightingState.set_source`), ``preset`` (:attr:`~LightingState.label`:
where the base light comes from), ``direction``, ``intensity``, ``color``, ``ambient``, ``linked``, and
``coefficients`` (the target lighting, after any change of it), in that order. So a control's setter emits its
own signal and ``coefficients`` (``set_intensity`` changes neither the direction nor the colour); a preset, a
reset or a new source also emit the modifiers they put back to their defaults. The Relight dock
(:class:`relight_app.widgets.lighting_panel.LightingPanel`) updates only the controls whose signal came; the
frame view re-renders on ``coefficients``.

Gizmo geometry (:func:`direction_from_disc`, :func:`disc_from_direction`): in units of the sphere's
radius, a point ``(u, v)`` (u right, v up) inside the disc is the visible front hemisphere,
``(u, v, sqrt(1 - u^2 - v^2))``; a ring of width ``GIZMO_RIM`` around it reaches the back hemisphere:
at ``rho = 1 + GIZMO_RIM t`` (t in [0, 1]) the direction is ``(u, v)/rho`` in azimuth at polar angle
``(1 + t) pi/2`` from the viewer, so the rim is ``z = 0`` and the ring's outer edge directly behind the
head (points further out clamp to it).
"""

from __future__ import annotations

import math

import numpy as np

from solver.errors import LightingError, RelightError
from solver.presets import PRESETS, get_preset, match_exposure, preset_lighting
from solver.lighting import LUMINANCE, as_lighting
from solver.sh import ambient_lighting, sh_rotation

from .events import Evented, Signal, SignalGroup, emits_changes

__all__ = [
    "LightingError", "LightingState", "ESTIMATED", "CUSTOM", "FORMAT", "CHANNEL_NAMES", "GIZMO_RIM",
    "dominant_direction", "rotation_between", "angles_from_direction", "direction_from_disc",
    "disc_from_direction", "read_record",
]

#: The preset combo's first entry and :attr:`LightingState.label` of the photo's own lighting.
ESTIMATED = "estimated"
#: :attr:`LightingState.label` of a lighting that is neither the estimate nor a preset.
CUSTOM = "custom"
#: ``to_dict()["format"]``.
FORMAT = "relight-lighting"
CHANNEL_NAMES = ("R", "G", "B")
#: Width of the gizmo's back-hemisphere ring, in sphere radii.
GIZMO_RIM = 0.3
#: Below this, a band-1 vector has no direction and ``intensity * color`` cannot be divided out.
_TINY = 1e-9
_CAMERA_AXIS = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------------------------------
# lighting math (numpy)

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


def _three(L, name: str = "lighting") -> np.ndarray:
    """:func:`solver.lighting.as_lighting` (the one lighting validator), one channel broadcast to three:
    (9, 3) float64."""
    a = as_lighting(L, name=name)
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

class LightingEvents(SignalGroup):
    """The signals of a :class:`LightingState` (see the module text), one per value that changes."""

    source = Signal(object)          # the solved face (a solver.Decomposition) or None
    preset = Signal(str)             # LightingState.label: "estimated", a preset's name or "custom"
    direction = Signal(object)       # (3,) unit direction, or None before a solve
    intensity = Signal(float)
    color = Signal(object)           # (3,) in [0, 1]
    ambient = Signal(float)
    linked = Signal(bool)
    coefficients = Signal(object)    # (9, 3) the target lighting, or None before a solve


class LightingState(Evented):
    """The target lighting of the app and the values its controls show (see the module text).

    Before :meth:`set_source` (or after ``set_source(None)``) there is no lighting: ``coefficients`` and
    ``estimated`` are None and the setters raise :class:`LightingError`. ``generation`` grows with each
    source, so a background result for a replaced photo can be recognised. Events (:class:`LightingEvents`):
    one signal per value, see the module text.
    """

    Events = LightingEvents

    def __init__(self) -> None:
        super().__init__()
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

    def _observed(self) -> dict:
        """The values the signals carry, by signal name (:meth:`Evented.changing` emits those that change)."""
        return {"source": self._source, "preset": self.label, "direction": self.direction,
                "intensity": self._intensity, "color": self._color.copy(), "ambient": self._ambient,
                "linked": self._linked, "coefficients": self.coefficients}

    # source ------------------------------------------------------------------------------------------------

    @emits_changes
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
            return
        est = _three(decomposition.lighting, "the decomposition's lighting")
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
        self._unit_ambient = _three(unit)
        self._set_base(est.copy(), ESTIMATED, None)
        if old is not None:
            kind, preset, base, direction, turned, intensity, color, ambient = old
            if kind == "preset":
                try:
                    self._set_base(_three(match_exposure(decomposition, preset_lighting(preset))),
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
        with self.changing():
            self._linked = bool(value)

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

    @emits_changes
    def reset(self) -> None:
        """Back to the estimated lighting (``coefficients == estimated``)."""
        self._require()
        self._set_base(self._estimated.copy(), ESTIMATED, None)

    @emits_changes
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
            base = _three(match_exposure(self._source, preset_lighting(name)))
        except LightingError:
            raise
        except RelightError as exc:
            raise LightingError(str(exc)) from None
        self._set_base(base, "preset", name)

    @emits_changes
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

    @emits_changes
    def set_intensity(self, value: float) -> None:
        """Scale of the base light (1 = as estimated / as the preset), >= 0."""
        self._require()
        self._intensity = _nonnegative(value, "intensity")

    @emits_changes
    def set_color(self, rgb) -> None:
        """Colour of the base light, three numbers in [0, 1] (white = as estimated)."""
        self._require()
        self._color = _as_color(rgb)

    @emits_changes
    def set_ambient(self, value: float) -> None:
        """Extra uniform white light, >= 0; 1 alone gives the face the photo's mean exposure."""
        self._require()
        self._ambient = _nonnegative(value, "ambient")

    @emits_changes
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

    @emits_changes
    def set_coefficients(self, L) -> None:
        """A whole lighting, (9,), (9, 1) or (9, 3) white-balanced: ``coefficients`` becomes it (one channel
        broadcast), as is (no exposure matching), with the modifiers at their defaults."""
        self._require()
        self._set_base(_three(L, "coefficients"), CUSTOM, None)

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

    @emits_changes
    def from_dict(self, d) -> None:
        """Restore :meth:`to_dict`'s output (after :meth:`set_source` of the photo). A dict with only
        ``coefficients`` (a ``relight estimate --json`` / ``lighting.json`` record) is applied with
        :meth:`set_coefficients`. Everything is checked (:func:`read_record`) before anything changes."""
        self._require()
        r = read_record(d, linked=self._linked)
        if r["base"] is None:
            self._linked = r["linked"]
            self.set_coefficients(r["coefficients"])
            return
        self._set_base(r["base"], r["kind"], r["preset"])
        self._rotation, self._D = r["rotation"], sh_rotation(r["rotation"])
        self._intensity, self._color, self._ambient = r["intensity"], r["color"], r["ambient"]
        self._linked = r["linked"]


def read_record(d, *, linked: bool = True) -> dict:
    """Check a lighting record (:meth:`LightingState.to_dict`'s output, or a dict with only
    ``coefficients``) without a solved face: the validated values ``coefficients`` ((9, 3) or None),
    ``base`` ((9, 3), None for a coefficients-only record), ``rotation``, ``intensity``, ``color``,
    ``ambient``, ``kind``, ``preset``, ``linked`` (default ``linked`` when the record has none).

    A project file's lighting is checked with it when the project is opened
    (:func:`relight_app.project.load_project`), so a bad record is refused there, not after the solve.
    Raises :class:`LightingError` with a one-line message."""
    if not isinstance(d, dict):
        raise LightingError("lighting settings must be a JSON object")
    if "base" not in d and "coefficients" not in d:
        raise LightingError("lighting settings have neither \"base\" nor \"coefficients\"")
    out = {"coefficients": None, "base": None, "rotation": np.eye(3), "intensity": 1.0, "color": np.ones(3),
           "ambient": 0.0, "kind": CUSTOM, "preset": None}
    if "coefficients" in d:       # the target: what a coefficients-only record applies; checked in any record
        out["coefficients"] = _three(d["coefficients"], "coefficients")
    out["linked"] = d.get("linked", linked)
    if not isinstance(out["linked"], bool):
        raise LightingError(f"linked must be true or false, got {out['linked']!r}")
    if "base" not in d:
        return out
    if d.get("format", FORMAT) != FORMAT:
        raise LightingError(f"not a relight lighting record (format {d.get('format')!r})")
    out["base"] = _three(d["base"], "base")
    out["rotation"] = _as_rotation(d.get("rotation", np.eye(3).tolist()))
    out["intensity"] = _nonnegative(d.get("intensity", 1.0), "intensity")
    out["ambient"] = _nonnegative(d.get("ambient", 0.0), "ambient")
    out["color"] = _as_color(d.get("color", (1.0, 1.0, 1.0)))
    kind = out["kind"] = d.get("kind", CUSTOM)
    if kind not in (ESTIMATED, CUSTOM, "preset"):
        raise LightingError(f"unknown lighting kind {kind!r}")
    if kind == "preset":
        preset = d.get("preset")
        if preset not in PRESETS:
            raise LightingError(f"unknown lighting preset {preset!r}; known presets: {', '.join(PRESETS)}")
        out["preset"] = preset
    return out
