"""Benchmark: the desktop app's event loop while a real solve runs -- the gaps between a 10 ms timer's ticks.

    python benchmarks/responsiveness.py [--runs N] [--photo PATH] [--json OUT]

The window (``QT_QPA_PLATFORM=offscreen``) opens the photo (default ``portraits/obama.jpg``, 910 x 1137),
waits for its landmarks, then times the solve (the library's default method) with a 10 ms ``QTimer``
running on the GUI thread: the longest and median gap between ticks from the solve's start to its
end, ``--runs`` times (default 3; the photo is opened afresh each time). A window frozen by the solve would show
one gap of the solve's length (seconds); the goal (issue 20) is a longest gap <= 250 ms. The test
(tests/test_app_solve.py) asserts what this means without a duration: the solve runs off the GUI thread
and the timer's ticks arrive while it runs. Writes ``benchmarks/results/responsiveness.json`` with the
load average (on the shared 2-core machine the figures are noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
PHOTO = Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared")) / "data" / "portraits" / "obama.jpg"
GOAL_MAX_GAP_S = 0.25


def one_solve(window, photo: Path) -> dict:
    from PySide6.QtCore import QTimer

    if not (window.open_path(str(photo)) and window.wait_for_detection(120_000)):
        raise SystemExit(f"could not open {photo}: {window.status_text()}")
    ticks, ended = [], []
    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    window.solve_done.connect(lambda g: ended.append(time.perf_counter()))
    timer.start()
    t0 = time.perf_counter()
    if not window.wait_until_idle(300_000) or not window.state.solved:
        raise SystemExit(f"the solve did not finish: {window.status_text()}")
    timer.stop()
    window.solve_done.disconnect()
    during = [t for t in ticks if t <= ended[0]]
    gaps = [b - a for a, b in zip([t0] + during, during + [ended[0]])]
    return {"solve_s": round(ended[0] - t0, 3), "ticks": len(during), "max_gap_ms": round(max(gaps) * 1000, 1),
            "median_gap_ms": round(statistics.median(gaps) * 1000, 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--photo", type=Path, default=PHOTO)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "responsiveness.json")
    args = ap.parse_args(argv)
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    settings = tempfile.TemporaryDirectory()            # never the user's real settings
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, settings.name)
    from relight_app import gui

    load_before = os.getloadavg()
    window = gui.MainWindow(interactive=True)
    window.state.method = None                          # the library's default method
    window.show()
    runs = []
    for i in range(args.runs):
        runs.append(one_solve(window, args.photo))
        print(f"run {i + 1}: solve {runs[-1]['solve_s']:.2f} s, {runs[-1]['ticks']} ticks, longest gap "
              f"{runs[-1]['max_gap_ms']:.0f} ms, median {runs[-1]['median_gap_ms']:.1f} ms")
    window.close()
    app.processEvents()
    worst = max(r["max_gap_ms"] for r in runs)
    record = {"benchmark": "responsiveness",
              "command": "python benchmarks/responsiveness.py " + " ".join(argv or sys.argv[1:]),
              "photo": args.photo.name, "timer_interval_ms": 10,
              "machine": {"cores": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform()},
              "load_average_before": [round(x, 2) for x in load_before],
              "load_average_after": [round(x, 2) for x in os.getloadavg()],
              "goal_max_gap_ms": GOAL_MAX_GAP_S * 1000, "worst_max_gap_ms": worst,
              "goal_met": worst <= GOAL_MAX_GAP_S * 1000,
              "note": "gaps between 10 ms timer ticks on the GUI thread during a solve (noisy on a shared machine)",
              "runs": runs}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.json} (load average {record['load_average_before']} -> {record['load_average_after']})")
    settings.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
