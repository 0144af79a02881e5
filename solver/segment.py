"""The person in a photo by a learned segmenter: MediaPipe's selfie segmentation, run by LiteRT.

:func:`selfie_segmentation` gives a soft person mask (H x W float32 in [0, 1]) from
``resources/selfie_segmentation.tflite`` (MediaPipe, Apache 2.0; origin and licence in
``resources/MediaPipe-NOTICE.txt`` and ``resources/MediaPipe-LICENSE.txt``), run by the LiteRT runtime
(``ai-edge-litert``) on one thread. The photo is scaled to the model's 256 x 256 input (its aspect ratio is not
kept, as MediaPipe's graph does not), and the mask back to the photo's size. Measured on the six FFHQ portraits
(1024 x 1024): the model loads in about 0.01 s and runs in 5-6 ms. It counts every person in the frame and
makes hats half transparent (the model's README), so :func:`solver.person.person_matte` uses it to seed
GrabCut, not as the matte.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import threading
from importlib import resources

import cv2
import numpy as np
from ai_edge_litert.interpreter import Interpreter

__all__ = ["MODEL_FILE", "MODEL_SIZE", "selfie_segmentation"]

#: The model file in :mod:`solver.resources`.
MODEL_FILE = "selfie_segmentation.tflite"
#: Its input size (width, height).
MODEL_SIZE = (256, 256)

_lock = threading.Lock()


@contextlib.contextmanager
def _quiet_stderr():
    """File descriptor 2 sent to /dev/null: LiteRT's native code prints an INFO line when it creates its XNNPACK
    delegate (which the model's transposed-convolution op needs), and a command's stderr is its errors only."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):          # no file descriptor 2 (an embedding host): nothing to hide
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


@functools.lru_cache(maxsize=1)
def _interpreter() -> Interpreter:
    path = resources.files("solver.resources") / MODEL_FILE
    with resources.as_file(path) as p, _quiet_stderr():
        it = Interpreter(model_path=str(p), num_threads=1)
        it.allocate_tensors()
    return it


def selfie_segmentation(image) -> np.ndarray:
    """The person's soft mask of a photo.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) float
        The photo, values in [0, 1] (gray is repeated into three channels).

    Returns
    -------
    (H, W) float32
        In [0, 1]: the model's probability that a pixel shows a person (bilinearly scaled up).

    References
    ----------
    MediaPipe Selfie Segmentation (Google, Apache 2.0), ``mediapipe/modules/selfie_segmentation``.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    H, W = img.shape[:2]
    x = cv2.resize(np.ascontiguousarray(img[..., :3]), MODEL_SIZE, interpolation=cv2.INTER_AREA)
    x = np.clip(x, 0.0, 1.0)[None].astype(np.float32)
    with _lock:                             # one interpreter, its tensors shared: one call at a time
        it = _interpreter()
        it.set_tensor(it.get_input_details()[0]["index"], x)
        it.invoke()
        mask = np.array(it.get_tensor(it.get_output_details()[0]["index"])[0, ..., 0], dtype=np.float32)
    mask = cv2.resize(mask, (W, H), interpolation=cv2.INTER_LINEAR)
    return np.clip(mask, 0.0, 1.0)
