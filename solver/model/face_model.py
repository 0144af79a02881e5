"""The statistical face model (Sec. 3-4): the ICT Face Model Light's shape and expressions with the
Extended Yale B photometric-stereo appearance on the texels of the ICT face UV layout.

:class:`FaceModel` is what :func:`solver.decompose` poses, rasterizes and fits; it is built by
:func:`solver.model.build.build_model` and stored as one versioned, compressed ``.npz``
(:func:`save_model`, :func:`load_model`; ``resources/face_model.npz`` is the shipped one). Per texel
(row-major over ``mask``) the PCA blocks of albedo (Eq. 1, 17), normals (Eq. 19), normal detail, SH basis
images ``b = rho H(n)`` (Eq. 7-9) and the MRF's region statistics (Eq. 17-18); the ICT neutral shape,
identity modes and 53 expression blendshapes (Eq. 1-3, extended) and the mesh with its UVs and parts.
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
from .ict import IctMesh
from .pca import PCA
from .uv import TexelFrame, render_mesh

__all__ = ["FORMAT", "FORMAT_VERSION", "DEFAULT_MODEL_NAME", "PCA_BLOCKS", "FaceModel", "save_model", "load_model",
           "shipped_model", "shipped_model_path", "model_output_path", "read_model_npz", "write_model_npz"]

FORMAT = "relight-face-model"
#: Version 2: the whole-face model on the ICT topology. Version 1 (the Yale-crop model of relight
#: <= 0.x, brows to upper lip) is no longer read.
FORMAT_VERSION = 2
DEFAULT_MODEL_NAME = "face_model.npz"


PCA_BLOCKS = ("shape", "normals", "normal_detail", "albedo", "shb")


@dataclass
class FaceModel:
    """The face model: appearance on the ICT face UV texels, the ICT shape and mesh.

    N is the number of face texels, V of vertices, M of training subjects. The main fields:

    Attributes
    ----------
    mask : numpy.ndarray of bool, shape (R, R)
        The face texels of the UV tile (rows from the top, :mod:`solver.model.uv`).
    albedo, normals, normal_detail, shb : solver.model.pca.PCA
        The appearance blocks: albedo (D = N, Eq. 1, 17), absolute normals (D = 3N, Eq. 19), measured minus
        fitted-mesh normals (D = 3N), SH basis images ``b = rho H(n)`` (D = 9N, Eq. 7-9).
    shape : solver.model.pca.PCA
        The ICT identity modes kept (mean: the neutral, 3V, cm).
    expression : numpy.ndarray, shape (53, V, 3)
        The ICT expression blendshapes (weights in [0, 1]).
    observed : numpy.ndarray, shape (N,)
        How well the Yale crops saw each texel (0: completed, not measured).
    region_labels, region_components, region_pairs, region_sigma : numpy.ndarray
        The MRF's region statistics (Eq. 17-18) on a ``region_size`` texel grid.
    meta : dict
        Format, version, subjects, build figures.

    Notes
    -----
    Texel frame: ``mask`` (R, R) (rows from the top, :mod:`solver.model.uv`), per texel (row-major)
    ``texel_triangle`` (N,) into ``triangles``, ``texel_vertex`` (N, 3), ``texel_bary`` (N, 3),
    ``texel_region`` (N,) into :data:`solver.model.uv.REGION_NAMES`, ``observed`` (N,) the mean over the
    subjects of the weight with which the Yale crops saw the texel (0: completed, not measured);
    ``exemplar_observed`` (M, N) each subject's (stored to 1/255).

    PCA blocks (:class:`solver.model.pca.PCA`): ``albedo`` (D = N, Eq. 1/17), ``normals`` (absolute unit
    normals in the model frame, D = 3N, Eq. 19), ``normal_detail`` (measured minus fitted-mesh normals,
    D = 3N: add to a fitted mesh's normals), ``shb`` (``b = rho H(n)``, D = 9N, Eq. 7-9), ``shape`` (the ICT
    identity modes kept: mean = ICT neutral (3V, cm), components = the unit modes, std = their norms, so
    ICT weights ``w = coeffs / std`` are N(0, 1); the modes are orthogonal over ICT's whole head, so over
    the kept vertices only nearly: |cos| up to about 1e-3). ``expression`` (53, V, 3) blendshapes in [0, 1].

    Mesh: ``triangles`` (T, 3), ``triangle_uv`` (T, 3) into ``uv`` (U, 2), ``triangle_part`` (T,) into
    :data:`solver.model.ict.PART_NAMES` (the parts of :data:`solver.model.uv.MODEL_PARTS`),
    ``landmark_vertices`` (68,); ``template`` (68, 2): the ICT neutral's landmarks seen from the front
    (x right, y down, cm); ``landmark_texels`` (68, 2). Region statistics for the MRF (Eq. 17-18) on a
    ``region_size`` texel grid: ``region_labels`` (N,), ``region_components`` (K, N) every region's own albedo
    eigenvectors, ``region_pairs`` (P, 2) 4-neighbouring regions, ``region_sigma`` (P, K) the deviation of their
    coefficient differences over the exemplars; ``exemplar_albedo`` (M, N) to compute them for another grid
    (:func:`solver.model.regions.region_statistics`).
    """

    mask: np.ndarray
    texel_triangle: np.ndarray
    texel_vertex: np.ndarray
    texel_bary: np.ndarray
    texel_region: np.ndarray
    observed: np.ndarray
    template: np.ndarray
    landmark_texels: np.ndarray
    shape: PCA
    normals: PCA
    normal_detail: PCA
    albedo: PCA
    shb: PCA
    expression: np.ndarray
    expression_names: tuple
    triangles: np.ndarray
    triangle_uv: np.ndarray
    uv: np.ndarray
    triangle_part: np.ndarray
    landmark_vertices: np.ndarray
    exemplar_albedo: np.ndarray
    exemplar_observed: np.ndarray
    exemplar_identity: np.ndarray
    exemplar_expression: np.ndarray
    region_size: int
    region_labels: np.ndarray
    region_components: np.ndarray
    region_pairs: np.ndarray
    region_sigma: np.ndarray
    meta: dict = field(default_factory=dict)
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def derived(self, key, compute):
        """A value derived from this model, computed once per ``key`` and kept with the model.

        For the MRF's region models of a grid size (:mod:`solver.mrf`), the meshes, the texel frame.

        Parameters
        ----------
        key : hashable
            What is derived.
        compute : callable
            ``compute()`` gives the value the first time.

        Returns
        -------
        object
            The kept value.
        """
        if key not in self._derived:
            self._derived[key] = compute()
        return self._derived[key]

    @property
    def canonical_size(self) -> tuple[int, int]:
        """(R, R): the UV tile's shape."""
        return tuple(int(v) for v in self.mask.shape)

    @property
    def n_pixels(self) -> int:
        """The face texels."""
        return int(self.mask.sum())

    @property
    def subjects(self) -> list[str]:
        """The Yale B subjects the model was built from."""
        return list(self.meta.get("subjects", []))

    @property
    def resolution(self) -> int:
        """R: texels per side of the UV tile."""
        return int(self.mask.shape[0])

    @property
    def n_texels(self) -> int:
        """The face texels (:attr:`n_pixels`)."""
        return self.n_pixels

    @property
    def n_identity(self) -> int:
        """The identity modes kept."""
        return int(self.shape.components.shape[0])

    @property
    def frame(self) -> TexelFrame:
        """The :class:`solver.model.uv.TexelFrame` of the face texels."""
        return self.derived("frame", lambda: TexelFrame(self.resolution, self.mask, self.texel_triangle,
                                                        self.texel_vertex, self.texel_bary))

    def to_image(self, values, fill=0.0) -> np.ndarray:
        """Per-texel values as a texel image (:meth:`solver.model.uv.TexelFrame.to_image`).

        Parameters
        ----------
        values : array_like, shape (N, ...)
            One row per face texel.
        fill : float, optional
            The value outside the face.

        Returns
        -------
        numpy.ndarray, shape (R, R, ...)
        """
        return self.frame.to_image(values, fill)

    def identity_modes(self) -> np.ndarray:
        """ICT identity offsets for weights ~ N(0, 1).

        Returns
        -------
        numpy.ndarray, shape (K, V, 3)
            cm.
        """
        return (self.shape.components * self.shape.std[:, None]).reshape(self.n_identity, -1, 3)

    def vertices(self, identity=None, expression=None) -> np.ndarray:
        """Vertices of a shape: neutral + identity . modes + expression . blendshapes.

        Parameters
        ----------
        identity : array_like, shape (K,), optional
            Identity weights (N(0, 1) prior; default 0).
        expression : array_like, shape (53,), optional
            Expression weights in [0, 1] (default 0).

        Returns
        -------
        numpy.ndarray, shape (V, 3)
            cm, model frame.
        """
        return self.ict_mesh().vertices(identity, expression)

    def ict_mesh(self) -> IctMesh:
        """The stored shape as an :class:`solver.model.ict.IctMesh` (kept identity modes, all 53
        expressions, the kept parts' triangles): what :func:`solver.fit.fit_face` takes."""
        def make():
            return IctMesh(neutral=self.shape.mean.reshape(-1, 3),
                           identity=self.identity_modes().astype(np.float32),
                           expression=self.expression.astype(np.float32),
                           identity_names=tuple(f"identity{k:03d}" for k in range(self.n_identity)),
                           expression_names=tuple(self.expression_names), triangles=self.triangles,
                           triangle_uv=self.triangle_uv, uv=self.uv, triangle_part=self.triangle_part,
                           landmarks=self.landmark_vertices)
        return self.derived("ict_mesh", make)

    def render_mesh(self):
        """:func:`solver.model.uv.render_mesh` of the stored mesh (split at UV seams)."""
        return self.derived("render_mesh", lambda: render_mesh(self.ict_mesh(), self.resolution))

    def summary(self) -> str:
        """The text ``relight model info`` prints: subjects, texel frame, shape, PCA blocks, build figures."""
        m = self.meta
        lines = [f"relight face model v{m.get('format_version')} ({m.get('source', '?')})",
                 f"  built from {len(self.subjects)} subjects: {', '.join(self.subjects)}",
                 f"  UV frame {self.resolution}x{self.resolution} texels, {self.n_texels} face texels, "
                 f"{int((self.observed > 0.5).sum())} observed (mean weight > 0.5)",
                 f"  shape: {self.shape.mean.size // 3} vertices, {self.n_identity} identity modes, "
                 f"{len(self.expression_names)} expressions, {self.triangles.shape[0]} triangles"]
        for name in PCA_BLOCKS[1:]:
            p: PCA = getattr(self, name)
            lines.append(f"  {name:13s} PCA: D={p.mean.size}, {p.components.shape[0]} components, first 5 "
                         f"explain {', '.join(f'{100 * e:.1f}%' for e in p.explained[:5])}")
        for k, v in m.get("figures", {}).items():
            if not k.startswith("explained_variance_") and not isinstance(v, (list, dict)):
                lines.append(f"    {k}: {v}")
        return "\n".join(lines)


