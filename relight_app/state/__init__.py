"""The desktop app's state as plain Python, apart from Qt: what is shown and edited, with change events.

* :mod:`relight_app.state.events` -- change signals on psygnal, one per attribute
  (``state.events.NAME.connect(callback)``);
* :mod:`relight_app.state.lighting` -- :class:`LightingState`, the target lighting and its controls;
* :mod:`relight_app.state.viewer` -- :class:`ViewerState`, the photo, faces, landmarks, solve and view.

These modules import numpy and :mod:`solver` only (never PySide6 or moderngl; the import-linter contracts
in ``pyproject.toml`` check it), so they can be used and tested without a display.
"""

from .events import Evented
from .lighting import LightingEvents, LightingState
from .viewer import ViewerEvents, ViewerState

__all__ = ["Evented", "LightingEvents", "LightingState", "ViewerEvents", "ViewerState"]
