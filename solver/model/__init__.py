"""The statistical face model (Sec. 3-4 of the paper): ICT-FaceKit shape with Extended Yale B appearance, as
the solve uses it. The offline builder is :mod:`solver.model.build` (with :mod:`~solver.model.scan`,
:mod:`~solver.model.photometric_stereo`, :mod:`~solver.model.yale`, :mod:`~solver.model.depth`), which the
runtime never imports."""

from .face_model import FaceModel, load_model, save_model, shipped_model, shipped_model_path
from .pca import PCA, pca

__all__ = ["FaceModel", "load_model", "save_model", "shipped_model", "shipped_model_path", "PCA", "pca"]
