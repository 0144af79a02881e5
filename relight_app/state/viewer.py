"""What the relight desktop app shows and edits, as plain Python (no Qt): :class:`ViewerState`.

:class:`ViewerState` holds one photo, its detected faces, the 68 landmarks being solved (those of one
picked face, edited by the user, or the model's mean template placed by hand when no face was found)
with an undo/redo history, the state of the solve (:func:`solver.decompose`) and its result, the
target lighting, the relight mode and the view. Every result that comes back from a background job carries the
``generation`` (one per image) and the ``solve_id`` (one per solve) it was started with; a result for
an image or a landmark set that was replaced since is recognised and dropped.

**Events** (:class:`ViewerEvents`, psygnal signals, :mod:`relight_app.state.events`;
``state.events.NAME.connect(callback)``, ``callback(value)``), one per attribute that changes, each emitted once
per change, after it, and never for a refused or empty one:

* ``image`` -- a new photo (value: its generation);
* ``faces`` -- a detection result or failure (and the landmarks it gives);
* ``landmarks`` -- an edit of the landmarks being solved: move, replace, pick a face, place the template,
  reset, undo, redo (value: the new (68, 2) landmarks);
* ``solve`` -- the solve's status or result changed (requested, started, cancelled, done, failed);
* ``progress`` -- a running solve reached a stage (:attr:`solve_stage`, :attr:`solve_fraction`);
* ``view`` -- the view changed (value: its name);
* ``split`` -- the split view's divider moved (value: :attr:`ViewerState.split`);
* ``relight_mode`` -- the chosen relight mode changed (:meth:`ViewerState.set_relight_mode`, or a new solve
  that cannot relight in it; value: the new choice, None for the decomposition's default);
* ``maps`` -- new :attr:`ViewerState.maps` of the same decomposition, for another relight mode (value: the
  mode); a solve's own maps come with its ``solve`` event;
* ``scope`` -- :attr:`ViewerState.scope` changed (``"person"`` or ``"face"``, :meth:`ViewerState.set_scope`, or
  ``"person"`` by a brush stroke; value: the scope);
* ``strokes`` -- the brush strokes on the person's matte changed (:meth:`ViewerState.add_stroke`,
  :meth:`ViewerState.clear_strokes`, :meth:`ViewerState.set_scope`, an undo or redo of a stroke; strokes share
  the landmarks' undo history; value: :attr:`ViewerState.matte_strokes`).

  On ``scope`` and ``strokes`` what is relit changed: a controller relights with it. The app's controller then
  re-scopes the decomposition it has (:func:`relight_app.widgets.workers.rescope`) when the landmarks are those it
  was solved with.

**Relight mode** (:data:`solver.relight.REGISTRY`): :attr:`ViewerState.relight_mode` is the user's
choice (None: the decomposition's default, ``"hybrid"`` for mrf, ``"ratio"`` for shbmm), kept across photos
and solves as long as the decomposition can relight in it (else it falls back to the default);
:attr:`ViewerState.effective_relight_mode` is the mode frames and exports are relit in, and ``maps``
(:func:`solver.relight.prepare`) are built for it. When the choice changes the maps are
rebuilt at once (0.03-0.15 s at 1 MP), unless :attr:`ViewerState.background_maps` says a controller builds
them on a worker thread (the app's :class:`relight_app.widgets.solve_controller.SolveController` does, and hands
them to :meth:`ViewerState.set_maps`); meanwhile :attr:`ViewerState.maps_stale` is true.

The target lighting is :attr:`ViewerState.lighting`, a :class:`relight_app.state.lighting.LightingState`
with events of its own. The Qt side subscribes: the window's widgets redraw, and
:class:`relight_app.widgets.solve_controller.SolveController` re-solves after landmark edits.

Landmark coordinates are the package's pixel coordinates: ``(x, y)`` = (column, row), 0-based, the
centre of the top-left pixel at (0, 0), iBUG 68-point order, in the pixels of :attr:`ViewerState.image`.

**Large photos.** A photo of more than :data:`solver.working.DIRECT_PIXELS` pixels is shown and solved on a
working copy (:func:`read_photo`): the whole photo scaled down by area averaging to at most
:data:`VIEW_PIXELS` (:func:`solver.working.make_working_copy` with ``crop=False``). :attr:`ViewerState.image`,
the landmarks, the faces and every view are then in the working copy's pixels; :attr:`ViewerState.working`
(a :class:`solver.working.WorkingCopy` holding the photo's own samples) maps them to the photo
(:meth:`ViewerState.to_full`, :meth:`ViewerState.to_view`): project files keep full-photo landmarks, and
exports are carried to the full photo (:mod:`relight_app.export`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from solver.decompose import DEFAULT_METHOD
from solver.errors import RelightError
from solver.fit import fit_plausibility
from solver.io import image_pixels, read_image, read_samples
from solver.landmarks import as_landmarks
from solver.person import SCOPES, as_strokes
from solver.relight import MODE_NAMES as RELIGHT_MODES
from solver.relight import check_mode, default_mode, get_mode, modes_for, prepare
from solver.working import (
    DIRECT_PIXELS,
    WORK_PIXELS,
    WorkingCopy,
    make_working_copy,
    needs_working_copy,
    samples_to_float,
)

from .events import Evented, Signal, SignalGroup
from .lighting import LightingState
from .views import VIEWS

__all__ = ["ViewerState", "place_template", "SOLVE_STATES", "NO_FACE_TEXT", "DETECTING_TEXT",
           "SOLVING_TEXT", "CANCELLED_TEXT", "TEMPLATE_FRACTION", "TEMPLATE_FACE", "RELIGHT_MODES",
           "MODE_NAMES", "check_relight_mode", "relight_mode_for", "VIEW_PIXELS", "read_photo"]

NO_FACE_TEXT = "no face found \u2014 the solver needs a face"
DETECTING_TEXT = "detecting\u2026"
SOLVING_TEXT = "solving\u2026"
CANCELLED_TEXT = "solve cancelled"

#: ``solve_status`` values: nothing to solve yet, a solve requested (debounced) or running, a result,
#: a failure, or cancelled by the user.
SOLVE_STATES = ("idle", "queued", "solving", "done", "failed", "cancelled")

#: Short names of the relight modes (:data:`solver.relight.REGISTRY`) for the status bar.
MODE_NAMES = {name: get_mode(name).short for name in RELIGHT_MODES}

#: The placed mean template is as wide as this fraction of the photo.
TEMPLATE_FRACTION = 0.4
#: ``face_index`` of landmarks that come from the placed template (or a project file), not a detection.
TEMPLATE_FACE = -1


#: A photo of more than :data:`solver.working.DIRECT_PIXELS` pixels is shown, edited and solved in the app on
#: the whole photo scaled down to at most this many pixels (the command line's working-copy size,
#: :data:`solver.working.WORK_PIXELS`); exports are at full size. The app's peak memory on a 48 MP photo
#: (``relight-app PHOTO --screenshot OUT.png``): 1.54 GB with 1.2 MP, 2.26 GB with 2.5 MP.
VIEW_PIXELS = WORK_PIXELS


def read_photo(path):
    """``(image, info, working)``: the photo at ``path`` as the app shows it. Up to
    :data:`solver.working.DIRECT_PIXELS` pixels: :func:`solver.io.read_image` (float32 in [0, 1]) and
    ``working`` None. Larger: its samples (:func:`solver.io.read_samples`, no float copy of the photo), the
    whole photo scaled down to at most :data:`VIEW_PIXELS` as ``image``, and the
    :class:`solver.working.WorkingCopy` mapping it to the photo. Raises :class:`solver.errors.ImageError`."""
    n = image_pixels(path)
    if n is None or n <= DIRECT_PIXELS:
        image, info = read_image(path)
        return image, info, None
    samples, info = read_samples(path)
    if samples.ndim == 3 and samples.shape[2] == 1:
        samples = samples[..., 0]
    if not needs_working_copy(samples.shape, DIRECT_PIXELS):      # the header said more than the pixels hold
        return samples_to_float(samples), info, None
    working, image = make_working_copy(samples, None, VIEW_PIXELS, crop=False)
    return image, info, working


def place_template(template, size, fraction: float = TEMPLATE_FRACTION) -> np.ndarray:
    """The model's mean landmarks (``FaceModel.template``, (68, 2) canonical pixels) scaled to
    ``fraction`` of the photo's width and centred on the photo (``size = (width, height)``)."""
    t = np.asarray(template, dtype=np.float64)
    w, h = float(size[0]), float(size[1])
    lo, hi = t.min(axis=0), t.max(axis=0)
    scale = fraction * w / max(float(hi[0] - lo[0]), 1e-9)
    centre = (lo + hi) / 2.0
    return (t - centre) * scale + np.array([(w - 1) / 2.0, (h - 1) / 2.0])