def _orthonormal_rows(C) -> np.ndarray:
    """Symmetric (Loewdin) orthonormalization ``(C C^T)^(-1/2) C``: the orthonormal rows closest to C's,
    which restores the PCA rows after float16 storage."""
    if C.shape[0] == 0:
        return C
    w, U = np.linalg.eigh(C @ C.T)
    return (U / np.sqrt(np.maximum(w, 1e-30))) @ U.T @ C


def save_model(model: FaceModel, path, *, overwrite: bool = False) -> Path:
    """Write a model file (``.npz``, compressed) atomically.

    Large arrays are float16: PCA rows (scaled by sqrt(D)), exemplar albedo, region components, expression
    blendshapes.

    Parameters
    ----------
    model : FaceModel
        The model.
    path : str or os.PathLike
        The file, ending in ``.npz``.
    overwrite : bool, optional
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    solver.errors.ModelError
        For a path not ending in ``.npz``, an existing file without ``overwrite``, a missing folder or a
        failed write.
    """
    path = model_output_path(path, overwrite)
    arrays = {
        "mask": model.mask, "texel_triangle": model.texel_triangle.astype(np.int32),
        "texel_vertex": model.texel_vertex.astype(np.int32), "texel_bary": model.texel_bary.astype(np.float32),
        "texel_region": model.texel_region.astype(np.int8), "observed": model.observed.astype(np.float32),
        "template": model.template.astype(np.float32), "landmark_texels": model.landmark_texels.astype(np.float32),
        "expression": model.expression.astype(np.float16),
        "expression_names": np.array(model.expression_names), "triangles": model.triangles.astype(np.int32),
        "triangle_uv": model.triangle_uv.astype(np.int32), "uv": model.uv.astype(np.float32),
        "triangle_part": model.triangle_part.astype(np.int8),
        "landmark_vertices": model.landmark_vertices.astype(np.int32),
        "exemplar_albedo": model.exemplar_albedo.astype(np.float16),
        "exemplar_observed": np.round(np.clip(model.exemplar_observed, 0, 1) * 255).astype(np.uint8),
        "exemplar_identity": model.exemplar_identity.astype(np.float32),
        "exemplar_expression": model.exemplar_expression.astype(np.float32),
        "region_labels": model.region_labels.astype(np.int32),
        "region_components": model.region_components.astype(np.float16),
        "region_pairs": model.region_pairs.astype(np.int32), "region_sigma": model.region_sigma.astype(np.float32),
    }
    for name in PCA_BLOCKS:
        p: PCA = getattr(model, name)
        arrays[f"{name}_mean"] = p.mean.astype(np.float32)
        arrays[f"{name}_components"] = (p.components * np.sqrt(p.mean.size)).astype(np.float16)
        arrays[f"{name}_std"] = p.std.astype(np.float32)
        arrays[f"{name}_explained"] = p.explained.astype(np.float32)
    meta = dict(model.meta, format=FORMAT, format_version=FORMAT_VERSION, region_size=model.region_size)
    return write_model_npz(path, arrays, meta, overwrite=overwrite)


