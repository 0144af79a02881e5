"""The desktop app's person scope: View > Relight the whole person, its project fields (scope and the matte's
brush strokes) and what the export then changes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_app_support import (  # noqa: F401 - fixtures
    make_window, open_and_solve, private_settings, wait_idle, warnings_shown, window,
)

from relight_app.project import load_project, save_project
from solver.errors import RelightError
from solver.io import read_image


def _changed(a, b):
    return np.abs(a.astype(np.float64) - b.astype(np.float64)).max(axis=2) > 2 / 255


def test_scope_toggle_relights_the_person_or_the_face(qtbot, window, obama_photo, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, obama_photo)
    st = window.state
    d = st.decomposition
    assert st.scope == "person" and d.scope == "person" and d.matte is not None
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
    assert st.scope == "face" and st.decomposition.scope == "face" and not window.scope_action.isChecked()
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
    assert d.person_alpha[int(y), int(x)] == 0 and list(d.matte_strokes) == strokes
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
