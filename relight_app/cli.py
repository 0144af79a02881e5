"""The ``relight`` command line.

Commands::

    relight run IN -o OUT [--light PRESET | --light FILE.json | --light-from REF] [--method M]
                [--landmarks FILE] [--save-maps DIR] [--overwrite] [--no-detail] [--relight-mode M] [--quality Q]
                [--scope face|person] [--match-exposure | --no-match-exposure] [--model FILE.npz] [--face N] [--strict]
                [--jobs N | --dask ADDRESS] [--progress | --no-progress]
    relight delight IN -o OUT [--method M] [--landmarks FILE] [--save-maps DIR] [--overwrite]
                [--quality Q] [--model FILE.npz] [--face N] [--strict] [--jobs N | --dask ADDRESS]
                [--progress | --no-progress]
    relight estimate IN [--json] [--method M] [--landmarks FILE] [--model FILE.npz] [--face N] [--strict]
    relight presets [--json]
    relight model info|build ...,  relight demo ...

``run`` and ``delight`` write OUT with the input's size, channels (gray/colour, alpha) and bit depth; the
format follows OUT's suffix (alpha is dropped, with a warning, for formats that cannot store it). OUT
may be an existing folder (the output then takes IN's name). IN may be a folder: every file in it with
an image suffix (png jpg jpeg tif tiff bmp gif webp pgm ppm), or whose first bytes are an image's
signature whatever its name (e.g. the Yale Face Database's ``subject01.happy``; not recursive, hidden
files skipped), is processed into the folder OUT (created if missing) under its own name (``.gif`` becomes ``.png``, which
relight can write), with ``--save-maps DIR`` writing each image's maps into ``DIR/<image stem>/``. A
failing file is reported as ``name: message`` and the others go on; the report keeps the name order.
``--jobs N`` runs N worker processes, ``--dask ADDRESS`` a Dask distributed cluster
(:mod:`relight_app.batch`); a tqdm progress bar is shown on stderr when it is a terminal (``--progress`` /
``--no-progress``). Ctrl-C leaves only whole files (exit 130).

Lighting for ``run`` (default ``--light front``): a preset name (``relight presets``) is scaled by
:func:`solver.presets.match_exposure` so the face keeps the photo's exposure; coefficients from a JSON
file (``{"coefficients": [[...], ...]}`` with 9 rows of 1 or 3 values, or a plain 9-vector; what
``relight estimate --json`` and ``--save-maps``' ``lighting.json`` write) and the lighting estimated from
another photo (``--light-from REF``, the paper's lighting transfer) are applied as they are, so the
result takes the reference's exposure too. ``--match-exposure`` / ``--no-match-exposure`` override either
default. ``--landmarks`` reads ``{"landmarks": [[x, y], ...68]}`` (the demo's, ``--save-maps``' and
``estimate --json``'s format) or an iBUG ``.pts`` file (1-based); collinear points or coinciding eye
corners are a usage error. A lighting or landmark file holding ``true``/``false`` is refused, one with a
UTF-8 byte-order mark is read.

Faces: the largest detected face is solved; when there are several, a ``relight: note:`` line on stderr
names the one solved (its index, box and how many were found) and ``--face N`` picks another (0 = the
largest; out of range: exit 2). Implausible fits (:func:`solver.fit.fit_plausibility`: landmarks that fit
no face, an upside-down or mirrored face -- also told from the photo by
:func:`solver.landmarks.looks_upside_down` --, a pose beyond the model's range, a face out of scale with
the photo) give one ``relight: warning:`` line and the result (exit 0); ``--strict`` makes them an error,
exit 3, before the solve. Outputs are checked before any work: their suffix, their folder (it must
accept a new file), and that none is an input (IN, REF, the lighting and the landmark files).

Exit codes: 0 success, 2 usage error (bad arguments, unknown preset, unreadable lighting or landmark
file, an output that exists without ``--overwrite``, an output that is an input -- refused even with
``--overwrite``, ``--face N`` beyond the faces found), 3 no face found (or, with ``--strict``, an
implausible fit), 4 unreadable image (IN or REF missing, not an image, corrupt), 5 model error, 1
anything else (e.g. an output folder that cannot be written), 141 stdout closed by its reader (``relight
presets --json | head``; nothing printed). For a folder IN: 0 when every image succeeded, else the code
of the first image that failed (in name order). Errors are one line on stderr; ``--debug`` shows the
traceback.

Imports: the commands import what they use inside their functions, so that ``relight --help``, ``relight
presets`` and ``relight --version`` start in about 0.1 s (their budget is 0.3 s): numpy, scipy, OpenCV, dlib
and the solver together take about 1.5 s to import (``python -X importtime``: solver.relight's modes alone
0.9 s). Only the folder machinery (:mod:`relight_app.batch`, no numpy) and the relight modes' names (the
registry, :data:`solver.relight.MODE_NAMES`) load with the parser.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
import warnings
from pathlib import Path

from relight_app.batch import IMAGE_SUFFIXES, Job as _Job  # the folder machinery (imports neither numpy nor solver)
from solver.errors import one_line
from solver.relight import MODE_NAMES  # the relight modes' names (the registry; loads no numpy)

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_FACE, EXIT_IMAGE, EXIT_MODEL = 0, 1, 2, 3, 4, 5


class CLIError(Exception):
    def __init__(self, message: str, code: int = EXIT_FAIL):
        super().__init__(message)
        self.code = code


def default_yale_dir() -> Path:
    env = os.environ.get("RELIGHT_YALE")
    return Path(env) if env else Path("..") / "shared" / "data" / "CroppedYale"


def _cmd_model_info(args) -> int:
    from solver.model.face_model import load_model, shipped_model_path

    path = Path(args.file) if args.file else shipped_model_path()
    model = load_model(path)
    if args.json:
        print(json.dumps({"path": str(path), "size_bytes": path.stat().st_size, **model.meta}, indent=2))
    else:
        print(f"{path} ({path.stat().st_size / 1e6:.1f} MB)")
        print(model.summary())
    return EXIT_OK


def _cmd_model_build(args) -> int:
    from solver.model.build import build_model
    from solver.model.face_model import save_model

    out = Path(args.output)
    if out.suffix != ".npz":
        raise CLIError(f"output must end in .npz: {out}", EXIT_USAGE)
    if out.exists() and not args.overwrite:
        raise CLIError(f"{out} exists; pass --overwrite to replace it", EXIT_USAGE)
    if not out.parent.exists():
        raise CLIError(f"output folder does not exist: {out.parent}", EXIT_USAGE)
    print(f"building the face model from {args.data}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = build_model(args.data, args.ict, subjects=args.subjects, resolution=args.resolution,
                            region_size=args.region_size, loso=not args.no_loso,
                            progress=lambda m: print(m, flush=True))
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    t = time.perf_counter()
    save_model(model, out, overwrite=args.overwrite)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t:.1f} s")
    print(model.summary())
    if args.json:
        Path(args.json).write_text(json.dumps(model.meta, indent=2))
    return EXIT_OK


def _cmd_demo(args) -> int:
    """``relight demo``: the headless run on the bundled sample portrait (:func:`relight_app.demo.run_demo`)."""
    from relight_app.demo import existing_outputs, run_demo

    found = existing_outputs(Path(args.output))
    if found and not args.overwrite:
        raise CLIError(f"{found[0]} exists; pass --overwrite to replace the demo's results", EXIT_USAGE)
    for line in run_demo(Path(args.output), overwrite=args.overwrite):
        print(line)
    return EXIT_OK


# ------------------------------------------------------------------------------ run / delight / estimate

def exit_code(exc: BaseException) -> int:
    """The exit code for an exception (see the module docstring); running out of memory anywhere (numpy's
    ``_ArrayMemoryError``, the solver's one-line ``OutOfMemory`` and ``ImageMemoryError``) is 1."""
    if isinstance(exc, CLIError):
        return exc.code
    if isinstance(exc, MemoryError):
        return EXIT_FAIL
    from solver.errors import ImageError, ModelError

    if isinstance(exc, ImageError):
        return EXIT_IMAGE
    if isinstance(exc, ModelError):
        return EXIT_MODEL
    decompose_mod = sys.modules.get("solver.decompose")
    if decompose_mod is not None and isinstance(exc, decompose_mod.NoFaceError):
        return EXIT_NO_FACE
    presets_mod = sys.modules.get("solver.presets")
    if presets_mod is not None and isinstance(exc, presets_mod.UnknownPresetError):
        return EXIT_USAGE
    return EXIT_FAIL


def _quality(text: str) -> int:
    try:
        q = int(text)
    except ValueError:
        q = 0
    if not 1 <= q <= 100:
        raise argparse.ArgumentTypeError(f"quality must be an integer from 1 to 100, not {text!r}")
    return q


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"--jobs must be a positive integer, not {text!r}")
    return n