def check_relight_mode(mode, decomposition=None) -> str | None:
    """``mode`` (None: the decomposition's default) when it is a relight mode (:data:`solver.relight.REGISTRY`)
    and ``decomposition`` (if given) can relight in it (:func:`solver.relight.check_mode`); else RelightError,
    one line."""
    if mode is not None:
        get_mode(mode)
    if decomposition is not None:
        check_mode(decomposition, mode)
    return mode


def relight_mode_for(decomposition, mode) -> str:
    """The mode ``decomposition`` is relit in for the choice ``mode``: ``mode`` when it can relight in it,
    else its method's default (:func:`_mode_of_method`)."""
    return _mode_of_method(decomposition.method, mode)


def _mode_of_method(method: str, mode) -> str:
    """``mode`` when a decomposition of ``method`` can relight in it, else the method's default
    (:func:`solver.relight.default_mode`)."""
    if mode is not None and method in get_mode(mode).methods:
        return mode
    return default_mode(method)


def fit_warnings(decomposition) -> list[str]:
    """:func:`solver.fit.fit_plausibility` of a decomposition, in the full photo's pixels (it may have been
    solved on a working copy of a large photo, :mod:`solver.working`); [] when the fit is plausible."""
    d = decomposition
    working = getattr(d, "working", None)
    if working is None:
        landmarks, shape = d.landmarks, d.image.shape[:2]
    else:
        landmarks, shape = working.to_full(d.landmarks), working.shape
    return fit_plausibility(d.fit, landmarks, shape)


