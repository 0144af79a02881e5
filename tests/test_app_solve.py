"""The desktop app's background solve: stage progress, Cancel, failures, the default method, and the
solve running off the GUI thread while its event loop goes on (benchmarks/responsiveness.py times it)."""

from __future__ import annotations

import inspect
import threading
import time

import numpy as np
import pytest
from PySide6.QtCore import QTimer
from test_app_support import (  # noqa: F401 - fixtures
    make_window, open_and_solve, private_settings, wait_idle, warnings_shown, window, yale,
)

from relight_app import gui, pipeline
from relight_app.widgets import workers
from solver import decompose
from solver.decompose import STAGES

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

def test_progress_shows_stages_and_cancel_keeps_the_window_usable(qtbot, warnings_shown, yale):
    window = make_window(qtbot, method=None)            # the default method: a solve of a few seconds
    seen, texts = [], []
    jobs = window.solver.solves                          # the solve jobs' signals (relight_app.widgets.workers.Jobs)
    jobs.progress.connect(lambda key, stage, f: seen.append(stage))
    outcome = []
    jobs.cancelled.connect(lambda key: outcome.append("cancelled"))
    jobs.finished.connect(lambda key, result: outcome.append("finished"))

    def on_progress(*_):
        texts.append((window.progress.isVisible(), window.cancel_button.isVisible(), window.progress.text()))
        if len(texts) == 2:
            window.cancel_button.click()                 # the user cancels as soon as a stage shows

    jobs.progress.connect(on_progress)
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
    assert window.solver.wait_for_workers(60_000)           # the worker stopped at a stage boundary ...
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
    assert window.state.maps.mode == ("hybrid" if default == "mrf" else "ratio")
    assert not warnings_shown


def test_solver_failure_is_a_dialog_and_the_landmarks_stay_editable(qtbot, window, yale, warnings_shown,
                                                                   monkeypatch):
    from solver.errors import RelightError

    real = pipeline.decompose
    open_and_solve(qtbot, window, yale)

    def broken(image, **kw):
        raise RelightError("the pose fit failed")

    monkeypatch.setattr(pipeline, "decompose", broken)
    window.move_landmark(30, 80, 90)
    wait_idle(window)
    assert len(warnings_shown) == 1 and "pose fit failed" in warnings_shown[0][2]
    assert window.state.solve_status == "failed" and not window.state.solved
    assert window.status_text() == "1 face found \u2014 solving failed"
    assert all(it.isVisible() for it in window.view.movable_items())     # back to editing
    monkeypatch.setattr(pipeline, "decompose", real)
    window.undo()
    wait_idle(window)
    assert window.state.solved and len(warnings_shown) == 1


def test_the_solve_runs_off_the_gui_thread_while_the_event_loop_runs(qtbot, warnings_shown, data_dir, monkeypatch):
    """A real solve (default method, a 910 x 1137 portrait) runs on a thread other than the GUI thread, and
    meanwhile the GUI thread's event loop goes on delivering events: a 10 ms timer's ticks arrive between the
    solve's start and its end. (No duration is asserted; benchmarks/responsiveness.py times the gaps.)"""
    gui_thread = threading.get_ident()
    solving = threading.Event()
    solve_threads, ticks = [], []
    real = pipeline.decompose

    def spy(*args, **kwargs):                    # the real solve, noting its thread and when it runs
        solve_threads.append(threading.get_ident())
        solving.set()
        try:
            return real(*args, **kwargs)
        finally:
            solving.clear()

    monkeypatch.setattr(pipeline, "decompose", spy)
    window = make_window(qtbot, method=None)
    assert window.open_path(str(data_dir / "portraits" / "obama.jpg"))
    assert window.wait_for_detection(60_000)
    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append((threading.get_ident(), solving.is_set(), window.state.solving)))
    timer.start()
    assert window.state.solving
    with qtbot.waitSignal(window.solve_done, timeout=120_000):
        pass
    timer.stop()
    assert window.state.solved, warnings_shown
    assert len(solve_threads) == 1 and solve_threads[0] != gui_thread
    during = [t for t in ticks if t[1]]                                # ticks delivered while the solve ran
    assert len(during) >= 3 and all(t[2] for t in during), (len(during), len(ticks))
    assert {t[0] for t in ticks} == {gui_thread}                      # ... by the GUI thread's event loop


# --------------------------------------------------------------------------------------------------------------
# the solve controller on its own (a ViewerState, no window)