def _read_json(path: Path, what: str):
    try:
        obj = json.loads(path.read_text(encoding="utf-8-sig"))     # a UTF-8 BOM (Windows editors) is fine
    except FileNotFoundError:
        raise CLIError(f"{what} file not found: {path}", EXIT_USAGE) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CLIError(f"cannot read the {what} file {path}: {getattr(exc, 'strerror', None) or exc}",
                       EXIT_USAGE) from None
    except json.JSONDecodeError as exc:
        raise CLIError(f"{path} is not valid JSON ({exc.msg}, line {exc.lineno})", EXIT_USAGE) from None
    return obj


def _holds_boolean(obj) -> bool:
    """Whether a parsed JSON value holds ``true``/``false`` anywhere (keys' values and list items)."""
    if isinstance(obj, bool):
        return True
    if isinstance(obj, dict):
        return any(_holds_boolean(v) for v in obj.values())
    if isinstance(obj, list):
        return any(_holds_boolean(v) for v in obj)
    return False


def read_lighting_file(path):
    """Lighting coefficients as a (9, C) array (:func:`solver.lighting.as_lighting`: 9 rows of 1 or 3
    finite numbers, or a plain 9-vector) from ``{"coefficients": ...}`` or a bare JSON array.

    Any problem with the file is a :class:`CLIError` (exit code 2) whose one line names the file."""
    from solver.errors import LightingError
    from solver.lighting import as_lighting

    path = Path(path)
    obj = _read_json(path, "lighting")
    if isinstance(obj, dict):
        if "coefficients" not in obj:
            raise CLIError(f"{path}: no \"coefficients\" in the lighting file", EXIT_USAGE)
        obj = obj["coefficients"]
    if _holds_boolean(obj):             # json true/false would pass numpy as 1/0
        raise CLIError(f"{path}: the lighting coefficients must be numbers, not true/false", EXIT_USAGE)
    try:
        return as_lighting(obj, name="the lighting coefficients")
    except LightingError as exc:
        raise CLIError(f"{path}: {one_line(exc)}", EXIT_USAGE) from None