class ViewerEvents(SignalGroup):
    """The signals of a :class:`ViewerState` (see the module text)."""

    image = Signal(int)              # the new generation
    faces = Signal(object)           # the detected faces, None on a detection failure
    landmarks = Signal(object)       # (68, 2) the landmarks being solved, or None
    solve = Signal(str)              # solve_status
    progress = Signal(object)        # (stage, fraction)
    view = Signal(str)
    split = Signal(float)
    relight_mode = Signal(object)    # the chosen relight mode, None: the default
    maps = Signal(object)            # the relight mode of the new maps
    scope = Signal(str)
    strokes = Signal(object)         # the matte's brush strokes (a tuple)


class ViewerState(Evented):
    """One photo, its faces and landmarks, the solve and the lighting (see the module docstring).

    ``faces`` is ``None`` while detection runs (or before any), else the list from
    :func:`solver.landmarks.detect_faces` (largest first; possibly empty). ``face_index`` is the picked
    face (:data:`TEMPLATE_FACE` for the placed template), ``landmarks`` the (68, 2) landmarks the solve
    uses (the picked face's, as edited), ``None`` when there are none. ``lighting`` is the
    :class:`relight_app.state.lighting.LightingState` (one for the state's life; its source is the current
    decomposition) and ``coefficients`` its target lighting, what frames are rendered with.
    ``relight_mode`` is the chosen relight mode (None: the decomposition's default), ``maps_mode`` the
    mode ``maps`` were built for. Events and the relight mode: see the module text.
    """

    Events = ViewerEvents

    def __init__(self) -> None:
        super().__init__()
        self.image: np.ndarray | None = None
        self.working: WorkingCopy | None = None   # a large photo's working copy: image is its pixels
        self.info = None
        self.path: Path | None = None
        self.name: str = ""
        self.faces: list | None = None
        self.detection_error: str | None = None
        self.face_error: str | None = None     # a project's face index that the detection does not have
        self.generation = 0
        self.solve_id = 0
        self.method: str | None = None     # None: the library's default method of solver.decompose
        self.model = None                  # None: the shipped face model
        self.view = "relit"
        self.split = 0.5                   # split view: the fraction of the width showing the photo
        self.relight_mode: str | None = None   # the chosen relight mode; None: the decomposition's default
        self.background_maps = False       # True: a controller builds the maps of a new mode (set_maps)
        self.scope = "person"              # what is relit (solver.person.SCOPES): set_scope
        self.lighting = LightingState()
        self._clear_landmarks()
        self._clear_solve()

    def _clear_landmarks(self) -> None:
        self.face_index: int | None = None
        self.landmarks: np.ndarray | None = None
        self._reset_to: np.ndarray | None = None
        self._undo: list = []
        self._redo: list = []
        self.matte_strokes: tuple = ()     # brush strokes on the person's matte (the photo's), view pixels
        self.pending_landmarks: np.ndarray | None = None   # from a project file, used instead of detection
        self.pending_face: int | None = None               # ... and the face they belong to
        self.pending_lighting: dict | None = None          # from a project file, applied after the solve

    def _clear_solve(self) -> None:
        self.decomposition = None          # solver.decompose.Decomposition of the landmarks' face
        self.maps = None                   # solver.render_ref.RenderMaps of it
        self.maps_mode: str | None = None  # the relight mode the maps are for
        self.solve_error: str | None = None
        self.solve_status = "idle"
        self.solve_stage = ""
        self.solve_fraction = 0.0
        self.fit_warnings: list[str] = []  # solver.fit.fit_plausibility of the decomposition (empty: plausible)

    # image and detection ----------------------------------------------------------------------------------

    @property
    def has_image(self) -> bool:
        return self.image is not None

    @property
    def detecting(self) -> bool:
        return self.image is not None and self.faces is None and self.detection_error is None

    @property
    def size(self) -> tuple[int, int] | None:
        """``(width, height)`` of the image, or None."""
        if self.image is None:
            return None
        return int(self.image.shape[1]), int(self.image.shape[0])

    def set_image(self, image: np.ndarray, path: Path | None, info=None, name: str | None = None,
                  working: WorkingCopy | None = None) -> int:
        """Replace the image; faces are unknown until :meth:`set_faces`. Returns the new generation.
        ``working``: ``image`` is that working copy of a large photo (:func:`read_photo`)."""
        if working is not None and tuple(working.size) != (int(image.shape[1]), int(image.shape[0])):
            raise RelightError(f"the image is {image.shape[1]} x {image.shape[0]}, its working copy "
                               f"{working.size[0]} x {working.size[1]}")
        self.image = image
        self.working = working
        self.info = info
        self.path = None if path is None else Path(path)
        self.name = name if name is not None else (self.path.name if self.path is not None else "")
        self.faces = None
        self.detection_error = None
        self.face_error = None
        self.generation += 1
        self.solve_id += 1
        self._clear_landmarks()
        self._clear_solve()
        self.lighting.set_source(None)
        self.events.image.emit(self.generation)
        return self.generation

    def to_full(self, landmarks) -> np.ndarray | None:
        """Landmarks (68, 2) of the view (:attr:`image`'s pixels) in the photo's own pixels (the same unless
        the photo is shown as a working copy); None stays None."""
        if landmarks is None:
            return None
        lm = np.asarray(landmarks, dtype=np.float64)
        return lm.copy() if self.working is None else self.working.to_full(lm)

    def to_view(self, landmarks) -> np.ndarray | None:
        """Full-photo landmarks (68, 2) in the view's pixels (the inverse of :meth:`to_full`)."""
        if landmarks is None:
            return None
        lm = np.asarray(landmarks, dtype=np.float64)
        return lm.copy() if self.working is None else self.working.to_work(lm)

    def strokes_between(self, strokes, to: str) -> tuple:
        """Brush strokes (:func:`solver.person.as_strokes`) carried ``to="full"`` (the photo's own pixels, a
        project's) or ``to="view"`` (the view's), points and radius (the same unless a working copy)."""
        strokes = as_strokes(strokes)
        if self.working is None:
            return tuple(strokes)
        move = self.to_full if to == "full" else self.to_view
        a, b = move(np.array([[0.0, 0.0], [1.0, 0.0]]))
        scale = float(np.linalg.norm(b - a))
        return tuple({**st, "points": move(np.asarray(st["points"], dtype=np.float64)).tolist(),
                      "radius": st["radius"] * scale} for st in strokes)

    @property
    def full_landmarks(self) -> np.ndarray | None:
        """The landmarks being solved, in the photo's own pixels (what a project file keeps)."""
        return self.to_full(self.landmarks)

    @property
    def full_size(self) -> tuple[int, int] | None:
        """``(width, height)`` of the photo itself (of the working copy's photo for a large one), or None."""
        if self.working is not None:
            return int(self.working.shape[1]), int(self.working.shape[0])
        return self.size

    def set_faces(self, generation: int, faces: list) -> bool:
        """Record a detection result and take the largest face's landmarks (or those of a project file);
        False (and nothing changes) when it is for a replaced image."""
        if generation != self.generation:
            return False
        self.faces = list(faces)
        self.detection_error = None
        self.face_error = None
        self._undo, self._redo = [], []
        fi, n = self.pending_face, len(self.faces)
        if fi is not None and fi != TEMPLATE_FACE and not 0 <= fi < n:
            kept = self.pending_landmarks is not None
            self.face_error = (f"the project's face {fi} is out of range: {n} face{'' if n == 1 else 's'} found in "
                               f"{self.name or 'the photo'}; " + ("its saved landmarks are solved as placed by hand"
                                                                 if kept else "pick a face (Edit ▸ Pick face)"))
            fi = TEMPLATE_FACE if kept else None
        if self.pending_landmarks is not None:
            fi = TEMPLATE_FACE if fi is None else fi
            self.face_index, self.landmarks = fi, self.pending_landmarks.copy()
            self._reset_to = self._detected(fi) if fi >= 0 else self.landmarks.copy()
            self.pending_landmarks = self.pending_face = None
        elif self.face_error is not None:                 # the project's face is not there: nothing picked
            self.face_index = self.landmarks = self._reset_to = None
            self.pending_face = None
        elif fi is not None and fi >= 0:                  # the project's face, as detected
            self.face_index, self.landmarks = fi, self._detected(fi)
            self._reset_to = self.landmarks.copy()
            self.pending_face = None
        elif self.faces:
            self.face_index, self.landmarks = 0, self._detected(0)
            self._reset_to = self.landmarks.copy()
        else:
            self.face_index = self.landmarks = self._reset_to = None
        self.events.faces.emit(self.faces)
        return True

    def set_detection_error(self, generation: int, message: str) -> bool:
        if generation != self.generation:
            return False
        self.faces = None
        self.detection_error = message
        self.events.faces.emit(None)
        return True

    def _detected(self, i: int) -> np.ndarray:
        return np.array(self.faces[i].landmarks, dtype=np.float64)

    # landmark editing (each edit is one undo step) ---------------------------------------------------------

    def _snapshot(self):
        return (self.face_index, None if self.landmarks is None else self.landmarks.copy(),
                None if self._reset_to is None else self._reset_to.copy(), self.matte_strokes)

    def _restore(self, snap) -> None:
        self.face_index, self.landmarks, self._reset_to, strokes = snap
        if strokes != self.matte_strokes:             # a stroke's step: the landmarks are as they were
            self.matte_strokes = strokes
            self.events.strokes.emit(strokes)
        else:                                         # a landmark edit's step
            self.events.landmarks.emit(self.landmarks)

    def add_stroke(self, stroke: dict) -> bool:
        """Paint one brush stroke on the person's matte (:func:`solver.person.as_strokes`: ``mode`` add or
        remove, ``radius`` and ``points`` in the view's pixels); one undo step, shared with the landmark edits.
        The scope becomes ``person``; a ``strokes`` event (and ``scope`` when it was ``face``). ValueError (one line,
        nothing changes) for a bad stroke; False when there is no image."""
        if self.image is None:
            return False
        (stroke,) = as_strokes([stroke])
        self._undo.append(self._snapshot())
        self._redo.clear()
        self.matte_strokes = self.matte_strokes + (stroke,)
        scoped, self.scope = self.scope != "person", "person"
        if scoped:
            self.events.scope.emit(self.scope)
        self.events.strokes.emit(self.matte_strokes)
        return True

    def clear_strokes(self) -> bool:
        """Take every brush stroke off the matte (one undo step); False when there were none."""
        if not self.matte_strokes:
            return False
        self._undo.append(self._snapshot())
        self._redo.clear()
        self.matte_strokes = ()
        self.events.strokes.emit(self.matte_strokes)
        return True

    def _edit(self, face_index, landmarks, reset_to=None) -> bool:
        new = as_landmarks(landmarks)
        if (face_index == self.face_index and self.landmarks is not None
                and np.array_equal(new, self.landmarks) and reset_to is None):
            return False
        self._undo.append(self._snapshot())
        self._redo.clear()
        self.face_index, self.landmarks = face_index, new
        if reset_to is not None:
            self._reset_to = np.array(reset_to, dtype=np.float64)
        self.events.landmarks.emit(self.landmarks)
        return True

    def move_landmark(self, index: int, x: float, y: float) -> bool:
        """Move landmark ``index`` (0..67) of the current set to ``(x, y)``; False if nothing changed."""
        if self.landmarks is None:
            return False
        if not 0 <= int(index) < 68:
            raise IndexError(f"landmark index {index} out of 0..67")
        new = self.landmarks.copy()
        new[int(index)] = (float(x), float(y))
        return self._edit(self.face_index, new)

    def set_landmarks(self, landmarks) -> bool:
        """Replace all 68 landmarks (one undo step)."""
        return self._edit(TEMPLATE_FACE if self.face_index is None else self.face_index, landmarks)

    def pick_face(self, i: int) -> bool:
        """Solve detected face ``i`` (its detected landmarks); False if it is already the current one."""
        if not self.faces or not 0 <= int(i) < len(self.faces):
            raise RelightError(f"there is no face {int(i) + 1} (found {len(self.faces or [])})")
        if int(i) == self.face_index:
            return False
        det = self._detected(int(i))
        return self._edit(int(i), det, reset_to=det)

    def place_template(self, template) -> bool:
        """Put the model's mean landmarks (``FaceModel.template``) on the photo for the user to adjust
        (:func:`place_template`); they become what "reset" goes back to."""
        if self.image is None:
            raise RelightError("no image is open")
        placed = place_template(template, self.size)
        return self._edit(TEMPLATE_FACE, placed, reset_to=placed)

    def reset_landmarks(self) -> bool:
        """Back to the picked face's detected landmarks (or the template as placed)."""
        if self._reset_to is None:
            return False
        return self._edit(self.face_index, self._reset_to)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def undo(self) -> bool:
        if not self._undo:
            return False
        self._redo.append(self._snapshot())
        self._restore(self._undo.pop())
        return True

    def redo(self) -> bool:
        if not self._redo:
            return False
        self._undo.append(self._snapshot())
        self._restore(self._redo.pop())
        return True

    @property
    def edited(self) -> bool:
        """Whether the landmarks differ from what "reset" goes back to."""
        return (self.landmarks is not None and self._reset_to is not None
                and not np.array_equal(self.landmarks, self._reset_to))

    # the solve -----------------------------------------------------------------------------------------------

    @property
    def solving(self) -> bool:
        """A solve requested or running for the current landmarks."""
        return self.solve_status in ("queued", "solving")

    @property
    def busy(self) -> bool:
        """Detection, the solve of the current image or the maps of the chosen relight mode still pending."""
        return self.detecting or self.solving or self.maps_stale

    @property
    def solved(self) -> bool:
        return self.decomposition is not None

    def request_solve(self) -> int | None:
        """Mark a solve of the current landmarks as wanted (started after a delay); any running solve's
        result will be dropped. Returns the new solve id, None when there are no landmarks."""
        self.solve_id += 1
        if self.landmarks is None:
            if self.solve_status != "idle":
                self.solve_status = "idle"
                self.events.solve.emit(self.solve_status)
            return None
        self.solve_status = "queued"
        self.solve_error = None
        self.events.solve.emit(self.solve_status)
        return self.solve_id

    def begin_solve(self, solve_id: int):
        """Start the requested solve ``solve_id``: ``(generation, solve_id, image, landmarks)`` for the
        worker, or None when it was replaced or cancelled meanwhile."""
        if solve_id != self.solve_id or self.solve_status != "queued" or self.landmarks is None:
            return None
        self.solve_status, self.solve_stage, self.solve_fraction = "solving", "", 0.0
        self.events.solve.emit(self.solve_status)
        return self.generation, self.solve_id, self.image, self.landmarks.copy()

    def _current(self, generation: int, solve_id: int) -> bool:
        return generation == self.generation and solve_id == self.solve_id and self.solve_status == "solving"

    def set_progress(self, generation: int, solve_id: int, stage: str, fraction: float) -> bool:
        if not self._current(generation, solve_id):
            return False
        self.solve_stage, self.solve_fraction = stage, float(fraction)
        self.events.progress.emit((stage, self.solve_fraction))
        return True

    def cancel_solve(self) -> bool:
        """Stop waiting for the solve (its result, if any, is dropped); the previous result stays shown."""
        if not self.solving:
            return False
        self.solve_id += 1
        self.solve_status = "cancelled"
        self.events.solve.emit(self.solve_status)
        return True

    def set_decomposition(self, generation: int, solve_id: int, decomposition, maps,
                          mode: str | None = None) -> bool:
        """Record a solve result: the decomposition and its ``maps``, built for the relight mode ``mode``
        (None: its default; a mode it cannot relight in: its default too, as :func:`relight_mode_for`).
        The lighting's source becomes it: the first solve of a photo starts from the estimate (or a
        project's saved lighting), a re-solve keeps the lighting being edited
        (``LightingState.set_source(keep=True)``). False when the result is stale.

        The chosen relight mode is kept when the decomposition can relight in it, else it goes back to the
        default (a ``relight_mode`` event). Maps of another mode than the effective one are rebuilt: at
        once, or by the controller when :attr:`background_maps`.

        The solve stays "solving" until the lighting has taken the result: if that raises, the caller can
        still end this solve as failed (:meth:`set_solve_error`), so nothing is left waiting for it."""
        if not self._current(generation, solve_id):
            return False
        self.decomposition, self.maps = decomposition, maps
        self.maps_mode = relight_mode_for(decomposition, mode)
        self.solve_error = None
        self.fit_warnings = fit_warnings(decomposition)
        self.lighting.set_source(decomposition, keep=self.lighting.solved)
        if self.pending_lighting is not None:
            saved, self.pending_lighting = self.pending_lighting, None
            self.lighting.from_dict(saved)
        if self.relight_mode is not None and relight_mode_for(decomposition, self.relight_mode) != self.relight_mode:
            self.relight_mode = None                      # e.g. "eq22" chosen, then a shbmm solve: "ratio"
            self.events.relight_mode.emit(None)
        if self.maps_stale and not self.background_maps:
            self._build_maps()
        self.solve_status = "done"
        self.events.solve.emit(self.solve_status)
        return True

    def set_solve_error(self, generation: int, solve_id: int, message: str) -> bool:
        if not self._current(generation, solve_id):
            return False
        self.decomposition = self.maps = self.maps_mode = None
        self.solve_error = message
        self.solve_status = "failed"
        self.events.solve.emit(self.solve_status)
        return True

    def set_cancelled(self, generation: int, solve_id: int) -> bool:
        """The worker stopped at a stage boundary (:class:`solver.Cancelled`)."""
        if not self._current(generation, solve_id):
            return False
        self.solve_status = "cancelled"
        self.events.solve.emit(self.solve_status)
        return True

    # lighting ----------------------------------------------------------------------------------------------

    @property
    def coefficients(self) -> np.ndarray | None:
        """The target lighting (white-balanced SH, (9, 3)) frames are rendered with; None before a solve."""
        return self.lighting.coefficients if self.solved else None

    def lighting_dict(self) -> dict | None:
        """The lighting as saved in a project file (:meth:`LightingState.to_dict`), None before a solve."""
        return self.lighting.to_dict() if self.lighting.solved else None

    # relight mode ------------------------------------------------------------------------------------------

    @property
    def effective_relight_mode(self) -> str:
        """The relight mode frames and exports use: the chosen one, or the decomposition's default; before a
        solve the chosen one, or the default of the method that will solve (``"ratio"`` for shbmm, else
        ``"hybrid"``)."""
        method = self.decomposition.method if self.decomposition is not None else (self.method or DEFAULT_METHOD)
        return _mode_of_method(method, self.relight_mode)

    @property
    def offered_relight_modes(self) -> tuple[str, ...]:
        """The relight modes the app offers for the decomposition (before a solve: for the method that will
        solve): those that can relight its method (:func:`solver.relight.modes_for`): ``"hybrid"``, ``"eq22"``
        (Eq. 22, the paper's) and ``"ratio"`` (Eq. 16) for mrf, ``"ratio"`` for shbmm."""
        method = self.decomposition.method if self.decomposition is not None else (self.method or DEFAULT_METHOD)
        return modes_for(method)

    @property
    def maps_stale(self) -> bool:
        """Whether the maps are not (yet) those of :attr:`effective_relight_mode`."""
        return self.decomposition is not None and self.maps_mode != self.effective_relight_mode

    def set_scope(self, scope: str, strokes=None) -> bool:
        """Relight ``scope`` (:data:`solver.person.SCOPES`: the whole person in its matte, or the face) from the
        next solve on, with the brush ``strokes`` on the matte (:func:`solver.person.as_strokes`, the view's
        pixels; None: those kept). A ``scope`` event (a controller relights with it); ValueError (one line,
        nothing changes) for an unknown scope or bad strokes; a ``strokes`` event when they change. False when
        nothing changed."""
        if scope not in SCOPES:
            raise ValueError(f"scope must be one of {', '.join(SCOPES)}, got {scope!r}")
        strokes = self.matte_strokes if strokes is None else tuple(as_strokes(strokes))
        if scope == self.scope and strokes == self.matte_strokes:
            return False
        scoped, stroked = scope != self.scope, strokes != self.matte_strokes
        self.scope, self.matte_strokes = scope, strokes
        if scoped:
            self.events.scope.emit(scope)
        if stroked:
            self.events.strokes.emit(strokes)
        return True

    def set_relight_mode(self, mode: str | None) -> bool:
        """Relight in ``mode`` (:data:`RELIGHT_MODES`; None: the decomposition's default) from now on, also
        in later solves that can. Raises RelightError (one line, nothing changes) for a mode that does not
        exist or that the decomposition cannot relight in. The maps are rebuilt for it (a ``maps`` event):
        at once, or by the controller when :attr:`background_maps`. False when it was the choice already."""
        check_relight_mode(mode, self.decomposition)
        if mode == self.relight_mode:
            return False
        self.relight_mode = mode
        self.events.relight_mode.emit(mode)
        if self.maps_stale and not self.background_maps:
            self._build_maps()
            self.events.maps.emit(self.maps_mode)
        return True

    def _build_maps(self) -> None:
        mode = self.effective_relight_mode
        self.maps, self.maps_mode = prepare(self.decomposition, mode), mode

    def set_maps(self, decomposition, mode: str, maps) -> bool:
        """Take ``maps`` built (on a worker thread) for ``decomposition`` in ``mode``; False (dropped) when
        the decomposition was replaced or another mode is wanted meanwhile, or the maps are those already."""
        if decomposition is not self.decomposition or mode != self.effective_relight_mode or not self.maps_stale:
            return False
        self.maps, self.maps_mode = maps, mode
        self.events.maps.emit(mode)
        return True

    def maps_failed(self, decomposition, mode: str) -> bool:
        """Building the maps of ``mode`` for ``decomposition`` failed: the choice goes back to the mode the
        maps are of (a ``relight_mode`` event). False when that result was stale."""
        if decomposition is not self.decomposition or mode != self.effective_relight_mode or not self.maps_stale:
            return False
        self.relight_mode = self.maps_mode
        self.events.relight_mode.emit(self.relight_mode)
        return True

    def relight_mode_text(self) -> str:
        """The relight mode for the status bar, e.g. ``"relight mode: Eq. 22"`` (an ellipsis while its maps
        are built)."""
        mode = self.effective_relight_mode
        more = "\u2026" if self.maps_stale else ""
        return f"relight mode: {MODE_NAMES.get(mode, mode)}{more}"

    # view and texts ------------------------------------------------------------------------------------------

    def set_view(self, view: str) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        if view != self.view:
            self.view = view
            self.events.view.emit(view)

    def set_split(self, fraction: float) -> None:
        """Where the split view changes from the photo (left) to the relit photo, 0..1 of the width."""
        split = float(np.clip(float(fraction), 0.0, 1.0))
        if split != self.split:
            self.split = split
            self.events.split.emit(split)

    @property
    def landmarks_shown(self) -> bool:
        """Whether the photo view draws the landmarks: before the solve, and in the original view."""
        return not self.solved or self.view == "original"

    def frame_args(self) -> dict | None:
        """What the current view's frame is rendered from: ``maps``, ``lighting`` (the target
        coefficients) and the render options ``mode``, ``view``, ``split`` (keyword arguments of
        :func:`relight_app.render.renderer.render_image`); None before the solve."""
        if self.maps is None:
            return None
        return {"maps": self.maps, "lighting": self.coefficients, "mode": self.maps.mode, "view": self.view,
                "split": self.split}

    def size_text(self) -> str:
        if self.image is None:
            return ""
        w, h = self.size
        kind = {2: "gray"}.get(self.image.ndim) or {3: "RGB", 4: "RGBA"}.get(self.image.shape[2], "")
        if self.working is not None:
            return self.working_text(kind)
        return f"{w} \u00d7 {h} px {kind}".rstrip()

    def working_text(self, kind: str = "") -> str:
        """For a large photo shown as a working copy: ``"working copy 1264 × 948 of 8000 × 6000 px RGB; exports
        at full size"`` (``kind``: the channels, e.g. ``"RGB"``); else ""."""
        if self.working is None or self.image is None:
            return ""
        (w, h), (W, H) = self.size, self.full_size
        px = f"{W} \u00d7 {H} px {kind}".rstrip()
        return f"working copy {w} \u00d7 {h} of {px}; exports at full size"

    def faces_text(self) -> str:
        if self.image is None:
            return "no image \u2014 File \u25b8 Open\u2026 or drop an image here"
        if self.detection_error is not None:
            return "landmark detection failed"
        if self.faces is None:
            return DETECTING_TEXT
        n = len(self.faces)
        if self.face_index == TEMPLATE_FACE:
            found = "landmarks placed by hand" if n == 0 else "landmarks edited"
        elif n == 0:
            return NO_FACE_TEXT
        else:
            found = "1 face found" if n == 1 else f"{n} faces found, face {self.face_index + 1} picked"
        if self.solve_status == "failed":
            return f"{found} \u2014 solving failed"
        if self.solving:
            return f"{found} \u2014 {SOLVING_TEXT}"
        if self.solve_status == "cancelled":
            return f"{found} \u2014 {CANCELLED_TEXT}"
        if self.solved:
            label = self.lighting.label
            lit = "estimated lighting" if label == "estimated" else label
            return f"{found} \u2014 relit: {lit}{' (adjusted)' if self.lighting.modified else ''}"
        return found
