"""The desktop app's relight mode (View > Relight mode, the toolbar's Mode combo): hybrid (the mrf default),
the paper's Eq. 22, or Eq. 16 for shbmm. Switching re-renders the relit view from maps built on a worker
thread, a re-solve keeps the choice when it can, the export and project files follow it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_app_support import (  # noqa: F401 - fixtures
    make_window, open_and_solve, pixels, private_settings, wait_idle, warnings_shown, yale,
)

import solver
from relight_app import gui
from relight_app.project import SUFFIX, load_project
from relight_app.state.viewer import ViewerState
from solver.errors import RelightError
from solver.io import read_image
from solver.relight import prepare

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


def _u8(image) -> np.ndarray:
    """A relit image as the photo view shows it: RGB, 8 bits."""
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    return np.rint(np.clip(a[..., :3], 0.0, 1.0) * 255).astype(np.int64)


def _modes(window) -> dict:
    """Each mode action's (enabled, checked)."""
    return {m: (a.isEnabled(), a.isChecked()) for m, a in window.mode_actions.items()}


@pytest.fixture
def mrf_window(qtbot, warnings_shown):
    """A window solving with the library's default method (mrf)."""
    return make_window(qtbot, method=None)


def test_switching_mode_rerenders_the_relit_view_and_the_export_follows(qtbot, mrf_window, obama_photo, tmp_path,
                                                                       warnings_shown):
    w = mrf_window
    open_and_solve(qtbot, w, obama_photo)
    st = w.state
    d = st.decomposition
    assert d.method == "mrf" and st.relight_mode is None and st.effective_relight_mode == "hybrid"
    assert _modes(w) == {"hybrid": (True, True), "eq22": (True, False), "ratio": (True, False)}   # mrf: all three
    assert w.mode_combo.currentData() == "hybrid" and w.status.mode_label.text() == "relight mode: hybrid"
    assert w.mode_menu.title() == "Relight &mode"
    assert [a.text() for a in w.mode_menu.actions()] == [
        "Hybrid \u2014 keep the photo (default)", "Eq. 22 \u2014 re-synthesize (paper)", "Eq. 16 \u2014 SHBMM ratio"]
    w.panel.preset_combo.setCurrentText("left")
    L = st.coefficients.copy()
    hybrid = pixels(w)
    np.testing.assert_allclose(hybrid, _u8(solver.relight(d, L, mode="hybrid")), atol=2)

    w.mode_actions["eq22"].trigger()                       # the user's way: the menu
    assert st.relight_mode == "eq22" and w.status.mode_label.text().startswith("relight mode: Eq. 22")
    wait_idle(w)                                            # the maps come from the worker thread
    assert st.maps_mode == "eq22" and not st.maps_stale and st.decomposition is d
    assert w.status.mode_label.text() == "relight mode: Eq. 22"
    assert _modes(w) == {"hybrid": (True, False), "eq22": (True, True), "ratio": (True, False)}
    assert w.mode_combo.currentData() == "eq22"
    eq22 = pixels(w)
    np.testing.assert_allclose(eq22, _u8(solver.relight(d, L, mode="eq22")), atol=2)
    changed = np.abs(eq22 - hybrid).max(axis=2) > 8
    assert changed.sum() > 1000                            # the frame changed with the mode...
    assert not changed[st.maps.mask == 0].any()            # ...on the face only
    np.testing.assert_array_equal(st.coefficients, L)      # the lighting did not

    out = w.export_relit(tmp_path / "eq22.png")            # File > Export relit image: the mode in use
    exported = read_image(out)[0]
    expected = solver.relight(d, L, mode="eq22")
    assert exported.shape == expected.shape
    assert np.abs(exported - expected).max() <= 1.5 / 255  # 8-bit file: rounding + 1/255 renderer tolerance
    from relight_app.pipeline import render_relit

    np.testing.assert_allclose(render_relit(d, L, renderer="auto", mode="eq22"), expected, atol=1 / 255)
    w.mode_combo.setCurrentIndex(0)                        # the toolbar: back to hybrid
    assert st.relight_mode == "hybrid"
    wait_idle(w)
    np.testing.assert_array_equal(pixels(w), hybrid)
    other = read_image(w.export_relit(tmp_path / "hybrid.png"))[0]
    assert np.abs(other - exported).max() > 0.1
    assert not warnings_shown