def read_landmarks_file(path):
    """68 x 2 landmarks (:func:`solver.landmarks.as_landmarks`) from ``{"landmarks": [[x, y], ...]}``, a
    bare JSON array, or an iBUG .pts file (1-based on disk, 0-based here).

    Any problem with the file is a :class:`CLIError` (exit code 2) whose one line names the file."""
    from solver.errors import RelightError
    from solver.landmarks import as_landmarks, check_landmark_geometry, read_pts

    path = Path(path)
    if path.suffix.lower() == ".pts":
        if not path.is_file():
            raise CLIError(f"landmarks file not found: {path}", EXIT_USAGE)
        try:
            points = read_pts(path)
        except RelightError as exc:
            raise CLIError(one_line(exc), EXIT_USAGE) from None
    else:
        points = _read_json(path, "landmarks")
        if isinstance(points, dict):
            if "landmarks" not in points:
                raise CLIError(f"{path}: no \"landmarks\" in the landmarks file", EXIT_USAGE)
            points = points["landmarks"]
        if _holds_boolean(points):      # json true/false would pass numpy as 1/0
            raise CLIError(f"{path}: the landmarks must be numbers, not true/false", EXIT_USAGE)
    try:
        return check_landmark_geometry(as_landmarks(points, name="the landmarks"))
    except RelightError as exc:
        raise CLIError(f"{path}: {one_line(exc)}", EXIT_USAGE) from None


def _plan(args) -> tuple[list[_Job], bool]:
    """The (input, output, maps folder) of every image to process, and whether IN is a folder."""
    from solver.io import WRITE_SUFFIXES, same_file

    src, out = Path(args.input), Path(args.output)
    maps = Path(args.save_maps) if args.save_maps else None
    if not src.exists():
        raise CLIError(f"cannot read {src}: no such file or folder", EXIT_IMAGE)
    if same_file(src, out):
        raise CLIError(f"the output {out} is the input; refusing to overwrite an input", EXIT_USAGE)
    if src.is_dir():
        if args.landmarks:
            raise CLIError("--landmarks gives one face's landmarks; it cannot be used with a folder input",
                           EXIT_USAGE)
        if out.exists() and not out.is_dir():
            raise CLIError(f"the input {src} is a folder, so the output must be a folder, but {out} is a file",
                           EXIT_USAGE)
        from relight_app.batch import folder_jobs

        jobs = folder_jobs(src, out, maps)
        if not jobs:
            raise CLIError(f"no image files in {src} (looked for {' '.join(IMAGE_SUFFIXES)})", EXIT_USAGE)
        return jobs, True
    if out.is_dir():
        from relight_app.batch import output_name

        out = out / output_name(src, set(), WRITE_SUFFIXES)
    elif out.suffix.lower() not in WRITE_SUFFIXES:
        raise CLIError(f"cannot write {out}: unknown image type {out.suffix or '(no suffix)'!r}; use one of "
                       f"{', '.join(sorted(WRITE_SUFFIXES))}", EXIT_USAGE)
    elif not out.parent.is_dir():
        raise CLIError(f"output folder does not exist: {out.parent}", EXIT_USAGE)
    return [_Job(src, out, maps)], False


def _check_targets(jobs: list[_Job], args, inputs: list[Path]) -> None:
    """Usage errors, before any work: outputs that are inputs, or exist without --overwrite."""
    from relight_app.maps import ALL_MAP_NAMES as MAP_NAMES
    from solver.io import same_file

    existing = []
    for job in jobs:
        targets = [job.out] + ([job.maps / n for n in MAP_NAMES] if job.maps is not None else [])
        for t in targets:
            for p in inputs:
                if same_file(t, p):
                    raise CLIError(f"the output {t} is the input {p}; refusing to overwrite an input", EXIT_USAGE)
            if t.exists() and not args.overwrite:
                existing.append(t)
        if job.maps is not None and any(same_file(job.out, job.maps / n) for n in MAP_NAMES):
            raise CLIError(f"the output {job.out} is one of the maps --save-maps writes", EXIT_USAGE)
    if existing:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise CLIError(f"{existing[0]} exists{more}; pass --overwrite to replace it", EXIT_USAGE)
    folders = {job.out.parent for job in jobs} | {job.maps for job in jobs if job.maps is not None}
    for folder in sorted(folders, key=str):
        _check_writable(folder)


def _check_writable(folder: Path) -> None:
    """Before any work: ``folder`` (or, when it does not exist yet, the nearest folder above it, where it
    will be made) accepts a new file -- tried with a temporary file, which also catches read-only mounts
    and ACLs that permission bits do not show. A :class:`CLIError` (exit 1) when it does not."""
    import tempfile

    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise CLIError(f"cannot write into {folder}: {p} is not a folder", EXIT_USAGE)
    try:
        fd, tmp = tempfile.mkstemp(prefix=".relight-check-", dir=p)
    except OSError as exc:
        raise CLIError(f"cannot write into the output folder {p}: {exc.strerror or exc}", EXIT_FAIL) from None
    os.close(fd)
    os.unlink(tmp)


def _check_face(args) -> None:
    if args.face is None:
        return
    if args.landmarks:
        raise CLIError("--face picks a detected face; it cannot be used with --landmarks", EXIT_USAGE)
    if args.face < 0:
        raise CLIError(f"--face must be 0 (the largest face) or more, not {args.face}", EXIT_USAGE)


def _load_model_arg(args):
    """The face model of ``--model`` (default: the shipped one), loaded once per file version in this
    process (:func:`main` called again in-process, e.g. by the tests, reuses it; the model is read-only)."""
    from solver.model.face_model import shipped_model_path

    path = Path(args.model) if args.model else shipped_model_path()
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None                                 # missing: load_model's own one-line error
    return _cached_model(key, str(path))


@functools.lru_cache(maxsize=2)
def _cached_model(key, path: str):
    from solver.model import load_model

    return load_model(Path(path))


def _check_method(args) -> None:
    from solver.decompose import METHODS

    if args.method not in METHODS:
        raise CLIError(f"unknown method {args.method!r}; available: {', '.join(METHODS)}", EXIT_USAGE)


class _Light:
    """The target lighting of ``relight run``: coefficients, a label, and whether to match the exposure."""

    def __init__(self, lighting, label: str, match: bool, path: Path | None = None):
        self.lighting, self.label, self.match, self.path = lighting, label, match, path


