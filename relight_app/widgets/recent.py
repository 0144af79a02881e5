"""File > Open Recent: the last :data:`MAX_RECENT` files opened, kept in the app's ``QSettings``."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings

__all__ = ["RecentFiles", "MAX_RECENT", "RECENT_KEY"]

#: Entries in File > Open Recent.
MAX_RECENT = 8
RECENT_KEY = "recent_files"


class RecentFiles:
    """The recent files in ``settings`` (None: none are kept), newest first; :meth:`fill` lists them in a
    menu whose entries call ``open_path(path)``."""

    def __init__(self, settings: QSettings | None, open_path):
        self.settings = settings
        self.open_path = open_path

    def files(self) -> list[str]:
        if self.settings is None:
            return []
        value = self.settings.value(RECENT_KEY, [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])][:MAX_RECENT]

    def set(self, paths: list[str]) -> None:
        if self.settings is not None:
            self.settings.setValue(RECENT_KEY, paths[:MAX_RECENT])
            self.settings.sync()

    def add(self, path) -> None:
        p = str(Path(path).resolve())
        self.set([p] + [q for q in self.files() if q != p])

    def fill(self, menu) -> None:
        """Replace ``menu``'s entries by the recent files ("(none)" when there are none) and "Clear list"."""
        menu.clear()
        paths = self.files()
        for i, p in enumerate(paths):
            act = menu.addAction(f"&{i + 1} {Path(p).name}")
            act.setToolTip(p)
            act.triggered.connect(lambda checked=False, p=p: self.open_path(p))
        if not paths:
            menu.addAction("(none)").setEnabled(False)
        else:
            menu.addSeparator()
            menu.addAction("Clear list").triggered.connect(lambda: self.set([]))
