"""Every background job of the desktop app: a function run on a ``QThreadPool``, reporting through queued
signals.

:class:`Jobs` is one kind of job (its own signals) on a thread pool, which several kinds may share so
that they run one at a time (:func:`thread_pool`). :meth:`Jobs.submit` runs ``fn(*args, **kwargs)`` in
a pool thread; with ``progress=True`` it also passes ``progress=callback``, a ``(stage, fraction)``
callback that forwards each stage to the GUI thread and raises :class:`solver.Cancelled` once the job's
:meth:`Job.cancel` was called (so a solve stops at its next stage boundary). Every signal carries the
``key`` the job was submitted with (the ids it was started for), so that the receiver can drop results
that are stale. Messages are one line (:func:`solver.errors.one_line`).

The job functions:

* :func:`detect` -- :func:`solver.landmarks.detect_faces` on one image;
* :func:`solve` -- the pipeline's :func:`relight_app.pipeline.solve` with given landmarks (the library's
  default method unless one is named; the rasterizer ``relight run --renderer`` would use, so that the GUI's
  result is the command line's), then :func:`solver.relight.prepare`
  in the chosen relight mode (the decomposition's default when it cannot relight in it);
* :func:`relight_maps` -- :func:`solver.relight.prepare` of a solved decomposition in
  another relight mode (View > Relight mode);
* :func:`render_frame` -- one frame by the numpy reference renderer (used where no GL view exists), so that
  a large photo's frame is not computed on the GUI thread;
* :func:`estimate` -- :func:`solver.estimate_lighting` of another photo ("Match lighting of another photo").
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
from PySide6.QtCore import QCoreApplication, QDeadlineTimer, QEventLoop, QObject, QRunnable, QThreadPool, Signal

from relight_app import pipeline
from relight_app.render.renderer import render_image
from relight_app.state.viewer import VIEW_PIXELS, relight_mode_for
from solver import Cancelled
from solver.decompose import estimate_lighting
from solver.errors import one_line
from solver.landmarks import detect_faces
from solver.relight import prepare

__all__ = ["Job", "Jobs", "thread_pool", "detect", "solve", "relight_maps", "render_frame", "estimate"]


def thread_pool(parent: QObject | None = None, threads: int = 1) -> QThreadPool:
    """A thread pool of ``threads`` threads (one: its jobs run one at a time, in order)."""
    pool = QThreadPool(parent)
    pool.setMaxThreadCount(int(threads))
    return pool


# --------------------------------------------------------------------------------------------------------------
# the job functions (plain Python; run in a pool thread)

def detect(image, working=None):
    """The faces of ``image``, largest first (:func:`solver.landmarks.detect_faces`). ``working``: ``image``
    is that working copy of a large photo (:func:`relight_app.state.viewer.read_photo`); the faces are then
    found on the photo's own samples, as ``relight run`` finds them, and returned in ``image``'s pixels."""
    if working is None:
        return detect_faces(image)
    faces = detect_faces(working.photo)
    out = []
    for f in faces:
        corners = working.to_work(np.array(f.box, dtype=np.float64).reshape(2, 2)).ravel()
        out.append(replace(f, box=tuple(float(v) for v in corners), landmarks=working.to_work(f.landmarks)))
    return out


def solve(image, landmarks, method: str | None = None, renderer: str = "auto", *, progress=None, model=None,
          relight_mode: str | None = None, working=None, scope: str = "face", strokes=()):
    """``(Decomposition, RenderMaps)`` of ``image`` with ``landmarks`` by the pipeline
    (:func:`relight_app.pipeline.solve`: decompose, then the ``scope`` with the matte's brush ``strokes``);
    ``method=None`` leaves the method to :func:`solver.decompose`'s default, ``model=None`` the model.
    ``progress`` is passed to it (it may raise :class:`Cancelled`). The maps are those of ``relight_mode``
    (:func:`relight_app.state.viewer.relight_mode_for`: None, or a mode the decomposition cannot relight in,
    gives its default).

    ``working``: ``image`` is that working copy of a large photo (the whole photo scaled down,
    :func:`relight_app.state.viewer.read_photo`) and ``landmarks`` are in its pixels; the decomposition is then
    in ``image``'s pixels too, and its ``d.working`` carries exports to the full photo. Otherwise the photo is
    solved at its own size (the app's views and landmarks are in its pixels)."""
    kw = {} if method is None else {"method": method}
    if model is not None:
        kw["model"] = model
    d = pipeline.solve(image, renderer=renderer, landmarks=landmarks, progress=progress, working=working,
                       scope=scope, strokes=list(strokes), direct_pixels=None, work_pixels=VIEW_PIXELS, **kw)
    return d, prepare(d, relight_mode_for(d, relight_mode))


def rescope(decomposition, scope: str, strokes=(), *, model=None, relight_mode: str | None = None):
    """``(Decomposition, RenderMaps)``: ``decomposition`` set to ``scope`` with the matte's brush ``strokes``
    (:func:`relight_app.pipeline.rescope`; its matte is kept, so a stroke costs the person's geometry, not a
    solve), and its maps for ``relight_mode`` (as :func:`solve`)."""
    d = pipeline.rescope(decomposition, scope, strokes, model=model)
    return d, prepare(d, relight_mode_for(d, relight_mode))


def relight_maps(decomposition, mode: str | None):
    """The :class:`solver.relight.RenderMaps` of ``decomposition`` for the relight ``mode``."""
    return prepare(decomposition, mode)


def render_frame(maps, lighting, **options):
    """One frame by :func:`relight_app.render.renderer.render_image` with the numpy reference."""
    return render_image(maps, lighting, renderer="numpy", **options)


def estimate(path):
    """The lighting of the photo at ``path`` (:func:`solver.estimate_lighting`, method shbmm)."""
    return estimate_lighting(str(path), method="shbmm")


# --------------------------------------------------------------------------------------------------------------
# jobs

class Job(QRunnable):
    """One submitted function (see the module text); kept by its :class:`Jobs` until it has run."""

    def __init__(self, jobs: "Jobs", key, fn, args, kwargs, progress: bool):
        super().__init__()
        self.setAutoDelete(False)        # Jobs keeps a reference (to cancel it) until it has run
        self.jobs, self.key = jobs, key
        self._call = (fn, args, kwargs, progress)
        self._cancel = threading.Event()
        self.started = False             # set when run() begins
        self.done = False                # set when run() has returned (or it was cleared unstarted)

    def cancel(self) -> None:
        """Stop at the next progress report (thread-safe); its result, if it still comes, is reported as
        cancelled."""
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def _progress(self, stage: str, fraction: float) -> None:
        if self._cancel.is_set():
            raise Cancelled(f"cancelled before {stage}")
        self.jobs.progress.emit(self.key, stage, float(fraction))

    def run(self) -> None:  # runs in a pool thread
        self.started = True
        fn, args, kwargs, progress = self._call
        try:
            if progress:
                kwargs = {**kwargs, "progress": self._progress}
            result = fn(*args, **kwargs)
            if self._cancel.is_set():
                raise Cancelled("cancelled")
        except Cancelled:
            self.jobs.cancelled.emit(self.key)
        except Exception as exc:  # noqa: BLE001 - any failure goes to the user as a one-line message
            self.jobs.failed.emit(self.key, one_line(exc))
        else:
            self.jobs.finished.emit(self.key, result)
        finally:
            self.done = True


class Jobs(QObject):
    """One kind of background job on a thread pool (its own, one thread, unless ``pool`` is given).

    Signals (emitted from the pool's thread, delivered queued to receivers in the GUI thread):
    ``progress(key, stage, fraction)``, ``finished(key, result)``, ``failed(key, message)``,
    ``cancelled(key)``.
    """

    progress = Signal(object, str, float)
    finished = Signal(object, object)
    failed = Signal(object, str)
    cancelled = Signal(object)

    def __init__(self, pool: QThreadPool | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.pool = pool if pool is not None else thread_pool(self)
        self._jobs: list[Job] = []

    def submit(self, key, fn, *args, progress: bool = False, **kwargs) -> Job:
        """Run ``fn(*args, **kwargs)`` (plus ``progress=`` when ``progress``) in the pool; returns the job."""
        job = Job(self, key, fn, args, kwargs, progress)
        self._jobs = [j for j in self._jobs if not j.done] + [job]
        self.pool.start(job)
        return job

    @property
    def running(self) -> int:
        """How many of the submitted jobs have not returned yet."""
        return sum(not j.done for j in self._jobs)

    def cancel_all(self) -> None:
        for j in self._jobs:
            j.cancel()

    def wait(self, timeout_ms: int = 60_000) -> bool:
        """Block, processing events (so that results are delivered), until every submitted job has run and
        reported; False on timeout. For closing, scripts and tests."""
        deadline = QDeadlineTimer(int(timeout_ms))
        while self.running:
            if deadline.hasExpired():
                return False
            QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 20)
            self.pool.waitForDone(10)
        QCoreApplication.processEvents()          # the last job's queued report
        return True

    def shutdown(self, timeout_ms: int = 30_000) -> bool:
        """Cancel everything and wait for the pool (before the signals' receivers go away)."""
        self.cancel_all()
        self.pool.clear()                # queued jobs are dropped: they never run
        for j in self._jobs:
            if not j.started:
                j.done = True
        return self.pool.waitForDone(int(timeout_ms))
