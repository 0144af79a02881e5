"""The statistical face model (Sec. 3-4 of the paper): ICT-FaceKit shape with Extended Yale B appearance,
building it and using it."""

from .face_model import FaceModel, load_model, save_model, shipped_model_path
from .pca import PCA, pca

__all__ = ["FaceModel", "load_model", "save_model", "shipped_model_path", "PCA", "pca", "build_model"]


def build_model(*args, **kwargs):
    """Build a model from a CroppedYale folder and the ICT-FaceKit folder; see
    :func:`solver.model.build.build_model`."""
    from .build import build_model as _build

    return _build(*args, **kwargs)
