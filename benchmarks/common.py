"""Shared pieces of the Extended Yale B benchmarks (recognition.py, transfer.py): folds, fold models,
robust decomposition of the crops, the fixed face ellipse, JSON output.

Folds: the 28 CroppedYale subjects, sorted by name, dealt round-robin into ``k`` folds (fold ``i`` =
``subjects[i::k]``; with k = 3: 10 / 9 / 9 test subjects, like the paper's 10-subject Yale B gallery).
The model of a fold is built only from the OTHER subjects (``build_model(..., subjects=others,
loso=False)``) and cached as ``benchmarks/cache/fold{i}_<hash>.npz``; the hash covers the subject list,
the relight version and the contents of ``solver/model/*.py`` and of the other solver modules a build
runs (:data:`BUILD_DEPENDS`: sh, landmarks, fit, raster, lighting, io and its parts, errors), so a changed
builder gives a fresh model (about 90-100 s a fold).

Decomposing a crop: ``decompose(path, model=m, method=...)`` (the method always explicit, default
``shbmm``); on :class:`NoFaceError` (no detection, which happens
under extreme side light) it is retried with ``landmarks=`` the landmarks found on the subject's
``A+000E+00`` crop (the crops of one subject share the pose). The retries are counted. The crops of
one subject are only aligned to within a few pixels (the subject moves up to ~5 px between captures);
``subject_shifts`` gives the model builder's photometric-stereo registration of a subject's photos and
``register_to`` moves one photo into another's pixel frame (transfer.py reports both ways).

Face ellipse: the crops are 192 x 168 and aligned (over the 28 frontal crops A+000E+00, decomposed by
their fold models: outer eye corners ~ (15, 50) and (150, 49), mouth centre ~ (81, 151), the chin
(landmark 8) at y ~ 196 and the jaw ends at x ~ -6 and ~ 173, i.e. just outside the crop: the crop is the
inner face), so every comparison uses one fixed ellipse, centre (x, y) = (84, 100), semi-axes (60, 80):
15,053 pixels. The model covers the whole face: the ellipse lies inside every frontal decomposition's
coverage (and its mask at >= 0.999) for 100 % of its pixels, and the coverage fills 97-100 % (median
99.4 %) of the crop, so about 53 % of the covered pixels lie outside the ellipse. About 77 % (73-79 %)
of the ellipse is the model's skin; the rest is eyes, brows and lips, which have no statistical albedo
and are relit by their shading ratio.
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads: the fits are small matrix products, and on the 2-core machine,
# shared with other jobs, OpenBLAS's threads oversubscribe the cores (measured ~5x slower per
# decompose). Results are unchanged. (recognition.py and transfer.py import this module first.)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import hashlib
import json
import pickle
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solver._version import __version__  # noqa: E402
from solver.decompose import NoFaceError, decompose  # noqa: E402
from solver.model import yale  # noqa: E402
from solver.model.build import build_model  # noqa: E402
from solver.model.scan import FRONTAL_TAG  # noqa: E402
from solver.model.face_model import load_model, save_model  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "CroppedYale"
CACHE = ROOT / "benchmarks" / "cache"
RESULTS = ROOT / "benchmarks" / "results"
CROP_SHAPE = (192, 168)
ELLIPSE_CENTRE = (84.0, 100.0)      # (x, y) pixels
ELLIPSE_AXES = (60.0, 80.0)         # (semi-axis x, semi-axis y) pixels
SUBSETS = (1, 2, 3, 4, 5)
#: Paper, Fig. 9 (Yale B, 10 subjects, one frontal gallery image each): "Correlation" error rate (%).
PAPER_FIG9_CORRELATION = {"1,2": 0.0, "3": 23.3, "4": 73.6}


def ellipse_mask(shape=CROP_SHAPE, centre=ELLIPSE_CENTRE, axes=ELLIPSE_AXES) -> np.ndarray:
    H, W = shape
    yy, xx = np.mgrid[:H, :W]
    return ((xx - centre[0]) / axes[0]) ** 2 + ((yy - centre[1]) / axes[1]) ** 2 <= 1.0


def ellipse_info() -> dict:
    return {"centre_xy": list(ELLIPSE_CENTRE), "semi_axes_xy": list(ELLIPSE_AXES),
            "pixels": int(ellipse_mask().sum()), "crop_hw": list(CROP_SHAPE)}


# ----------------------------------------------------------------------------------------------------------
# folds and fold models

def subject_names(data=DATA) -> list[str]:
    return [f.name for f in yale.list_subjects(data)]


def make_folds(subjects, k: int = 3) -> list[tuple[list[str], list[str]]]:
    """[(test, train)] per fold: sorted subjects dealt round-robin, fold i = subjects[i::k]."""
    names = sorted(subjects)
    if not 2 <= k <= len(names):
        raise SystemExit(f"--folds must be between 2 and {len(names)}, got {k}")
    out = []
    for i in range(k):
        test = names[i::k]
        out.append((test, [s for s in names if s not in test]))
    return out


#: The solver modules outside solver/model/ that the model builder runs (fit: the 3D fit of the scans and
#: its Pose; raster: the texel frame and the scans' depth; lighting: the photometric-stereo thresholds;
#: io and its codecs and writer: reading the crops, writing the model; sh; landmarks: the scans' detection;
#: errors).
BUILD_DEPENDS = ("sh.py", "landmarks.py", "fit.py", "raster.py", "lighting.py", "io.py", "io_codecs.py",
                 "io_write.py", "errors.py")


#: ``RELIGHT_BENCH_CODE_FROM=COMMIT``: hash the builder's and the solver's code as they were at COMMIT, so
#: the fold models and stored decompositions computed then are reused while the relighting of the current
#: code is measured. Only valid when ``git diff COMMIT -- solver`` touches relighting alone (what
#: :func:`solver.relight` does with a decomposition, not the decomposition); every JSON's provenance
#: records it (``decompositions_from``).
CODE_FROM_ENV = "RELIGHT_BENCH_CODE_FROM"


def _source(path: Path) -> bytes:
    """``path``'s bytes now, or at the commit of :data:`CODE_FROM_ENV` (b"" where it did not exist)."""
    commit = os.environ.get(CODE_FROM_ENV)
    if not commit:
        return path.read_bytes()
    import subprocess

    rel = path.relative_to(ROOT).as_posix()
    r = subprocess.run(["git", "show", f"{commit}:{rel}"], cwd=ROOT, capture_output=True, timeout=30)
    return r.stdout if r.returncode == 0 else b""


