"""The desktop app's project file, ``NAME.relight.json``: what is needed to reopen a session as it was.

Contents (JSON object)::

    {"format": "relight-project", "version": 1,
     "image": "/abs/path/photo.jpg",        # null: the bundled sample portrait
     "landmarks": [[x, y], ... 68],         # the edited landmarks the solve used (pixel (x, y), 0-based)
     "face": 0,                             # the picked detected face, -1 for landmarks placed by hand
     "lighting": {...},                     # the lighting (LightingState.to_dict, relight_app.state.lighting)
     "view": "relit",
     "split": 0.5,                          # the split view's divider, fraction of the width
     "relight_mode": "eq22",                # View > Relight mode: eq22, ratio or hybrid; null or absent:
                                            # the decomposition's default
     "scope": "person",                     # View > Relight the whole person: person or face (absent: person)
     "matte_strokes": [...]}                # brush strokes on the person's matte (solver.person.as_strokes),
                                            # in the photo's own pixels (absent: none)

The image path is stored absolute and relative to the project's folder; on reading, the relative one is
tried first (a project moved with its photo still opens). Written atomically
(:func:`solver.io.atomic_write_bytes`); a file that is not a valid project (its ``lighting`` checked by
:func:`relight_app.state.lighting.read_record` too, ``relight_mode`` against
:data:`solver.relight.REGISTRY`) raises :class:`solver.errors.RelightError` with a
one-line message.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from relight_app.state.views import VIEWS
from relight_app.state.lighting import read_record
from solver.relight import MODE_NAMES as RELIGHT_MODES
from solver.errors import LightingError, RelightError
from solver.io import atomic_write_bytes, same_file
from solver.person import SCOPES, as_strokes

__all__ = ["Project", "SUFFIX", "FORMAT", "VERSION", "save_project", "load_project", "project_path"]

SUFFIX = ".relight.json"
FORMAT = "relight-project"
VERSION = 1


@dataclass
class Project:
    image: Path | None                      # None: the bundled sample
    landmarks: np.ndarray | None            # (68, 2) or None
    face: int | None = None
    lighting: dict = field(default_factory=dict)
    view: str = "relit"
    split: float = 0.5
    relight_mode: str | None = None         # None: the decomposition's default
    scope: str = "person"                   # solver.person.SCOPES
    matte_strokes: tuple = ()               # solver.person.as_strokes, photo pixels


def project_path(path) -> Path:
    """``path`` with the ``.relight.json`` suffix (added when missing)."""
    p = Path(path)
    return p if p.name.lower().endswith(SUFFIX) else p.with_name(p.name + SUFFIX)


def save_project(path, project: Project, *, overwrite: bool = True) -> Path:
    """Write ``project`` to ``path`` (``.relight.json`` added when missing) atomically. Refuses to write
    over the project's image. Returns the path written."""
    path = project_path(path)
    if project.image is not None and same_file(path, project.image):
        raise RelightError(f"cannot write {path}: it is the input image; refusing to overwrite an input")
    image = None
    rel = None
    if project.image is not None:
        image = str(Path(project.image).resolve())
        try:
            rel = os.path.relpath(image, path.resolve().parent)
        except ValueError:      # another drive (Windows)
            rel = None
    obj = {
        "format": FORMAT, "version": VERSION,
        "image": image, "image_relative": rel,
        "landmarks": None if project.landmarks is None else np.asarray(project.landmarks, float).round(4).tolist(),
        "face": project.face,
        "lighting": project.lighting,
        "view": project.view,
        "split": float(project.split),
        "relight_mode": project.relight_mode,
        "scope": project.scope,
        "matte_strokes": [dict(st) for st in project.matte_strokes],
    }
    payload = (json.dumps(obj, indent=1) + "\n").encode("utf-8")
    atomic_write_bytes(path, payload, overwrite=overwrite, error=RelightError)
    return path


def load_project(path) -> Project:
    """Read a project file; :class:`RelightError` (one line) when it is missing or not a project."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8-sig"))     # a UTF-8 BOM (Windows editors) is fine
    except FileNotFoundError:
        raise RelightError(f"project file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RelightError(f"cannot read the project file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    except json.JSONDecodeError as exc:
        raise RelightError(f"{path} is not a relight project (invalid JSON: {exc.msg}, line {exc.lineno})") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise RelightError(f"{path} is not a relight project (no \"format\": \"{FORMAT}\")")
    if obj.get("version") != VERSION:
        raise RelightError(f"{path}: unsupported project version {obj.get('version')!r} (this is version {VERSION})")
    image = None
    if obj.get("image") is not None:
        candidates = []
        if isinstance(obj.get("image_relative"), str):
            candidates.append(path.parent / obj["image_relative"])
        if not isinstance(obj["image"], str):
            raise RelightError(f"{path}: \"image\" must be a path or null")
        candidates.append(Path(obj["image"]))
        image = next((c.resolve() for c in candidates if c.is_file()), candidates[-1])
    landmarks = obj.get("landmarks")
    if landmarks is not None:
        try:
            landmarks = np.asarray(landmarks, dtype=np.float64)
        except (TypeError, ValueError):
            landmarks = np.zeros(0)
        if landmarks.shape != (68, 2) or not np.all(np.isfinite(landmarks)):
            raise RelightError(f"{path}: \"landmarks\" must be 68 finite [x, y] pairs")
    face = obj.get("face")
    if face is not None and (isinstance(face, bool) or not isinstance(face, int) or face < -1):
        raise RelightError(f"{path}: \"face\" must be a face number (0 the largest), -1 for landmarks placed by "
                           f"hand, or null, not {face!r}")
    lighting = obj.get("lighting") or {}
    if not isinstance(lighting, dict):
        raise RelightError(f"{path}: \"lighting\" must be an object")
    if lighting:                  # checked now, not after the solve (where it would fail in a Qt slot)
        try:
            read_record(lighting)
        except LightingError as exc:
            raise RelightError(f"{path}: \"lighting\": {exc}") from None
    view = obj.get("view", "relit")
    if view not in VIEWS:
        raise RelightError(f"{path}: unknown view {view!r} (one of {', '.join(VIEWS)})")
    split = obj.get("split", 0.5)
    if isinstance(split, bool) or not isinstance(split, (int, float)) or not 0.0 <= split <= 1.0:
        raise RelightError(f"{path}: \"split\" must be a number from 0 to 1")
    mode = obj.get("relight_mode")
    if mode is not None and (not isinstance(mode, str) or mode not in RELIGHT_MODES):
        raise RelightError(f"{path}: unknown relight mode {mode!r} (one of {', '.join(RELIGHT_MODES)}, or null)")
    scope = obj.get("scope", "person")
    if scope not in SCOPES:
        raise RelightError(f"{path}: unknown scope {scope!r} (one of {', '.join(SCOPES)})")
    try:
        strokes = tuple(as_strokes(obj.get("matte_strokes")))
    except ValueError as exc:
        raise RelightError(f"{path}: \"matte_strokes\": {exc}") from None
    return Project(image=image, landmarks=landmarks, face=face, lighting=lighting, view=view, split=float(split),
                   relight_mode=mode, scope=scope, matte_strokes=strokes)
