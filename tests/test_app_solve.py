"""The desktop app's background solve: stage progress, Cancel, failures, the default method, and the
event loop staying responsive while a real solve runs."""

from __future__ import annotations

import inspect
import time

import numpy as np
from PySide6.QtCore import QTimer
from test_app_support import (  # noqa: F401 - fixtures
    make_window, open_and_solve, private_settings, wait_idle, warnings_shown, window, yale,
)

from relight_app import gui, workers
from solver import decompose
from solver.decompose import STAGES

#: Bound on the longest gap between 10 ms timer ticks while a solve runs: a responsiveness check,
#: generous on purpose (a frozen window shows gaps of the solve's length, seconds).
MAX_GAP_S = 0.25


def test_progress_shows_stages_and_cancel_keeps_the_window_usable(qtbot, warnings_shown, yale):
    window = make_window(qtbot, method=None)            # the default method: a solve of a few seconds
    seen, texts = [], []
    window._solve_signals.progress.connect(lambda g, s, stage, f: seen.append(stage))
    outcome = []
    window._solve_signals.cancelled.connect(lambda g, s: outcome.append("cancelled"))
    window._solve_signals.finished.connect(lambda g, s, d, m: outcome.append("finished"))

    def on_progress(*_):
        texts.append((window.progress.isVisible(), window.cancel_button.isVisible(), window.progress.text()))
        if len(texts) == 2:
            window.cancel_button.click()                 # the user cancels as soon as a stage shows

    window._solve_signals.progress.connect(on_progress)
    assert window.open_path(str(yale))
    with qtbot.waitSignal(window.solve_done, timeout=60_000):
        pass
    st = window.state
    assert st.solve_status == "cancelled" and not st.solved and not st.solving
    assert window.status_text() == f"1 face found \u2014 {gui.CANCELLED_TEXT}"
    assert not window.progress.isVisible() and not window.cancel_button.isVisible()
    vis, cancel_vis, text = texts[0]
    assert vis and cancel_vis and text.split()[0] in STAGES
    assert seen[0] == STAGES[0] and set(seen) <= set(STAGES) | {"mrf"}
    window._pool.waitForDone(60_000)                       # the worker stopped at a stage boundary ...
    qtbot.wait(50)
    assert outcome == ["cancelled"]                        # ... by solver.Cancelled, not by finishing
    assert not st.solved and not warnings_shown
    # the window stays usable: solve again, to the end this time
    window.state.method = "shbmm"
    window.solve_action.trigger()
    wait_idle(window)
    assert st.solved and st.solve_status == "done"
    assert window.status_text().startswith("1 face found \u2014 relit")


def test_solve_uses_the_library_default_method(qtbot, warnings_shown, yale):
    window = make_window(qtbot, method=None)
    open_and_solve(qtbot, window, yale)
    default = inspect.signature(decompose).parameters["method"].default
    assert window.state.decomposition.method == default
    assert window.state.maps.mode == ("eq22" if default == "mrf" else "ratio")
    assert not warnings_shown


def test_solver_failure_is_a_dialog_and_the_landmarks_stay_editable(qtbot, window, yale, warnings_shown,
                                                                   monkeypatch):
    from solver.errors import RelightError

    real = workers.decompose
    open_and_solve(qtbot, window, yale)

    def broken(image, **kw):
        raise RelightError("the pose fit failed")

    monkeypatch.setattr(workers, "decompose", broken)
    window.move_landmark(30, 80, 90)
    wait_idle(window)
    assert len(warnings_shown) == 1 and "pose fit failed" in warnings_shown[0][2]
    assert window.state.solve_status == "failed" and not window.state.solved
    assert window.status_text() == "1 face found \u2014 solving failed"
    assert all(it.isVisible() for it in window.view.movable_items())     # back to editing
    monkeypatch.setattr(workers, "decompose", real)
    window.undo()
    wait_idle(window)
    assert window.state.solved and len(warnings_shown) == 1


def test_event_loop_stays_responsive_during_a_solve(qtbot, warnings_shown, data_dir):
    """A 10 ms timer keeps firing while a real solve (default method, a 910 x 1137 portrait) runs."""
    window = make_window(qtbot, method=None)
    path = data_dir / "portraits" / "obama.jpg"
    assert window.open_path(str(path))
    assert window.wait_for_detection(60_000)
    ticks = []
    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    ended = []
    window.solve_done.connect(lambda g: ended.append(time.perf_counter()))
    timer.start()
    t0 = time.perf_counter()
    assert window.state.solving
    with qtbot.waitSignal(window.solve_done, timeout=120_000):
        pass
    timer.stop()
    assert window.state.solved, warnings_shown
    during = np.array([t for t in ticks if t <= ended[0]])
    gaps = np.diff(np.concatenate([[t0], during]))
    print(f"solve {ended[0] - t0:.2f} s, {len(during)} ticks, longest gap {gaps.max() * 1000:.0f} ms, "
          f"median {np.median(gaps) * 1000:.1f} ms")
    assert ended[0] - t0 > 0.5          # a real solve, long enough to see a freeze
    assert gaps.max() < MAX_GAP_S, f"the event loop stalled for {gaps.max() * 1000:.0f} ms during the solve"
