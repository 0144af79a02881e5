"""Helpers shared by the command-line tests."""

import subprocess
import sys


def run_cli(*args, cwd=None):
    """Run ``relight ARGS`` in a subprocess (this interpreter); returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "relight_app.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def one_line_error(r) -> bool:
    """Whether a failed run printed exactly one ``relight: error:`` line and no traceback."""
    lines = r.stderr.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("relight: error:") and "Traceback" not in r.stderr