def _solver_files(pattern: str) -> list[Path]:
    commit = os.environ.get(CODE_FROM_ENV)
    if not commit:
        return sorted((ROOT / "solver").rglob(pattern))
    import fnmatch
    import subprocess

    names = subprocess.run(["git", "ls-tree", "-r", "--name-only", commit, "solver"], cwd=ROOT,
                           capture_output=True, text=True, timeout=30).stdout.split()
    return sorted(ROOT / n for n in names if fnmatch.fnmatch(Path(n).name, pattern))


def code_hash() -> str:
    h = hashlib.sha256(__version__.encode())
    files = [f for f in _solver_files("*.py") if f.parent == ROOT / "solver" / "model"]
    files += [ROOT / "solver" / f for f in BUILD_DEPENDS]
    for f in files:
        h.update(f.name.encode())
        h.update(_source(f))
    return h.hexdigest()


def fold_model(index: int, train, data=DATA, say=print):
    """The model built from ``train`` subjects only, from the cache when there."""
    h = hashlib.sha256(json.dumps(sorted(train)).encode())
    h.update(code_hash().encode())
    path = CACHE / f"fold{index}_{h.hexdigest()[:16]}.npz"
    if path.is_file():
        say(f"fold {index}: model from cache {path.relative_to(ROOT)}")
        return load_model(path), 0.0, True
    say(f"fold {index}: building the model from {len(train)} subjects (not cached yet) ...")
    t = time.perf_counter()
    model = build_model(data, subjects=list(train), loso=False)
    seconds = time.perf_counter() - t
    CACHE.mkdir(parents=True, exist_ok=True)
    gi = CACHE / ".gitignore"
    if not gi.exists():
        gi.write_text("*\n")
    save_model(model, path, overwrite=True)
    say(f"fold {index}: built in {seconds:.1f} s -> {path.relative_to(ROOT)}")
    return model, seconds, False


