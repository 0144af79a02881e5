"""The statistical face model: shape, normal, albedo and SH-basis PCA in one canonical frame.

A model is built by :func:`solver.model.build.build_model` from Extended Yale B photometric stereo and
stored as a versioned ``.npz`` (:func:`save_model`, :func:`load_model`). Everything lives on the
pixels of a canonical image (``canonical_size = (H, W)``) selected by ``mask``; vectors list those
pixels in row-major order. The model's 3D frame is camera-like: ``X = col - (W - 1)/2`` (right),
``Y = (H - 1)/2 - row`` (up), ``Z`` toward the viewer, all in canonical pixels.

PCA blocks (each ``mean``, ``components (K, D)``, ``std (K,)``, ``explained (K,)``):

* ``shape`` (Eq. 1-3, alpha): per pixel ``(X, Y, Z)`` followed by the 68 landmarks ``(X, Y, Z)``;
  ``D = 3 N + 204``.
* ``normals`` (Eq. 19, lambda): per pixel unit normal ``(n_x, n_y, n_z)``; ``D = 3 N``.
* ``albedo`` (Eq. 1, 17, beta): per pixel albedo; ``D = N``.
* ``shb`` (Eq. 7-9, gamma): per pixel the nine basis values ``b = rho H(n)``; ``D = 9 N``.

Region statistics for the MRF (Eq. 17-18): ``region_labels`` (N,) assigns each pixel to a cell of a
regular grid of ``region_size`` canonical pixels; ``region_components`` (K, N) holds every region's own
albedo eigenvectors on its pixels; ``region_pairs`` (P, 2) lists 4-neighbouring regions and
``region_sigma`` (P, K) the standard deviation of their coefficient differences over the exemplars.
``exemplar_albedo`` (M, N) keeps the data to compute the same for any other grid
(:func:`solver.model.regions.region_statistics`).
"""

from __future__ import annotations

import functools
import io
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..io import atomic_write_bytes
from .pca import PCA

FORMAT = "relight-face-model"
FORMAT_VERSION = 1
DEFAULT_MODEL_NAME = "face_model.npz"
PCA_BLOCKS = ("shape", "normals", "albedo", "shb")


class ModelFrame:
    """What every face model (v1 :class:`FaceModel`, v2 :class:`solver.model.build_v2.FaceModelV2`) says of
    its frame: ``mask`` (the canonical pixels or UV texels, row-major), ``meta``, and a ``_derived`` dict
    field for :meth:`derived` (declared by each dataclass)."""

    def derived(self, key, compute):
        """The value ``compute()`` derived from this model, computed once per ``key`` and kept with the
        model (the MRF's region models for a grid size, :mod:`solver.mrf`; a v2 model's meshes)."""
        if key not in self._derived:
            self._derived[key] = compute()
        return self._derived[key]

    @property
    def canonical_size(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.mask.shape)

    @property
    def n_pixels(self) -> int:
        """The frame's samples: canonical pixels (v1) or face texels (v2)."""
        return int(self.mask.sum())

    @property
    def subjects(self) -> list[str]:
        return list(self.meta.get("subjects", []))


