"""File dialog filters of the desktop app: the photos :func:`solver.io.read_image` reads and project files."""

from __future__ import annotations

from relight_app.project import SUFFIX as PROJECT_SUFFIX

__all__ = ["IMAGE_SUFFIXES", "IMAGE_FILTER", "FILE_FILTER", "PROJECT_FILTER", "EXPORT_FILTER"]

#: File suffixes the Open dialog offers (everything :func:`solver.io.read_image` reads).
IMAGE_SUFFIXES = ("png", "jpg", "jpeg", "tif", "tiff", "bmp", "gif", "webp", "pgm", "ppm")
IMAGE_FILTER = "Images (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + ")"
FILE_FILTER = ("Images and projects (" + " ".join(f"*.{s}" for s in IMAGE_SUFFIXES) + f" *{PROJECT_SUFFIX});;"
               + IMAGE_FILTER + ";;" + f"relight projects (*{PROJECT_SUFFIX});;All files (*)")
PROJECT_FILTER = f"relight projects (*{PROJECT_SUFFIX})"
EXPORT_FILTER = "PNG (*.png);;JPEG (*.jpg *.jpeg);;TIFF (*.tif *.tiff);;All files (*)"
