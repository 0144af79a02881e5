"""Background jobs of the desktop app (``QRunnable`` on a ``QThreadPool``), reporting through queued signals.

* :class:`DetectionJob` — :func:`solver.landmarks.detect_faces` on one image.
* :class:`SolveJob` — :func:`solver.decompose` with given landmarks (the library's default method unless
  one is named; the rasterizer ``relight run --renderer`` would use, :func:`relight_app.export.make_rasterizer`,
  so that the GUI's result is the command line's), then :func:`solver.render_ref.maps_from_decomposition`.
  Its ``progress`` callback forwards each stage of :data:`solver.decompose.STAGES` to the GUI thread
  and raises :class:`solver.Cancelled` once :meth:`SolveJob.cancel` was called, which stops the solve
  at the next stage boundary.
* :class:`FrameJob` — one frame by the numpy reference renderer (used where no GL view exists), so that
  a large photo's frame is not computed on the GUI thread.

Every signal carries the ids the job was started with; the window drops results that are stale.
"""

from __future__ import annotations

import threading

import numpy as np
from PySide6.QtCore import QObject, QRunnable, Signal

from solver import Cancelled, decompose
from solver.render_ref import maps_from_decomposition

__all__ = ["DetectionSignals", "DetectionJob", "SolveSignals", "SolveJob", "FrameSignals", "FrameJob",
           "one_line"]


def one_line(exc: BaseException) -> str:
    """An exception as a one-line message."""
    return " ".join(str(exc).split()) or type(exc).__name__


class DetectionSignals(QObject):
    """Signals of the detection worker; lives in the GUI thread, emitted from the pool's thread."""

    finished = Signal(int, object)     # generation, list[Face]
    failed = Signal(int, str)          # generation, one-line message


class DetectionJob(QRunnable):
    """Runs :func:`solver.landmarks.detect_faces` on one image and reports through ``signals``."""

    def __init__(self, generation: int, image: np.ndarray, signals: DetectionSignals):
        super().__init__()
        self.generation = generation
        self.image = image
        self.signals = signals

    def run(self) -> None:  # runs in a pool thread
        try:
            from solver.landmarks import detect_faces

            faces = detect_faces(self.image)
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as a message
            self.signals.failed.emit(self.generation, one_line(exc))
        else:
            self.signals.finished.emit(self.generation, faces)


class SolveSignals(QObject):
    """Signals of the solve worker; lives in the GUI thread, emitted from the pool's thread."""

    progress = Signal(int, int, str, float)       # generation, solve id, stage, fraction of the solve
    finished = Signal(int, int, object, object)   # generation, solve id, Decomposition, RenderMaps
    failed = Signal(int, int, str)                # generation, solve id, one-line message
    cancelled = Signal(int, int)                  # generation, solve id


class SolveJob(QRunnable):
    """Solves one image with given landmarks; reports through ``signals``. ``method=None`` leaves the
    method to :func:`solver.decompose`'s default."""

    def __init__(self, generation: int, solve_id: int, image: np.ndarray, landmarks, signals: SolveSignals,
                 method: str | None = None, renderer: str = "auto"):
        super().__init__()
        self.setAutoDelete(False)        # the window keeps a reference to cancel it
        self.generation = generation
        self.solve_id = solve_id
        self.image = image
        self.landmarks = landmarks
        self.signals = signals
        self.method = method
        self.renderer = renderer
        self.done = False                # set when run() has returned (the window may then drop it)
        self._cancel = threading.Event()

    def cancel(self) -> None:
        """Stop at the next stage boundary (thread-safe)."""
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def _progress(self, stage: str, fraction: float) -> None:
        if self._cancel.is_set():
            raise Cancelled(f"solve cancelled before {stage}")
        self.signals.progress.emit(self.generation, self.solve_id, stage, float(fraction))

    def run(self) -> None:  # runs in a pool thread
        ids = (self.generation, self.solve_id)
        rasterizer = None
        try:
            from relight_app.export import make_rasterizer

            kw = {} if self.method is None else {"method": self.method}
            rasterizer = make_rasterizer(self.renderer)
            d = decompose(self.image, landmarks=self.landmarks, progress=self._progress, rasterizer=rasterizer,
                          **kw)
            if self._cancel.is_set():
                raise Cancelled("solve cancelled")
            maps = maps_from_decomposition(d)
        except Cancelled:
            self.signals.cancelled.emit(*ids)
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as a message
            self.signals.failed.emit(*ids, one_line(exc))
        else:
            self.signals.finished.emit(*ids, d, maps)
        finally:
            if rasterizer is not None:
                rasterizer.release()
            self.done = True


class FrameSignals(QObject):
    finished = Signal(int, object)      # frame id, H x W x 3 float32
    failed = Signal(int, str)           # frame id, one-line message


class FrameJob(QRunnable):
    """Renders one frame with :func:`relight_app.render.renderer.render_image` (numpy reference)."""

    def __init__(self, frame_id: int, maps, lighting, options: dict, signals: FrameSignals):
        super().__init__()
        self.frame_id = frame_id
        self.maps = maps
        self.lighting = lighting
        self.options = options
        self.signals = signals

    def run(self) -> None:  # runs in a pool thread
        try:
            from relight_app.render.renderer import render_image

            frame = render_image(self.maps, self.lighting, renderer="numpy", **self.options)
        except Exception as exc:  # noqa: BLE001
            self.signals.failed.emit(self.frame_id, one_line(exc))
        else:
            self.signals.finished.emit(self.frame_id, frame)
