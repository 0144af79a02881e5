"""Image filters over a face's pixels that several stages share (OpenCV, where scipy.ndimage is slower).

* :func:`face_blur` -- per-face-pixel values Gaussian-blurred in the image;
* :func:`binary_opening` -- ``scipy.ndimage.binary_opening``'s pixels by OpenCV's erode and dilate.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["face_blur", "binary_opening"]


def face_blur(region, shape, values, sigma: float, pixels_per_sigma: float = 4.0) -> np.ndarray:
    """Per-face-pixel values of a :class:`solver.decomposition.FaceRegion` Gaussian-blurred in the image.

    The values are placed in the image (0 outside the face), blurred and read back at the face pixels.
    ``cv2.GaussianBlur`` on the face's bounding box plus 3 sigma (scipy.ndimage is several times slower at
    these widths); a wide blur runs on a copy scaled down to about ``pixels_per_sigma`` pixels per sigma (``cv2.resize``, area
    down, bilinear up), which keeps the low frequencies it passes.

    Parameters
    ----------
    region : solver.decomposition.FaceRegion
        The face region (its ``face_index``).
    shape : tuple of int
        ``(H, W)`` of the image.
    values : (n, K) array_like
        The values at the face pixels.
    sigma : float
        The Gaussian's sigma in pixels.
    pixels_per_sigma : float, optional
        A blur wider than twice this many pixels runs on a copy scaled to this many pixels per sigma
        (default 4; fewer is faster and coarser).

    Returns
    -------
    (n, K) float64
        The blurred values at the face pixels.
    """
    H, W = shape
    rows, cols = np.divmod(region.face_index, W)
    m = int(np.ceil(3 * sigma))
    y0, y1 = max(int(rows.min()) - m, 0), min(int(rows.max()) + m + 1, H)
    x0, x1 = max(int(cols.min()) - m, 0), min(int(cols.max()) + m + 1, W)
    K = values.shape[1]
    h, w = y1 - y0, x1 - x0
    img = np.zeros((h, w, K), dtype=np.float32)
    img[rows - y0, cols - x0] = values
    f = min(1.0, float(pixels_per_sigma) / sigma)
    if f < 0.5:
        size = (max(2, int(round(w * f))), max(2, int(round(h * f))))
        small = cv2.resize(img, size, interpolation=cv2.INTER_AREA).reshape(size[1], size[0], K)
        s = sigma * small.shape[1] / w
        k = 2 * int(np.ceil(3 * s)) + 1
        blur = np.stack([cv2.GaussianBlur(small[..., j], (k, k), s, borderType=cv2.BORDER_CONSTANT)
                         for j in range(K)], axis=-1)
        out = cv2.resize(blur, (w, h), interpolation=cv2.INTER_LINEAR).reshape(h, w, K)
    else:
        k = 2 * m + 1
        out = np.stack([cv2.GaussianBlur(img[..., j], (k, k), sigma, borderType=cv2.BORDER_CONSTANT)
                        for j in range(K)], axis=-1)
    return out[rows - y0, cols - x0].astype(np.float64)


def binary_opening(mask, structure) -> np.ndarray:
    """``scipy.ndimage.binary_opening(mask, structure)`` by OpenCV's erode and dilate.

    Outside the image counts as False. The same pixels, 40x faster for a disc of radius 8 at 1 MP (scipy's
    binary morphology visits the whole structure at every pixel).

    Parameters
    ----------
    mask : (H, W) array_like of bool
        The mask opened.
    structure : (h, w) array_like
        The structuring element (nonzero: in it).

    Returns
    -------
    (H, W) bool
    """
    k = np.asarray(structure, dtype=np.uint8)
    m = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    border = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
    return cv2.dilate(cv2.erode(m, k, **border), k, **border).astype(bool)