def _light_spec(args) -> _Light:
    """Parse --light (before any work, so a bad preset or file is a quick usage error)."""
    from solver.presets import PRESETS, UnknownPresetError, preset_lighting

    if args.light_from:
        return _Light(None, f"the lighting of {args.light_from}", bool(args.match_exposure))
    value = "front" if args.light is None else args.light
    if not value.strip():
        raise CLIError("--light needs a preset name (relight presets) or a JSON lighting file, not an empty "
                       "string", EXIT_USAGE)
    path = Path(value)
    if value not in PRESETS and (path.suffix.lower() == ".json" or path.is_file()):
        match = bool(args.match_exposure)
        return _Light(read_lighting_file(path), f"the lighting in {path}", match, path)
    try:
        L = preset_lighting(value)
    except UnknownPresetError as exc:
        raise CLIError(str(exc), EXIT_USAGE) from None
    return _Light(L, f"preset {value!r}", args.match_exposure is not False)


def _reference_lighting(args, model):
    """The lighting of the ``--light-from`` reference photo (:func:`relight_app.pipeline.solve`, its face)."""
    from relight_app.pipeline import RendererError, solve
    from solver.decompose import NoFaceError

    ref = Path(args.light_from)
    try:
        return solve(ref, renderer=getattr(args, "renderer", "auto"), model=model, method=args.method).lighting
    except NoFaceError as exc:
        raise CLIError(f"{ref}: {exc} (the --light-from reference)", EXIT_NO_FACE) from None
    except RendererError as exc:
        raise CLIError(f"--renderer gl: {one_line(exc)}", EXIT_FAIL) from None


def _write_output(path: Path, image, info, args, protect) -> list[str]:
    """:func:`relight_app.export.write_output` with the command line's options and exit code."""
    from relight_app.export import write_output
    from solver.errors import ImageError

    try:
        return write_output(path, image, info, quality=args.quality, overwrite=args.overwrite, protect=protect)
    except ImageError as exc:
        raise CLIError(one_line(exc), EXIT_FAIL) from None


def _render_relit(d, L, args):
    """The relit photo of ``relight run``: :func:`relight_app.pipeline.render_relit` for ``--renderer``,
    ``--relight-mode`` and ``--no-detail``."""
    from relight_app.pipeline import render_relit
    from solver.errors import RelightError
    from solver.relight import check_mode

    mode = getattr(args, "relight_mode", None)
    try:
        mode = check_mode(d, mode).name
    except RelightError as exc:     # e.g. --relight-mode hybrid with --method shbmm
        raise CLIError(f"--relight-mode: {one_line(exc)}", EXIT_USAGE) from None
    try:
        return render_relit(d, L, renderer=getattr(args, "renderer", "auto"), detail=not args.no_detail,
                            mode=mode)
    except MemoryError as exc:      # one line, exit 1 (solver.working.OutOfMemory)
        raise CLIError(one_line(exc), EXIT_FAIL) from None
    except RelightError as exc:     # --renderer gl without a context, or maps beyond its size limit
        raise CLIError(f"--renderer gl: {one_line(exc)}", EXIT_FAIL) from None


def _pick_face(src: Path, args):
    """``(landmarks, seconds, notes, problems)`` of face ``--face N`` (default 0, the largest) of
    :func:`solver.landmarks.find_faces` in ``src`` (the detection :func:`solver.decompose.decompose` does);
    when there are several faces a note says which one is relit. ``problems``: the face
    :func:`solver.landmarks.looks_upside_down` (the landmarks of an upside-down face look upright, so only
    the photo tells; two detections of a small crop, ~0.1-0.3 s). Raises :class:`NoFaceError` when there is none, a :class:`CLIError` (exit 2)
    when N is out of range."""
    from solver.decompose import CROP_SCORE, WEAK_SCORE, NoFaceError
    from solver.errors import RelightError
    from solver.io import read_samples
    from solver.landmarks import find_faces, looks_upside_down, pick_face

    t = time.perf_counter()
    # the file's own samples (uint8 for 8-bit photos; the detector takes them as they are): a float copy
    # of a 48 MP photo is 576 MB and seconds more
    img, _ = read_samples(src)
    faces = find_faces(img, weak_score=WEAK_SCORE, crop_score=CROP_SCORE)
    if not faces:
        raise NoFaceError("no face found in the image")
    index = 0 if args.face is None else args.face
    try:
        face = pick_face(faces, index)
    except RelightError as exc:
        raise CLIError(f"{src}: --face {index}: {one_line(exc)}", EXIT_USAGE) from None
    problems = []
    if looks_upside_down(img, face):
        problems.append("the face looks upside down (the detector finds it more clearly in the photo turned "
                        "180 degrees)")
    del img
    notes = []
    if len(faces) > 1:
        l, t_, r, b = (int(round(v)) for v in face.box)
        which = "the largest" if index == 0 else f"number {index} by size"
        notes.append(f"note: {len(faces)} faces found in {src.name}; solving face {index} ({which}, box "
                     f"{l},{t_} to {r},{b}); use --face N (0 to {len(faces) - 1}) to pick another")
    return face.landmarks, time.perf_counter() - t, notes, problems


def _full_photo(d):
    """``(landmarks, (H, W))`` of a decomposition in the full photo's pixels (it may have been solved on a
    working copy of a large photo: ``d.working``, :mod:`solver.working`)."""
    working = getattr(d, "working", None)
    if working is None:
        return d.landmarks, d.image.shape[:2]
    return working.to_full(d.landmarks), working.shape


def _plausibility_notes(d, src: Path, args, problems=()) -> list[str]:
    """The warning of an implausible fit (:func:`solver.fit.fit_plausibility`, and ``problems`` found
    before), one line; with ``--strict`` a :class:`CLIError` with exit code 3 instead."""
    from solver.fit import fit_plausibility

    landmarks, shape = _full_photo(d)
    problems = list(problems) + fit_plausibility(d.fit, landmarks, shape)
    if not problems:
        return []
    _refuse_if_strict(problems, args)
    return [f"warning: implausible face fit in {src.name}: {'; '.join(problems)}; the result may be wrong "
            "(--strict makes this an error)"]


