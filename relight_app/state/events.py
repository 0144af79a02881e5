"""Change signals of the app's plain-Python state, on `psygnal <https://psygnal.readthedocs.io>`_ (napari's own
evented library; no Qt).

A state class lists its signals in a :class:`psygnal.SignalGroup` subclass, one :class:`psygnal.Signal` per
attribute that changes, and names it ``Events``; :class:`Evented` makes ``self.events`` an instance of it
bound to the state. ``state.events.NAME.connect(callback)`` calls ``callback(value)`` (or ``callback()``: psygnal
passes only the arguments a callback takes) after each change of ``NAME``, with its new value;
``state.events.all.connect(callback)`` hears every signal of the group (with a :class:`psygnal.EmissionInfo`);
``state.events.NAME.blocked()`` / ``state.events.blocked()`` silence them. Callbacks run synchronously, in the
thread that changed the state (the GUI thread in the app).

A state emits each signal once per real change, after the change is complete, never for a refused or no-op
change. :class:`Evented` helps with that: :meth:`Evented.changing` (or the :func:`emits_changes` decorator on a
method) reads the observed values (:meth:`Evented._observed`) before and after a change and emits the signal
of each value that differs, in the order ``_observed`` lists them; nested changes emit once, at the outermost end.
"""

from __future__ import annotations

import contextlib
import functools
from typing import Any, Iterator

import numpy as np
from psygnal import EmissionInfo, Signal, SignalGroup

__all__ = ["Evented", "EmissionInfo", "Signal", "SignalGroup", "emits_changes", "same"]


def same(a: Any, b: Any) -> bool:
    """Whether an observed value is unchanged: arrays by value (shape and elements), None only equal to
    None, other objects by identity or ``==``."""
    if a is b:
        return True
    if a is None or b is None:
        return False
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


class Evented:
    """Base of the state classes: ``self.events`` is an instance of the class's ``Events`` signal group."""

    Events: type[SignalGroup] = SignalGroup

    def __init__(self) -> None:
        self.events = self.Events(self)
        self._changing_depth = 0

    def _observed(self) -> dict[str, Any]:
        """The values whose changes :meth:`changing` emits, by signal name (none by default)."""
        return {}

    @contextlib.contextmanager
    def changing(self) -> Iterator[None]:
        """Inside the ``with`` block the state changes; at its end each observed value that differs emits its
        signal once, with the new value. Nothing is emitted when the block raises (a refused change), and
        a nested block emits nothing itself (the outermost one does)."""
        if self._changing_depth:
            yield
            return
        before = self._observed()
        self._changing_depth += 1
        try:
            yield
        finally:
            self._changing_depth -= 1
        after = self._observed()
        for name, value in after.items():
            if not same(before[name], value):
                self.events[name].emit(value)


def emits_changes(method):
    """Decorate a state method so that it runs inside :meth:`Evented.changing`."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with self.changing():
            return method(self, *args, **kwargs)

    return wrapper
