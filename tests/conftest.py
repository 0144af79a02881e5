"""Shared test fixtures and data paths.

Every test data path goes through :data:`DATA`: ``$RELIGHT_SHARED/data``, by default ``../shared/data``
beside the project root (where CI lays it). Tests take the ``data_dir`` fixture (or the ones built on
it below), which fails clearly when the data is missing; module-level code may use :func:`yale_crop`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# Under pytest-xdist (`make test`: one worker a core) each worker computes with one BLAS thread: several
# workers with a BLAS thread a core each oversubscribe the cores (results are unchanged). Set before numpy
# loads in the worker.
if os.environ.get("PYTEST_XDIST_WORKER") and "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import pytest  # noqa: E402

from helpers import call_cli  # noqa: E402
from model_cache import cached_build  # noqa: E402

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


#: The small model's subjects and UV texel frame (the shipped one is built from all 38 on 176 texels).
SMALL_MODEL_SUBJECTS = ["yaleB11", "yaleB15", "yaleB22"]
SMALL_MODEL_RESOLUTION = 96


@pytest.fixture(scope="session")
def small_model(data_dir):
    """A face model built by the builder from three Yale subjects on a reduced texel frame: built once, into
    the content-hashed cache of :mod:`model_cache` (a later session, or another xdist worker, loads it)."""
    return cached_build(data_dir / "CroppedYale", data_dir / "ict-facekit", subjects=SMALL_MODEL_SUBJECTS,
                        resolution=SMALL_MODEL_RESOLUTION)


@pytest.fixture(scope="session")
def portraits_dir(data_dir) -> Path:
    """The portrait photos (obama.jpg, ffhq_*.png, ...)."""
    return data_dir / "portraits"


@pytest.fixture(scope="session")
def obama_photo(portraits_dir) -> Path:
    """A 910 x 1137 colour portrait (JPEG), the suite's usual real photo."""
    return portraits_dir / "obama.jpg"


@pytest.fixture(scope="session")
def solved_photo():
    """``solved_photo(path, method=None)``: ``solver.decompose(path)`` with ``method`` (None: the library's
    default), made once per session and shared by the modules that only read it (under pytest-xdist once
    per worker: those modules share an ``xdist_group``, which keeps them on one worker)."""
    import solver
    from solver.decompose import DEFAULT_METHOD

    made = {}

    def get(path, method=None):
        key = (str(Path(path).resolve()), method or DEFAULT_METHOD)
        if key not in made:
            made[key] = solver.decompose(path, method=key[1])
        return made[key]

    return get


#: The xdist_group of the modules that share :func:`solved_photo`'s solves of obama.jpg.
OBAMA_GROUP = "obama-solves"


