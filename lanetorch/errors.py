"""Errors a user can act on: each message names the file and the problem."""

import errno


class InputError(ValueError):
    """Bad input (corrupt file, missing topic, unknown encoding, wrong-sized frame, NaN)."""


class OutputError(OSError):
    """An output could not be written or does not read back (disk full, read-only folder,
    a video the encoder could not finish); the message names the file."""


_HINTS = {errno.ENOSPC: " (the disk is full)", errno.EDQUOT: " (disk quota exceeded)",
          errno.EFBIG: " (file size limit reached)"}


def describe_os_error(exc: OSError) -> str:
    """``<path>: <reason>`` of an OSError, with a hint for the usual causes."""
    reason = (exc.strerror or str(exc) or type(exc).__name__) + _HINTS.get(exc.errno, "")
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    return f"{' -> '.join(paths)}: {reason}" if paths else reason


def describe_error(exc: BaseException) -> str:
    """One line for any exception met while handling one input."""
    if isinstance(exc, InputError):
        return str(exc)
    if isinstance(exc, OSError):
        return describe_os_error(exc)
    if isinstance(exc, MemoryError):
        return "out of memory"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