@dataclass
class FaceModel(ModelFrame):
    mask: np.ndarray                    # (H, W) bool
    template: np.ndarray                # (68, 2) canonical pixel coords of the mean landmarks
    control_points: np.ndarray          # (P, 2) landmarks + forehead points used for the warp
    triangles: np.ndarray               # (T, 3) triangulation of control_points
    shape: PCA
    normals: PCA
    albedo: PCA
    shb: PCA
    exemplar_albedo: np.ndarray         # (M, N)
    region_size: int
    region_labels: np.ndarray           # (N,)
    region_components: np.ndarray       # (K, N)
    region_pairs: np.ndarray            # (P, 2)
    region_sigma: np.ndarray            # (P, K)
    meta: dict = field(default_factory=dict)
    #: Arrays derived from the model once and kept with it (see :meth:`derived`); not saved.
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @functools.cached_property
    def grid_triangles(self) -> np.ndarray:
        """(T, 3) triangles of the model's pixel grid: the mesh that is posed and rasterized into a photo
        (:func:`solver.raster.grid_triangles` of ``mask``; computed once)."""
        from ..raster import grid_triangles

        return grid_triangles(self.mask)

    def pixel_coords(self) -> np.ndarray:
        """(N, 2) canonical ``(x, y)`` pixel coordinates of the model's pixels, row-major."""
        r, c = np.nonzero(self.mask)
        return np.stack([c, r], axis=1).astype(np.float64)

    def to_image(self, values, fill=0.0) -> np.ndarray:
        """Scatter per-pixel values (N, ...) into a canonical image (H, W, ...)."""
        v = np.asarray(values)
        out = np.full(self.mask.shape + v.shape[1:], fill, dtype=v.dtype if v.dtype.kind == "f" else float)
        out[self.mask] = v
        return out

    def mean_shape(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean dense vertices (N, 3) and mean 3D landmarks (68, 3) in the model frame."""
        N = self.n_pixels
        s = self.shape.mean
        return s[:3 * N].reshape(N, 3), s[3 * N:].reshape(68, 3)

    def summary(self) -> str:
        m = self.meta
        H, W = self.canonical_size
        lines = [
            f"relight face model v{m.get('format_version')} ({m.get('source', '?')})",
            f"  built from {len(self.subjects)} subjects: {', '.join(self.subjects)}",
            f"  canonical frame {W}x{H} px, {self.n_pixels} face pixels, "
            f"{self.control_points.shape[0]} warp control points, {self.triangles.shape[0]} triangles",
            f"  region grid {self.region_size}x{self.region_size} px: {int(self.region_labels.max()) + 1} "
            f"regions, {self.region_pairs.shape[0]} neighbour pairs",
        ]
        for name in PCA_BLOCKS:
            p: PCA = getattr(self, name)
            ev = p.explained
            cum = np.cumsum(ev)
            k90 = int(np.searchsorted(cum, 0.9) + 1) if cum.size else 0
            lines.append(f"  {name:8s} PCA: D={p.mean.size}, {p.components.shape[0]} components, "
                         f"first 5 explain {', '.join(f'{100 * e:.1f}%' for e in ev[:5])}; "
                         f"{k90} reach 90%")
        fig = m.get("figures", {})
        if fig:
            lines.append("  figures measured at build time:")
            for k, v in fig.items():
                if not k.startswith("explained_variance_"):    # shown per PCA block above
                    lines.append(f"    {k}: {v}")
        if "build_seconds" in m:
            lines.append(f"  build time {m['build_seconds']:.1f} s with relight {m.get('relight_version')}")
        return "\n".join(lines)


def shipped_model_path() -> Path:
    """Path of the model shipped in the package's ``resources/``."""
    return Path(str(resources.files("solver.resources").joinpath(DEFAULT_MODEL_NAME)))


def model_output_path(path, overwrite: bool) -> Path:
    """``path`` as a model file to write: ``.npz``, not an existing file without ``overwrite``, in an
    existing folder; else a one-line :class:`ModelError` (shared by both model formats)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ModelError(f"model file must end in .npz: {path}")
    if path.exists() and not overwrite:
        raise ModelError(f"{path} exists; pass overwrite (CLI: --overwrite) to replace it")
    if not path.parent.exists():
        raise ModelError(f"output folder does not exist: {path.parent}")
    return path


def save_model(model: FaceModel, path, *, overwrite: bool = False) -> Path:
    """Write ``model`` to ``path`` (``.npz``) atomically: a temporary file in the folder, then rename."""
    path = model_output_path(path, overwrite)
    arrays = {
        "mask": model.mask, "template": model.template, "control_points": model.control_points,
        "triangles": model.triangles, "exemplar_albedo": model.exemplar_albedo.astype(np.float32),
        "region_labels": model.region_labels.astype(np.int32),
        "region_components": model.region_components.astype(np.float32),
        "region_pairs": model.region_pairs.astype(np.int32),
        "region_sigma": model.region_sigma.astype(np.float32),
    }
    for name in PCA_BLOCKS:
        p: PCA = getattr(model, name)
        arrays[f"{name}_mean"] = p.mean.astype(np.float32)
        arrays[f"{name}_components"] = p.components.astype(np.float32)
        arrays[f"{name}_std"] = p.std.astype(np.float32)
        arrays[f"{name}_explained"] = p.explained.astype(np.float32)
    meta = dict(model.meta, format=FORMAT, format_version=FORMAT_VERSION, region_size=model.region_size)
    return write_model_npz(path, arrays, meta, overwrite=overwrite)


def write_model_npz(path: Path, arrays: dict, meta: dict, *, overwrite: bool = False) -> Path:
    """``arrays`` and ``meta`` (as the ``meta_json`` array) in one compressed ``.npz``, written atomically
    (both model formats)."""
    arrays = dict(arrays, meta_json=np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue(), overwrite=overwrite, error=ModelError)
    return path


def read_model_npz(path):
    """``(arrays, meta)`` of a model file (both formats): every array of the ``.npz`` and its decoded
    ``meta_json``; a one-line :class:`ModelError` when it is missing, unreadable or has no metadata."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"face model not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # zip/npz decoding errors of many kinds
        raise ModelError(f"not a readable face model file: {path} ({exc.__class__.__name__})") from None
    try:
        meta = json.loads(bytes(data["meta_json"]).decode("utf-8"))
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError):
        raise ModelError(f"not a relight face model (no metadata): {path}") from None
    return data, meta