def _refuse_if_strict(problems, args) -> None:
    if problems and getattr(args, "strict", False):
        raise CLIError(f"implausible face fit: {'; '.join(problems)} (--strict)", EXIT_NO_FACE)


def _image_shape(src: Path) -> tuple[int, int]:
    """``(H, W)`` of the photo as :func:`solver.io.read_image` gives it (EXIF orientation applied), from its
    header alone; a one-line :class:`solver.errors.ImageError` when it is not an image."""
    from PIL import Image, UnidentifiedImageError

    from solver.errors import ImageError

    try:
        with Image.open(src) as im:
            W, H = im.size
            turned = im.getexif().get(0x0112, 1) in (5, 6, 7, 8)
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise ImageError(f"cannot read {src}: {one_line(exc)}") from None
    return (W, H) if turned else (H, W)


def _strict_precheck(src: Path, args, model, landmarks) -> None:
    """``--strict``: the landmark fit :func:`solver.decompose.decompose` will make (:func:`solver.fit.fit_face`
    is deterministic), checked before the solve, so an implausible face costs no solve."""
    from solver.fit import fit_face, fit_plausibility

    shape = _image_shape(src)
    _refuse_if_strict(fit_plausibility(fit_face(landmarks, model.ict_mesh()), landmarks, shape), args)


#: ``relight run --scope`` (solver.person.SCOPES, spelled here so --help imports no numpy).
SCOPE_CHOICES = ("face", "person")


def _solve(src: Path, args, model, landmarks):
    """``(decomposition, notes)``: the face ``--face`` picks (or ``landmarks``), solved by the pipeline
    (:func:`relight_app.pipeline.solve`: decompose, then ``--scope``), with the notes on which face and on an
    implausible fit (:func:`_pick_face`, :func:`_plausibility_notes`)."""
    from relight_app.pipeline import RendererError, solve
    from solver.decompose import with_timing

    notes, t_detect, problems = [], 0.0, []
    if landmarks is None:
        landmarks, t_detect, notes, problems = _pick_face(src, args)
    if getattr(args, "strict", False):      # refuse before the solve (the fit is decompose's own, ~0.3 s)
        _refuse_if_strict(problems, args)
        _strict_precheck(src, args, model, landmarks)
    try:
        d = solve(src, renderer=getattr(args, "renderer", "auto"), model=model, method=args.method,
                  landmarks=landmarks, scope=getattr(args, "scope", "face"))
    except RendererError as exc:
        raise CLIError(f"--renderer gl: {one_line(exc)}", EXIT_FAIL) from None
    if t_detect:
        d = with_timing(d, "landmarks", t_detect)
    return d, notes + _plausibility_notes(d, src, args, problems)


def _process_one(job: _Job, args, model, light, landmarks, protect):
    from relight_app.pipeline import render_delit
    from relight_app.maps import save_maps
    from solver.errors import ImageError, RelightError

    d, solve_notes = _solve(job.src, args, model, landmarks)
    if light is None:
        try:
            image = render_delit(d)       # a large photo's working copy: carried to the full photo
        except MemoryError as exc:
            raise CLIError(one_line(exc), EXIT_FAIL) from None
    else:
        L = light.lighting
        if light.match:
            from solver.presets import match_exposure
            L = match_exposure(d, L)
        image = _render_relit(d, L, args)
    notes = solve_notes + _write_output(job.out, image, d.source, args, protect)
    if job.maps is not None:
        try:
            save_maps(d, model, job.maps, overwrite=args.overwrite, image_name=job.src.name, protect=protect)
        except (ImageError, RelightError, OSError, MemoryError) as exc:
            raise CLIError(one_line(exc), EXIT_FAIL) from None
    return d, notes


def _cmd_process(args, light_mode: bool) -> int:
    """``relight run`` (``light_mode``) or ``relight delight``: every usage check before any work, then
    one image (:func:`_process_file`) or a folder of them (:func:`_process_folder`)."""
    light = _light_spec(args) if light_mode else None
    _check_method(args)
    landmarks = read_landmarks_file(args.landmarks) if args.landmarks else None
    _check_face(args)
    jobs, is_folder = _plan(args)
    inputs = [j.src for j in jobs] + ([Path(args.light_from)] if light_mode and args.light_from else [])
    inputs += [p for p in (getattr(light, "path", None), Path(args.landmarks) if args.landmarks else None) if p]
    _check_targets(jobs, args, inputs)
    model = _load_model_arg(args)
    if light is not None and light.lighting is None:
        light.lighting = _reference_lighting(args, model)
    what = "relit" if light_mode else "delit"
    if not is_folder:
        return _process_file(jobs[0], args, model, light, landmarks, inputs, what)
    return _process_folder(jobs, args, model, light, inputs, what)


def _process_file(job: _Job, args, model, light, landmarks, inputs, what: str) -> int:
    try:
        d, notes = _process_one(job, args, model, light, landmarks, inputs)
    except Exception as exc:
        if not args.debug and exit_code(exc) == EXIT_NO_FACE:
            raise CLIError(f"{job.src}: {one_line(exc)}", EXIT_NO_FACE) from None
        raise
    for n in notes:
        print(f"relight: {n}", file=sys.stderr)
    how = f" with {light.label}" + (" (exposure matched)" if light.match else "") if light else ""
    print(f"{what} {job.src}{how} in {sum(d.timings.values()):.2f} s -> {job.out}")
    if job.maps is not None:
        print(f"wrote the maps to {job.maps}/")
    return EXIT_OK


