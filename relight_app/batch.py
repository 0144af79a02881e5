"""Folder jobs: ``relight run DIR -o OUT`` and ``relight delight DIR -o OUT`` on one core, a process pool or a
Dask cluster.

* :func:`folder_jobs` -- the (input, output, maps folder) :class:`Job` of every image in a folder, in name order,
  with the output naming of the command line (``.gif`` becomes ``.png``, a name clash keeps the whole name);
* :func:`run_jobs` -- runs a picklable ``task(job, model) -> notes`` on every job and yields one :class:`Outcome`
  per job **in input order** (results are streamed back as they complete and held until their turn). Backends:
  serial (``n_jobs=1``, the default), a :class:`concurrent.futures.ProcessPoolExecutor` (``n_jobs > 1``; the spawn
  context; each worker loads the face model and the dlib detector and 68-point predictor once, with
  ``OPENBLAS_NUM_THREADS=1``) or Dask distributed (``client=``: a :class:`distributed.Client`, e.g.
  ``Client("tcp://scheduler:8786")``; each worker process loads the model once, :func:`worker_model`);
* :func:`process_folder` -- the command line's report: one line per file in name order (``relit NAME -> OUT``
  on stdout, ``NAME: message`` on stderr for a file that failed, the others go on), a tqdm progress bar on stderr
  and the summary; the exit code is 0 when every file succeeded, else the first failing file's (name order).

Only whole files: every output is written atomically (:func:`solver.io.atomic_write_bytes`: a hidden temporary
file in the output folder, renamed into place). On Ctrl-C pending files are cancelled, the files being processed
finish (pool and Dask workers ignore SIGINT; nothing is killed half-way through a write), and
``KeyboardInterrupt`` is raised again for the command line's one-line exit 130.

From Python, with a cluster::

    from distributed import Client
    from relight_app.cli import main
    main(["run", "photos/", "-o", "relit/", "--light", "left", "--dask", "tcp://scheduler:8786"])

(the workers need relight installed: ``pip install 'relight[cluster]'``). This module imports no numpy, no solver
beyond its errors and no Dask at import time (its functions import them), so a spawned worker sets its thread
limits before numpy starts and ``relight --help`` stays within its 0.3 s.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from solver.errors import one_line

__all__ = ["IMAGE_SUFFIXES", "Job", "Outcome", "folder_jobs", "output_name", "run_jobs", "process_folder",
           "worker_model", "connect", "BatchError"]

#: Files a folder IN contributes, by suffix (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".gif", ".webp", ".pgm", ".ppm")

#: Thread limits a worker process sets before numpy loads: one BLAS/OpenMP thread per process.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class BatchError(Exception):
    """A batch could not run (no Dask installed, a cluster that cannot be reached, a worker that died);
    one line."""


@dataclass(frozen=True)
class Job:
    """One image of a folder: where it is read, where its output goes, where its maps go (or None)."""

    src: Path
    out: Path
    maps: Path | None = None


@dataclass
class Outcome:
    """What processing one :class:`Job` gave: ``notes`` for the user, or the failure's one-line ``error``,
    its exit ``code`` and (for ``--debug``) its formatted ``trace``."""

    index: int
    job: Job
    notes: list[str] = field(default_factory=list)
    error: str | None = None
    code: int = 0
    trace: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


# ------------------------------------------------------------------------------------------------ planning

def output_name(src: Path, taken: set, write_suffixes: Iterable[str]) -> str:
    """The output file name of ``src`` in the output folder: its own name when relight can write its suffix,
    ``stem.png`` for a readable-only suffix (``.gif``), ``name.png`` without an image suffix
    (``subject01.happy``) or when the name is already ``taken`` (``a.gif`` beside ``a.png``)."""
    suffix = src.suffix.lower()
    if suffix in write_suffixes:
        name = src.name
    elif suffix in IMAGE_SUFFIXES:                # readable but not writable (.gif)
        name = src.stem + ".png"
    else:                                         # no image suffix (subject01.happy): keep the whole name
        name = src.name + ".png"
    if name.lower() in taken:                     # e.g. a.gif beside a.png
        name = src.name + ".png"
    taken.add(name.lower())
    return name


def folder_files(src: Path) -> list[Path]:
    """The images of a folder, in name order: an image suffix, or an image's first bytes whatever the name
    (not recursive, hidden files skipped)."""
    from solver.io import looks_like_image

    return sorted((p for p in src.iterdir() if not p.name.startswith(".") and p.is_file()
                   and (p.suffix.lower() in IMAGE_SUFFIXES or looks_like_image(p))), key=lambda p: p.name)


def folder_jobs(src: Path, out: Path, maps: Path | None) -> list[Job]:
    """A :class:`Job` per image of the folder ``src`` (:func:`folder_files`), written into the folder ``out``
    (:func:`output_name`), with its maps in ``maps/<stem>/`` (``maps/<name>/`` when two files share a stem)."""
    from solver.io import WRITE_SUFFIXES

    files = folder_files(src)
    taken: set = set()
    stems = Counter(p.stem.lower() for p in files)
    return [Job(p, out / output_name(p, taken, WRITE_SUFFIXES),
                None if maps is None else maps / (p.stem if stems[p.stem.lower()] == 1 else p.name))
            for p in files]


# --------------------------------------------------------------------------------------------- the workers

_model_lock = threading.Lock()
_models: dict = {}


def _set_worker_env() -> None:
    for k, v in WORKER_ENV.items():
        os.environ[k] = v


def worker_model(model_path: str | None, *, warm_detector: bool = True):
    """The face model of ``model_path`` (None: the shipped one), loaded once per process and then cached;
    the first call also loads dlib's face detector and 68-point predictor (:func:`solver.landmarks.load_detector`),
    so a worker pays both once, not per photo. Thread-safe (a Dask worker may run several tasks at once)."""
    key = model_path
    model = _models.get(key)
    if model is not None:
        return model
    with _model_lock:
        if key not in _models:
            from solver.model import load_model

            _models[key] = load_model(None if model_path is None else Path(model_path))
            if warm_detector:
                from solver.landmarks import load_detector

                load_detector()
        return _models[key]


def _seed_model(model_path: str | None, model) -> None:
    """Use an already loaded model for ``model_path`` in this process (the serial backend)."""
    with _model_lock:
        _models.setdefault(model_path, model)


def _init_pool_worker(model_path: str | None) -> None:
    """A pool worker's start: one BLAS thread, Ctrl-C left to the parent (which lets running files finish),
    then the model and the landmark detector, once."""
    _set_worker_env()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    worker_model(model_path)


def run_task(task: Callable, job: Job, index: int, model_path: str | None, classify: Callable,
             debug: bool = False) -> Outcome:
    """Run ``task(job, model)`` in this process; any failure becomes the :class:`Outcome`'s one-line error
    and ``classify(exc)`` exit code (exceptions themselves are not sent between processes: a custom one may not
    unpickle)."""
    try:
        notes = task(job, worker_model(model_path))
    except Exception as exc:            # one bad file does not stop the batch (code 1 if unexpected)
        return Outcome(index, job, error=one_line(exc), code=classify(exc),
                       trace=traceback.format_exc() if debug else None)
    return Outcome(index, job, notes=list(notes or ()))


def _dask_task(task, job, index, model_path, classify, debug) -> Outcome:
    """:func:`run_task` on a Dask worker (whose nanny already sets one BLAS thread per worker)."""
    return run_task(task, job, index, model_path, classify, debug)


# -------------------------------------------------------------------------------------------------- backends

def _in_order(completed: Iterator[Outcome]) -> Iterator[Outcome]:
    """Outcomes arriving in any order, yielded in index order (each as soon as all before it arrived)."""
    pending: dict[int, Outcome] = {}
    nxt = 0
    for outcome in completed:
        pending[outcome.index] = outcome
        while nxt in pending:
            yield pending.pop(nxt)
            nxt += 1


def _serial(jobs, task, model_path, classify, debug, on_done):
    for i, job in enumerate(jobs):
        outcome = run_task(task, job, i, model_path, classify, debug)
        on_done(outcome)
        yield outcome


def _window(n_workers: int) -> int:
    """Files in flight at once: enough to keep every worker busy, few enough that a huge folder is never
    pickled at once and Ctrl-C has little to cancel."""
    return 2 * n_workers + 2


def _pool(jobs, task, model_path, classify, debug, on_done, n_jobs):
    # multiprocessing and concurrent.futures.process take 60 ms to import: only for --jobs N
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # spawn: a fresh interpreter per worker, which imports this module (no numpy) and runs the initializer,
    # so the thread limits are set before numpy loads
    executor = ProcessPoolExecutor(max_workers=n_jobs, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_pool_worker, initargs=(model_path,))
    todo = iter(enumerate(jobs))
    running: dict = {}
    try:
        while True:
            while len(running) < _window(n_jobs):
                item = next(todo, None)
                if item is None:
                    break
                i, job = item
                running[executor.submit(run_task, task, job, i, model_path, classify, debug)] = job
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                job = running.pop(fut)
                try:
                    outcome = fut.result()
                except BrokenProcessPool:
                    raise BatchError(f"a worker process died while processing {job.src.name} (out of memory?)"
                                     ) from None
                on_done(outcome)
                yield outcome
    except BaseException:       # Ctrl-C, a broken pool, or the consumer stopping: cancel what has not started
        executor.shutdown(wait=True, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


def _dask(jobs, task, model_path, classify, debug, on_done, client):
    from distributed import as_completed

    n_workers = max(1, sum(client.nthreads().values()))
    todo = iter(enumerate(jobs))
    futures = []

    batch_id = uuid.uuid4().hex

    def submit(item):
        i, job = item       # the workers' working folder is not ours: absolute paths (on a shared file system)
        far = Job(job.src.absolute(), job.out.absolute(), None if job.maps is None else job.maps.absolute())
        return client.submit(_dask_task, task, far, i, model_path, classify, debug, pure=False,
                             key=f"relight-{batch_id}-{i}")

    first = [submit(item) for item in (next(todo, None) for _ in range(_window(n_workers))) if item is not None]
    futures.extend(first)
    queue = as_completed(first)
    try:
        for fut in queue:
            try:
                outcome = fut.result()
            except Exception as exc:        # a worker lost (KilledWorker), a task that could not unpickle
                raise BatchError(f"a Dask task failed: {exc.__class__.__name__}: {exc}".splitlines()[0]) from None
            fut.release()
            outcome.job = jobs[outcome.index]
            item = next(todo, None)
            if item is not None:
                new = submit(item)
                futures.append(new)
                queue.add(new)
            on_done(outcome)
            yield outcome
    except BaseException:
        client.cancel([f for f in futures if not f.done()])
        raise


def connect(address: str):
    """A :class:`distributed.Client` for the scheduler at ``address`` (``tcp://host:port``); a one-line
    :class:`BatchError` when Dask is not installed or the scheduler cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise BatchError("--dask needs Dask distributed: pip install 'relight[cluster]'") from None
    try:
        return Client(address, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise BatchError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def run_jobs(jobs: list[Job], task: Callable, *, classify: Callable, model_path: str | None = None, model=None,
             n_jobs: int = 1, client=None, debug: bool = False,
             on_done: Callable[[Outcome], None] | None = None) -> Iterator[Outcome]:
    """Run ``task(job, model)`` (picklable, e.g. a module-level function or a :func:`functools.partial` of one;
    it returns a list of notes) on every job and yield the :class:`Outcome` of each **in input order**.

    ``model_path``: the face model file each worker loads once (None: the shipped model); ``model``: the same
    model already loaded here (the serial backend then reuses it). ``n_jobs``: worker processes (1: this
    process); ``client``: a :class:`distributed.Client` (then ``n_jobs`` is ignored). ``classify(exc)``: the exit
    code of a file's failure. ``on_done(outcome)`` is called as each file completes (in completion order; the
    progress bar); an exception it raises (Ctrl-C) stops the batch the same way: pending files cancelled,
    running ones finished, the exception re-raised.
    """
    on_done = on_done or (lambda outcome: None)
    if model is not None:
        _seed_model(model_path, model)
    if client is not None:
        completed = _dask(jobs, task, model_path, classify, debug, on_done, client)
    elif n_jobs > 1 and len(jobs) > 1:
        completed = _pool(jobs, task, model_path, classify, debug, on_done, min(n_jobs, len(jobs)))
    else:
        completed = _serial(jobs, task, model_path, classify, debug, on_done)
    ordered = _in_order(completed)
    try:
        yield from ordered
    finally:
        ordered.close()
        completed.close()


# ---------------------------------------------------------------------------------------------- the report

class _Report:
    """The per-file lines, written around a tqdm progress bar on stderr (shown when stderr is a terminal,
    or always with ``progress=True``; never with ``progress=False``)."""

    def __init__(self, total: int, progress: bool | None, what: str):
        self.bar = None
        enabled = sys.stderr.isatty() if progress is None else progress
        if enabled and total > 0:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="photo", desc=what, file=sys.stderr, dynamic_ncols=True,
                            leave=False)

    def tick(self, outcome: Outcome) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(outcome.job.src.name, refresh=False)
            self.bar.update(1)

    def line(self, text: str, stream) -> None:
        if self.bar is not None:
            self.bar.write(text, file=stream)
        else:
            print(text, file=stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def process_folder(jobs: list[Job], task: Callable, *, classify: Callable, what: str, output: str,
                   save_maps: str | None = None, model_path: str | None = None, model=None, n_jobs: int = 1,
                   dask: str | None = None, progress: bool | None = None, debug: bool = False,
                   on_done: Callable[[Outcome], None] | None = None) -> int:
    """Every job of a folder (:func:`run_jobs`), reported as the command line does (module docstring); returns
    the exit code: 0, or the first failing file's ``classify`` code. ``dask``: a scheduler address.
    ``on_done``: also called as each file completes, after the progress bar's tick."""
    client = connect(dask) if dask else None
    report = _Report(len(jobs), progress, what)

    def done(outcome: Outcome) -> None:
        report.tick(outcome)
        if on_done is not None:
            on_done(outcome)

    failures: list[tuple[str, int]] = []
    try:
        for outcome in run_jobs(jobs, task, classify=classify, model_path=model_path, model=model, n_jobs=n_jobs,
                                client=client, debug=debug, on_done=done):
            name = outcome.job.src.name
            if not outcome.ok:
                if outcome.trace:
                    report.line(outcome.trace.rstrip("\n"), sys.stderr)
                report.line(f"{name}: {outcome.error}", sys.stderr)
                failures.append((name, outcome.code))
                continue
            for n in outcome.notes:
                report.line(n, sys.stderr)
            report.line(f"{what} {name} -> {outcome.job.out}", sys.stdout)
    finally:
        report.close()
        if client is not None:
            client.close()
    ok = len(jobs) - len(failures)
    maps_note = f" (maps in {save_maps}/<name>/)" if save_maps else ""
    print(f"{what} {ok} of {len(jobs)} images into {output}/{maps_note}")
    if failures:
        print(f"relight: error: {len(failures)} of {len(jobs)} images failed (first: {failures[0][0]})",
              file=sys.stderr)
        return failures[0][1]
    return 0
