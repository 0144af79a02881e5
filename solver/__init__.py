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

from ._version import __version__
from .errors import RelightError, ImageError, ModelError, Cancelled
from .sh import (sh_basis, sh_basis_jacobian, irradiance, lighting_from_direction, ambient_lighting,
                 rotate_lighting, sh_rotation)
from .model import load_model
from .landmarks import detect_faces
from .fit import fit_face
from .shbmm import shbmm_fit
from .decompose import Decomposition, NoFaceError, decompose, relight, delight, estimate_lighting

__all__ = [
    "__version__",
    "RelightError", "ImageError", "ModelError", "NoFaceError", "Cancelled",
    "sh_basis", "sh_basis_jacobian", "irradiance", "lighting_from_direction", "ambient_lighting",
    "rotate_lighting", "sh_rotation",
    "load_model", "detect_faces", "fit_face", "shbmm_fit",
    "Decomposition", "decompose", "relight", "delight", "estimate_lighting",
]