def _folder_task(args, light, refs, job: _Job, model) -> list[str]:
    """One image of a folder IN, in whichever process runs it (:mod:`relight_app.batch`): its notes. Its output
    never replaces its own input or the ``--light-from`` reference (the other inputs were checked up front)."""
    return _process_one(job, args, model, light, None, [job.src, *refs])[1]


def _process_folder(jobs: list[_Job], args, model, light, inputs, what: str) -> int:
    """Every image of a folder IN (:func:`relight_app.batch.process_folder`: serially, ``--jobs N`` worker
    processes or ``--dask ADDRESS``); a failing one is reported as ``name: message`` and the rest go on."""
    import functools

    from relight_app import batch

    try:
        Path(args.output).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"cannot create the output folder {args.output}: {exc.strerror or exc}") from None
    refs = [Path(args.light_from).absolute()] if light is not None and args.light_from else []
    task = functools.partial(_folder_task, args, light, refs)
    try:
        return batch.process_folder(
            jobs, task, classify=exit_code, what=what, output=args.output, save_maps=args.save_maps,
            model_path=str(Path(args.model).absolute()) if args.model else None, model=model,
            n_jobs=args.jobs, dask=args.dask, progress=args.progress, debug=args.debug)
    except batch.BatchError as exc:
        raise CLIError(str(exc), EXIT_FAIL) from None


def _cmd_run(args) -> int:
    return _cmd_process(args, light_mode=True)


def _cmd_delight(args) -> int:
    return _cmd_process(args, light_mode=False)


def _cmd_estimate(args) -> int:
    import numpy as np

    from relight_app.maps import LANDMARK_CONVENTION, lighting_record

    _check_method(args)
    landmarks = read_landmarks_file(args.landmarks) if args.landmarks else None
    _check_face(args)
    src = Path(args.input)
    if src.is_dir():
        raise CLIError(f"{src} is a folder; relight estimate takes one image", EXIT_USAGE)
    model = _load_model_arg(args)
    try:
        d, notes = _solve(src, args, model, landmarks)
    except Exception as exc:
        if not args.debug and exit_code(exc) == EXIT_NO_FACE:
            raise CLIError(f"{src}: {one_line(exc)}", EXIT_NO_FACE) from None
        raise
    timings = {k: round(float(v), 4) for k, v in d.timings.items()}
    timings["total"] = round(sum(timings.values()), 4)
    fit = {"iterations": int(d.iterations), "converged": bool(d.converged),
           "fit_pixels": int(d.shbmm.fit_pixels),
           "landmark_rms_px": round(float(d.fit.info.get("rms_px", float("nan"))), 4),
           "warnings": [n for n in notes if n.startswith("warning:")]}
    for n in notes:
        print(f"relight: {n}", file=sys.stderr)
    pose = {k: (round(float(v), 6) if not isinstance(v, list) else [round(float(x), 4) for x in v])
            for k, v in getattr(d, "full_pose", d.pose).as_dict().items()}
    if args.json:
        rec = lighting_record(d, str(src))
        rec.update({"landmark_convention": LANDMARK_CONVENTION,
                    "landmarks": np.round(_full_photo(d)[0], 3).tolist(), "pose": pose,
                    "timings_s": timings, "fit": fit})
        print(json.dumps(rec, indent=2))
        return EXIT_OK
    _print_estimate(src, d, pose, fit, timings)
    return EXIT_OK


def _print_estimate(src: Path, d, pose: dict, fit: dict, timings: dict) -> None:
    """``relight estimate`` without ``--json``: the lighting table, chroma, pose, landmarks, fit, timings."""
    from relight_app.maps import LANDMARK_CONVENTION, SH_BASIS_FORMULAS

    landmarks, (H, W) = _full_photo(d)          # the photo's own pixels (also when solved on a working copy)
    C = d.channels
    names = ["gray"] if C == 1 else ["R", "G", "B"]
    print(f"image: {src} ({W} x {H}, {'gray' if C == 1 else 'colour'}{', alpha' if d.alpha is not None else ''})")
    print(f"lighting ({9} x {C}): coefficients l1..l9 of the SH irradiance basis h1..h9 of Wang et al. 2009, "
          f"Eq. 5, with the constants of solver.sh; E(n) = sum_i h_i(n) l_i; camera space x right, y up, "
          f"z toward the viewer; white-balanced (raw per-channel lighting = lighting * chroma)")
    print("      " + "".join(f"{n:>11s}" for n in names) + "   basis")
    for i in range(9):
        print(f"  h{i + 1}  " + "".join(f"{v:11.5f}" for v in d.lighting[i]) +
              f"   {SH_BASIS_FORMULAS[f'h{i + 1}']}")
    print("chroma: " + ", ".join(f"{n} {v:.4f}" for n, v in zip(names, d.chroma)))
    print(f"pose: scale {pose['scale']:.4f}, pitch {pose['pitch_deg']:.2f} deg, "
          f"yaw {pose['yaw_deg']:.2f} deg, roll {pose['roll_deg']:.2f} deg, translation "
          f"({pose['translation'][0]:.1f}, {pose['translation'][1]:.1f}) px")
    print(f"landmarks (68, {LANDMARK_CONVENTION}):")
    for r in range(0, 68, 4):
        print("  " + "  ".join(f"{k:2d}: {landmarks[k, 0]:8.2f} {landmarks[k, 1]:8.2f}"
                               for k in range(r, min(r + 4, 68))))
    print(f"fit: {fit['iterations']} iterations, converged {fit['converged']}, {fit['fit_pixels']} pixels, "
          f"landmark rms {fit['landmark_rms_px']:.2f} px")
    print("timings: " + ", ".join(f"{k} {v:.3f} s" for k, v in timings.items()))


