"""The app's lighting editor: LightingState's controls and events (relight_app.state.lighting) and the
LightingPanel widgets (relight_app.widgets.lighting_panel)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import QColorDialog, QFileDialog

import solver
from relight_app.state import lighting as lt
from relight_app.state.lighting import LightingState
from relight_app.widgets import lighting_panel as lp
from relight_app.widgets.lighting_panel import LightingPanel
from solver.errors import LightingError
from solver.io import read_image, write_image
from solver.model.yale import light_direction
from solver.presets import PRESETS, match_exposure, preset_lighting
from solver.sh import irradiance, lighting_from_direction

MATCH_TIMEOUT_MS = 60_000
rng = np.random.default_rng(7)
NORMALS = rng.normal(size=(200, 3))
NORMALS /= np.linalg.norm(NORMALS, axis=1, keepdims=True)


def _yale(data_dir, subject, name):
    return data_dir / "CroppedYale" / subject / f"{subject}_{name}.pgm"


@pytest.fixture(scope="module")
def gray_decomposition(data_dir):
    return solver.decompose(_yale(data_dir, "yaleB11", "P00A+000E+00"), method="shbmm")


@pytest.fixture(scope="module")
def color_decomposition(data_dir):
    """A real colour solve: the frontal Yale B photo tinted warm, so the estimate has three distinct channels."""
    img, _ = read_image(_yale(data_dir, "yaleB11", "P00A+000E+00"))
    tinted = np.clip(np.dstack([img * 1.0, img * 0.8, img * 0.65]), 0.0, 1.0).astype(np.float32)
    return solver.decompose(tinted, method="shbmm")


@pytest.fixture
def state(color_decomposition):
    s = LightingState()
    s.set_source(color_decomposition)
    return s


@pytest.fixture
def panel(qtbot, state):
    p = LightingPanel(state)
    qtbot.addWidget(p)
    p.resize(320, 700)
    p.show()
    qtbot.waitExposed(p)
    return p


def _face_mean(d, L):
    """Mask-weighted mean face shading of a lighting (as match_exposure measures it)."""
    w = np.asarray(d.mask, dtype=np.float64).ravel()[d.face_index]
    return float((w / w.sum()) @ d.shading(L).mean(axis=1))


# --------------------------------------------------------------------------------------------------------------
# LightingState

def test_no_source_no_lighting():
    s = LightingState()
    assert s.coefficients is None and s.estimated is None and s.direction is None and not s.solved
    for call in (lambda: s.set_preset("front"), lambda: s.set_intensity(1.0), lambda: s.reset(),
                 lambda: s.set_direction((0, 0, 1)), lambda: s.set_coefficients(np.zeros(9)), lambda: s.to_dict()):
        with pytest.raises(LightingError, match="no face has been solved"):
            call()


@pytest.mark.slow
def test_source_gives_the_estimate(state, color_decomposition, gray_decomposition):
    d = color_decomposition
    assert state.coefficients.shape == (9, 3)
    np.testing.assert_array_equal(state.coefficients, d.lighting)
    np.testing.assert_array_equal(state.estimated, d.lighting)
    assert state.label == lt.ESTIMATED and state.preset is None and not state.modified
    # gray photo: the (9, 1) estimate on three equal channels
    g = LightingState()
    g.set_source(gray_decomposition)
    assert gray_decomposition.lighting.shape == (9, 1)
    np.testing.assert_array_equal(g.coefficients, np.repeat(gray_decomposition.lighting, 3, axis=1))
    g.set_source(None)
    assert g.coefficients is None and g.estimated is None


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_exact(state, color_decomposition, name):
    state.set_intensity(0.3)
    state.set_ambient(0.4)
    state.set_preset(name)
    expected = match_exposure(color_decomposition, preset_lighting(name))
    np.testing.assert_array_equal(state.coefficients, np.repeat(expected, 3, axis=1))
    assert state.preset == name and state.label == name
    assert state.intensity == 1.0 and state.ambient == 0.0
    np.testing.assert_allclose(state.direction, PRESETS[name].direction, atol=1e-12)


def test_estimated_preset_and_reset(state, color_decomposition):
    state.set_preset("left")
    state.set_direction((0, 1, 1))
    state.set_color((1, 0.2, 0.2))
    state.set_preset(None)
    np.testing.assert_array_equal(state.coefficients, color_decomposition.lighting)
    state.set_preset("top")
    state.set_preset(lt.ESTIMATED)
    np.testing.assert_array_equal(state.coefficients, color_decomposition.lighting)
    state.set_coefficient(4, 2, 0.9)
    state.set_intensity(2.0)
    state.reset()
    np.testing.assert_array_equal(state.coefficients, state.estimated)
    assert state.label == lt.ESTIMATED and not state.modified


def test_unknown_preset_leaves_state(state):
    state.set_preset("front")
    before = state.coefficients
    with pytest.raises(LightingError, match="unknown lighting preset 'sunset'.*known presets: front"):
        state.set_preset("sunset")
    np.testing.assert_array_equal(state.coefficients, before)
    assert state.preset == "front"


def test_set_direction_moves_a_preset_light(state, color_decomposition):
    state.set_preset("front")
    scale = state.coefficients[1, 0] / preset_lighting("front")[1, 0]     # the exposure-matching factor
    w = np.array([0.3, -0.4, 0.5])
    state.set_direction(w)
    np.testing.assert_allclose(state.direction, w / np.linalg.norm(w), atol=1e-14)
    # the same light (intensity, ambient of the preset), now from w
    expected = scale * lighting_from_direction(w, intensity=1.0, ambient=PRESETS["front"].ambient)
    np.testing.assert_allclose(state.coefficients, expected, atol=1e-12)
    assert state.preset == "front" and state.modified
    # behind the head too
    state.set_direction((0.2, 0.1, -1.0))
    np.testing.assert_allclose(state.direction, np.array([0.2, 0.1, -1.0]) / np.linalg.norm([0.2, 0.1, -1.0]),
                               atol=1e-14)
    state.set_direction(-np.asarray(PRESETS["front"].direction))          # straight behind: a half turn
    np.testing.assert_allclose(state.direction, (0, 0, -1), atol=1e-14)


def test_set_direction_turns_the_estimate_and_keeps_the_other_controls(state):
    est = state.estimated
    state.set_intensity(0.7)
    state.set_color((0.9, 0.6, 0.3))
    state.set_ambient(0.25)
    d0 = state.direction
    w = lt.rotation_between((0, 0, 1), (0.6, 0.3, 0.74)) @ d0
    state.set_direction(w)
    np.testing.assert_allclose(state.direction, w, atol=1e-14)
    assert state.intensity == 0.7 and state.ambient == 0.25
    np.testing.assert_array_equal(state.color, (0.9, 0.6, 0.3))
    # the estimated light turned as a whole: E(n; target) = gain * E(R^T n; est) + ambient * E(n; U)
    R = state.rotation
    np.testing.assert_allclose(R @ d0, w, atol=1e-14)
    gain = 0.7 * np.array([0.9, 0.6, 0.3])
    expected = gain * irradiance(NORMALS @ R, est) + 0.25 * irradiance(NORMALS, state.unit_ambient)
    np.testing.assert_allclose(irradiance(NORMALS, state.coefficients), expected, atol=1e-12)


def test_intensity_colour_ambient(state, color_decomposition):
    d = color_decomposition
    est = state.estimated
    state.set_intensity(1.5)
    np.testing.assert_allclose(state.coefficients, 1.5 * est, atol=1e-14)
    state.set_color((1.0, 0.5, 0.25))
    np.testing.assert_allclose(state.coefficients, 1.5 * est * [1.0, 0.5, 0.25], atol=1e-14)
    direction = state.direction
    state.set_ambient(0.5)
    U = state.unit_ambient
    np.testing.assert_allclose(state.coefficients, 1.5 * est * [1.0, 0.5, 0.25] + 0.5 * U, atol=1e-14)
    np.testing.assert_allclose(state.direction, direction, atol=0)
    # the ambient unit is uniform, white, and alone gives the face the photo's mean exposure
    assert np.all(U[1:] == 0) and np.all(U[0] == U[0, 0]) and U[0, 0] > 0
    E = irradiance(NORMALS, U)
    np.testing.assert_allclose(E, E[0, 0])
    assert _face_mean(d, U) == pytest.approx(_face_mean(d, d.lighting), rel=1e-9)
    state.set_intensity(0.0)
    np.testing.assert_allclose(state.coefficients, 0.5 * U, atol=1e-15)
    assert (state.intensity, state.ambient) == (0.0, 0.5)


def test_colour_does_not_move_the_direction_of_the_estimate(state):
    # the estimate's channels point slightly differently; the direction control ignores the colour
    est = state.estimated
    assert not np.allclose(est[[3, 2, 1], 0] / np.linalg.norm(est[[3, 2, 1], 0]),
                           est[[3, 2, 1], 1] / np.linalg.norm(est[[3, 2, 1], 1]), atol=1e-4)
    d = state.direction
    state.set_color((0.1, 1.0, 0.4))
    np.testing.assert_array_equal(state.direction, d)


def test_linked_coefficient_edit_changes_all_channels_equally(state):
    assert state.linked
    state.set_preset("loop-left")
    state.set_intensity(0.8)
    state.set_color((1.0, 0.7, 0.5))
    state.set_ambient(0.2)
    state.set_direction((0.1, 0.2, 1.0))
    before = state.coefficients
    state.set_coefficient(3, 1, before[3, 1] + 0.05)
    delta = state.coefficients - before
    np.testing.assert_allclose(delta[3], [0.05, 0.05, 0.05], atol=1e-13)
    np.testing.assert_allclose(np.delete(delta, 3, axis=0), 0.0, atol=1e-13)
    assert state.intensity == 0.8 and state.ambient == 0.2
    np.testing.assert_array_equal(state.color, (1.0, 0.7, 0.5))
    assert state.preset is None and state.label == lt.CUSTOM
    # more light toward +x (h4 is the x term) moves the light to the right
    d0 = state.direction
    state.set_coefficient(3, 0, state.coefficients[3, 0] + 0.2)
    assert state.direction[0] > d0[0] + 0.05


def test_unlinked_coefficient_edit_changes_one_channel(state):
    state.linked = False
    before = state.coefficients
    state.set_coefficient(5, 2, -0.3)
    after = state.coefficients
    assert after[5, 2] == pytest.approx(-0.3, abs=1e-14)
    mask = np.ones((9, 3), bool)
    mask[5, 2] = False
    np.testing.assert_allclose(after[mask], before[mask], atol=1e-13)


def test_coefficient_edit_at_zero_intensity_stays_exact(state):
    state.set_intensity(0.0)
    state.set_ambient(0.3)
    state.linked = False
    before = state.coefficients
    state.set_coefficient(0, 0, 0.4)
    after = state.coefficients
    assert after[0, 0] == pytest.approx(0.4, abs=1e-14)
    np.testing.assert_allclose(np.delete(after.ravel(), 0), np.delete(before.ravel(), 0), atol=1e-14)
    assert state.ambient == 0.3


def test_set_coefficients_shapes(state, color_decomposition):
    L = np.linspace(-0.2, 0.6, 9)
    for given in (L, L[:, None]):
        state.set_coefficients(given)
        np.testing.assert_array_equal(state.coefficients, np.repeat(L[:, None], 3, axis=1))
    L3 = np.arange(27, dtype=float).reshape(9, 3) / 30
    state.set_intensity(2.0)
    state.set_coefficients(L3)
    np.testing.assert_array_equal(state.coefficients, L3)
    assert state.intensity == 1.0 and state.label == lt.CUSTOM
    for bad, msg in ((np.zeros(8), r"shape \(9,\), \(9, 1\) or \(9, 3\)"), (np.zeros((9, 2)), "shape"),
                     (np.zeros((3, 9)), "shape"), ([[1, 2]] * 9 + [[1]], "array of numbers"),
                     (np.full(9, np.nan), "finite"), ("abc", "array of numbers"),
                     (np.r_[1e300, np.zeros(8)], "at most"), (np.full(9, -2e6), "at most")):
        with pytest.raises(LightingError, match=msg):
            state.set_coefficients(bad)
    np.testing.assert_array_equal(state.coefficients, L3)


def test_bad_control_values_raise(state):
    before = state.coefficients
    cases = [
        (lambda: state.set_direction((0, 0, 0)), "zero vector"),
        (lambda: state.set_direction((1, np.nan, 0)), "finite"),
        (lambda: state.set_direction((1, 0)), "three finite numbers"),
        (lambda: state.set_intensity(-0.1), ">= 0"),
        (lambda: state.set_intensity(np.inf), "finite"),
        (lambda: state.set_intensity("x"), "number"),
        (lambda: state.set_ambient(-1), ">= 0"),
        (lambda: state.set_color((1.2, 0, 0)), r"in \[0, 1\]"),
        (lambda: state.set_color((1, 1)), r"three numbers"),
        (lambda: state.set_color((np.nan, 0, 0)), r"in \[0, 1\]"),
        (lambda: state.set_coefficient(9, 0, 0.1), r"index must be an integer in 0..8"),
        (lambda: state.set_coefficient(0, 3, 0.1), r"channel must be an integer in 0..2"),
        (lambda: state.set_coefficient(1.5, 0, 0.1), "index"),
        (lambda: state.set_coefficient(0, 0, np.nan), "finite"),
    ]
    for call, msg in cases:
        with pytest.raises(LightingError, match=msg):
            call()
    np.testing.assert_array_equal(state.coefficients, before)
    with pytest.raises(LightingError):
        state.linked = "yes"
    assert issubclass(LightingError, solver.RelightError) and issubclass(LightingError, ValueError)


def test_to_dict_from_dict_round_trip(state, color_decomposition):
    state.set_preset("rembrandt-right")
    state.set_direction((-0.4, 0.5, 0.6))
    state.set_intensity(1.3)
    state.set_color((0.95, 0.8, 0.6))
    state.set_ambient(0.15)
    state.linked = False
    saved = json.loads(json.dumps(state.to_dict()))
    assert saved["format"] == lt.FORMAT and np.shape(saved["coefficients"]) == (9, 3)
    C = state.coefficients
    other = LightingState()
    other.set_source(color_decomposition)
    other.from_dict(saved)
    np.testing.assert_allclose(other.coefficients, C, atol=1e-14)
    np.testing.assert_allclose(other.direction, state.direction, atol=1e-14)
    assert (other.intensity, other.ambient, other.preset, other.label, other.linked) == \
        (1.3, 0.15, "rembrandt-right", "rembrandt-right", False)
    np.testing.assert_array_equal(other.color, (0.95, 0.8, 0.6))
    # a plain lighting record ({"coefficients": ...}, as relight estimate --json writes)
    other.from_dict({"coefficients": color_decomposition.lighting.tolist()})
    np.testing.assert_array_equal(other.coefficients, color_decomposition.lighting)
    assert other.label == lt.CUSTOM


@pytest.mark.parametrize("change, msg", [
    ({"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "rotation"),
    ({"kind": "mystery"}, "unknown lighting kind"),
    ({"kind": "preset", "preset": "nope"}, "unknown lighting preset"),
    ({"base": [[0.0]] * 8}, "shape"),
    ({"color": [2, 0, 0]}, "color"),
    ({"intensity": -1}, ">= 0"),
    ({"linked": "no"}, "linked"),
    ({"format": "something-else"}, "not a relight lighting record"),
])
def test_from_dict_rejects_bad_records(state, change, msg):
    good = state.to_dict()
    state.set_intensity(0.5)
    before = state.coefficients
    with pytest.raises(LightingError, match=msg):
        state.from_dict({**good, **change})
    np.testing.assert_array_equal(state.coefficients, before)
    with pytest.raises(LightingError, match="neither"):
        state.from_dict({"lighting": []})
    with pytest.raises(LightingError, match="JSON object"):
        state.from_dict([1, 2])


def test_set_source_keep_for_a_re_solve(state, color_decomposition, gray_decomposition):
    state.set_preset("loop-right")
    state.set_direction((0.4, 0.4, 0.8))
    state.set_intensity(0.9)
    state.set_color((1.0, 0.9, 0.7))
    state.set_ambient(0.1)
    direction = state.direction
    state.set_source(gray_decomposition, keep=True)                 # another face: the preset re-matched
    assert (state.preset, state.intensity, state.ambient) == ("loop-right", 0.9, 0.1)
    np.testing.assert_allclose(state.direction, direction, atol=1e-14)
    np.testing.assert_array_equal(state.color, (1.0, 0.9, 0.7))
    state.set_intensity(1.0)
    state.set_color((1, 1, 1))
    state.set_ambient(0.0)
    state.set_direction(PRESETS["loop-right"].direction)
    expected = match_exposure(gray_decomposition, preset_lighting("loop-right"))
    np.testing.assert_allclose(state.coefficients, np.repeat(expected, 3, axis=1), atol=1e-12)
    # an estimated base becomes the new estimate; a custom one stays
    state.reset()
    state.set_intensity(1.2)
    state.set_source(color_decomposition, keep=True)
    np.testing.assert_allclose(state.coefficients, 1.2 * color_decomposition.lighting, atol=1e-14)
    state.set_coefficients(np.ones(9))
    state.set_source(gray_decomposition, keep=True)
    np.testing.assert_array_equal(state.coefficients, np.ones((9, 3)))
    state.set_source(color_decomposition)                            # without keep: the estimate
    np.testing.assert_array_equal(state.coefficients, color_decomposition.lighting)


def _signal_log(state):
    """Every signal of the state, as (name, value), in the order emitted."""
    log = []
    state.events.all.connect(lambda info: log.append((info.signal.name, *info.args)))
    return log


def test_events_hear_every_change_once(state, color_decomposition):
    calls = []
    state.events.coefficients.connect(lambda value: calls.append(state.coefficients))
    seen = []
    state.events.coefficients.connect(seen.append)
    state.set_preset("front")
    state.set_direction((1, 0, 1))
    state.set_intensity(0.5)
    state.set_color((1, 1, 0.5))
    state.set_ambient(0.1)
    state.set_coefficient(2, 0, 0.01)
    state.set_coefficients(np.ones(9))
    state.reset()
    state.linked = False
    assert len(seen) == 8                      # the coefficients signal carries the new target ...
    np.testing.assert_array_equal(seen[-1], state.estimated)
    np.testing.assert_array_equal(seen[2], calls[2])     # ... which subscribers also read from the state
    log = _signal_log(state)
    with pytest.raises(LightingError):
        state.set_intensity(-1)
    state.linked = False                       # nor is setting a value it already has a change
    state.reset()
    assert log == []                           # a refused change is no change
    sources = []
    state.events.source.connect(lambda value: sources.append((value, state.solved)))
    state.set_source(None)
    state.set_source(None)                     # no source before and after: no signal
    state.set_source(color_decomposition)
    assert sources == [(None, False), (color_decomposition, True)] and len(seen) == 10
    with pytest.raises(TypeError):
        state.events.coefficients.connect(3)


@pytest.mark.parametrize("setter, args, own", [
    ("set_intensity", (0.5,), "intensity"),
    ("set_ambient", (0.25,), "ambient"),
    ("set_color", ((1.0, 0.5, 0.25),), "color"),
    ("set_direction", ((1.0, 0.2, 0.5),), "direction"),
])
def test_a_setter_emits_only_its_own_signal_once(state, setter, args, own):
    """A control's setter emits its own signal and the target lighting's, each once, after the change."""
    log = _signal_log(state)
    seen = []
    state.events[own].connect(lambda value: seen.append(getattr(state, own)))
    getattr(state, setter)(*args)
    assert [name for name, *_ in log] == [own, "coefficients"]
    np.testing.assert_array_equal(log[0][1], getattr(state, own))        # the new value ...
    np.testing.assert_array_equal(seen[0], getattr(state, own))          # ... already in the state
    np.testing.assert_array_equal(log[1][1], state.coefficients)
    log.clear()
    getattr(state, setter)(*args)                                         # the same value again: no-op
    assert log == []


def test_refused_and_noop_changes_emit_nothing(state):
    log = _signal_log(state)
    for call in (lambda: state.set_intensity(-1), lambda: state.set_ambient(float("nan")),
                 lambda: state.set_color((2, 0, 0)), lambda: state.set_direction((0, 0, 0)),
                 lambda: state.set_preset("no such preset"), lambda: state.set_coefficient(9, 0, 1.0),
                 lambda: state.from_dict({"base": "nonsense"})):
        with pytest.raises(LightingError):
            call()
    with pytest.raises(LightingError):
        state.linked = "yes"
    state.set_intensity(state.intensity)
    state.set_color(state.color)
    state.set_ambient(state.ambient)
    state.linked = state.linked
    state.reset()                                                         # already the estimate
    assert log == []
    LightingState().set_source(None)                                      # never solved: nothing either


def test_preset_linked_and_coefficient_signals(state):
    log = _signal_log(state)
    state.set_intensity(1.5)
    log.clear()
    state.set_preset("front")          # the base (label, direction, target) and the intensity put back to 1
    assert [name for name, *_ in log] == ["preset", "direction", "intensity", "coefficients"]
    assert log[0][1] == "front" and log[2][1] == 1.0
    log.clear()
    state.linked = False
    assert log == [("linked", False)]
    log.clear()
    state.set_coefficient(0, 1, 0.3)   # h1 of one channel: the label becomes custom, the direction stays
    assert [name for name, *_ in log] == ["preset", "coefficients"] and log[0][1] == lt.CUSTOM


def test_gizmo_disc_mapping():
    u, v = np.meshgrid(np.linspace(-1.3, 1.3, 41), np.linspace(-1.3, 1.3, 41))
    dirs = lt.direction_from_disc(u, v)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
    inside = np.hypot(u, v) <= 1
    np.testing.assert_allclose(dirs[inside][:, :2], np.stack([u[inside], v[inside]], -1), atol=1e-12)
    assert np.all(dirs[~inside][:, 2] < 1e-12)                              # the ring is the back half
    back = (np.hypot(u, v) > 1) & (np.hypot(u, v) < 1 + lt.GIZMO_RIM)
    for uu, vv, w in zip(u[inside | back], v[inside | back], dirs[inside | back]):
        np.testing.assert_allclose(lt.disc_from_direction(w), (uu, vv), atol=1e-9)
    np.testing.assert_allclose(lt.direction_from_disc(1 + lt.GIZMO_RIM / 2, 0.0),
                               (np.sqrt(0.5), 0, -np.sqrt(0.5)), atol=1e-12)
    np.testing.assert_allclose(lt.direction_from_disc(0, -5.0), (0, 0, -1), atol=1e-12)   # clamps behind


def test_rotation_between_and_angles():
    for a, b in (((0, 0, 1), (1, 0, 0)), ((0.2, 0.3, 0.9), (-0.2, -0.3, -0.9)), ((1, 0, 0), (1, 0, 0))):
        a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
        R = lt.rotation_between(a, b)
        np.testing.assert_allclose(R @ a, b, atol=1e-14)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0)
    for p in PRESETS.values():
        assert lt.angles_from_direction(p.direction) == pytest.approx((p.azimuth, p.elevation), abs=1e-9)


# --------------------------------------------------------------------------------------------------------------
# LightingPanel

def _gizmo_point(gizmo, u, v) -> QPoint:
    cx, cy, r = gizmo.sphere_geometry()
    return QPoint(round(cx + u * r), round(cy - v * r))


def _expected_direction(gizmo, point: QPoint) -> np.ndarray:
    cx, cy, r = gizmo.sphere_geometry()
    u, v = (point.x() - cx) / r, (cy - point.y()) / r
    return np.array([u, v, np.sqrt(1 - u * u - v * v)])


def test_gizmo_drag_moves_the_light(qtbot, panel, state):
    panel.preset_combo.setCurrentText("front")
    scale = state.coefficients[1, 0] / preset_lighting("front")[1, 0]
    g = panel.gizmo
    emitted = []
    panel.changed.connect(lambda: emitted.append(state.direction))
    start, end = _gizmo_point(g, 0.0, 0.0), _gizmo_point(g, 0.55, 0.3)
    qtbot.mousePress(g, Qt.MouseButton.LeftButton, pos=start)
    np.testing.assert_allclose(state.direction, _expected_direction(g, start), atol=1e-12)
    qtbot.mouseMove(g, pos=_gizmo_point(g, 0.3, 0.2))
    qtbot.mouseMove(g, pos=end)
    qtbot.mouseRelease(g, Qt.MouseButton.LeftButton, pos=end)
    w = _expected_direction(g, end)
    np.testing.assert_allclose(state.direction, w, atol=1e-12)
    assert len(emitted) >= 3                                       # press + each move: tracking
    expected = scale * lighting_from_direction(w, ambient=PRESETS["front"].ambient)
    np.testing.assert_allclose(state.coefficients, expected, atol=1e-12)
    assert state.preset == "front"
    # after release, moves do nothing
    qtbot.mouseMove(g, pos=_gizmo_point(g, -0.5, 0.0))
    np.testing.assert_allclose(state.direction, w, atol=1e-12)
    # the gizmo shows the current lighting: its right half (toward the light) is the brighter one
    img = g.shading(64)
    lum = img[..., :3].mean(-1)
    assert lum[:, 40:][img[:, 40:, 3] > 0].mean() > lum[:, :24][img[:, :24, 3] > 0].mean() + 0.1
    # the coefficient sliders followed (linked: each row shows the channels' mean)
    for i in range(9):
        assert panel.sh_sliders[i][0].value() == panel.sh_position(state.coefficients[i].mean())
    assert panel.direction_label.text().startswith("azimuth +")


def test_gizmo_ring_reaches_behind(qtbot, panel, state):
    g = panel.gizmo
    p = _gizmo_point(g, -(1 + lt.GIZMO_RIM / 2), 0.0)
    qtbot.mousePress(g, Qt.MouseButton.LeftButton, pos=p)
    qtbot.mouseRelease(g, Qt.MouseButton.LeftButton, pos=p)
    d = state.direction
    assert d[2] < -0.5 and d[0] < -0.5
    np.testing.assert_allclose(d, g.direction_at(p), atol=1e-12)
    assert "behind" in panel.direction_label.text()


def test_gizmo_arrow_keys(qtbot, panel, state):
    state.set_preset("front")
    panel.refresh()
    with qtbot.waitSignal(panel.changed):
        qtbot.keyClick(panel.gizmo, Qt.Key.Key_Right)
    assert lt.angles_from_direction(state.direction) == pytest.approx((lp.GIZMO_KEY_STEP, 0.0), abs=1e-9)
    qtbot.keyClick(panel.gizmo, Qt.Key.Key_Up)
    qtbot.keyClick(panel.gizmo, Qt.Key.Key_Up)
    assert lt.angles_from_direction(state.direction) == pytest.approx((5.0, 2 * lp.GIZMO_KEY_STEP), abs=1e-9)


def test_sh_slider_linked_and_unlinked(qtbot, panel, state):
    panel.show_coefficients(True)
    assert panel.sh_area.isVisible()
    assert not panel.sh_sliders[0][1].isVisible() and panel.sh_sliders[0][0].isVisible()   # linked: one per row
    before = state.coefficients
    with qtbot.waitSignal(panel.changed):
        panel.sh_sliders[3][0].setValue(300)
    after = state.coefficients
    target = panel.sh_value(300)
    np.testing.assert_allclose(after[3].mean(), target, atol=1e-12)
    np.testing.assert_allclose(after[3] - before[3], (target - before[3].mean()) * np.ones(3), atol=1e-12)
    np.testing.assert_allclose(np.delete(after, 3, 0), np.delete(before, 3, 0), atol=1e-12)
    assert panel.sh_labels[3][0].text() == f"{target:+.4f}"

    panel.linked_check.setChecked(False)
    assert not state.linked and panel.sh_sliders[0][1].isVisible()
    before = state.coefficients
    with qtbot.waitSignal(panel.changed):
        panel.sh_sliders[6][2].setValue(-250)
    after = state.coefficients
    assert after[6, 2] == pytest.approx(panel.sh_value(-250), abs=1e-12)
    mask = np.ones((9, 3), bool)
    mask[6, 2] = False
    np.testing.assert_allclose(after[mask], before[mask], atol=1e-12)
    # the slider range is scaled to the estimate
    m = max(np.abs(state.estimated).max(), state.scale)
    assert panel.sh_value(lp.SH_STEPS) == pytest.approx(lp.SH_RANGE_FACTOR * m)


def test_preset_combo_applies_presets(qtbot, panel, state, color_decomposition):
    names = [panel.preset_combo.itemText(i) for i in range(panel.preset_combo.count())]
    assert names == [lt.ESTIMATED, *PRESETS]
    assert panel.preset_combo.itemData(1, Qt.ItemDataRole.ToolTipRole) == PRESETS[names[1]].description
    with qtbot.waitSignal(panel.changed):
        panel.preset_combo.setCurrentText("split-right")
    expected = match_exposure(color_decomposition, preset_lighting("split-right"))
    np.testing.assert_array_equal(state.coefficients, np.repeat(expected, 3, axis=1))
    # dim it, then choose the same entry again: the preset comes back
    panel.intensity_slider.setValue(40)
    assert state.intensity == pytest.approx(0.4) and panel.preset_combo.currentText() == "split-right"
    panel.preset_combo.activated.emit(panel.preset_combo.currentIndex())
    np.testing.assert_array_equal(state.coefficients, np.repeat(expected, 3, axis=1))
    # an edited coefficient: the combo shows "custom"
    panel.sh_sliders[0][0].setValue(panel.sh_sliders[0][0].value() - 10)
    assert panel.preset_combo.currentIndex() == -1 and panel.preset_combo.placeholderText() == lt.CUSTOM
    panel.preset_combo.setCurrentText(lt.ESTIMATED)
    np.testing.assert_array_equal(state.coefficients, state.estimated)


def test_sliders_colour_reset(qtbot, panel, state, monkeypatch):
    for sl in [panel.intensity_slider, panel.ambient_slider] + [s for row in panel.sh_sliders for s in row]:
        assert sl.hasTracking()
    with qtbot.waitSignal(panel.changed):
        panel.intensity_slider.setValue(150)
    assert state.intensity == 1.5 and panel.intensity_label.text() == "150 %"
    with qtbot.waitSignal(panel.changed):
        panel.ambient_slider.setValue(30)
    assert state.ambient == pytest.approx(0.3)
    monkeypatch.setattr(QColorDialog, "getColor", lambda *a, **k: QColor.fromRgbF(1.0, 0.5, 0.0))
    with qtbot.waitSignal(panel.changed):
        panel.color_button.click()
    np.testing.assert_allclose(state.color, (1.0, 0.5, 0.0), atol=1e-3)
    monkeypatch.setattr(QColorDialog, "getColor", lambda *a, **k: QColor())      # cancelled: no change
    with qtbot.assertNotEmitted(panel.changed):
        panel.color_button.click()
    panel.apply_color((0.2, 0.4, 0.6))
    np.testing.assert_allclose(state.color, (0.2, 0.4, 0.6))
    errors = []
    panel.failed.connect(errors.append)
    panel.apply_color((2.0, 0, 0))
    assert len(errors) == 1 and "color must be three numbers" in errors[0]
    with qtbot.waitSignal(panel.changed):
        panel.reset_button.click()
    np.testing.assert_array_equal(state.coefficients, state.estimated)
    assert panel.intensity_slider.value() == 100 and panel.ambient_slider.value() == 0
    assert panel.preset_combo.currentText() == lt.ESTIMATED


def test_refresh_shows_state_silently(qtbot, panel, state):
    state.set_preset("bottom")
    state.set_intensity(0.6)
    state.linked = False
    with qtbot.assertNotEmitted(panel.changed):
        panel.refresh()
    assert panel.preset_combo.currentText() == "bottom" and panel.intensity_slider.value() == 60
    assert not panel.linked_check.isChecked()
    assert panel.sh_sliders[2][1].value() == panel.sh_position(state.coefficients[2, 1])


def test_panel_updates_only_what_changed(qtbot, panel, state, monkeypatch):
    """Dragging the intensity re-shows the intensity and the target's preview only: the direction, colour,
    ambient, preset and linked controls are not set again (each follows its own signal)."""
    state.set_direction((0.6, 0.3, 0.7))
    state.set_color((0.9, 0.7, 0.5))
    state.set_ambient(0.2)
    direction_text, ambient = panel.direction_label.text(), panel.ambient_slider.value()
    color_key = panel.color_button.icon().cacheKey()
    touched = []
    for widget, method in ((panel.gizmo, "set_direction"), (panel.direction_label, "setText"),
                           (panel.color_button, "setIcon"), (panel.ambient_slider, "setValue"),
                           (panel.ambient_label, "setText"), (panel.preset_combo, "setCurrentIndex"),
                           (panel.linked_check, "setChecked")):
        monkeypatch.setattr(widget, method, lambda *a, m=method: touched.append(m))
    with qtbot.waitSignal(panel.changed):
        panel.intensity_slider.setValue(170)
    for pos in (160, 150, 140):                                   # a drag: every step tracked
        panel.intensity_slider.setValue(pos)
    monkeypatch.undo()
    assert touched == []
    assert state.intensity == pytest.approx(1.4) and panel.intensity_label.text() == "140 %"
    assert panel.direction_label.text() == direction_text and panel.ambient_slider.value() == ambient
    assert panel.color_button.icon().cacheKey() == color_key
    np.testing.assert_allclose(panel.gizmo._coefficients, state.coefficients)   # the preview followed
    assert panel.sh_sliders[0][0].value() == panel.sh_position(state.coefficients[0].mean())


def test_panel_shows_changes_made_elsewhere(qtbot, panel, state):
    """A change made on the state (not through the panel) shows in its own control, without ``changed``."""
    with qtbot.assertNotEmitted(panel.changed):
        state.set_ambient(0.45)
        state.set_preset("bottom")
        state.set_intensity(0.6)
        state.linked = False
    assert panel.ambient_slider.value() == 0 and panel.ambient_label.text() == "0 %"   # the preset's default
    assert panel.preset_combo.currentText() == "bottom" and panel.intensity_slider.value() == 60
    assert not panel.linked_check.isChecked() and not panel.sh_sliders[2][1].isHidden()
    assert panel.sh_sliders[2][1].value() == panel.sh_position(state.coefficients[2, 1])
    state.set_direction((-1.0, 0.0, 0.2))
    assert panel.direction_label.text().startswith("azimuth -")
    assert panel.intensity_slider.value() == 60 and panel.preset_combo.currentText() == "bottom"


def test_enabled_only_when_solved(qtbot, color_decomposition):
    s = LightingState()
    p = LightingPanel(s)
    qtbot.addWidget(p)
    assert not p.controls.isEnabled() and not p.match_button.isEnabled()
    p.gizmo.dragged.emit(np.array([1.0, 0, 0]))                  # nothing to move: no error, no change
    assert s.coefficients is None
    s.set_source(color_decomposition)
    p.refresh()
    p.set_enabled_for(True)
    assert p.controls.isEnabled() and p.match_button.isEnabled()
    errors = []
    p.failed.connect(errors.append)
    s.set_source(None)
    p.refresh()
    p.set_enabled_for(False)
    p.match_photo("whatever.png")
    assert errors == ["cannot match lighting: no face has been solved yet"]


def _recorder(signal):
    got = []
    signal.connect(lambda *args: got.append(args))
    return got


# The match tests wait by processing events (LightingPanel.wait_for_match), not in a nested event loop
# (qtbot.waitSignal): an earlier test module may have quit the application's loop, after which nested
# loops return at once.

@pytest.mark.slow
def test_match_photo(qtbot, panel, state, data_dir, monkeypatch):
    other = _yale(data_dir, "yaleB20", "P00A-050E+00")
    expected = solver.estimate_lighting(other, method="shbmm")
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(other), ""))
    errors, changed, done = _recorder(panel.failed), _recorder(panel.changed), _recorder(panel.match_done)
    panel.match_button.click()
    assert panel.matching and not panel.match_button.isEnabled()
    assert panel.wait_for_match(MATCH_TIMEOUT_MS)
    assert not errors and len(changed) == 1 and len(done) == 1
    assert not panel.matching and panel.match_button.isEnabled()
    np.testing.assert_allclose(state.coefficients, np.repeat(expected, 3, axis=1), rtol=1e-9, atol=1e-12)
    assert state.label == lt.CUSTOM and panel.preset_combo.currentIndex() == -1
    # Yale B's light at azimuth -50 is on the picture's right (solver.model.yale.light_direction): the
    # matched light brightens the face's right side (irradiance on a normal turned 45 degrees to the
    # picture's right over one turned to its left, measured 0.92 / 0.12) and its gizmo direction points
    # right (measured x = 0.30: the 2D model's test asked 0.5; on this face the estimate's h2 is -0.45
    # against h1 = 2.53, the h1 / h2 trade-off of a face's normals, which tips the band-1 direction
    # toward the back)
    assert light_direction(-50, 0)[0] > 0.7
    sides = solver.sh_basis(np.array([[1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]]) / np.sqrt(2.0)) @ expected[:, 0]
    assert sides[0] > 3.0 * sides[1] and state.direction[0] > 0.25


def test_match_photo_errors(qtbot, panel, state, tmp_path):
    not_image = tmp_path / "notes.png"
    not_image.write_text("this is not a picture\n")
    flat = tmp_path / "flat.png"
    write_image(flat, np.full((120, 160), 0.5, dtype=np.float32))
    before = state.coefficients
    errors, changed = _recorder(panel.failed), _recorder(panel.changed)
    panel.match_photo(not_image)
    assert panel.wait_for_match(MATCH_TIMEOUT_MS)
    panel.match_photo(flat)
    assert panel.wait_for_match(MATCH_TIMEOUT_MS)
    assert len(errors) == 2 and not changed
    (first,), (second,) = errors
    assert first.startswith("cannot match the lighting of notes.png: ") and "\n" not in first
    assert second.startswith("cannot match the lighting of flat.png: ") and "no face" in second
    assert "\n" not in second
    np.testing.assert_array_equal(state.coefficients, before)
    assert panel.match_button.isEnabled()


def test_match_result_for_a_replaced_photo_is_dropped(qtbot, panel, state, data_dir, color_decomposition):
    errors, changed, done = _recorder(panel.failed), _recorder(panel.changed), _recorder(panel.match_done)
    panel.match_photo(_yale(data_dir, "yaleB20", "P00A-050E+00"))
    state.set_source(color_decomposition)                         # another solve meanwhile
    assert panel.wait_for_match(MATCH_TIMEOUT_MS)
    assert len(done) == 1 and not changed and not errors
    np.testing.assert_array_equal(state.coefficients, color_decomposition.lighting)
