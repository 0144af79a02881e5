"""Atomic file writes: the one way relight writes any output file (images, models, JSON, projects).

:func:`atomic_write_bytes` writes to a temporary file beside the target, fsyncs it and renames it over the
target, so a reader never sees a partial file and a failure leaves the old file (if any) untouched;
:func:`check_target` refuses a missing folder, an existing file (without ``overwrite``) and an input the
output must never replace (:func:`same_file`). ``atomic_write_bytes`` and ``same_file`` are also importable
from :mod:`solver.io`.
"""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import suppress
from pathlib import Path

from .errors import ImageError

__all__ = ["atomic_write_bytes", "check_target", "same_file", "as_path_list"]


def as_path_list(protect) -> list[Path]:
    """``protect`` (None, one path or an iterable of paths) as a list of Paths.

    Parameters
    ----------
    protect : str, bytes, os.PathLike, iterable of them, or None
        The paths.

    Returns
    -------
    list of pathlib.Path
    """
    if protect is None:
        return []
    if isinstance(protect, (str, bytes, os.PathLike)):
        protect = (protect,)
    return [Path(os.fsdecode(p)) for p in protect]


def same_file(a, b) -> bool:
    """Whether two paths name the same file (by inode when both exist, else by resolved path).

    Parameters
    ----------
    a, b : str or os.PathLike
        The paths.

    Returns
    -------
    bool
    """
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.normcase(str(a.resolve())) == os.path.normcase(str(b.resolve()))


def check_target(target: Path, *, overwrite: bool, protect=(), error: type[Exception] = ImageError) -> None:
    """Refuse to write ``target`` unless it may be written.

    Refused when its folder is missing, it is a directory, it is the same file as one of ``protect`` (the
    inputs; even with ``overwrite``), or it exists and ``overwrite`` is false.

    Parameters
    ----------
    target : pathlib.Path
        The file to write.
    overwrite : bool
        An existing file may be replaced.
    protect : str, os.PathLike or iterable of them, optional
        Files that must never be overwritten (:func:`as_path_list`).
    error : type, optional
        The exception class raised (default :class:`ImageError`).

    Raises
    ------
    error
        With a one-line message naming ``target``.
    """
    parent = target.parent
    if not parent.is_dir():
        raise error(f"cannot write {target}: the folder {parent} does not exist")
    if target.is_dir():
        raise error(f"cannot write {target}: it is a directory")
    for source in as_path_list(protect):
        if same_file(target, source):
            raise error(f"cannot write {target}: it is the input {source}; refusing to overwrite an input")
    if target.exists() and not overwrite:
        raise error(f"cannot write {target}: the file already exists (pass overwrite=True to replace it)")


def _new_file_mode(target: Path) -> int:
    """Permissions for the written file: the replaced file's, else what ``open()`` would give."""
    with suppress(OSError):
        return stat.S_IMODE(target.stat().st_mode)
    umask = None
    with suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    umask = int(line.split()[1], 8)
    if umask is None:
        umask = os.umask(0o022)
        os.umask(umask)
    return 0o666 & ~umask


def atomic_write_bytes(target, payload: bytes, *, overwrite: bool = False,
                       error: type[Exception] = ImageError) -> None:
    """Write ``payload`` to a temporary file beside ``target``, fsync it, then rename it over ``target``.

    The one way relight writes any output file (images, models, JSON): a reader never sees a partial
    file, and a failure leaves the old file (if any) untouched. Without ``overwrite`` an existing
    ``target`` is never replaced. The file keeps a replaced file's permissions (new: ``0o666 & ~umask``).

    Parameters
    ----------
    target : str or os.PathLike
        The file written.
    payload : bytes
        Its contents (any bytes-like object).
    overwrite : bool, optional
        Replace an existing file (default False).
    error : type, optional
        The exception class raised (default :class:`ImageError`).

    Raises
    ------
    error
        When ``target`` exists without ``overwrite``, or on an OS error.
    """
    target = Path(target)
    mode = _new_file_mode(target)
    tmp: str | None = None
    try:
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp",
                                         delete=False) as fh:
            tmp = fh.name
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        if overwrite:
            os.replace(tmp, target)
        else:
            try:
                os.link(tmp, target)                   # atomic "create, never clobber"
            except FileExistsError:
                raise error(f"cannot write {target}: the file already exists "
                            f"(pass overwrite=True to replace it)") from None
            except OSError:                            # hard links unsupported here
                if target.exists():
                    raise error(f"cannot write {target}: the file already exists "
                                f"(pass overwrite=True to replace it)") from None
                os.replace(tmp, target)
            else:
                os.unlink(tmp)
        tmp = None
        if os.name == "posix":                         # make the rename itself durable
            with suppress(OSError):
                fd = os.open(target.parent, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
    except OSError as exc:
        raise error(f"cannot write {target}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            with suppress(OSError):
                os.unlink(tmp)
