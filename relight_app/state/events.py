"""Change events for the app's plain-Python state, in the style of napari's ``EmitterGroup``.

A state object lists its events by name (``EVENTS``); ``state.events.NAME`` is an :class:`EventEmitter`
with ``connect(callback)`` / ``disconnect(callback)``, and ``state.events.connect(callback)`` hears every
event of the group. A callback gets one :class:`Event` (``type``: the event's name, ``source``: the state,
``value``: what changed to, when the emitter passes one). The state emits each event once per change,
after the change is complete, and never for a refused or empty change.

Written here rather than taken from napari (``napari.utils.events``) so that the state modules depend on
numpy and the library only: napari would bring Qt, vispy and pydantic with it. No Qt: these callbacks run
synchronously, in the thread that changed the state (the GUI thread in the app).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["Event", "EventEmitter", "EmitterGroup", "Evented"]


@dataclass(frozen=True)
class Event:
    """One change: ``type`` (the event's name), ``source`` (the object that changed), ``value`` (its new
    value, or None when the event does not carry one)."""

    type: str
    source: Any
    value: Any = None


class _Callbacks:
    """Connected callbacks and a blocking counter: what an event and a group of events share."""

    def __init__(self) -> None:
        self._callbacks: list[Callable[[Event], Any]] = []
        self._blocked = 0

    def connect(self, callback: Callable[[Event], Any]) -> Callable[[Event], Any]:
        """Call ``callback(event)`` on each emit; returns it (usable as a decorator). Connecting the same
        callback twice has no effect."""
        if not callable(callback):
            raise TypeError(f"event callback must be callable, got {callback!r}")
        if callback not in self._callbacks:
            self._callbacks.append(callback)
        return callback

    def disconnect(self, callback: Callable[[Event], Any] | None = None) -> None:
        """Stop calling ``callback`` (all callbacks when None); unknown callbacks are ignored."""
        if callback is None:
            self._callbacks.clear()
        elif callback in self._callbacks:
            self._callbacks.remove(callback)

    @property
    def callbacks(self) -> tuple:
        return tuple(self._callbacks)

    @contextlib.contextmanager
    def blocker(self):
        """Inside the ``with`` block nothing is emitted (nothing is queued for later)."""
        self._blocked += 1
        try:
            yield self
        finally:
            self._blocked -= 1


class EventEmitter(_Callbacks):
    """One named event: callbacks connected with :meth:`connect` are called, in the order connected,
    with an :class:`Event` on each :meth:`emit`."""

    def __init__(self, source, name: str, group: "EmitterGroup | None" = None):
        super().__init__()
        self.source = source
        self.name = name
        self._group = group

    def emit(self, value: Any = None) -> Event | None:
        """Tell every callback (then the group's) that the event happened; returns the :class:`Event`, or
        None when blocked."""
        if self._blocked or (self._group is not None and self._group._blocked):
            return None
        event = Event(self.name, self.source, value)
        for cb in list(self._callbacks):
            cb(event)
        if self._group is not None:
            for cb in list(self._group._callbacks):
                cb(event)
        return event


class EmitterGroup(_Callbacks):
    """The named events of one object: ``group.NAME`` is that event's :class:`EventEmitter`;
    :meth:`connect` on the group hears all of them (after the event's own callbacks); blocking the group
    blocks every event of it."""

    def __init__(self, source, names):
        clash = [n for n in names if n.startswith("_") or hasattr(EmitterGroup, n)]
        if clash:
            raise ValueError(f"event names {clash} are taken by EmitterGroup's own attributes")
        super().__init__()
        self._source = source
        self._emitters = {name: EventEmitter(source, name, self) for name in names}

    def __getattr__(self, name: str) -> EventEmitter:
        try:
            return self.__dict__["_emitters"][name]
        except KeyError:
            raise AttributeError(f"no event {name!r}; events: {', '.join(self.__dict__.get('_emitters', {}))}") \
                from None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._emitters)

    def disconnect(self, callback: Callable[[Event], Any] | None = None) -> None:
        """Disconnect ``callback`` from the group and from every event (everything when None)."""
        super().disconnect(callback)
        for em in self._emitters.values():
            em.disconnect(callback)


class Evented:
    """Base of the state classes: ``self.events`` is an :class:`EmitterGroup` of the class's ``EVENTS``."""

    EVENTS: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.events = EmitterGroup(self, self.EVENTS)