def test_export_in_eq22_is_what_relight_run_writes(qtbot, mrf_window, yale, tmp_path, cli, warnings_shown):
    w = mrf_window
    open_and_solve(qtbot, w, yale)
    st = w.state
    w.panel.preset_combo.setCurrentText("left")
    w.choose_relight_mode("eq22")
    wait_idle(w)
    out = w.export_relit(tmp_path / "gui.png")
    (tmp_path / "L.json").write_text(json.dumps(st.lighting.to_dict()))
    (tmp_path / "lm.json").write_text(json.dumps({"landmarks": st.landmarks.tolist()}))
    args = ["run", yale, "--light", tmp_path / "L.json", "--landmarks", tmp_path / "lm.json"]
    for mode in ("eq22", "hybrid"):
        r = cli(*args, "-o", tmp_path / f"{mode}.png", "--relight-mode", mode)
        assert r.returncode == 0, r.stderr
    a = read_image(out)[0]
    np.testing.assert_array_equal(a, read_image(tmp_path / "eq22.png")[0])
    assert np.abs(a - read_image(tmp_path / "hybrid.png")[0]).max() > 0.05     # the mode matters here
    assert not warnings_shown


def test_the_choice_survives_a_resolve_and_shbmm_offers_only_eq16(qtbot, mrf_window, yale, warnings_shown):
    w = mrf_window
    st = w.state
    before = _modes(w)
    assert before["ratio"] == (True, False) and before["hybrid"] == (True, True)
    open_and_solve(qtbot, w, yale)
    assert w.choose_relight_mode("eq22")
    wait_idle(w)
    first = st.decomposition
    w.move_landmark(33, float(st.landmarks[33, 0]) + 1.5, float(st.landmarks[33, 1]))     # re-solves
    wait_idle(w)
    assert st.decomposition is not first and st.relight_mode == "eq22" and st.maps_mode == "eq22"
    np.testing.assert_array_equal(st.maps.mask, prepare(st.decomposition, "eq22").mask)
    assert _modes(w)["eq22"] == (True, True)

    st.method = "shbmm"                                     # a shbmm solve cannot relight by Eq. 22
    assert w.solver.request(0)
    wait_idle(w)
    assert st.decomposition.method == "shbmm"
    assert st.relight_mode is None and st.effective_relight_mode == "ratio" and st.maps_mode == "ratio"
    assert _modes(w) == {"hybrid": (False, False), "eq22": (False, False), "ratio": (True, True)}
    assert w.status.mode_label.text() == "relight mode: Eq. 16 ratio"
    item = w.mode_combo.model().item
    assert [item(i).isEnabled() for i in range(3)] == [False, False, True]
    assert not warnings_shown
    assert w.choose_relight_mode("hybrid") is False         # e.g. from a script: a one-line dialog
    assert len(warnings_shown) == 1 and "mrf" in warnings_shown[0][2] and "\n" not in warnings_shown[0][2]
    assert st.relight_mode is None and _modes(w)["ratio"] == (True, True)
    assert not st.maps_stale


