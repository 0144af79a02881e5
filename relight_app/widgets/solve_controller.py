"""The desktop app's background detection and solve, as a controller over a
:class:`relight_app.state.viewer.ViewerState` (Qt side).

:class:`SolveController` subscribes to the state's events and owns what the window used to do itself:

* a new photo (``image`` event) cancels the running solve and starts detection
  (:func:`relight_app.widgets.workers.detect`);
* the detection result goes to :meth:`ViewerState.set_faces`, and its landmarks are solved at once;
* every landmark edit (``landmarks`` event: a drag, undo, redo, reset, pick a face, place the template)
  asks for a new solve after :data:`SOLVE_DELAY_MS` (the debounce: further edits meanwhile restart the
  delay, so quick edits give one solve); the running solve is cancelled;
* the solve (:func:`relight_app.widgets.workers.solve`, the library's default method unless ``state.method``
  names one) reports its stages to :meth:`ViewerState.set_progress`; :meth:`cancel` stops it at the next
  stage boundary (its progress callback raises :class:`solver.Cancelled`);
* results carry the ``(generation, solve_id)`` they were started with; one for a replaced photo or landmark
  set is dropped (the state refuses it);
* the relight mode: a solve builds its maps in the state's chosen mode (:attr:`ViewerState.relight_mode`);
  when the choice changes (``relight_mode`` event), or a solve's maps are of another mode than the one
  wanted now, the maps are rebuilt on a thread of their own (:func:`relight_app.widgets.workers.relight_maps`, so
  they never wait behind a solve) and handed to :meth:`ViewerState.set_maps`; the controller sets
  :attr:`ViewerState.background_maps`. Maps that cannot be built: a warning, and the choice goes back.

Detection and solves share one thread of a pool (:func:`relight_app.widgets.workers.thread_pool`), so they run one
at a time. Signals: ``detection_done(generation)`` when the current photo's detection has ended;
``solve_done(generation)`` when the current solve request has ended (result, failure, cancel; or right
after detection when there is nothing to solve); ``warning(message)`` with a one-line message for the
user (detection or solve failed). A result the state cannot take (an exception in the result's slot, e.g.
a project's lighting that cannot be applied) ends the detection or the solve as failed, with that
warning, so nothing waits for it.
"""

from __future__ import annotations

import numpy as np

from PySide6.QtCore import QObject, QTimer, Signal

from relight_app.widgets import workers
from relight_app.state.viewer import ViewerState
from solver.errors import one_line

__all__ = ["SolveController", "SOLVE_DELAY_MS"]

#: Delay between a landmark edit and the solve it asks for (further edits meanwhile restart it).
SOLVE_DELAY_MS = 300


