"""relight's numerical core (numpy/scipy; no Qt, no GL).

Array conventions, used by every module of the package:

* Images are float32 in [0, 1], shape H x W (gray) or H x W x C (C = 3 colour, 4 with alpha kept
  aside by :mod:`solver.io`). Row 0 is the top of the picture.
* Pixel coordinates are ``(x, y)`` = (column, row) with the origin at the centre of the top-left pixel,
  as in dlib and OpenCV; landmark arrays are 68 x 2 in the iBUG order.
* Normals are H x W x 3 unit vectors in camera space: x to the right, y up, z toward the viewer.
  (Image rows grow downward, so ``y_camera = -row``.)
* Spherical-harmonic lighting coefficients are (9, C) in the paper's order h1 ... h9 (Eq. 5), one
  column per colour channel, with the constants documented in :mod:`solver.sh`.
* Light directions point from the surface toward the light, in the same camera space.
"""

import importlib
import sys
import types

from ._version import __version__

#: Where each public name lives. The submodules load on first use (PEP 562), so ``import solver`` -- and a
#: command like ``relight --help`` -- does not pay for numpy, scipy, OpenCV and dlib it does not use.
_EXPORTS = {
    "RelightError": "errors", "ImageError": "errors", "ModelError": "errors", "Cancelled": "errors",
    "sh_basis": "sh", "sh_basis_jacobian": "sh", "irradiance": "sh", "lighting_from_direction": "sh",
    "ambient_lighting": "sh", "rotate_lighting": "sh", "sh_rotation": "sh",
    "load_model": "model",
    "detect_faces": "landmarks",
    "fit_face": "fit",
    "shbmm_fit": "shbmm",
    "Decomposition": "decomposition", "NoFaceError": "decompose", "decompose": "decompose", "relight": "relight",
    "delight": "decompose", "estimate_lighting": "decompose",
    "with_scope": "person", "person_matte": "person",
}

__all__ = [
    "__version__",
    "RelightError", "ImageError", "ModelError", "NoFaceError", "Cancelled",
    "sh_basis", "sh_basis_jacobian", "irradiance", "lighting_from_direction", "ambient_lighting",
    "rotate_lighting", "sh_rotation",
    "load_model", "detect_faces", "fit_face", "shbmm_fit",
    "Decomposition", "decompose", "relight", "delight", "estimate_lighting", "with_scope", "person_matte",
]


def __getattr__(name: str):
    """``solver.X`` for the names of ``__all__``: imported from their submodule on first use, then cached."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'solver' has no attribute {name!r}")

    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """``solver``'s module type: ``solver.decompose`` and ``solver.relight`` stay the functions even after the
    import system binds the submodules of the same names (``solver/decompose.py``, ``solver/relight/``): the
    binding is dropped, and the function is looked up on first use (:func:`__getattr__`), so importing the
    submodule (``from solver.relight import MODE_NAMES``) loads nothing more."""

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.{name}" and name in _EXPORTS:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
