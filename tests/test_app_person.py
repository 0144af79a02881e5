"""The desktop app's person scope: View > Relight the whole person, its project fields (scope and the matte's
brush strokes) and what the export then changes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6.QtCore import QEvent, QPointF, Qt
from test_app_support import (  # noqa: F401 - fixtures
    _mouse, make_window, open_and_solve, private_settings, wait_idle, warnings_shown, window,
)

from relight_app.project import load_project, save_project
from solver.errors import RelightError
from solver.io import read_image

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


def _changed(a, b):
    return np.abs(a.astype(np.float64) - b.astype(np.float64)).max(axis=2) > 2 / 255


def test_scope_toggle_relights_the_person_or_the_face(qtbot, window, obama_photo, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, obama_photo)
    st = window.state
    d = st.decomposition
    assert st.scope == "person" and d.scope.name == "person" and d.scope.matte is not None
    assert window.scope_action.isChecked()
    window.panel.preset_combo.setCurrentText("left")
    wait_idle(window)
    photo, _ = read_image(obama_photo)
    person = read_image(window.export_relit(tmp_path / "person.png"))[0]
    alpha = d.person_alpha
    beyond = (alpha > 0.99) & (np.asarray(d.mask) == 0)          # hair, neck, clothes
    outside = alpha == 0
    assert beyond.mean() > 0.05 and outside.mean() > 0.05
    assert _changed(person, photo)[beyond].mean() > 0.3
    np.testing.assert_array_equal(person[outside], photo[outside])

    window.scope_action.trigger()                                # off: the face only, solved again
    wait_idle(window)
    assert st.scope == "face" and st.decomposition.scope.name == "face" and not window.scope_action.isChecked()
    face = read_image(window.export_relit(tmp_path / "face.png"))[0]
    assert _changed(face, photo)[beyond].mean() < 0.5 * _changed(person, photo)[beyond].mean()
    assert not warnings_shown


def test_matte_strokes_round_trip_through_the_project(qtbot, window, obama_photo, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, obama_photo)
    st = window.state
    H, W = st.image.shape[:2]
    alpha = st.decomposition.person_alpha
    ys, xs = np.nonzero((alpha > 0.99) & (np.asarray(st.decomposition.mask) == 0))
    x, y = float(xs[len(xs) // 2]), float(ys[len(ys) // 2])      # a point of the person beyond the face
    strokes = [{"mode": "remove", "radius": 12.0, "points": [[x, y]]},
               {"mode": "add", "radius": 5.0, "points": [[-50.0, -50.0], [-10.0, -20.0]]}]    # off the photo
    assert st.set_scope("person", strokes)
    wait_idle(window)
    d = st.decomposition
    assert d.person_alpha[int(y), int(x)] == 0 and list(d.scope.strokes) == strokes
    out = window.save_project(tmp_path / "p")
    saved = json.loads(out.read_text())
    assert saved["scope"] == "person" and saved["matte_strokes"] == strokes

    other = make_window(qtbot)
    assert other.open_path(str(out))
    wait_idle(other)
    s2 = other.state
    assert s2.scope == "person" and list(s2.matte_strokes) == strokes
    np.testing.assert_array_equal(s2.decomposition.person_alpha, d.person_alpha)
    # face scope is kept too
    assert other.choose_scope("face")
    wait_idle(other)
    assert json.loads(other.save_project(tmp_path / "f").read_text())["scope"] == "face"
    assert not warnings_shown


@pytest.mark.parametrize("field, value", [("scope", "body"), ("matte_strokes", "abc"),
                                          ("matte_strokes", [{"mode": "add", "radius": 0, "points": [[1, 2]]}]),
                                          ("matte_strokes", [{"mode": "add", "radius": 3, "points": [[1, None]]}])])
def test_bad_scope_or_strokes_in_a_project_are_one_line_errors(obama_photo, tmp_path, field, value):
    from relight_app.project import Project

    path = save_project(tmp_path / "p", Project(image=obama_photo, landmarks=np.zeros((68, 2))))
    obj = json.loads(path.read_text())
    obj[field] = value
    path.write_text(json.dumps(obj))
    with pytest.raises(RelightError) as e:
        load_project(path)
    msg = str(e.value)
    assert "\n" not in msg and field in msg


def test_matte_brush_paints_undoes_and_relights_without_a_solve(qtbot, window, obama_photo, tmp_path,
                                                               warnings_shown):
    """Edit > Matte brush: a stroke dragged on the photo view takes the person there out of the matte (the
    relight follows, without a new solve); Undo / Redo step through it; strokes off the photo or with
    bad points are harmless."""
    open_and_solve(qtbot, window, obama_photo)
    st = window.state
    d0 = st.decomposition
    alpha0 = d0.person_alpha.copy()
    ys, xs = np.nonzero((alpha0 > 0.99) & (np.asarray(d0.mask) == 0))
    x, y = float(xs[len(xs) // 2]), float(ys[len(ys) // 2])
    window.brush_size.setValue(10)
    window.brush_actions["remove"].trigger()
    assert window.view.brush_mode == "remove" and st.view == "original"
    assert window.view.matte_item is not None and window.view.matte_item.isVisible()
    solves = []
    st.events.progress.connect(lambda value: solves.append(value))
    vp = window.view.viewport()
    start = QPointF(window.view.mapFromScene(QPointF(x, y)))
    _mouse(vp, QEvent.Type.MouseButtonPress, start, Qt.MouseButton.LeftButton)
    for k in range(1, 4):
        _mouse(vp, QEvent.Type.MouseMove, start + QPointF(2.0 * k, 0.0), Qt.MouseButton.LeftButton)
    _mouse(vp, QEvent.Type.MouseButtonRelease, start + QPointF(6.0, 0.0), Qt.MouseButton.NoButton)
    wait_idle(window)
    assert len(st.matte_strokes) == 1 and st.matte_strokes[0]["mode"] == "remove"
    assert st.matte_strokes[0]["radius"] == 10.0
    d1 = st.decomposition
    assert d1.person_alpha[int(round(y)), int(round(x))] == 0 and d1.scope.matte is d0.scope.matte      # no new matte
    assert not solves                                             # relit with the stroke, not solved again
    assert np.array_equal(d1.landmarks, d0.landmarks)
    assert window.clear_strokes_action.isEnabled()

    assert window.undo()
    wait_idle(window)
    assert st.matte_strokes == () and np.array_equal(st.decomposition.person_alpha, alpha0)
    assert window.redo()
    wait_idle(window)
    np.testing.assert_array_equal(st.decomposition.person_alpha, d1.person_alpha)

    # off the photo: nothing changes but the history; bad points: one warning, nothing changes
    assert window.paint_stroke("add", 20.0, [[-500.0, -500.0], [-300.0, -400.0]])
    wait_idle(window)
    np.testing.assert_array_equal(st.decomposition.person_alpha, d1.person_alpha)
    n = len(st.matte_strokes)
    assert not window.paint_stroke("add", 5.0, [[float("nan"), 3.0]])
    assert len(st.matte_strokes) == n and len(warnings_shown) == 1 and "stroke" in warnings_shown[0][2]
    window.set_brush(None)
    assert window.view.brush_mode is None and not window.view.matte_item.isVisible()
