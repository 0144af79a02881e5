"""Helpers shared by the command-line tests: the ``relight`` command in this process or in a subprocess."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class CliResult:
    """What a ``relight`` run left: its exit code and what it printed (``subprocess.CompletedProcess``'s
    attribute names, so a test reads both alike)."""

    returncode: int
    stdout: str
    stderr: str


def call_cli(capsys, *args, cwd=None) -> CliResult:
    """Run ``relight ARGS`` in this process through :func:`relight_app.cli.main`, reading what it prints
    with pytest's ``capsys`` (anything printed before the call is dropped); ``cwd``: the working folder
    for the call."""
    from relight_app.cli import main

    capsys.readouterr()
    with contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext():
        code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return CliResult(code, out, err)


def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """Run ``python -m relight_app.cli ARGS`` in a subprocess (this interpreter), for the end-to-end tests
    (the module's ``__main__`` entry, ``--debug`` tracebacks, a whole run on a real photo)."""
    return subprocess.run([sys.executable, "-m", "relight_app.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def one_line_error(r) -> bool:
    """Whether a failed run printed exactly one ``relight: error:`` line and no traceback."""
    lines = r.stderr.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("relight: error:") and "Traceback" not in r.stderr


def unwritable_folder():
    """``(folder, reason)``: an existing folder that refuses a new file even to root (permission bits do not
    bind root, so a ``chmod 0o555`` folder is no test there): sysfs, which has no files to create (EACCES;
    EROFS where a container mounts it read-only). ``reason`` is ``os.strerror`` of the refusal, checked
    here, so the test that uses it stands on a folder that really refuses."""
    import os
    import tempfile
    from pathlib import Path

    folder = Path("/sys")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder)
    except OSError as exc:
        assert folder.is_dir() and exc.strerror, exc
        return folder, exc.strerror
    os.close(fd)
    os.unlink(tmp)
    raise AssertionError(f"{folder} accepted a new file: no unwritable folder here")