def test_state_relight_mode_without_qt(yale):
    """ViewerState alone (no controller): the maps are rebuilt at once, with one event each."""
    image = read_image(yale)[0]
    d = solver.decompose(image)
    st = ViewerState()
    gen = st.set_image(image, None)
    st.set_faces(gen, [])
    st.set_landmarks(d.landmarks)
    sid = st.request_solve()
    st.begin_solve(sid)
    assert st.set_decomposition(gen, sid, d, prepare(d))
    log = []
    st.events.all.connect(lambda info: log.append((info.signal.name, *info.args)))
    assert st.frame_args()["maps"] is st.maps and st.maps_mode == "hybrid"
    assert st.set_relight_mode("eq22")
    assert log == [("relight_mode", "eq22"), ("maps", "eq22")]
    ref = prepare(d, "eq22")
    assert st.maps_mode == "eq22" and st.frame_args()["mode"] == ref.mode
    np.testing.assert_array_equal(st.maps.ratio_weight, ref.ratio_weight)
    assert not np.array_equal(prepare(d, "hybrid").ratio_weight, ref.ratio_weight)
    assert st.set_relight_mode("eq22") is False and len(log) == 2
    with pytest.raises(RelightError, match="unknown relight mode") as info:
        st.set_relight_mode("paper")
    assert "\n" not in str(info.value) and st.relight_mode == "eq22" and len(log) == 2

    shb = solver.decompose(image, method="shbmm", landmarks=d.landmarks)
    sid = st.request_solve()
    st.begin_solve(sid)
    log.clear()
    assert st.set_decomposition(gen, sid, shb, prepare(shb), None)
    assert st.relight_mode is None and st.maps_mode == "ratio" and not st.maps_stale
    assert log == [("relight_mode", None), ("solve", "done")]
    with pytest.raises(RelightError, match="needs an mrf decomposition"):
        st.set_relight_mode("eq22")
    assert st.offered_relight_modes == ("ratio",)


def test_project_saves_and_restores_the_relight_mode(qtbot, mrf_window, yale, tmp_path, warnings_shown):
    w = mrf_window
    open_and_solve(qtbot, w, yale)
    w.choose_relight_mode("eq22")
    wait_idle(w)
    out = w.save_project(tmp_path / "p")
    saved = json.loads(out.read_text())
    assert saved["relight_mode"] == "eq22"
    assert load_project(out).relight_mode == "eq22"

    other = make_window(qtbot, method=None)
    assert other.open_path(str(out))
    assert other.state.relight_mode == "eq22" and _modes(other)["eq22"] == (True, True)
    wait_idle(other)
    assert other.state.maps_mode == "eq22" and other.state.effective_relight_mode == "eq22"
    np.testing.assert_allclose(pixels(other), pixels(w), atol=1)

    del saved["relight_mode"]                               # an older project file: the default
    old = tmp_path / f"old{SUFFIX}"
    old.write_text(json.dumps(saved))
    assert load_project(old).relight_mode is None
    assert other.open_path(str(old))
    assert other.state.relight_mode is None
    wait_idle(other)
    assert other.state.maps_mode == "hybrid" and _modes(other)["hybrid"] == (True, True)
    assert not warnings_shown


@pytest.mark.parametrize("value", ["paper", 22, ["eq22"]])
def test_project_with_an_invalid_relight_mode_is_refused_in_one_line(qtbot, mrf_window, yale, tmp_path,
                                                                    warnings_shown, capsys, value):
    proj = tmp_path / f"bad{SUFFIX}"
    proj.write_text(json.dumps({"format": "relight-project", "version": 1, "image": str(yale),
                                "landmarks": None, "relight_mode": value}))
    with pytest.raises(RelightError, match="unknown relight mode"):
        load_project(proj)
    assert mrf_window.open_path(str(proj)) is False
    assert len(warnings_shown) == 1
    text = warnings_shown[0][2]
    assert "relight mode" in text and "\n" not in text and proj.name in text
    assert not mrf_window.state.has_image
    capsys.readouterr()
    assert gui.main([str(proj), "--screenshot", str(tmp_path / "shot.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "relight mode" in err


def test_command_line_relight_mode(qapp, yale, tmp_path, capsys):
    shot = tmp_path / "shot.png"
    assert gui.main([str(yale), "--screenshot", str(shot), "--method", "shbmm", "--relight-mode", "eq22"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--relight-mode eq22" in err and not shot.exists()
    assert gui.main([str(yale), "--screenshot", str(shot), "--relight-mode", "paper"]) == 2
    assert not shot.exists()