# ----------------------------------------------------------------------------------------------------------
# photos and robust decomposition

def photos_of(subject: str, data=DATA) -> list:
    """The subject's single-light photos (``.bad`` and ambient skipped), frontal first, then by angle."""
    photos = yale.subject_photos(Path(data) / subject)
    return sorted(photos, key=lambda p: (p.tag != FRONTAL_TAG, p.angle, p.tag))


def frontal_of(photos):
    for p in photos:
        if p.tag == FRONTAL_TAG:
            return p
    raise SystemExit(f"no {FRONTAL_TAG} photo for {photos[0].subject if photos else '?'}")


def spread(photos, n: int) -> list:
    """``n`` photos spread evenly over a list sorted by light angle (all subsets represented)."""
    if n >= len(photos):
        return list(photos)
    idx = np.unique(np.round(np.linspace(0, len(photos) - 1, n)).astype(int))
    return [photos[i] for i in idx]


@dataclass
class RobustDecomposer:
    """``decompose`` with the frontal-landmark fallback for one model and ``method``; counts the fallbacks.

    ``method`` is passed explicitly (default ``"shbmm"``), so a benchmark row does not change when the
    library's default method does. ``fallbacks`` maps subset -> number of photos that needed the
    fallback, ``failures`` lists the photos that failed even then (with the error).
    ``frontal_landmarks`` is filled lazily per subject. :meth:`again` decomposes the same photo with
    another method from the landmarks already found (same landmarks, so the same pose and fallback).

    ``store`` (a folder, from :func:`decomposition_store`) keeps every decomposition on disk (pickled,
    ~2 MB each), so the benchmarks that decompose the same photos with the same fold model and solver
    code (recognition, invariance, transfer) compute each one once; ``seconds`` then counts the
    computed ones only (``reused`` counts the others).
    """

    model: object
    data: Path = DATA
    method: str = "shbmm"
    fallbacks: dict = field(default_factory=lambda: {s: 0 for s in SUBSETS})
    fallback_tags: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    frontal_landmarks: dict = field(default_factory=dict)
    seconds: float = 0.0
    count: int = 0
    method_seconds: dict = field(default_factory=dict)
    method_count: dict = field(default_factory=dict)
    store: Path | None = None
    reused: int = 0

    def _load(self, photo, method):
        if self.store is None:
            return None
        f = self.store / f"{photo.subject}_{photo.tag}_{method}.pkl"
        if not f.is_file():
            return None
        with open(f, "rb") as fh:
            self.reused += 1
            return pickle.load(fh)

    def _save(self, photo, method, value):
        if self.store is None:
            return
        self.store.mkdir(parents=True, exist_ok=True)
        f = self.store / f"{photo.subject}_{photo.tag}_{method}.pkl"
        tmp = f.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, f)

    def _frontal(self, subject: str) -> np.ndarray:
        if subject not in self.frontal_landmarks:
            ph = frontal_of(yale.subject_photos(Path(self.data) / subject))
            self.frontal_landmarks[subject] = decompose(ph.path, model=self.model,
                                                        method="shbmm").landmarks
        return self.frontal_landmarks[subject]

    def __call__(self, photo):
        """(Decomposition, used_fallback) of a YalePhoto; raises when even the fallback fails."""
        kept = self._load(photo, self.method)
        if kept is not None:
            d, fb = kept
            if fb:
                self.fallbacks[photo.subset] += 1
                self.fallback_tags.append(f"{photo.subject}_{photo.tag}")
            elif photo.tag == FRONTAL_TAG:
                self.frontal_landmarks.setdefault(photo.subject, d.landmarks)
            return d, fb
        d, fb = self._compute(photo)
        self._save(photo, self.method, (d, fb))
        return d, fb

    def _compute(self, photo):
        t = time.perf_counter()
        try:
            try:
                d = decompose(photo.path, model=self.model, method=self.method)
                if photo.tag == FRONTAL_TAG:
                    self.frontal_landmarks.setdefault(photo.subject, d.landmarks)
                return d, False
            except NoFaceError:
                pass
            d = decompose(photo.path, model=self.model, landmarks=self._frontal(photo.subject),
                          method=self.method)
            self.fallbacks[photo.subset] += 1
            self.fallback_tags.append(f"{photo.subject}_{photo.tag}")
            return d, True
        finally:
            self.seconds += time.perf_counter() - t
            self.count += 1

    def again(self, d, photo, method: str):
        """``photo`` decomposed with ``method`` from the landmarks of its decomposition ``d``."""
        kept = self._load(photo, method)
        if kept is not None:
            return kept
        t = time.perf_counter()
        try:
            out = decompose(photo.path, model=self.model, landmarks=d.landmarks, method=method)
            self._save(photo, method, out)
            return out
        finally:
            self.method_seconds[method] = self.method_seconds.get(method, 0.0) + time.perf_counter() - t
            self.method_count[method] = self.method_count.get(method, 0) + 1


