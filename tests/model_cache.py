"""The test model, built once into a content-hashed on-disk cache (issue 20).

:func:`cached_build` returns ``build_model(yale_dir, ict_dir, **params)``'s model, from
``$RELIGHT_TEST_CACHE`` (default ``$XDG_CACHE_HOME/relight-tests``, i.e. ``~/.cache/relight-tests``) when a
build with the same key is there, else built and stored (a pickle: exact, unlike the float16 ``.npz``).

The key is a SHA-256 of everything the build reads or runs: the bytes of every ``.py`` file of the
``solver`` package (the builder imports only from it, and the glob makes a new module count too) and of
``resources/``; the bytes of the input files (the subjects' Yale folders and the ICT folder); the
parameters; and the versions of Python and of the libraries the builder computes with. A changed builder,
input or parameter is a miss, never a stale model. Concurrent sessions (pytest-xdist workers) build it
once: the first takes a lock on the cache folder, the others wait and load its result.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pickle
import platform
import tempfile
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Libraries whose numerics the build goes through (their versions are part of the key).
LIBRARIES = ("numpy", "scipy", "opencv-contrib-python-headless", "dlib-bin", "scikit-image", "pillow", "tifffile",
             "trimesh")
CACHE_ENV = "RELIGHT_TEST_CACHE"
#: How many builds the cache keeps (the newest; one is ~60 MB).
KEEP = 3


def cache_dir() -> Path:
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "relight-tests"


def _files(folder: Path, pattern: str = "*"):
    return sorted(p for p in folder.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts)


def build_key(yale_dir: Path, ict_dir: Path, params: dict) -> str:
    h = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        h.update(f"{label}\0{len(data)}\0".encode())
        h.update(data)

    yale = [p for s in params.get("subjects") or ["*"] for p in _files(Path(yale_dir), f"{s}/*")]
    ict = _files(Path(ict_dir))
    if not yale or not ict:
        raise FileNotFoundError(f"no model build inputs under {yale_dir} and {ict_dir}")
    for base, files in ((ROOT, _files(ROOT / "solver", "*.py") + _files(ROOT / "resources")),
                        (Path(yale_dir), yale), (Path(ict_dir), ict)):
        for p in files:
            add(str(p.relative_to(base)), p.read_bytes())
    add("params", json.dumps(params, sort_keys=True, default=str).encode())
    versions = {"python": platform.python_version()}
    for lib in LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            versions[lib] = None
    add("versions", json.dumps(versions, sort_keys=True).encode())
    return h.hexdigest()[:20]


def cached_build(yale_dir, ict_dir, **params):
    """``build_model(yale_dir, ict_dir, **params)``, from the cache when built before with the same key (the
    newest :data:`KEEP` builds are kept). A cache folder that cannot be written: built, not cached."""
    from solver.model.build import build_model

    folder = cache_dir()
    path = folder / f"model-{build_key(Path(yale_dir), Path(ict_dir), params)}.pickle"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = open(folder / ".lock", "a")
    except OSError:
        return build_model(yale_dir, ict_dir, **params)
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)                   # one builder at a time; the others then load
        if path.is_file():
            with open(path, "rb") as f:
                return pickle.load(f)
        model = build_model(yale_dir, ict_dir, **params)
        fd, tmp = tempfile.mkstemp(prefix=".model-", dir=folder)
        with os.fdopen(fd, "wb") as f:
            pickle.dump(model, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
        for old in sorted(folder.glob("model-*.pickle"), key=lambda p: p.stat().st_mtime)[:-KEEP]:
            old.unlink(missing_ok=True)
        return model