def model_from_arrays(data: dict, meta: dict, path) -> FaceModel:
    """The :class:`FaceModel` of a model file's arrays and metadata.

    Parameters
    ----------
    data : dict of str to numpy.ndarray
        The arrays, as :func:`read_model_npz` gives them.
    meta : dict
        The metadata.
    path : str or os.PathLike
        The file, for messages.

    Returns
    -------
    FaceModel

    Raises
    ------
    solver.errors.ModelError
        When an array is missing or malformed.
    """
    try:
        blocks = {}
        for name in PCA_BLOCKS:
            mean = data[f"{name}_mean"].astype(np.float64)
            comps = data[f"{name}_components"].astype(np.float64) / np.sqrt(mean.size)
            if name != "shape":      # the ICT modes are orthogonal over the whole head, not the kept part
                comps = _orthonormal_rows(comps)
            blocks[name] = PCA(mean, comps, data[f"{name}_std"].astype(np.float64),
                               data[f"{name}_explained"].astype(np.float64))
        f64 = {k: data[k].astype(np.float64) for k in ("texel_bary", "observed", "template", "landmark_texels",
                                                        "uv", "exemplar_albedo", "exemplar_identity",
                                                        "exemplar_expression", "region_components",
                                                        "region_sigma")}
        i64 = {k: data[k].astype(np.int64) for k in ("texel_triangle", "texel_vertex", "texel_region",
                                                      "triangles", "triangle_uv", "triangle_part",
                                                      "landmark_vertices", "region_labels", "region_pairs")}
        return FaceModel(mask=data["mask"].astype(bool), expression=data["expression"].astype(np.float32),
                           exemplar_observed=data["exemplar_observed"].astype(np.float64) / 255.0,
                           expression_names=tuple(str(s) for s in data["expression_names"]),
                           region_size=int(meta["region_size"]), meta=meta, **f64, **i64, **blocks)
    except KeyError as exc:
        raise ModelError(f"{path}: face model file is missing {exc.args[0]}") from None


