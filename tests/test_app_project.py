"""The desktop app's files: project save/open round trip, bad project files, export of the relit photo
(the pixels ``relight run`` writes) and of the maps, recent files, and the File/Edit/View/Help menus."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from test_app_support import (  # noqa: F401 - fixtures
    make_window, open_and_solve, pixels, private_settings, show_photo_as, wait_idle, warnings_shown, window, yale,
)

from relight_app import gui
from relight_app.maps import ALL_MAP_NAMES, MAP_NAMES
from relight_app.project import SUFFIX, load_project
from solver.errors import RelightError
from solver.io import read_image, write_image


@pytest.mark.slow
def test_project_round_trip(qtbot, window, yale, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, yale)
    st = window.state
    window.move_landmark(30, float(st.landmarks[30, 0]) + 3.25, float(st.landmarks[30, 1]) - 2.5)
    wait_idle(window)
    window.panel.preset_combo.setCurrentText("left")
    window.panel.intensity_slider.setValue(130)
    window.panel.ambient_slider.setValue(20)
    window.choose_view("split")
    window.split_slider.setValue(30)
    assert st.split == pytest.approx(0.3) and window.split_action.isVisible()
    shown = pixels(window)
    photo8 = np.rint(read_image(yale)[0] * 255).astype(np.uint8)
    cut = round(0.3 * photo8.shape[1])
    np.testing.assert_array_equal(shown[:, :cut, 0], photo8[:, :cut])          # the photo left of the divider
    assert np.abs(shown[:, cut:, 0].astype(int) - photo8[:, cut:]).max() > 8    # relit right of it
    assert st.lighting.preset == "left" and st.lighting.intensity == pytest.approx(1.3)
    out = window.save_project(tmp_path / "session")               # the suffix is added
    assert out == tmp_path / f"session{SUFFIX}" and out.is_file()
    assert [p.name for p in tmp_path.iterdir()] == [out.name]      # written atomically: no temporary left
    assert window.project_file == out and out.name in window.windowTitle()
    saved = json.loads(out.read_text())
    assert saved["image"] == str(yale.resolve()) and saved["view"] == "split"
    np.testing.assert_allclose(saved["lighting"]["coefficients"], st.coefficients)

    other = make_window(qtbot)
    assert other.open_path(str(out))
    wait_idle(other)
    s2 = other.state
    assert s2.path == yale and s2.view == "split" and other.view_combo.currentText() == "split"
    assert s2.split == pytest.approx(0.3) and other.split_slider.value() == 30
    np.testing.assert_allclose(s2.landmarks, st.landmarks, atol=1e-4)
    np.testing.assert_allclose(s2.decomposition.landmarks, s2.landmarks)       # solved with the saved points
    assert s2.face_index == st.face_index == 0
    np.testing.assert_array_equal(s2.faces[0].landmarks, st.faces[0].landmarks)
    assert s2.lighting.preset == "left" and s2.lighting.intensity == pytest.approx(1.3)
    assert s2.lighting.ambient == pytest.approx(0.2)
    np.testing.assert_allclose(s2.coefficients, st.coefficients, rtol=1e-6, atol=1e-9)
    assert other.panel.intensity_slider.value() == 130
    shot = tmp_path / "shot.png"                                    # --screenshot of a project
    assert gui.main([str(out), "--screenshot", str(shot), "--method", "shbmm"]) == 0 and shot.is_file()
    other.reset_landmarks()                                         # reset goes back to the detection
    np.testing.assert_array_equal(s2.landmarks, s2.faces[0].landmarks)
    wait_idle(other)
    assert not warnings_shown


@pytest.mark.parametrize("content, message", [
    ("{not json", "not a relight project (invalid JSON"),
    ('{"format": "something-else"}', "not a relight project"),
    ('{"format": "relight-project", "version": 1, "image": "/nowhere/p.png", "landmarks": null}', "p.png"),
    ('{"format": "relight-project", "version": 1, "image": null, "landmarks": [[1, 2]]}', "68 finite"),
    ('{"format": "relight-project", "version": 1, "image": null, "view": "sideways"}', "unknown view"),
    ('{"format": "relight-project", "version": 1, "image": null, "split": 2}', "split"),
])
def test_bad_project_file_is_a_one_line_dialog(qtbot, window, tmp_path, warnings_shown, content, message):
    path = tmp_path / f"bad{SUFFIX}"
    path.write_text(content)
    gen = window.state.generation
    assert window.open_path(str(path)) is False
    assert len(warnings_shown) == 1
    text = warnings_shown[0][2]
    assert message in text and "\n" not in text
    assert window.state.generation == gen and not window.state.has_image


def test_save_project_refuses_to_overwrite_the_photo(qtbot, window, tmp_path, yale, warnings_shown):
    photo = tmp_path / f"face{SUFFIX}"
    photo.write_bytes(yale.read_bytes())                  # a photo that happens to have the project suffix
    show_photo_as(window, yale, photo)
    before = photo.read_bytes()
    with pytest.raises(RelightError, match="refusing to overwrite an input"):
        window.save_project(photo)
    assert photo.read_bytes() == before
    with pytest.raises(RelightError, match="not found|relight project"):
        load_project(tmp_path / f"missing{SUFFIX}")


@pytest.mark.slow
def test_export_relit_is_what_relight_run_writes(qtbot, window, data_dir, tmp_path, warnings_shown):
    src = data_dir / "yalefaces" / "subject01.normal"      # a 320 x 243 gray photo with background (GIF)
    open_and_solve(qtbot, window, src)
    st = window.state
    window.move_landmark(33, float(st.landmarks[33, 0]) + 2, float(st.landmarks[33, 1]) + 1)
    wait_idle(window)
    window.panel.preset_combo.setCurrentText("loop-left")
    window.panel.ambient_slider.setValue(10)
    out = window.export_relit(tmp_path / "gui.png")
    assert out.is_file()
    # the same job on the command line: these landmarks, this lighting as a lighting file, same method
    (tmp_path / "L.json").write_text(json.dumps(st.lighting.to_dict()))
    (tmp_path / "lm.json").write_text(json.dumps({"landmarks": st.landmarks.tolist()}))
    r = subprocess.run([sys.executable, "-m", "relight_app.cli", "run", str(src), "-o", str(tmp_path / "cli.png"),
                        "--light", str(tmp_path / "L.json"), "--landmarks", str(tmp_path / "lm.json"),
                        "--method", st.decomposition.method], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    a, ia = read_image(out)
    b, ib = read_image(tmp_path / "cli.png")
    assert a.shape == b.shape == read_image(src)[0].shape and ia.bit_depth == ib.bit_depth
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - read_image(src)[0]).max() > 0.1                 # relit, not the photo
    # never over the input
    photo = tmp_path / "in.png"
    write_image(photo, read_image(src)[0])
    show_photo_as(window, photo, photo)
    before = photo.read_bytes()
    with pytest.raises(RelightError, match="input"):
        window.export_relit(photo)
    assert photo.read_bytes() == before
    assert not warnings_shown


@pytest.mark.slow
def test_export_maps_writes_the_save_maps_files(qtbot, window, yale, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, yale)
    folder = tmp_path / "maps"
    written = window.export_maps(folder)
    assert sorted(p.name for p in written) == sorted(ALL_MAP_NAMES)          # the app relights the person
    rec = json.loads((folder / "lighting.json").read_text())
    np.testing.assert_allclose(rec["coefficients"], window.state.decomposition.lighting, atol=1e-7)
    lm = json.loads((folder / "landmarks.json").read_text())
    np.testing.assert_allclose(lm["landmarks"], window.state.landmarks, atol=1e-3)
    with pytest.raises(RelightError, match="already exists"):
        window.export_maps(folder)
    assert window.export_maps(folder, overwrite=True)


def test_recent_files_max_8_in_private_settings(qtbot, window, tmp_path, private_settings, warnings_shown):
    paths = []
    for i in range(gui.MAX_RECENT + 2):
        p = tmp_path / f"img{i}.png"
        write_image(p, np.full((40, 50), i / 20, np.float32))
        assert window.open_path(str(p))
        wait_idle(window)
        paths.append(str(p.resolve()))
    recent = window.recent.files()
    assert recent == paths[::-1][: gui.MAX_RECENT]
    assert window.open_path(paths[3])
    wait_idle(window)
    assert window.recent.files()[0] == paths[3] and len(window.recent.files()) == gui.MAX_RECENT
    ini = list(private_settings.rglob("*.ini"))
    assert ini and paths[3] in "".join(f.read_text() for f in ini)    # stored in the private folder
    assert window.settings.fileName().startswith(str(private_settings))
    window.recent_menu.aboutToShow.emit()                 # File > Open Recent is opened
    acts = [a for a in window.recent_menu.actions() if a.toolTip() in paths]
    assert [a.toolTip() for a in acts] == window.recent.files()
    acts[1].trigger()                                     # File > Open Recent > 2
    wait_idle(window)
    assert str(window.state.path.resolve()) == window.recent.files()[0]
    gone = tmp_path / "img9.png"
    gone.unlink()
    assert window.open_path(str(gone)) is False and len(warnings_shown) == 1


def test_menus_and_standard_shortcuts(window):
    menus = [a.text().replace("&", "") for a in window.menuBar().actions()]
    assert menus == ["File", "Edit", "View", "Help"]
    assert window.open_action.shortcut().toString() == "Ctrl+O"
    assert window.save_action.shortcut().toString() == "Ctrl+S"
    assert window.undo_action.shortcut().toString() == "Ctrl+Z"
    assert window.quit_action.shortcut().toString() == "Ctrl+Q"
    assert window.zoom_in_action.shortcut().toString() in ("Ctrl++", "Ctrl+=")
    assert window.zoom_out_action.shortcut().toString() == "Ctrl+-"
    assert sorted(window.view_actions) == sorted(gui.VIEWS)
    window.view_actions["albedo"].trigger()
    assert window.state.view == "albedo" and window.view_combo.currentText() == "albedo"
    assert "Extended Yale Face Database B" in window.about_text()


@pytest.mark.slow
def test_file_dialog_paths(qtbot, window, yale, tmp_path, warnings_shown, monkeypatch):
    """The menu actions behind the file dialogs (the dialogs answer with chosen paths)."""
    from PySide6.QtWidgets import QFileDialog, QMessageBox

    answers = {}
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (answers["open"], ""))
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (answers["save"], ""))
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", lambda *a, **k: answers["folder"])
    questions = []
    monkeypatch.setattr(QMessageBox, "question",
                        lambda *a, **k: questions.append(a[2]) or QMessageBox.StandardButton.Yes)
    answers["open"] = str(yale)
    window.open_action.trigger()
    wait_idle(window)
    assert window.state.path == yale and window.state.solved
    answers["save"] = str(tmp_path / "p")                       # Save project: asks for a name the first time
    window.save_action.trigger()
    assert (tmp_path / f"p{SUFFIX}").is_file() and window.project_file == tmp_path / f"p{SUFFIX}"
    answers["save"] = str(tmp_path / "relit.png")
    window.export_action.trigger()
    assert read_image(tmp_path / "relit.png")[0].shape == read_image(yale)[0].shape
    answers["folder"] = str(tmp_path / "maps")
    (tmp_path / "maps").mkdir()
    window.export_maps_action.trigger()
    assert not questions and all((tmp_path / "maps" / n).is_file() for n in MAP_NAMES)
    window.export_maps_action.trigger()                          # again: asks before overwriting
    assert len(questions) == 1 and "Overwrite" in questions[0]
    answers["save"] = str(yale)                                   # never over the photo: a dialog
    window.export_action.trigger()
    assert len(warnings_shown) == 1 and "refusing to overwrite an input" in warnings_shown[0][2]


def _project(path, photo, lighting=None):
    """A project file at ``path`` naming ``photo`` (relative, from another folder too) with ``lighting``."""
    path.write_text(json.dumps({"format": "relight-project", "version": 1, "image": str(photo),
                                "image_relative": None, "landmarks": None, "lighting": lighting or {}}))
    return path


def test_screenshot_never_writes_over_the_projects_photo(qapp, tmp_path, yale, capsys):
    """Issue 13.1: ``relight-app P.relight.json --screenshot PHOTO`` used to replace the photo the project
    names (only the argument itself was protected)."""
    photo = tmp_path / "photos" / "face.png"
    photo.parent.mkdir()
    write_image(photo, read_image(yale)[0])
    before = photo.read_bytes()
    proj = _project(tmp_path / f"p{SUFFIX}", photo)
    capsys.readouterr()
    for out in (photo, tmp_path / "photos" / ".." / "photos" / "face.png"):
        assert gui.main([str(proj), "--screenshot", str(out), "--method", "shbmm"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "refusing to overwrite" in err and "face.png" in err, err
        assert photo.read_bytes() == before
    assert sorted(p.name for p in photo.parent.iterdir()) == ["face.png"]      # no temporary left


@pytest.mark.slow
def test_outputs_refuse_every_input_of_the_window(qtbot, window, yale, tmp_path, warnings_shown):
    """The screenshot and the exports refuse the photo and the project file the window has read."""
    photo = tmp_path / "face.png"
    write_image(photo, read_image(yale)[0])
    proj = _project(tmp_path / f"p{SUFFIX}", photo)
    assert window.open_path(str(proj))
    wait_idle(window)
    assert window.state.solved
    saved = {p: p.read_bytes() for p in (photo, proj)}
    for target in (photo, proj):
        with pytest.raises(RelightError, match="refusing to overwrite an input"):
            gui.save_screenshot(window, target)
        with pytest.raises(RelightError, match="refusing to overwrite an input"):
            window.export_relit(target)
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "albedo.png").symlink_to(photo)             # a map name that is the photo
    with pytest.raises(RelightError, match="input"):
        window.export_maps(maps, overwrite=True)
    assert {p: p.read_bytes() for p in (photo, proj)} == saved
    assert window.inputs() == [photo.resolve(), proj]
    assert not warnings_shown


BAD_LIGHTING = [
    ({"coefficients": "abc"}, "coefficients"),
    ({"coefficients": [[float("nan")] * 3] * 9}, "coefficients"),
    ({"base": [[0.1] * 3] * 9, "intensity": -1}, "intensity must be >= 0"),
]


@pytest.mark.parametrize("lighting, message", BAD_LIGHTING)
def test_project_with_bad_lighting_is_refused_when_opened(qtbot, window, yale, tmp_path, warnings_shown,
                                                          capsys, lighting, message):
    """Issue 13.2: a project's invalid lighting used to raise inside the solved slot, after the solve: the
    solve never ended (``--screenshot`` waited, then exited 0 with the estimated lighting)."""
    proj = _project(tmp_path / f"p{SUFFIX}", yale, lighting)
    with pytest.raises(RelightError, match=message):
        load_project(proj)
    shot = tmp_path / "shot.png"
    capsys.readouterr()
    assert gui.main([str(proj), "--screenshot", str(shot), "--method", "shbmm"]) == 2    # not a timed-out wait (1)
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '"lighting"' in err and message in err, err
    assert not shot.exists()
    assert window.open_path(str(proj)) is False                          # the app: a one-line dialog
    assert len(warnings_shown) == 1 and message in warnings_shown[0][2] and "\n" not in warnings_shown[0][2]
    assert not window.state.has_image