def add_method_arguments(ap, json_name: str) -> None:
    """The options every method-comparing benchmark takes: --data, --json, --methods, --folds."""
    from solver.decompose import METHODS as available

    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--json", type=Path, default=RESULTS / json_name)
    ap.add_argument("--methods", default=",".join(m for m in ("shbmm", "mrf") if m in available),
                    help="comma-separated methods (default: shbmm and mrf, those available)")
    ap.add_argument("--folds", type=int, default=3, help="number of leave-subjects-out folds (default 3)")


def parse_methods(text: str) -> list[str]:
    """The --methods list, checked against ``solver.decompose.METHODS``."""
    from solver.decompose import METHODS as available

    methods = [m.strip() for m in text.split(",") if m.strip()]
    missing = [m for m in methods if m not in available]
    if missing or not methods:
        raise SystemExit(f"method(s) not available in solver.decompose: {', '.join(missing) or '(none)'} "
                         f"(available: {', '.join(available)})")
    return methods


#: Solver modules a decomposition does not depend on (relighting only; it is recomputed from a stored
#: decomposition), so editing them keeps the stored decompositions.
RELIGHT_ONLY = ("presets.py", "synthetic.py")


def solver_hash() -> str:
    """sha256 of the version and every ``solver/**/*.py`` but :data:`RELIGHT_ONLY`: what a
    decomposition depends on."""
    h = hashlib.sha256(__version__.encode())
    for f in _solver_files("*.py"):
        if f.name in RELIGHT_ONLY and f.parent == ROOT / "solver":
            continue
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(_source(f))
    return h.hexdigest()


def decomposition_store(train) -> Path:
    """The folder of stored decompositions for the fold model of ``train`` and the current solver code."""
    h = hashlib.sha256(json.dumps(sorted(train)).encode())
    h.update(code_hash().encode())
    return CACHE / "decompositions" / f"{h.hexdigest()[:16]}_{solver_hash()[:16]}"