def shipped_model_path() -> Path:
    """Path of the model shipped in the package's ``resources/``.

    Returns
    -------
    pathlib.Path
    """
    return Path(str(resources.files("solver.resources").joinpath(DEFAULT_MODEL_NAME)))


def model_output_path(path, overwrite: bool) -> Path:
    """Check a path as a model file to write (shared by both model formats).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    overwrite : bool
        Whether an existing file may be replaced.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    solver.errors.ModelError
        For a path not ending in ``.npz``, an existing file without ``overwrite``, or a folder that does
        not exist (one line).
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ModelError(f"model file must end in .npz: {path}")
    if path.exists() and not overwrite:
        raise ModelError(f"{path} exists; pass overwrite (CLI: --overwrite) to replace it")
    if not path.parent.exists():
        raise ModelError(f"output folder does not exist: {path.parent}")
    return path


def write_model_npz(path: Path, arrays: dict, meta: dict, *, overwrite: bool = False) -> Path:
    """Write arrays and metadata as one compressed ``.npz``, atomically (both model formats).

    Parameters
    ----------
    path : pathlib.Path
        The file.
    arrays : dict of str to numpy.ndarray
        The arrays.
    meta : dict
        JSON-serializable metadata, stored as the ``meta_json`` array.
    overwrite : bool, optional
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    solver.errors.ModelError
        When the file exists without ``overwrite`` or cannot be written.
    """
    arrays = dict(arrays, meta_json=np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue(), overwrite=overwrite, error=ModelError)
    return path


def read_model_npz(path):
    """Read a model file (both formats).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file.

    Returns
    -------
    arrays : dict of str to numpy.ndarray
        Every array of the file but ``meta_json``.
    meta : dict
        Its decoded ``meta_json``.

    Raises
    ------
    solver.errors.ModelError
        When the file is missing, unreadable or has no metadata (one line).
    """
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


@functools.lru_cache(maxsize=1)
def shipped_model() -> FaceModel:
    """The shipped model (:func:`shipped_model_path`), loaded once per process."""
    return load_model()


def load_model(path=None) -> FaceModel:
    """Load a model file (:func:`save_model`).

    Parameters
    ----------
    path : str or os.PathLike, optional
        The file; None loads the model shipped with relight (``resources/face_model.npz``).

    Returns
    -------
    FaceModel

    Raises
    ------
    solver.errors.ModelError
        For a missing, unreadable or foreign file, or one of another format version (one line).
    """
    path = shipped_model_path() if path is None else Path(path)
    data, meta = read_model_npz(path)
    if meta.get("format") != FORMAT:
        raise ModelError(f"not a relight face model: {path}")
    if str(meta.get("format_version")) != str(FORMAT_VERSION):
        raise ModelError(f"{path}: model format version {meta.get('format_version')} is not supported (this "
                         f"relight reads version {FORMAT_VERSION}, the whole-face model); rebuild it with "
                         f"`relight model build`")
    return model_from_arrays(data, meta, path)
