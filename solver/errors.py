"""Exception types a user sees. Every message is one line that says what is wrong and with what."""


class RelightError(Exception):
    """Base class of relight's user-facing errors."""


class ImageError(RelightError):
    """An image could not be read or written (missing, not an image, corrupt, too large, ...)."""


class ModelError(RelightError):
    """A face model could not be built or loaded."""


class Cancelled(Exception):
    """Raised by a progress callback to stop a running :func:`solver.decompose` (not an error)."""


class LightingError(RelightError, ValueError):
    """Lighting coefficients that are not a finite (9,), (9, 1) or (9, 3) array of numbers."""


def one_line(exc: BaseException) -> str:
    """The one-line message a user sees for an exception.

    Parameters
    ----------
    exc : BaseException
        Any exception.

    Returns
    -------
    str
        Its text with whitespace runs (newlines included) collapsed to single spaces, or its class name
        when it has no text.
    """
    return " ".join(str(exc).split()) or type(exc).__name__
