"""What the viewer shows of a relit frame: the views, the split view's divider, nearest sampling to an
output size, and the display transfer. Shared by the numpy reference (:mod:`relight_app.render.reference`),
the GL renderer (:mod:`relight_app.render.renderer`, whose shader implements the same rules) and the app.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VIEWS", "split_column", "sample_index", "display"]

#: The views of a frame: the relit photo, the photo, the split view (photo left of the divider, relit
#: right of it), and the maps: albedo, normals, shading and the effective mask.
VIEWS = ("relit", "original", "split", "albedo", "normals", "shading", "mask")


def split_column(split: float, width: int) -> int:
    """Columns ``< split_column`` show the original photo in the split view (the rest the relit one)."""
    return int(np.clip(np.floor(float(split) * width + 0.5), 0, width))


def sample_index(n_out: int, n_in: int) -> np.ndarray:
    """Nearest source index of each output pixel centre: ``((2 i + 1) n_in) // (2 n_out)`` (exact integers)."""
    i = np.arange(n_out, dtype=np.int64)
    return ((2 * i + 1) * n_in) // (2 * n_out)


def display(rgb, exposure: float = 0.0, gamma: float = 1.0) -> np.ndarray:
    """Display transfer: ``clip(v * 2**exposure, 0, 1) ** (1 / gamma)`` (identity at the defaults)."""
    v = np.asarray(rgb, dtype=np.float32)
    if exposure != 0.0:
        v = np.clip(v * np.float32(2.0 ** exposure), 0.0, 1.0)
    if gamma != 1.0:
        v = np.where(v > 0, np.power(np.maximum(v, 1e-30), 1.0 / gamma), 0.0)
    return v.astype(np.float32)