def pytest_collection_modifyitems(items):
    """Under ``--dist loadgroup`` (`make test`) a test file without an ``xdist_group`` mark is one group, so
    its module-scoped fixtures are made once; the files that share a session fixture name one group."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))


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


# --------------------------------------------------------------------------------------------------------------
# system parts a fresh machine may lack: Xvfb and Qt's xcb platform (the on-screen GL tests), an EGL OpenGL
# context (the offscreen renderer and rasterizer). Where one is missing its tests SKIP with one line naming
# the Debian packages; with RELIGHT_REQUIRE_DISPLAY=1 (.ci/run sets it, after installing them) they FAIL.

#: Whether the display and GL tests are mandatory (fail instead of skip when a system part is missing).
REQUIRE_DISPLAY = os.environ.get("RELIGHT_REQUIRE_DISPLAY", "").strip() not in ("", "0")


def _debian_packages() -> dict[str, tuple[str, ...]]:
    """The groups of ``.ci/debian-packages.txt`` (the one list, which .ci/run installs): name -> packages."""
    groups = {}
    path = Path(__file__).resolve().parent.parent / ".ci" / "debian-packages.txt"
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, packages = line.partition(":")
            groups[name.strip()] = tuple(packages.split())
    return groups


_DEBS = _debian_packages()
#: Debian packages for a private Xvfb and Qt's xcb platform plugin (Qt >= 6.5 also needs libxcb-cursor0).
XVFB_DEBS = _DEBS["XVFB_DEBS"]
#: Debian packages for an offscreen OpenGL 3.3 context through EGL (Mesa).
EGL_DEBS = _DEBS["EGL_DEBS"]
#: Debian packages PySide6's QtGui / QtWidgets load even on the ``offscreen`` platform. Without them Qt
#: cannot be imported and pytest-qt stops the whole run (no skip is possible): .ci/run installs them.
QT_DEBS = _DEBS["QT_DEBS"]
_MISSING_PREFIX = "missing system part: "


def missing_system_part(what: str, debs) -> None:
    """Skip the test (one line: what is missing and the Debian packages to install), or fail it when
    ``RELIGHT_REQUIRE_DISPLAY=1``."""
    line = f"{_MISSING_PREFIX}{what}; install the Debian packages: {' '.join(debs)}"
    if REQUIRE_DISPLAY:
        pytest.fail(f"{line} (RELIGHT_REQUIRE_DISPLAY=1 makes this test mandatory)", pytrace=False)
    pytest.skip(line)


@pytest.fixture(scope="session")
def egl():
    """An offscreen OpenGL context can be made (moderngl through EGL); else skip or fail
    (:func:`missing_system_part`)."""
    from relight_app.render.gl import standalone_context

    try:
        standalone_context()          # cached per thread, as the renderer and rasterizer use it
    except Exception:  # noqa: BLE001 - RelightError, or a library's own error: the same missing part
        missing_system_part("no offscreen OpenGL 3.3 context through EGL (moderngl)", EGL_DEBS)


def _free_display() -> int:
    for n in range(87, 400):
        if not os.path.exists(f"/tmp/.X11-unix/X{n}") and not os.path.exists(f"/tmp/.X{n}-lock"):
            return n
    pytest.fail("no free X display number in :87..:399")


def _start_xvfb(exe: str):
    """Start ``Xvfb`` on a free display: ``(process, ":N")``, or ``(None, its output)``."""
    import subprocess
    import time

    last = ""
    for _attempt in range(3):                 # a display number taken meanwhile: try the next one
        n = _free_display()
        proc = subprocess.Popen([exe, f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        sock = Path(f"/tmp/.X11-unix/X{n}")
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and proc.poll() is None and not sock.exists():
            time.sleep(0.05)
        if proc.poll() is None and sock.exists():
            return proc, f":{n}"
        if proc.poll() is None:
            proc.kill()
        try:
            last = proc.communicate(timeout=5)[1].decode(errors="replace").strip()
        except subprocess.TimeoutExpired:
            pass
    return None, last


def _xcb_starts(display: str) -> str | None:
    """None when a Qt application starts on ``display`` with the xcb platform, else the first line of
    Qt's complaint (e.g. a missing libxcb-cursor0)."""
    import subprocess
    import sys

    env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb")
    env.pop("WAYLAND_DISPLAY", None)
    r = subprocess.run([sys.executable, "-c", "from PySide6.QtGui import QGuiApplication; QGuiApplication([])"],
                       env=env, capture_output=True, text=True, timeout=60)
    if r.returncode == 0:
        return None
    lines = [ln.strip() for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
    return lines[0] if lines else f"exit status {r.returncode}"


@pytest.fixture(scope="session")
def xvfb():
    """A private Xvfb server on which Qt's xcb platform starts; yields its DISPLAY (":NN") and kills it at
    the end of the session. Without Xvfb, or when Qt cannot start on it: skip or fail
    (:func:`missing_system_part`)."""
    import shutil
    import subprocess

    exe = shutil.which("Xvfb")
    if exe is None:
        missing_system_part("Xvfb not found (the on-screen GL tests run on a private X server)", XVFB_DEBS)
    proc, display = _start_xvfb(exe)
    if proc is None:
        missing_system_part(f"Xvfb did not start ({' '.join(display.split())[-300:]})", XVFB_DEBS)
    try:
        problem = _xcb_starts(display)
        if problem is not None:
            missing_system_part(f"Qt's xcb platform does not start on Xvfb ({problem})", XVFB_DEBS)
        yield display
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def pytest_terminal_summary(terminalreporter):
    """Each missing system part once, with how many tests it skipped (``pytest -q`` lists no skip reasons)."""
    counts: dict[str, int] = {}
    for rep in terminalreporter.stats.get("skipped", []):
        reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        reason = reason.removeprefix("Skipped: ")
        if reason.startswith(_MISSING_PREFIX):
            counts[reason] = counts.get(reason, 0) + 1
    for reason, n in counts.items():
        terminalreporter.write_line(f"relight: {n} skipped, {reason} "
                                    f"(.ci/run installs them; RELIGHT_REQUIRE_DISPLAY=1 makes them mandatory)")

