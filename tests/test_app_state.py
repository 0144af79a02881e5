"""The desktop app's Qt-free state (relight_app.state): the evented base, ViewerState's events, and the
state modules importing without PySide6 or moderngl."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from relight_app.state.events import Evented, Signal, SignalGroup, emits_changes, same
from relight_app.state.viewer import ViewerState
from solver.errors import RelightError
from solver.landmarks import Face


class _ThingEvents(SignalGroup):
    size = Signal(int)
    colour = Signal(object)


class _Thing(Evented):
    Events = _ThingEvents

    def __init__(self):
        super().__init__()
        self.size, self.colour = 1, np.zeros(3)

    def _observed(self):
        return {"size": self.size, "colour": self.colour.copy()}

    @emits_changes
    def set(self, size=None, colour=None):
        if size is not None and size < 0:
            raise ValueError("size must be >= 0")
        if size is not None:
            self.size = size
        if colour is not None:
            self.colour = np.asarray(colour, dtype=float)
            self.set(size=self.size)                 # a nested change emits nothing itself


def test_events_connect_emit_disconnect_block():
    """The psygnal groups of the state: one signal per value, emitted once per real change, after it."""
    t = _Thing()
    got, everything = [], []

    def cb(value):
        got.append((value, t.size))

    t.events.size.connect(cb)
    t.events.all.connect(lambda info: everything.append((info.signal.name, info.args)))
    assert t.events.instance is t
    t.set(size=3)
    assert got == [(3, 3)] and everything == [("size", (3,))]   # once, after the change, the new value
    t.set(size=3)                                    # no change, no signal
    with pytest.raises(ValueError):
        t.set(size=-1)                               # refused: no signal
    t.set(colour=(1, 0, 0))                          # only what changed; the nested set emits nothing
    assert len(got) == 1 and [name for name, _ in everything] == ["size", "colour"]
    t.set(colour=(1, 0, 0))                          # equal arrays: no change
    t.set(size=4, colour=(0, 1, 0))                  # both, each once, in _observed order
    assert [name for name, _ in everything] == ["size", "colour", "size", "colour"]
    with t.events.size.blocked():
        t.set(size=5)
    with t.events.blocked():
        t.set(colour=(0, 0, 1))
    assert len(got) == 2 and len(everything) == 4
    t.events.size.disconnect(cb)
    t.set(size=6)
    assert len(got) == 2 and len(everything) == 5
    assert set(t.events) == {"size", "colour"}
    with pytest.raises(AttributeError):
        t.events.weight
    with pytest.raises(TypeError):
        t.events.size.connect("not callable")
    assert same(None, None) and not same(None, 0) and same(np.ones(2), np.ones(2)) and not same(np.ones(2), 1.0)


def _faces(n=2):
    rng = np.random.default_rng(3)
    return [Face(box=(10 + 60 * i, 10, 50 + 60 * i, 50), landmarks=rng.uniform(10, 50, size=(68, 2)) + 60 * i)
            for i in range(n)]


def test_viewer_state_emits_one_event_per_change():
    st = ViewerState()
    log = []
    st.events.all.connect(lambda info: log.append(info.signal.name))
    st.lighting.events.all.connect(lambda info: log.append("lighting." + info.signal.name))
    landmarks = []
    st.events.landmarks.connect(lambda value: landmarks.append((value.copy(), st.landmarks.copy())))
    gen = st.set_image(np.zeros((100, 200), np.float32), None)
    assert log == ["image"]                          # the lighting had no source and still has none
    faces = _faces(2)
    assert not st.set_faces(gen - 1, faces) and log[-1] == "image"       # stale: nothing changes
    assert st.set_faces(gen, faces) and log[-1] == "faces"
    log.clear()
    assert st.move_landmark(3, 1.5, 2.5)
    assert not st.move_landmark(3, 1.5, 2.5)                                 # same place: no event
    assert st.pick_face(1) and st.undo() and st.reset_landmarks() and st.undo() and st.redo()
    assert log == ["landmarks"] * 6
    new, seen = landmarks[0]
    assert tuple(new[3]) == (1.5, 2.5) and np.array_equal(new, seen)        # subscribers see the new value
    with pytest.raises(RelightError):
        st.set_landmarks(np.zeros((5, 2)))
    assert len(log) == 6                                                      # refused: no event
    log.clear()
    sid = st.request_solve()
    g, s, _, _ = st.begin_solve(sid)
    assert st.set_progress(g, s, "pose", 0.25)
    assert not st.set_progress(g, s - 1, "pose", 0.5)
    assert st.cancel_solve()
    assert log == ["solve", "solve", "progress", "solve"]
    log.clear()
    st.set_view("original")
    st.set_view("original")
    st.set_split(0.25)
    st.set_split(0.25)
    assert log == ["view", "split"]
    assert st.frame_args() is None                                            # nothing to render before a solve


_IMPORT_CHILD = """
import json, sys
import relight_app.state, relight_app.state.viewer, relight_app.state.lighting, relight_app.state.events
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("PySide6", "moderngl"))))
"""


def test_state_imports_without_qt_or_gl():
    """In a fresh interpreter the state modules load neither PySide6 nor moderngl."""
    r = subprocess.run([sys.executable, "-c", _IMPORT_CHILD], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
