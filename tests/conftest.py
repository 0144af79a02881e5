"""Shared test fixtures and data paths.

Every test data path goes through :data:`DATA`: ``$RELIGHT_SHARED/data``, by default ``../shared/data``
beside the project root (where CI lays it). Tests take the ``data_dir`` fixture (or the ones built on
it below), which fails clearly when the data is missing; module-level code may use :func:`yale_crop`.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from helpers import call_cli

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared")).resolve()
DATA = SHARED / "data"
PORTRAITS = DATA / "portraits"
YALE_DIR = DATA / "CroppedYale"


def yale_crop(subject: str = "yaleB11", light: str = "A+000E+00") -> Path:
    """An Extended Yale B crop: ``CroppedYale/<subject>/<subject>_P00<light>.pgm`` (``light`` is the
    file name's azimuth/elevation of the flash, e.g. ``A+035E+15``: 35 deg toward the picture's left)."""
    return YALE_DIR / subject / f"{subject}_P00{light}.pgm"


@pytest.fixture(scope="session")
def project_root() -> Path:
    """The repository's root folder (pyproject.toml, resources/, shaders/)."""
    return ROOT


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"test data not found at {DATA} (set RELIGHT_SHARED, or lay it at ../shared/data "
                    f"beside the project)")
    return DATA


@pytest.fixture(scope="session")
def portraits_dir(data_dir) -> Path:
    """The portrait photos (obama.jpg, ffhq_*.png, ...)."""
    return data_dir / "portraits"


@pytest.fixture(scope="session")
def obama_photo(portraits_dir) -> Path:
    """A 910 x 1137 colour portrait (JPEG), the suite's usual real photo."""
    return portraits_dir / "obama.jpg"


@pytest.fixture(scope="session")
def yale_frontal(data_dir) -> Path:
    """A 168 x 192 gray Yale crop lit from the front (yaleB11, A+000E+00)."""
    return yale_crop()


@pytest.fixture(scope="session")
def yale_side(data_dir) -> Path:
    """A Yale crop lit from the picture's left (yaleB12, A+035E+15)."""
    return yale_crop("yaleB12", "A+035E+15")


@pytest.fixture(scope="session")
def shipped_model():
    """The face model shipped with relight (loaded once per test session; treat it as read-only)."""
    from solver.model import load_model

    return load_model()


@pytest.fixture
def cli(capsys):
    """``cli(*args, cwd=None)`` runs ``relight ARGS`` in this process (:func:`relight_app.cli.main`) and
    returns an object with ``returncode``, ``stdout`` and ``stderr``, like ``subprocess.run``'s."""
    return lambda *args, cwd=None: call_cli(capsys, *args, cwd=cwd)
