"""The CLI's last line of defence: whatever goes wrong reaches the user as one line.

``run_command(args)`` runs a parsed sub-command and turns every exception into a message
and an exit code:

========================================  ==========================================  ====
exception                                  what the user sees                          exit
========================================  ==========================================  ====
:class:`~lanetorch.errors.InputError`      ``error: <file>: <problem>``                2
(checkpoint, calibration, labels, ...)
``UnicodeDecodeError``                     ``error: <file>: not UTF-8 text ...``       2
``OSError`` (disk full, permission, not    ``error: <path>: <reason>``                 1
a folder, read-only file system)
``MemoryError``                            ``error: out of memory ...``                1
``BrokenPipeError`` (``| head``)           nothing                                     141
``KeyboardInterrupt``                      ``interrupted``                             130
anything else (a bug)                      ``error: internal error: <type>: <text>``   1
========================================  ==========================================  ====

A traceback is printed only with ``--debug`` or ``LANETORCH_DEBUG=1``. Nothing here imports
torch: the handler is part of the CLI's start-up.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import traceback

from lanetorch.errors import InputError, describe_os_error

# OpenCV reads its decoders' pixel limit when it is imported, and the commands import it
# after this module: an image bigger than a camera's is refused instead of filling memory
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(2**27))

DEBUG_ENV = "LANETORCH_DEBUG"
EXIT_BAD_INPUT = 2
EXIT_FAILED = 1
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a writer whose reader left
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


def add_debug_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", default=False,
                        help=f"print the traceback of an error ({DEBUG_ENV}=1 does the same)")


def debug_enabled(args: argparse.Namespace | None = None) -> bool:
    if args is not None and getattr(args, "debug", False):
        return True
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def describe(exc: BaseException) -> tuple[str, int]:
    """The one-line message and the exit code for an exception."""
    if isinstance(exc, InputError):
        return str(exc), EXIT_BAD_INPUT
    if isinstance(exc, UnicodeDecodeError):
        return (f"an input is not UTF-8 text ({exc.reason} at byte {exc.start})",
                EXIT_BAD_INPUT)
    if isinstance(exc, OSError):
        return describe_os_error(exc), EXIT_FAILED
    if isinstance(exc, MemoryError):
        return "out of memory (try a smaller --batch-size or smaller frames)", EXIT_FAILED
    if isinstance(exc, RecursionError):
        return "input is nested too deeply to read", EXIT_BAD_INPUT
    text = str(exc).strip().splitlines()
    return (f"internal error: {type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
            + " (run with --debug for the traceback)", EXIT_FAILED)


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the interpreter's final flush
    does not raise again ("Exception ignored ... BrokenPipeError")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def quiet_native_libraries() -> None:
    """Keep FFmpeg's and OpenCV's own log lines ("[mjpeg @ 0x...] overread 8") off the
    terminal: they name no file, and each problem they report reaches the user as one of
    our lines naming it. ``--debug`` keeps them."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    cv2 = sys.modules.get("cv2")
    with contextlib.suppress(Exception):
        if cv2 is not None:
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


class _Terminated(BaseException):
    """SIGTERM, raised where the process is, so that every ``finally`` runs."""


def _printable_streams() -> None:
    """File names that are not valid UTF-8 are printed with escapes instead of raising."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.reconfigure(errors="backslashreplace")


def _terminate_cleanly() -> None:
    """SIGTERM (``kill``, a job scheduler) unwinds like Ctrl-C: temporary files are removed
    and finished work is kept, instead of the process vanishing mid-write."""
    import signal

    def handler(signum, frame):
        raise _Terminated

    with contextlib.suppress(ValueError, OSError):  # not the main thread: leave it
        signal.signal(signal.SIGTERM, handler)


def run_command(args: argparse.Namespace) -> int:
    """Run ``args._run(args)``; every exception becomes one line on stderr and a code."""
    debug = debug_enabled(args)
    if not debug:
        quiet_native_libraries()
    _printable_streams()
    _terminate_cleanly()
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows up here for buffered output
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Terminated:
        with contextlib.suppress(OSError, ValueError):
            print("terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - the point of this function
        message, code = describe(exc)
        if debug:
            traceback.print_exc()
        try:
            print(f"error: {message}", file=sys.stderr)
        except (OSError, ValueError):
            pass
        return code
