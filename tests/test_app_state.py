"""The desktop app's Qt-free state (relight_app.state): the evented base, ViewerState's events, and the
state modules importing without PySide6 or moderngl."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from relight_app.state.events import Event, EmitterGroup, Evented
from relight_app.state.viewer import ViewerState
from solver.errors import RelightError
from solver.landmarks import Face


class _Thing(Evented):
    EVENTS = ("size", "colour")

    def __init__(self):
        super().__init__()
        self.size = 1

    def set_size(self, size):
        if size != self.size:
            self.size = size
            self.events.size.emit(size)


def test_events_connect_emit_disconnect_block():
    t = _Thing()
    got, everything = [], []
    cb = t.events.size.connect(lambda e: got.append((e.type, e.value, t.size, e.source is t)))
    t.events.connect(everything.append)
    t.events.size.connect(cb)                        # connecting twice: still called once
    t.set_size(3)
    assert got == [("size", 3, 3, True)]             # once, after the change, seeing the new value
    assert everything == [Event("size", t, 3)]
    t.set_size(3)                                    # no change, no event
    t.events.colour.emit("red")
    assert len(got) == 1 and [e.type for e in everything] == ["size", "colour"]
    with t.events.size.blocker():
        t.set_size(4)
    with t.events.blocker():
        t.events.colour.emit("blue")
    assert len(got) == 1 and len(everything) == 2
    t.events.size.disconnect(cb)
    t.events.disconnect(everything.append)
    t.set_size(5)
    assert len(got) == 1 and len(everything) == 2
    assert t.events.names == ("size", "colour")
    with pytest.raises(AttributeError, match="no event 'weight'"):
        t.events.weight
    with pytest.raises(TypeError):
        t.events.size.connect("not callable")
    with pytest.raises(ValueError, match="taken"):
        EmitterGroup(t, ("connect",))


def _faces(n=2):
    rng = np.random.default_rng(3)
    return [Face(box=(10 + 60 * i, 10, 50 + 60 * i, 50), landmarks=rng.uniform(10, 50, size=(68, 2)) + 60 * i)
            for i in range(n)]


def test_viewer_state_emits_one_event_per_change():
    st = ViewerState()
    log = []
    st.events.connect(lambda e: log.append(e.type))
    st.lighting.events.connect(lambda e: log.append("lighting." + e.type))
    landmarks = []
    st.events.landmarks.connect(lambda e: landmarks.append((e.value.copy(), st.landmarks.copy())))
    gen = st.set_image(np.zeros((100, 200), np.float32), None)
    assert log == ["lighting.source", "image"]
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
    assert log == ["view", "view"]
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
