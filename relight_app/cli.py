"""The ``relight`` command line.

Exit codes: 0 success, 2 usage error, 3 no face found, 4 unreadable image, 5 model error, 1 anything
else. Errors are one line on stderr; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_FACE, EXIT_IMAGE, EXIT_MODEL = 0, 1, 2, 3, 4, 5


class CLIError(Exception):
    def __init__(self, message: str, code: int = EXIT_FAIL):
        super().__init__(message)
        self.code = code


def default_yale_dir() -> Path:
    env = os.environ.get("RELIGHT_YALE")
    return Path(env) if env else Path("..") / "shared" / "data" / "CroppedYale"


def _cmd_model_info(args) -> int:
    from solver.model.face_model import load_model, shipped_model_path

    path = Path(args.file) if args.file else shipped_model_path()
    model = load_model(path)
    if args.json:
        print(json.dumps({"path": str(path), "size_bytes": path.stat().st_size, **model.meta}, indent=2))
    else:
        print(f"{path} ({path.stat().st_size / 1e6:.1f} MB)")
        print(model.summary())
    return EXIT_OK


def _cmd_model_build(args) -> int:
    from solver.model.build import build_model
    from solver.model.face_model import save_model

    out = Path(args.output)
    if out.suffix != ".npz":
        raise CLIError(f"output must end in .npz: {out}", EXIT_USAGE)
    if out.exists() and not args.overwrite:
        raise CLIError(f"{out} exists; pass --overwrite to replace it", EXIT_USAGE)
    if not out.parent.exists():
        raise CLIError(f"output folder does not exist: {out.parent}", EXIT_USAGE)
    print(f"building the face model from {args.data}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = build_model(args.data, subjects=args.subjects, scale=args.scale,
                            region_size=args.region_size, loso=not args.no_loso,
                            progress=lambda m: print(m, flush=True))
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    t = time.perf_counter()
    save_model(model, out, overwrite=args.overwrite)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t:.1f} s")
    print(model.summary())
    if args.json:
        Path(args.json).write_text(json.dumps(model.meta, indent=2))
    return EXIT_OK


def _cmd_demo(args) -> int:
    """The headless job behind ``make run`` until the desktop app exists."""
    from relight_app.demo import existing_outputs, run_demo

    found = existing_outputs(Path(args.output))
    if found and not args.overwrite:
        raise CLIError(f"{found[0]} exists; pass --overwrite to replace the demo's results", EXIT_USAGE)
    for line in run_demo(Path(args.output), overwrite=args.overwrite):
        print(line)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from solver import __version__

    p = argparse.ArgumentParser(prog="relight", description="Relight a face from a single photograph "
                                "(Wang et al., PAMI 2009).")
    p.add_argument("--version", action="version", version=f"relight {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    pm = sub.add_parser("model", help="build or describe the statistical face model")
    msub = pm.add_subparsers(dest="model_command", metavar="ACTION")
    pi = msub.add_parser("info", help="describe a model file (default: the shipped model)")
    pi.add_argument("file", nargs="?", help="model .npz (default: the model shipped with relight)")
    pi.add_argument("--json", action="store_true", help="print the metadata as JSON")
    pi.set_defaults(func=_cmd_model_info)
    pb = msub.add_parser("build", help="build a model from Extended Yale B crops by photometric stereo")
    pb.add_argument("--data", type=Path, default=default_yale_dir(),
                    help="CroppedYale folder (default: $RELIGHT_YALE or ../shared/data/CroppedYale)")
    pb.add_argument("--subjects", nargs="+", metavar="NAME", help="only these subjects (e.g. yaleB11)")
    pb.add_argument("-o", "--output", default="face_model.npz",
                    help="model file to write (default: ./face_model.npz)")
    pb.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    pb.add_argument("--scale", type=float, default=2.0 / 3.0,
                    help="canonical pixels per crop pixel (default 2/3: 112x128)")
    pb.add_argument("--region-size", type=int, default=12, help="MRF region grid size in canonical px")
    pb.add_argument("--no-loso", action="store_true", help="skip the leave-one-subject-out figures")
    pb.add_argument("--json", metavar="FILE", help="also write the metadata and figures as JSON")
    pb.set_defaults(func=_cmd_model_build)

    pd = sub.add_parser("demo", help="headless job on the bundled sample portrait (make run)")
    pd.add_argument("-o", "--output", default="out/demo", help="output folder (default out/demo)")
    pd.add_argument("--overwrite", action="store_true", help="replace files of an earlier run")
    pd.set_defaults(func=_cmd_demo)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        if args.command == "model":
            parser.parse_args(["model", "--help"])
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    from solver.errors import ImageError, ModelError, RelightError

    try:
        return func(args)
    except CLIError as exc:
        if args.debug:
            raise
        print(f"relight: error: {exc}", file=sys.stderr)
        return exc.code
    except (ImageError, ModelError, RelightError, OSError) as exc:
        if args.debug:
            raise
        code = EXIT_IMAGE if isinstance(exc, ImageError) else EXIT_MODEL if isinstance(exc, ModelError) \
            else EXIT_FAIL
        print(f"relight: error: {exc}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print("relight: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
