"""The desktop app on implausible fits and a project's face index (issue 13, item 6): the fit banner, a
project's ``face`` out of range as an error (never silently face 0), a project file with a UTF-8 BOM."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_app_support import (
    open_and_solve,
    private_settings,
    wait_idle,
    warnings_shown,
    window,
    yale,
)

from relight_app import gui
from relight_app.project import SUFFIX, load_project
from relight_app.state.viewer import TEMPLATE_FACE, ViewerState
from solver.errors import RelightError
from solver.io import read_image
from solver.landmarks import detect_faces


def _project(path, photo, landmarks=None, face=None):
    path.write_text(json.dumps({"format": "relight-project", "version": 1, "image": str(photo),
                                "image_relative": None, "face": face,
                                "landmarks": None if landmarks is None else np.asarray(landmarks).tolist()}))
    return path


@pytest.fixture(scope="module")
def yale_faces(data_dir):
    path = data_dir / "CroppedYale" / "yaleB11" / "yaleB11_P00A+000E+00.pgm"
    img, _ = read_image(path)
    return img, detect_faces(img)


def _state_with(img, faces, pending_landmarks, pending_face) -> ViewerState:
    st = ViewerState()
    g = st.set_image(img, None, name="photo")
    st.pending_landmarks, st.pending_face = pending_landmarks, pending_face
    assert st.set_faces(g, faces)
    return st


def test_project_face_out_of_range_is_an_error_not_face_0(yale_faces):
    img, faces = yale_faces
    assert len(faces) == 1
    st = _state_with(img, faces, None, 99)
    assert st.face_error is not None and "face 99 is out of range: 1 face found" in st.face_error
    assert st.landmarks is None and st.face_index is None            # nothing solved in its place
    saved = faces[0].landmarks + 2.0
    st = _state_with(img, faces, saved, 5)
    assert "face 5 is out of range" in st.face_error and st.face_index == TEMPLATE_FACE
    np.testing.assert_array_equal(st.landmarks, saved)                # the saved points, as placed by hand
    st = _state_with(img, faces, None, 0)
    assert st.face_error is None and st.face_index == 0
    np.testing.assert_array_equal(st.landmarks, faces[0].landmarks)


@pytest.mark.parametrize("face", [-7, -2, True, 1.5, "0"])
def test_project_face_must_be_a_face_number(tmp_path, yale, face):
    proj = _project(tmp_path / f"p{SUFFIX}", yale, face=face)
    with pytest.raises(RelightError, match='"face" must be a face number'):
        load_project(proj)


def test_project_file_with_a_bom_opens(tmp_path, yale):
    proj = _project(tmp_path / f"p{SUFFIX}", yale, face=0)
    proj.write_bytes(b"\xef\xbb\xbf" + proj.read_bytes())
    assert load_project(proj).face == 0


def test_screenshot_of_a_project_whose_face_is_missing_exits_2(qapp, tmp_path, yale, capsys):
    proj = _project(tmp_path / f"p{SUFFIX}", yale, face=99)
    shot = tmp_path / "shot.png"
    capsys.readouterr()
    assert gui.main([str(proj), "--screenshot", str(shot), "--method", "shbmm"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "face 99 is out of range" in err, err
    assert not shot.exists()


def test_opening_a_project_whose_face_is_missing_is_a_dialog(qtbot, window, yale, tmp_path, warnings_shown):
    proj = _project(tmp_path / f"p{SUFFIX}", yale, face=99)
    assert window.open_path(str(proj))
    wait_idle(window)
    assert len(warnings_shown) == 1 and "face 99 is out of range" in warnings_shown[0][2]
    assert window.isVisible() and window.state.landmarks is None


@pytest.mark.slow
def test_fit_banner_shows_an_implausible_fit(qtbot, window, yale, yale_faces, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, yale)
    assert window.state.solved and window.state.fit_warnings == []
    assert window.fit_banner.text() == ""                                 # an ordinary photo: no banner
    img, faces = yale_faces
    W = img.shape[1]
    lm = faces[0].landmarks
    mirrored = np.c_[W - 1 - lm[:, 0], lm[:, 1]]
    proj = _project(tmp_path / f"mirrored{SUFFIX}", yale, landmarks=mirrored, face=-1)
    assert window.open_path(str(proj))
    wait_idle(window)
    assert window.state.solved and not warnings_shown                    # not a modal dialog
    text = window.fit_banner.text()
    assert "implausible" in text and "mirrored" in text, text
    window.state.set_landmarks(lm)                                        # dragged back onto the face
    wait_idle(window)
    assert window.state.solved and window.fit_banner.text() == ""


@pytest.mark.slow
def test_a_matched_reference_photo_is_an_input(qtbot, window, yale, tmp_path, warnings_shown):
    """The photo read by "Match lighting of another photo..." is protected from the exports and the
    screenshot, as the photo and the project are."""
    from solver.io import write_image

    open_and_solve(qtbot, window, yale)
    ref = tmp_path / "reference.png"
    write_image(ref, read_image(yale)[0][:, ::-1])
    before = ref.read_bytes()
    window.panel.match_photo(ref)
    assert window.panel.wait_for_match()
    for write in (window.export_relit, lambda p: gui.save_screenshot(window, p)):
        with pytest.raises(RelightError, match="refusing to overwrite an input"):
            write(ref)
    assert ref.read_bytes() == before and ref.resolve() in [p.resolve() for p in window.inputs()]
