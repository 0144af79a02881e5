"""Relighting a decomposition: one module per relight mode behind one protocol, and one registry.

The modes (:data:`MODES`, in the app's menu order):

* ``"hybrid"`` (:mod:`solver.relight.hybrid`, the default for ``"mrf"``) -- the photo's own pixels under the
  shading ratio on the recovered geometry, Eq. 22 only where the photo lost the face;
* ``"eq22"`` (:mod:`solver.relight.eq22`) -- the paper's Eq. 22 with the Gaussian ratio detail of Sec. 7.1
  on all the skin;
* ``"ratio"`` (:mod:`solver.relight.ratio`, the default and only mode for ``"shbmm"``) -- Eq. 16, the SHBMM
  ratio image.

Each is a :class:`~solver.relight.mode.RelightMode`: ``prepare(decomposition) -> RenderMaps``,
``apply(maps, target)`` in numpy, and the GLSL ``defines`` the GL renderer compiles for it. Every mode
relights the face's parts without a statistical albedo, and the halo beyond the face (the face's fading one,
or the whole person of the person scope), by the shading ratio on the normals
(:mod:`solver.relight.shading_ratio`), its change of light made edge-aware with the photo as guide
(:mod:`solver.relight.edge_aware`: no edge the photo does not have). :func:`relight` is ``apply(prepare(d))`` composited into the photo:
what the command line writes and the app exports with the numpy renderer, and what the GL renderer draws
within 1/255.

To add a mode: a module of this package whose ``MODE`` is a :class:`~solver.relight.mode.RelightMode`, and one
line in :data:`REGISTRY`; the command line's choices, the app's menu, project files and the renderer take it
from here. The registry names the modules, which load on first use, so that ``relight --help`` lists the
modes without loading numpy (importing every mode costs about 0.9 s of scipy and OpenCV; the command's
start-up budget is 0.3 s).
"""

from __future__ import annotations

import importlib

from ..errors import RelightError

__all__ = ["REGISTRY", "MODE_NAMES", "DEFAULTS", "get_mode", "default_mode", "modes_for", "RelightMode",
           "RenderMaps", "check_mode", "prepare", "render", "relight", "with_alpha"]

#: The relight modes: name -> the module of this package whose ``MODE`` it is, in the app's menu order.
REGISTRY = {"hybrid": "hybrid", "eq22": "eq22", "ratio": "ratio"}
#: Their names (the command line's ``--relight-mode`` choices, project files' ``relight_mode``).
MODE_NAMES = tuple(REGISTRY)
#: The default relight mode of each decomposition method.
DEFAULTS = {"mrf": "hybrid", "shbmm": "ratio"}

#: Where the names below live (loaded on first use, PEP 562, like :mod:`solver`'s own).
_EXPORTS = {"RelightMode": "mode", "RenderMaps": "maps", "check_mode": "core", "prepare": "core",
            "render": "core", "relight": "core", "with_alpha": "core"}


def get_mode(name: str):
    """The :class:`~solver.relight.mode.RelightMode` called ``name`` (its module loads on first use).

    Parameters
    ----------
    name : str
        One of :data:`MODE_NAMES`.

    Returns
    -------
    solver.relight.mode.RelightMode

    Raises
    ------
    solver.errors.RelightError
        One line, for an unknown name.
    """
    module = REGISTRY.get(name) if isinstance(name, str) else None
    if module is None:
        raise RelightError(f"unknown relight mode {name!r}; available: {', '.join(MODE_NAMES)}")
    return importlib.import_module(f".{module}", __name__).MODE


def default_mode(method: str) -> str:
    """The default relight mode of decomposition ``method`` (:data:`DEFAULTS`).

    Parameters
    ----------
    method : str
        ``"mrf"`` or ``"shbmm"``.

    Returns
    -------
    str
        ``"hybrid"`` for ``"mrf"``, ``"ratio"`` for ``"shbmm"``.

    Raises
    ------
    KeyError
        For another method.
    """
    return DEFAULTS[method]


def modes_for(method: str) -> tuple[str, ...]:
    """The relight modes that can relight a decomposition of ``method``, in :data:`REGISTRY`'s order.

    Parameters
    ----------
    method : str
        A decomposition method (:data:`solver.decompose.METHODS`).

    Returns
    -------
    tuple of str
        Their names (loads every mode's module).
    """
    return tuple(n for n in MODE_NAMES if method in get_mode(n).methods)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
