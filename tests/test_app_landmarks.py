"""Landmark editing in the desktop app: drag, undo/redo, reset, the placed template, picking a face; each
edit re-solves with the edited landmarks."""

from __future__ import annotations

import numpy as np
import pytest
from test_app_support import (  # noqa: F401 - fixtures
    click_item, drag_item, open_and_solve, private_settings, wait_idle, warnings_shown, window, yale, yale_no_face,
)

from relight_app import gui, pipeline
from relight_app.widgets import workers
from relight_app.state.viewer import TEMPLATE_FRACTION, ViewerState, place_template
from solver import load_model
from solver.errors import RelightError
from solver.landmarks import Face

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


def _faces(n=2):
    rng = np.random.default_rng(1)
    out = []
    for i in range(n):
        lm = rng.uniform(10 + 60 * i, 50 + 60 * i, size=(68, 2))
        out.append(Face(box=(10 + 60 * i, 10, 50 + 60 * i, 50), landmarks=lm))
    return out


def test_state_edits_undo_redo_reset_and_pick():
    st = ViewerState()
    gen = st.set_image(np.zeros((120, 200), np.float32), None)
    faces = _faces(2)
    assert st.set_faces(gen, faces)
    np.testing.assert_array_equal(st.landmarks, faces[0].landmarks)
    assert st.face_index == 0 and not st.can_undo and not st.edited
    assert st.move_landmark(30, 5.5, 7.25)
    assert tuple(st.landmarks[30]) == (5.5, 7.25) and st.edited
    np.testing.assert_array_equal(np.delete(st.landmarks, 30, 0), np.delete(faces[0].landmarks, 30, 0))
    assert not st.move_landmark(30, 5.5, 7.25)          # no change, no undo step
    assert st.pick_face(1) and st.face_index == 1
    np.testing.assert_array_equal(st.landmarks, faces[1].landmarks)
    assert st.undo() and st.face_index == 0 and tuple(st.landmarks[30]) == (5.5, 7.25)
    assert st.undo() and not st.edited and not st.can_undo
    np.testing.assert_array_equal(st.landmarks, faces[0].landmarks)
    assert st.redo() and tuple(st.landmarks[30]) == (5.5, 7.25)
    assert st.reset_landmarks() and not st.edited
    np.testing.assert_array_equal(st.landmarks, faces[0].landmarks)
    assert st.undo() and st.edited                      # the reset itself is undoable
    assert st.move_landmark(0, 1, 1) and not st.can_redo      # a new edit clears the redo history
    with pytest.raises(RelightError):
        st.pick_face(2)
    with pytest.raises(IndexError):
        st.move_landmark(68, 0, 0)
    with pytest.raises(RelightError):
        st.set_landmarks(np.zeros((5, 2)))
    # a result of a solve started before the edit is dropped
    sid = st.request_solve()
    g, s, _, lm = st.begin_solve(sid)
    st.move_landmark(1, 2, 2)
    assert st.request_solve() != s
    assert not st.set_decomposition(g, s, object(), object())
    assert st.decomposition is None


def test_place_template_is_centred_at_40_percent_width():
    t = load_model().template
    placed = place_template(t, (300, 200))
    width = placed[:, 0].max() - placed[:, 0].min()
    assert width == pytest.approx(TEMPLATE_FRACTION * 300)
    centre = (placed.min(0) + placed.max(0)) / 2
    np.testing.assert_allclose(centre, [149.5, 99.5])
    # the shape is the template's (a similarity: same aspect)
    np.testing.assert_allclose(np.ptp(placed, 0) / np.ptp(t, 0), [width / np.ptp(t[:, 0])] * 2, rtol=1e-12)


def _landmark_dots(window):
    return window.view.movable_items()