def _controller(qtbot, yale):
    from relight_app.widgets.solve_controller import SolveController
    from relight_app.state.viewer import ViewerState
    from solver.io import read_image

    st = ViewerState()
    st.method = "shbmm"
    ctl = SolveController(st)
    with qtbot.waitSignal(ctl.solve_done, timeout=60_000):
        st.set_image(read_image(yale)[0], yale)          # the image event starts detection, then the solve
    assert st.solved
    return st, ctl


def test_controller_debounces_edits_into_one_solve(qtbot, yale, monkeypatch):
    from relight_app.widgets.solve_controller import SOLVE_DELAY_MS

    st, ctl = _controller(qtbot, yale)
    calls = []
    real = pipeline.decompose
    monkeypatch.setattr(pipeline, "decompose", lambda image, **kw: calls.append(kw["landmarks"]) or real(image, **kw))
    lm = st.landmarks.copy()
    t0 = time.perf_counter()
    for k in range(4):                                      # edits of the state itself: the controller hears them
        st.move_landmark(k, lm[k, 0] + 1, lm[k, 1])
        qtbot.wait(SOLVE_DELAY_MS // 3)                     # each before the previous one's delay ran out
    assert st.solve_status == "queued" and not calls
    with qtbot.waitSignal(ctl.solve_done, timeout=60_000):
        pass
    assert time.perf_counter() - t0 >= 3 * (SOLVE_DELAY_MS // 3) / 1000 + SOLVE_DELAY_MS / 1000 - 0.05
    assert len(calls) == 1 and st.solve_status == "done"
    np.testing.assert_array_equal(calls[0], st.landmarks)
    np.testing.assert_array_equal(st.decomposition.landmarks, st.landmarks)
    ctl.shutdown()


def test_controller_drops_a_stale_result(qtbot, yale, monkeypatch):
    """A solve that finishes after the landmarks were edited again is dropped by its solve id; the newer
    solve's result is the one kept."""
    st, ctl = _controller(qtbot, yale)
    real = pipeline.decompose
    started = []

    def slow(image, **kw):           # the first solve finishes only after the edit below
        started.append(kw["landmarks"])
        if len(started) == 1:
            time.sleep(0.5)
        return real(image, **kw)

    monkeypatch.setattr(pipeline, "decompose", slow)
    finished, kept = [], []
    ctl.solves.finished.connect(lambda key, result: finished.append(key))
    st.events.solve.connect(lambda status: status == "done" and kept.append(st.solve_id))
    st.move_landmark(30, float(st.landmarks[30, 0]) + 2, float(st.landmarks[30, 1]))
    ctl.request(0)
    qtbot.waitUntil(lambda: bool(started), timeout=30_000)
    first = ctl.job
    ctl.job = None                   # let the first run finish instead of stopping at its next stage
    st.move_landmark(31, float(st.landmarks[31, 0]) + 2, float(st.landmarks[31, 1]))
    with qtbot.waitSignal(ctl.solve_done, timeout=60_000):
        pass
    assert ctl.wait_for_workers(60_000)
    assert len(finished) == 2 and finished[0] == first.key and finished[0][1] < finished[1][1]
    assert kept == [finished[1][1]]                                  # only the newer result was taken
    np.testing.assert_array_equal(st.decomposition.landmarks, st.landmarks)
    np.testing.assert_array_equal(started[1], st.landmarks)
    ctl.shutdown()


def test_a_result_the_state_cannot_take_ends_the_solve_as_failed(qtbot, window, yale, warnings_shown,
                                                                 monkeypatch):
    """Issue 13.2: an exception while the solve's result is taken (the lighting's ``set_source`` /
    ``from_dict`` inside the solved slot) used to leave the solve "done" without ``solve_done``; now it
    ends as failed with a one-line dialog and the waits return."""
    from relight_app.state.lighting import LightingState

    real = LightingState.set_source

    def broken(self, decomposition, keep=False):
        if decomposition is None:                  # a new photo clears the lighting: fine
            return real(self, decomposition, keep=keep)
        raise ValueError("cannot take this result\n(second line)")

    monkeypatch.setattr(LightingState, "set_source", broken)
    ended = []
    window.solve_done.connect(ended.append)
    assert window.open_path(str(yale))
    assert window.wait_until_idle(30_000), window.status_text()     # the wait returns
    st = window.state
    assert st.solve_status == "failed" and not st.solved and ended == [st.generation]
    assert len(warnings_shown) == 1
    text = warnings_shown[0][2]
    assert text.startswith("solving failed:") and "cannot take this result" in text and "\n" not in text
    assert window.status_text() == "1 face found \u2014 solving failed"
