"""The central view of the desktop app: the photo with its landmarks, and the relit frames.

:class:`FrameView` is a stack of two pages over a :class:`relight_app.state.viewer.ViewerState`: the photo
view (:class:`relight_app.widgets.landmark_editor.ImageView`) and, on a real windowing platform, the GL
:class:`relight_app.render.qt_view.RelightView` in a :class:`relight_app.widgets.zoom.ZoomArea`. It
subscribes to the state's events and to its lighting's: a new photo is shown and fitted, the landmarks
are redrawn after detection and each edit (shown before the solve and in the original view), and the
frame is brought up to date after a solve, new maps of another relight mode (``maps`` event), a view or
split change and every change of the target lighting (the lighting's ``coefficients`` signal).

Frame updates asked for within one turn of the event loop are done once, at its end (a solve result
changes the decomposition, the lighting and the solve status; one frame follows). Where the GL view is
used (and has not failed) it draws the relit views; otherwise frames are rendered by the numpy reference
on a worker thread (:func:`relight_app.widgets.workers.render_frame`) into the photo view, the newest wanted frame
after the one being rendered. ``frame_done`` is emitted whenever the newest wanted frame is shown;
``warning`` once when the GL view fails (frames then come from numpy).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QStackedWidget

from relight_app.widgets import workers
from relight_app.widgets.landmark_editor import ImageView
from relight_app.render.qt_view import RelightView
from relight_app.state.viewer import ViewerState

from .zoom import ZoomArea

__all__ = ["FrameView", "GL_CHECK_MS"]

#: After the GL page is first shown, its context and first frame are checked this much later.
GL_CHECK_MS = 500


class FrameView(QStackedWidget):
    """The photo / relit view of ``state`` (see the module text); ``gl``: whether to use the GL view."""

    frame_done = Signal()
    warning = Signal(str)

    def __init__(self, state: ViewerState, gl: bool, parent=None):
        super().__init__(parent)
        self.state = state
        self.view = ImageView(self)
        self.addWidget(self.view)
        self.gl_view = self.gl_box = None
        self.gl_failed = False
        if gl:
            self.gl_view = RelightView()
            self.gl_view.setAcceptDrops(False)
            self.gl_box = ZoomArea(self.gl_view)
            self.addWidget(self.gl_box)
        self.jobs = workers.Jobs(workers.thread_pool(self), self)     # the pool first: deleted first, it waits
        self.jobs.finished.connect(self._on_frame)
        self.jobs.failed.connect(self._on_frame_failed)
        self._wanted = 0                   # id of the newest frame asked for
        self._running: int | None = None
        self._shown = 0
        self._update = QTimer(self)
        self._update.setSingleShot(True)
        self._update.setInterval(0)
        self._update.timeout.connect(self.show_frame)
        ev = state.events
        ev.image.connect(self._on_image)
        ev.faces.connect(self._draw_landmarks)
        ev.landmarks.connect(self._draw_landmarks)
        ev.solve.connect(self._on_solve)
        ev.view.connect(self._on_view)
        ev.split.connect(self.schedule)
        ev.maps.connect(self._on_maps)
        state.lighting.events.coefficients.connect(self.schedule)

    # state events ------------------------------------------------------------------------------------------

    def _on_image(self) -> None:
        image = self.state.image
        self._wanted += 1                  # any frame in flight is for the old image
        self.view.set_image(image)
        if self.gl_box is not None:
            self.gl_box.set_aspect(image.shape[1], image.shape[0])
        self.schedule()

    def _draw_landmarks(self) -> None:
        st = self.state
        self.view.show_landmarks(st.faces, st.face_index, st.landmarks)
        self.view.set_landmarks_visible(st.landmarks_shown)

    def _on_view(self) -> None:
        self.view.set_landmarks_visible(self.state.landmarks_shown)     # at once; the frame follows
        self.schedule()

    def _on_solve(self, status: str) -> None:
        if status in ("done", "failed"):
            if status == "done" and self.gl_view is not None:
                self.gl_view.set_maps(self.state.maps)
            self.view.set_landmarks_visible(self.state.landmarks_shown)
            self.schedule()

    def _on_maps(self) -> None:
        """New maps of the same decomposition (another relight mode): upload them, re-render."""
        if self.gl_view is not None and self.state.maps is not None:
            self.gl_view.set_maps(self.state.maps)
        self.schedule()

    # frames --------------------------------------------------------------------------------------------------

    def schedule(self) -> None:
        """Bring the frame up to date at the end of this turn of the event loop."""
        self._update.start()

    @property
    def gl_active(self) -> bool:
        """Whether frames go to the GL view (it exists and has not failed)."""
        return self.gl_view is not None and not self.gl_failed

    @property
    def pending(self) -> bool:
        """Whether a frame update is scheduled or the newest wanted frame is not shown yet."""
        return self._update.isActive() or self._shown < self._wanted

    def show_frame(self) -> None:
        """Show the state's view and lighting now: in the GL view, or rendered by the numpy reference on the
        render thread into the photo view (the photo itself before the solve and in the original view)."""
        self._update.stop()
        st = self.state
        gl = self.gl_active
        args = st.frame_args()
        if gl and args is not None and st.view != "original":
            self.gl_view.set_lighting(np.asarray(args.pop("lighting"), dtype=np.float32))
            args.pop("maps")
            self.gl_view.set_view(**args)
            if self.currentWidget() is not self.gl_box:
                self.setCurrentWidget(self.gl_box)
                QTimer.singleShot(GL_CHECK_MS, self._check_gl)
            self._shown = self._wanted
        else:
            self.setCurrentWidget(self.view)
            if st.has_image and (args is None or st.view == "original" or gl):
                self._wanted += 1
                self._shown = self._wanted
                self.view.set_frame(st.image)
            elif args is not None:
                self._wanted += 1
                self._render_next()
        self.view.set_landmarks_visible(st.landmarks_shown)
        if not self.pending:
            self.frame_done.emit()

    def _check_gl(self) -> None:
        """After the GL view was shown: if its context or drawing failed, fall back to numpy frames."""
        if self.gl_view is not None and not self.gl_failed and self.gl_view.gl_error is not None:
            self.gl_failed = True
            self.warning.emit(f"{self.gl_view.gl_error}; showing frames rendered without OpenGL")
            self.show_frame()

    def _render_next(self) -> None:
        """Start the newest wanted frame unless one is being rendered (then it follows that one)."""
        args = self.state.frame_args()
        if self._running is not None or self._shown >= self._wanted or args is None:
            return
        self._running = self._wanted
        self.jobs.submit(self._wanted, workers.render_frame, **args)

    def _on_frame(self, frame_id: int, frame) -> None:
        self._running = None
        if frame_id == self._wanted:
            self._shown = frame_id
            self.view.set_frame(frame)
            self.frame_done.emit()
        else:
            self._render_next()

    def _on_frame_failed(self, frame_id: int, message: str) -> None:
        self._running = None
        if frame_id == self._wanted:
            self._shown = frame_id
            self.warning.emit(f"rendering failed: {message}")
            self.frame_done.emit()
        else:
            self._render_next()

    # zoom ----------------------------------------------------------------------------------------------------

    def zoom(self, factor: float) -> None:
        """Zoom the page shown (the GL view or the photo view)."""
        if self.gl_active and self.currentWidget() is self.gl_box:
            self.gl_box.zoom(factor)
        else:
            self.view.zoom(factor)

    def fit(self) -> None:
        self.view.fit()
        if self.gl_box is not None:
            self.gl_box.fit()

    def shutdown(self, timeout_ms: int = 30_000) -> None:
        """Wait for the render thread and free the GL view (before the window goes away)."""
        self._update.stop()
        self.jobs.shutdown(timeout_ms)
        if self.gl_view is not None:
            self.gl_view.release()