def subject_shifts(subject: str, data=DATA, say=print) -> dict:
    """tag -> (dx, dy): the translation of each photo of ``subject`` to the stack's common frame.

    The crops of one Yale B subject are not exactly aligned (the subject moves up to ~5 px between
    captures); these are the shifts the model builder's photometric-stereo registration finds
    (``aligned_photometric_stereo``: Lucas-Kanade of each photo against its rendering under the same
    light, so the lighting does not bias it). ``photo(x + d)`` is in the common frame, so photo j is
    brought into photo i's frame by ``_shifted(photo_j, d_j - d_i)``. Cached in benchmarks/cache.
    """
    from solver.model.photometric_stereo import aligned_photometric_stereo

    path = CACHE / f"shifts_{code_hash()[:16]}.json"
    table = json.loads(path.read_text()) if path.is_file() else {}
    if subject not in table:
        t = time.perf_counter()
        images, lights, photos = yale.load_subject(Path(data) / subject)
        shifts = aligned_photometric_stereo(images, lights)[5]
        table = json.loads(path.read_text()) if path.is_file() else {}
        table[subject] = {p.tag: [round(float(v), 4) for v in d] for p, d in zip(photos, shifts)}
        CACHE.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(table, indent=1, sort_keys=True))
        os.replace(tmp, path)
        say(f"  {subject}: registration shifts {time.perf_counter() - t:.1f} s")
    return {k: np.array(v) for k, v in table[subject].items()}


def register_to(image, shifts: dict, tag_from: str, tag_to: str) -> np.ndarray:
    """Photo ``tag_from`` of a subject moved into the pixel frame of its photo ``tag_to``."""
    from solver.model.photometric_stereo import _shifted

    if tag_from not in shifts or tag_to not in shifts:
        return np.asarray(image)
    return _shifted(np.asarray(image, dtype=np.float64), shifts[tag_from] - shifts[tag_to])


# ----------------------------------------------------------------------------------------------------------
# small numeric helpers

def ncc_rows(X: np.ndarray) -> np.ndarray:
    """Rows made zero-mean and unit-norm (so a dot product is the normalized cross-correlation)."""
    X = np.asarray(X, dtype=np.float64)
    X = X - X.mean(axis=-1, keepdims=True)
    return X / np.maximum(np.linalg.norm(X, axis=-1, keepdims=True), 1e-12)


def masked_ncc(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    x = a[mask].astype(np.float64)
    y = b[mask].astype(np.float64)
    x -= x.mean()
    y -= y.mean()
    return float(x @ y / max(np.linalg.norm(x) * np.linalg.norm(y), 1e-12))


def subset_key(s) -> str:
    return ",".join(str(v) for v in s) if isinstance(s, tuple) else str(s)


# ----------------------------------------------------------------------------------------------------------
# output

def machine() -> dict:
    return {"cores": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(), "platform": platform.platform(),
            "relight_version": __version__}


def provenance() -> dict:
    """The code a run measured: the git commit, whether ``solver/`` differed from it, and the sha256
    (first 12 hex digits) of the solver files behind the methods (read at the start of the run)."""
    import subprocess

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  timeout=30).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    files = {}
    for name in ("decompose.py", "mrf.py", "shbmm.py", "synthetic.py"):
        f = ROOT / "solver" / name
        if f.is_file():
            files[f"solver/{name}"] = hashlib.sha256(f.read_bytes()).hexdigest()[:12]
    out = {"commit": git("rev-parse", "--short", "HEAD"),
           "solver_uncommitted": git("status", "--porcelain", "--", "solver").splitlines(),
           "solver_sha256": files}
    if os.environ.get(CODE_FROM_ENV):
        out["decompositions_from"] = os.environ[CODE_FROM_ENV]
    return out


def command() -> str:
    return " ".join(["python", *[a if " " not in a else repr(a) for a in sys.argv]])


def write_json(path: Path, result: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(dumps(result) + "\n")
    os.replace(tmp, path)
    print(f"wrote {path}")


def dumps(value, level: int = 0) -> str:
    """JSON with dicts and lists of containers indented, and each list of scalars on one line."""
    value = _plain(value)
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(str(k))}: {dumps(v, level + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + dumps(v, level + 1) for v in value) + "\n" + pad + "]"
    return json.dumps(value)


def _plain(v):
    if isinstance(v, (np.generic, np.ndarray, Path)):
        return _jsonable(v)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON serializable: {type(v).__name__}")