def test_drag_a_landmark_then_undo_redo_reset_resolve(qtbot, window, yale, warnings_shown):
    open_and_solve(qtbot, window, yale)
    st = window.state
    detected = st.faces[0].landmarks.copy()
    np.testing.assert_array_equal(st.decomposition.landmarks, detected)
    window.view_combo.setCurrentText("original")        # where the landmarks are drawn and dragged
    dots = _landmark_dots(window)
    assert len(dots) == 68 and all(d.isVisible() for d in dots)
    assert not window.undo_action.isEnabled() and not window.reset_landmarks_action.isEnabled()
    nose = dots[30]
    before = np.array([nose.pos().x(), nose.pos().y()])
    old = st.decomposition
    with qtbot.waitSignal(window.solve_done, timeout=60_000):
        drag_item(window.view, nose, 12, 8)
    moved = np.array([nose.pos().x(), nose.pos().y()])
    scale = window.view.current_scale()
    np.testing.assert_allclose(moved - before, np.array([12, 8]) / scale, atol=1.0 / scale + 1e-6)
    np.testing.assert_allclose(st.landmarks[30], moved)
    np.testing.assert_array_equal(np.delete(st.landmarks, 30, 0), np.delete(detected, 30, 0))
    wait_idle(window)
    assert st.decomposition is not old                   # re-solved ...
    np.testing.assert_array_equal(st.decomposition.landmarks, st.landmarks)   # ... with the edited points
    assert window.undo_action.isEnabled() and window.reset_landmarks_action.isEnabled()
    assert window.undo_action.shortcut().toString() == "Ctrl+Z"
    assert "Ctrl+Shift+Z" in [k.toString() for k in window.redo_action.shortcuts()]

    window.undo_action.trigger()
    wait_idle(window)
    np.testing.assert_array_equal(st.landmarks, detected)
    np.testing.assert_array_equal(st.decomposition.landmarks, detected)
    np.testing.assert_allclose([_landmark_dots(window)[30].pos().x(), _landmark_dots(window)[30].pos().y()],
                               detected[30])
    window.redo_action.trigger()
    wait_idle(window)
    np.testing.assert_allclose(st.landmarks[30], moved)
    np.testing.assert_array_equal(st.decomposition.landmarks, st.landmarks)
    window.reset_landmarks_action.trigger()
    wait_idle(window)
    np.testing.assert_array_equal(st.decomposition.landmarks, detected)
    assert not warnings_shown


def test_quick_edits_are_debounced_into_one_solve(qtbot, window, yale, monkeypatch):
    open_and_solve(qtbot, window, yale)
    calls = []
    real = pipeline.decompose

    def counting(image, **kw):
        calls.append(np.array(kw["landmarks"]))
        return real(image, **kw)

    monkeypatch.setattr(pipeline, "decompose", counting)
    lm = window.state.landmarks.copy()
    for k in range(5):
        window.move_landmark(k, lm[k, 0] + 2, lm[k, 1] + 1)
    assert window.state.solving
    wait_idle(window)
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0], window.state.landmarks)
    np.testing.assert_allclose(calls[0][:5], lm[:5] + [2, 1])


def test_no_face_says_so_and_template_can_be_placed_and_solved(qtbot, window, yale_no_face, warnings_shown):
    open_and_solve(qtbot, window, yale_no_face)
    st = window.state
    assert st.faces == [] and st.landmarks is None
    assert window.status_text() == gui.NO_FACE_TEXT
    assert "No face was found" in window.banner.text() and window.banner.place_button.isVisible()
    assert window.place_action.isEnabled()
    window.banner.place_button.click()
    expected = place_template(load_model().template, st.size)
    np.testing.assert_allclose(st.landmarks, expected)
    assert st.face_index == gui.TEMPLATE_FACE and st.view == "original"
    dots = _landmark_dots(window)
    assert len(dots) == 68 and all(d.isVisible() for d in dots)
    assert window.banner.text() == ""
    wait_idle(window)
    assert st.solved, warnings_shown
    assert window.status_text().startswith("landmarks placed by hand \u2014 relit")
    np.testing.assert_allclose(st.decomposition.landmarks, expected)
    # adjusting a placed point re-solves too; reset goes back to the template as placed
    window.move_landmark(8, expected[8, 0], expected[8, 1] + 5)
    wait_idle(window)
    assert st.decomposition.landmarks[8, 1] == pytest.approx(expected[8, 1] + 5)
    window.reset_landmarks()
    np.testing.assert_allclose(st.landmarks, expected)
    wait_idle(window)
    assert not warnings_shown


def test_several_faces_pick_one_by_click_or_combo(qtbot, window, data_dir, warnings_shown):
    path = data_dir / "landmarks" / "breakingbad.jpg"
    open_and_solve(qtbot, window, path)
    st = window.state
    assert len(st.faces) >= 2 and st.face_index == 0
    assert window.status_text().startswith(f"{len(st.faces)} faces found, face 1 picked")
    assert "faces found" in window.banner.text() and window.banner.face_combo.isVisible()
    window.view_combo.setCurrentText("original")
    others = [it for it in window.view.landmark_items if not it.movable]
    assert {it.data(gui.FACE_ROLE) for it in others} == set(range(1, len(st.faces)))
    with qtbot.waitSignal(window.solve_done, timeout=60_000):
        click_item(window.view, next(it for it in others if it.data(gui.FACE_ROLE) == 1))
    wait_idle(window)
    assert st.face_index == 1
    np.testing.assert_array_equal(st.decomposition.landmarks, st.faces[1].landmarks)
    assert window.banner.face_combo.currentIndex() == 1
    assert {it.data(gui.FACE_ROLE) for it in window.view.movable_items()} == {1}
    window.banner.face_combo.activated.emit(0)           # the user picks "Face 1" in the combo
    wait_idle(window)
    assert st.face_index == 0
    np.testing.assert_array_equal(st.decomposition.landmarks, st.faces[0].landmarks)
    window.undo()                                          # picking is undoable
    wait_idle(window)
    assert st.face_index == 1
    assert not warnings_shown