def _cmd_presets(args) -> int:
    from solver.presets import PRESETS

    if args.json:
        print(json.dumps({
            "convention": "camera space: x to the right of the picture, y up, z toward the viewer; the "
                          "direction points toward the light; left = the picture's left (camera -x)",
            "exposure": "relight run scales a preset so the face keeps the photo's mean shading "
                        "(solver.presets.match_exposure)",
            "presets": [{"name": p.name, "direction": list(p.direction), "azimuth_deg": p.azimuth,
                         "elevation_deg": p.elevation, "intensity": p.intensity, "ambient": p.ambient,
                         "description": p.description} for p in PRESETS.values()]}, indent=2))
        return EXIT_OK
    print("Lighting presets: a white directional light plus ambient. Directions in camera space (x to the "
          "right of the picture, y up, z toward the viewer), pointing toward the light; 'left' is the "
          "picture's left (the subject's right). Azimuth + = picture right, elevation + = up.")
    print("`relight run --light NAME` scales the preset so the face keeps the photo's exposure "
          "(solver.presets.match_exposure; --no-match-exposure turns that off).")
    print()
    print(f"{'name':16s} {'direction (x, y, z)':24s} {'az':>4s} {'el':>4s} {'amb':>5s}  description")
    for p in PRESETS.values():
        x, y, z = p.direction
        print(f"{p.name:16s} ({x:+.3f}, {y:+.3f}, {z:+.3f})  {p.azimuth:4.0f} {p.elevation:4.0f} "
              f"{p.ambient:5.2f}  {p.description}")
    return EXIT_OK


def _add_decompose_options(p) -> None:
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks on errors (also accepted before the command)")
    p.add_argument("--method", default="mrf", help="decomposition method: mrf (default: Algorithm 2, the "
                   "MRF refinement) or shbmm (Algorithm 1 alone, faster)")
    p.add_argument("--landmarks", metavar="FILE", help="68 landmarks to use instead of detecting them: "
                   "JSON {\"landmarks\": [[x, y], ...]} (as --save-maps writes) or an iBUG .pts file")
    p.add_argument("--model", metavar="FILE.npz", help="face model (default: the shipped model)")
    p.add_argument("--face", type=int, default=None, metavar="N",
                   help="which detected face to solve when the photo has several: 0 the largest (default), "
                   "1 the next largest, ... (a note names the face solved)")
    p.add_argument("--strict", action="store_true",
                   help="an implausible fit (an upside-down or mirrored face, landmarks that fit no face, a "
                   "pose beyond the model's range, a face out of scale with the photo) is an error, exit 3, "
                   "instead of a warning")
    p.add_argument("--renderer", choices=("auto", "gl", "numpy"), default="auto",
                   help="rasterize the posed face model and render the relit photo with OpenGL (EGL, "
                        "offscreen) or numpy; auto: GL when a context can be made and the image fits its "
                        "size limit (default)")


def _add_output_options(p) -> None:
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output image (suffix picks the format), or folder when IN is a folder")
    p.add_argument("--save-maps", metavar="DIR", help="also write albedo, normals, shading, mask, lighting, "
                   "landmarks and the textured face mesh (OBJ) into DIR (DIR/<name>/ for a folder IN); for a photo "
                   "above 2.5 MP these are the maps of the working copy it was solved on (at most 1.2 MP, "
                   "landmarks in its pixels)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs (never the input)")
    p.add_argument("--quality", type=_quality, default=95, metavar="Q",
                   help="JPEG/WebP quality 1-100 (default 95)")
    b = p.add_argument_group("folder IN (relight_app.batch)")
    g = b.add_mutually_exclusive_group()
    g.add_argument("--jobs", type=_jobs, default=1, metavar="N",
                   help="worker processes, each loading the model and the landmark detector once (default 1)")
    g.add_argument("--dask", metavar="ADDRESS", help="run on the Dask distributed cluster whose scheduler is at "
                   "ADDRESS (tcp://host:port); its workers need relight installed and the paths shared")
    b.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="a progress bar on stderr (default: when stderr is a terminal)")


def _add_commands(sub) -> None:
    pr = sub.add_parser("run", help="relight a photo (or a folder of photos)",
                        description="Relight the face in IN (Eq. 22 with Gaussian ratio detail; Eq. 16 with "
                        "--method shbmm) and write OUT with the "
                        "input's size, channels and bit depth. Presets keep the photo's exposure; a "
                        "lighting file or --light-from is applied as is (see --match-exposure).")
    pr.add_argument("input", metavar="IN", help="photo, or folder of photos")
    _add_output_options(pr)
    g = pr.add_mutually_exclusive_group()
    g.add_argument("--light", metavar="PRESET|FILE.json",
                   help="a preset name (relight presets; default front) or a JSON lighting file "
                   "({\"coefficients\": 9 rows}, as relight estimate --json writes)")
    g.add_argument("--light-from", metavar="REF", help="use the lighting estimated from another photo")
    pr.add_argument("--match-exposure", action=argparse.BooleanOptionalAction, default=None,
                    help="scale the target lighting so the face keeps the photo's exposure (default: on "
                    "for presets, off for a lighting file and --light-from)")
    pr.add_argument("--no-detail", action="store_true",
                    help="without the Gaussian ratio detail: Eq. 22's parts (all the skin with --relight-mode "
                    "eq22) rendered from the model alone; shbmm: the SHBMM rendering of Eq. 10 instead of the "
                    "ratio image")
    pr.add_argument("--relight-mode", choices=MODE_NAMES, default=None,
                    help="hybrid (the default for mrf: the photo's own pixels under the shading ratio of the "
                    "recovered geometry, Eq. 22 only where the photo lost the face: cast shadows, highlights "
                    "and occluders inside it, attached shadows), eq22 (the paper's Eq. 22 with the Gaussian "
                    "ratio detail on all the skin), ratio (Eq. 16; shbmm's only mode)")
    pr.add_argument("--scope", choices=SCOPE_CHOICES, default="person",
                    help="what takes the new light: person (the default: the face, and hair, ears, neck and "
                    "shoulders inside an automatic matte of the person, by the shading ratio on an "
                    "approximate geometry; the background keeps its light) or face (the face, fading out "
                    "just beyond it)")
    _add_decompose_options(pr)
    pr.set_defaults(func=_cmd_run)

    pl = sub.add_parser("delight", help="remove the lighting from a photo (or a folder): the albedo (Eq. 13)")
    pl.add_argument("input", metavar="IN", help="photo, or folder of photos")
    _add_output_options(pl)
    _add_decompose_options(pl)
    pl.set_defaults(func=_cmd_delight)

    pe = sub.add_parser("estimate", help="print the lighting, landmarks and pose of the face in a photo")
    pe.add_argument("input", metavar="IN", help="photo")
    pe.add_argument("--json", action="store_true", help="print one JSON object (readable by run --light)")
    _add_decompose_options(pe)
    pe.set_defaults(func=_cmd_estimate)

    pp = sub.add_parser("presets", help="list the lighting presets")
    pp.add_argument("--json", action="store_true", help="print them as JSON")
    pp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    pp.set_defaults(func=_cmd_presets)


