"""The Relight dock inside the window: lighting controls re-render without re-solving, a landmark re-solve
keeps the lighting being edited, and a failed "match lighting" is a dialog."""

from __future__ import annotations

import numpy as np
import pytest
from test_app_support import (  # noqa: F401 - fixtures
    open_and_solve, pixels, private_settings, wait_idle, warnings_shown, window, yale,
)

from solver.io import write_image

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


def test_controls_rerender_without_resolving(qtbot, window, yale, warnings_shown):
    open_and_solve(qtbot, window, yale)
    st, panel = window.state, window.panel
    d, sid = st.decomposition, st.solve_id
    before = pixels(window)
    face = st.maps.mask > 0.5
    frames = []
    window.frame_done.connect(lambda: frames.append(1))
    panel.gizmo.dragged.emit(np.array([0.8, 0.2, 0.57]))       # the light dragged to the right
    after_gizmo = pixels(window)
    assert np.abs(after_gizmo.astype(int) - before)[face].max() > 8
    slider = panel.sh_sliders[0][0]                            # h1, linked channels: brighter overall
    slider.setValue(slider.value() + 20)
    brighter = pixels(window)
    assert brighter[face].astype(int).mean() > after_gizmo[face].astype(int).mean()
    assert frames and st.decomposition is d and st.solve_id == sid and not st.solving   # no re-solve
    assert "(adjusted)" in window.status_text() or "custom" in window.status_text()
    assert not warnings_shown


def test_resolve_after_a_landmark_edit_keeps_the_preset(qtbot, window, yale, warnings_shown):
    open_and_solve(qtbot, window, yale)
    st = window.state
    window.panel.preset_combo.setCurrentText("right")
    window.panel.intensity_slider.setValue(120)
    old = st.decomposition
    window.move_landmark(8, float(st.landmarks[8, 0]), float(st.landmarks[8, 1]) + 3)
    wait_idle(window)
    assert st.decomposition is not old
    assert st.lighting.preset == "right" and abs(st.lighting.intensity - 1.2) < 1e-12
    assert window.panel.preset_combo.currentText() == "right"
    assert window.status_text().endswith("relit: right (adjusted)")
    assert not warnings_shown


def test_failed_match_is_a_dialog(qtbot, window, yale, tmp_path, warnings_shown):
    open_and_solve(qtbot, window, yale)
    L = window.state.coefficients.copy()
    flat = tmp_path / "flat.png"
    write_image(flat, np.full((100, 120), 0.4, np.float32))
    with qtbot.waitSignal(window.panel.match_done, timeout=60_000):
        window.panel.match_photo(str(flat))
    assert len(warnings_shown) == 1 and "\n" not in warnings_shown[0][2]
    np.testing.assert_array_equal(window.state.coefficients, L)
    # a photo with a face: its lighting is applied, re-rendered, not re-solved
    sid = window.state.solve_id
    other = yale.parent / "yaleB11_P00A+050E+00.pgm"
    with qtbot.waitSignal(window.panel.match_done, timeout=60_000):
        window.panel.match_photo(str(other))
    assert len(warnings_shown) == 1
    assert not np.allclose(window.state.coefficients, L) and window.state.solve_id == sid
    assert window.wait_for_frame()