def load_model(path=None):
    """Load a model file; ``path=None`` loads the model shipped with relight. Version 1 files give a
    :class:`FaceModel`, version 2 files (the whole-face ICT-topology model) a
    :class:`solver.model.build_v2.FaceModelV2` (both are what :func:`solver.decompose` takes)."""
    path = shipped_model_path() if path is None else Path(path)
    data, meta = read_model_npz(path)
    if meta.get("format") != FORMAT:
        raise ModelError(f"not a relight face model: {path}")
    version = int(meta.get("format_version", -1)) if str(meta.get("format_version", "")).isdigit() else -1
    if version == 2:                    # the whole-face model on the ICT topology (issue 11)
        from .build_v2 import model_v2_from_arrays

        return model_v2_from_arrays(data, meta, path)
    if version != FORMAT_VERSION:
        raise ModelError(f"{path}: model format version {meta.get('format_version')} is not supported "
                         f"(this relight reads versions {FORMAT_VERSION} and 2); rebuild it with "
                         f"`relight model build`")
    try:
        blocks = {name: PCA(data[f"{name}_mean"].astype(np.float64),
                            data[f"{name}_components"].astype(np.float64),
                            data[f"{name}_std"].astype(np.float64),
                            data[f"{name}_explained"].astype(np.float64)) for name in PCA_BLOCKS}
        return FaceModel(
            mask=data["mask"].astype(bool), template=data["template"].astype(np.float64),
            control_points=data["control_points"].astype(np.float64),
            triangles=data["triangles"].astype(np.int64),
            exemplar_albedo=data["exemplar_albedo"].astype(np.float64),
            region_size=int(meta["region_size"]), region_labels=data["region_labels"].astype(np.int64),
            region_components=data["region_components"].astype(np.float64),
            region_pairs=data["region_pairs"].astype(np.int64),
            region_sigma=data["region_sigma"].astype(np.float64), meta=meta, **blocks)
    except KeyError as exc:
        raise ModelError(f"{path}: face model file is missing {exc.args[0]}") from None