def build_parser() -> argparse.ArgumentParser:
    from solver import __version__

    p = argparse.ArgumentParser(prog="relight", description="Relight a face from a single photograph "
                                "(Wang et al., PAMI 2009).")
    p.add_argument("--version", action="version", version=f"relight {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    pm = sub.add_parser("model", help="build or describe the statistical face model")
    msub = pm.add_subparsers(dest="model_command", metavar="ACTION")
    pi = msub.add_parser("info", help="describe a model file (default: the shipped model)")
    pi.add_argument("file", nargs="?", help="model .npz (default: the model shipped with relight)")
    pi.add_argument("--json", action="store_true", help="print the metadata as JSON")
    pi.set_defaults(func=_cmd_model_info)
    pb = msub.add_parser("build", help="build the model: ICT-FaceKit shape with the appearance of Extended Yale B "
                         "crops by photometric stereo")
    pb.add_argument("--data", type=Path, default=default_yale_dir(),
                    help="CroppedYale folder (default: $RELIGHT_YALE or ../shared/data/CroppedYale)")
    pb.add_argument("--ict", type=Path, default=None,
                    help="ICT-FaceKit folder (default: $RELIGHT_ICT or ../shared/data/ict-facekit)")
    pb.add_argument("--subjects", nargs="+", metavar="NAME", help="only these subjects (e.g. yaleB11)")
    pb.add_argument("-o", "--output", default="face_model.npz",
                    help="model file to write (default: ./face_model.npz)")
    pb.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    pb.add_argument("--resolution", type=int, default=176,
                    help="texels per side of the face UV frame (default 176: 29,484 face texels)")
    pb.add_argument("--region-size", type=int, default=12, help="stored MRF region grid size in texels")
    pb.add_argument("--no-loso", action="store_true", help="skip the leave-one-subject-out figures")
    pb.add_argument("--json", metavar="FILE", help="also write the metadata and figures as JSON")
    pb.set_defaults(func=_cmd_model_build)

    pd = sub.add_parser("demo", help="headless run on the bundled sample portrait: landmarks, delit and "
                        "relit photos, the model's mean maps")
    pd.add_argument("-o", "--output", default="out/demo", help="output folder (default out/demo)")
    pd.add_argument("--overwrite", action="store_true", help="replace files of an earlier run")
    pd.set_defaults(func=_cmd_demo)
    _add_commands(sub)
    return p


#: Exit code when the reader of stdout went away (``relight presets --json | head``): 128 + SIGPIPE, as a
#: command killed by the signal, and no message.
EXIT_BROKEN_PIPE = 141


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush does not report the closed pipe again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):   # stdout without a file descriptor (captured in tests)
        pass


def main(argv=None) -> int:
    """Run ``relight ARGV`` (default: ``sys.argv[1:]``) and return its exit code (module docstring).

    Callable in-process: argparse's own exits (``--help``, ``--version``, usage errors) are returned as
    codes, not raised. Errors print one ``relight: error:`` line on stderr; with ``--debug`` the
    exception propagates instead (the ``relight`` console script then prints its traceback, exit 1).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            if args.command == "model":
                parser.parse_args(["model", "--help"])      # prints the model actions and exits 0
            parser.print_help(sys.stderr)
            return EXIT_USAGE
    except SystemExit as exc:
        return EXIT_OK if exc.code is None else int(exc.code)
    from solver.errors import ImageError, ModelError, RelightError

    try:
        code = args.func(args)
        sys.stdout.flush()              # a closed pipe shows here (relight presets --json | head)
        return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except CLIError as exc:
        if args.debug:
            raise
        print(f"relight: error: {exc}", file=sys.stderr)
        return exc.code
    except (ImageError, ModelError, RelightError, OSError) as exc:
        if args.debug:
            raise
        print(f"relight: error: {one_line(exc)}", file=sys.stderr)
        return exit_code(exc)
    except MemoryError as exc:          # numpy's _ArrayMemoryError anywhere: one line, exit 1 (exit_code)
        if args.debug:
            raise
        print(f"relight: error: not enough memory ({one_line(exc)})", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        print("relight: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # ``python -m relight_app.cli``: run the main of the module imported by its name, so the functions a
    # ``--dask`` batch sends (the folder task, the exit-code classifier, the cached model loader) pickle by
    # reference to ``relight_app.cli``, which a scheduler and its workers can import; as ``__main__``'s
    # they cannot be found there (``Can't get attribute '_cached_model' on <module '__main__'>``)
    from relight_app.cli import main as _main

    sys.exit(_main())
