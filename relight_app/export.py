"""Writing results the way ``relight run`` does: one implementation for the command line and the app.

:func:`write_output` writes a result (:func:`relight_app.pipeline.render_relit`, ``render_delit``) in the
input's format, bit depth and metadata (:func:`solver.io.write_like`), atomically, never over a protected
input.

Errors are :class:`solver.errors.RelightError` / :class:`solver.errors.ImageError` with one-line
messages; the command line turns them into its exit codes.
"""

from __future__ import annotations

from pathlib import Path


from solver.io import write_like

__all__ = ["ALPHA_SUFFIXES", "write_output"]

#: Output suffixes that can store an alpha channel.
ALPHA_SUFFIXES = (".png", ".tif", ".tiff", ".webp")


def write_output(path, image, info, *, quality: int = 95, overwrite: bool = False, protect=()) -> list[str]:
    """Write ``image`` like the input described by ``info`` (an :class:`solver.io.ImageInfo`).

    Returns notes for the user (e.g. an alpha channel the output format cannot store was dropped).
    Raises :class:`solver.errors.ImageError` (one line) when it cannot be written, the file exists
    without ``overwrite``, or ``path`` is one of ``protect``.
    """
    path = Path(path)
    notes = []
    if image.ndim == 3 and image.shape[2] == 4 and path.suffix.lower() not in ALPHA_SUFFIXES:
        image = image[..., :3]
        notes.append(f"warning: {path.suffix} cannot store the alpha channel of {info.path.name}; "
                     f"dropped it in {path}")
    write_like(path, image, info, quality=quality, overwrite=overwrite, protect=list(protect))
    return notes