class SolveController(QObject):
    """Detection and the solve of ``state``'s photo in the background (see the module text)."""

    detection_done = Signal(int)
    solve_done = Signal(int)
    warning = Signal(str)

    def __init__(self, state: ViewerState, parent: QObject | None = None, *, renderer: str = "auto"):
        super().__init__(parent)
        self.state = state
        self.renderer = renderer
        self.pool = workers.thread_pool(self)           # detection and solves, one at a time
        self.detections = workers.Jobs(self.pool, self)
        self.solves = workers.Jobs(self.pool, self)
        self.maps_jobs = workers.Jobs(workers.thread_pool(self), self)     # relight-mode maps, their own thread
        self.maps_job: workers.Job | None = None        # the maps being waited for
        self._maps_n = 0                                # key of the maps jobs: (n, decomposition, mode)
        self.job: workers.Job | None = None             # the solve being waited for
        self._rescope = False                           # the wanted solve is a re-scope (request)
        self.timer = QTimer(self)
        self.timer.setSingleShot(True)
        self.timer.setInterval(SOLVE_DELAY_MS)
        self.timer.timeout.connect(self._start)
        self.detections.finished.connect(self._on_faces)
        self.detections.failed.connect(self._on_detection_failed)
        self.solves.progress.connect(self._on_progress)
        self.solves.finished.connect(self._on_solved)
        self.solves.failed.connect(self._on_failed)
        self.solves.cancelled.connect(self._on_cancelled)
        self.maps_jobs.finished.connect(self._on_maps)
        self.maps_jobs.failed.connect(self._on_maps_failed)
        state.background_maps = True
        state.events.image.connect(self._on_image)
        state.events.landmarks.connect(lambda: self.request())
        state.events.relight_mode.connect(lambda: self.refresh_maps())
        state.events.scope.connect(self._on_scope)
        state.events.strokes.connect(self._on_scope)

    # requests ------------------------------------------------------------------------------------------------

    def request(self, delay_ms: int | None = None, *, rescope: bool = False) -> bool:
        """Solve the current landmarks after ``delay_ms`` (default :data:`SOLVE_DELAY_MS`); a running solve
        is cancelled. False when there is nothing to solve. ``rescope``: only the scope or the matte's strokes
        changed, so the decomposition in hand is re-scoped (:func:`relight_app.widgets.workers.rescope`) when it was
        solved with these landmarks; any other request in the meantime makes it a full solve."""
        self._stop()
        self._rescope = bool(rescope)
        if self.state.request_solve() is None:
            return False
        self.timer.start(SOLVE_DELAY_MS if delay_ms is None else int(delay_ms))
        return True

    def cancel(self) -> bool:
        """Stop the solve (the worker stops at its next stage); False when none was wanted."""
        gen = self.state.generation
        self._stop()
        if not self.state.cancel_solve():
            return False
        self.solve_done.emit(gen)
        return True

    def _stop(self) -> None:
        self.timer.stop()
        if self.job is not None:
            self.job.cancel()
            self.job = None

    def _start(self) -> None:
        st = self.state
        args = st.begin_solve(st.solve_id)
        if args is None:
            return
        gen, sid, image, landmarks = args
        d = st.decomposition
        if (self._rescope and d is not None and np.array_equal(d.landmarks, landmarks)
                and d.image.shape[:2] == image.shape[:2]):
            # the same photo and landmarks: only the scope or the matte's strokes changed, no new solve
            self.job = self.solves.submit((gen, sid, st.relight_mode), workers.rescope, d, st.scope,
                                          st.matte_strokes, model=st.model, relight_mode=st.relight_mode)
            return
        self.job = self.solves.submit((gen, sid, st.relight_mode), workers.solve, image, landmarks, st.method,
                                      self.renderer, progress=True, model=st.model, relight_mode=st.relight_mode,
                                      working=st.working, scope=st.scope, strokes=st.matte_strokes)

    def _on_image(self, generation: int) -> None:
        self._stop()
        self.detections.submit(generation, workers.detect, self.state.image, self.state.working)

    def _on_scope(self) -> None:
        """What is relit changed (``scope`` or ``strokes``): re-scope the decomposition in hand, if any."""
        if self.state.solved:
            self.request(0, rescope=True)

    # results -------------------------------------------------------------------------------------------------

    def _on_faces(self, generation: int, faces) -> None:
        try:
            if not self.state.set_faces(generation, faces):
                return
        except Exception as exc:  # noqa: BLE001 - a result that cannot be taken ends the detection as failed
            self._on_detection_failed(generation, one_line(exc))
            return
        if self.state.face_error is not None:         # a project's face the photo does not have: a dialog
            self.warning.emit(self.state.face_error)
        solving = self.state.landmarks is not None and self.request(0)
        self.detection_done.emit(generation)
        if not solving:
            self.solve_done.emit(generation)     # nothing to solve

    def _on_detection_failed(self, generation: int, message: str) -> None:
        if not self.state.set_detection_error(generation, message):
            return
        self.warning.emit(f"landmark detection failed: {message}")
        self.detection_done.emit(generation)
        self.solve_done.emit(generation)

    def _on_progress(self, key, stage: str, fraction: float) -> None:
        self.state.set_progress(*key[:2], stage, fraction)

    def _on_solved(self, key, result) -> None:
        gen, sid, mode = key
        try:
            decomposition, maps = result
            taken = self.state.set_decomposition(gen, sid, decomposition, maps, mode)    # False: stale, dropped
        except Exception as exc:  # noqa: BLE001 - a result that cannot be taken ends the solve as failed
            self._on_failed(key, one_line(exc))      # (the state is still "solving": set_decomposition)
            return
        if taken:
            self.job = None
            self.refresh_maps()                      # the mode was changed while it solved
            self.solve_done.emit(gen)

    def _on_failed(self, key, message: str) -> None:
        if self.state.set_solve_error(*key[:2], message):
            self.job = None
            self.warning.emit(f"solving failed: {message}")
            self.solve_done.emit(key[0])

    def _on_cancelled(self, key) -> None:
        if self.state.set_cancelled(*key[:2]):
            self.job = None
            self.solve_done.emit(key[0])

    # relight-mode maps -------------------------------------------------------------------------------------

    def refresh_maps(self) -> bool:
        """Build the maps of the state's relight mode on the maps thread when the state's are of another
        mode; False when they need no rebuilding."""
        st = self.state
        if not st.maps_stale:
            return False
        d, mode = st.decomposition, st.effective_relight_mode
        if self.maps_job is not None:
            _, jd, jmode = self.maps_job.key
            if jd is d and jmode == mode:
                return True                           # on its way
            self.maps_job.cancel()                    # its result is reported as cancelled
        self._maps_n += 1
        self.maps_job = self.maps_jobs.submit((self._maps_n, d, mode), workers.relight_maps, d, mode)
        return True

    def _maps_ended(self, key) -> None:
        if self.maps_job is not None and self.maps_job.key[0] == key[0]:
            self.maps_job = None

    def _on_maps(self, key, maps) -> None:
        self._maps_ended(key)
        self.state.set_maps(key[1], key[2], maps)     # False: stale, dropped
        self.refresh_maps()

    def _on_maps_failed(self, key, message: str) -> None:
        self._maps_ended(key)
        if self.state.maps_failed(key[1], key[2]):
            self.warning.emit(f"cannot relight in mode {key[2]}: {message}")

    # waiting and closing -------------------------------------------------------------------------------------

    def wait_for_workers(self, timeout_ms: int = 120_000) -> bool:
        """Block (processing events) until every detection and solve submitted has run and its result was
        handled; False on timeout."""
        return self.detections.wait(timeout_ms) and self.solves.wait(timeout_ms) and self.maps_jobs.wait(timeout_ms)

    def shutdown(self, timeout_ms: int = 30_000) -> None:
        """Stop: queued runs are dropped, a running one stops at its next stage and its result is ignored;
        waits for the pool (before the objects it reports through go away)."""
        self._stop()
        self.detections.shutdown(timeout_ms)
        self.solves.shutdown(timeout_ms)
        self.maps_jobs.shutdown(timeout_ms)
