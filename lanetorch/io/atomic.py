"""Write outputs under a temporary name and rename when complete, so a crash or a bad
input never leaves a half-written file behind.

Temporary names are ``.<stem>.<tag>.<random>.tmp<suffix>`` beside the target, where the tag
names the writing process (``lt<pid>-<start>-<host>``). A run killed outright (kill -9, a
power cut) cannot remove its temporaries; :func:`remove_stale_temporaries` removes those
of processes of this machine that are gone, and is called by each run in each folder it
writes, before writing. Another live run's temporaries (on this or another machine sharing
the folder) are left alone.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from lanetorch.errors import OutputError

# temporaries in the format of earlier versions (no process tag) count as stale after this
LEGACY_STALE_S = 3600.0
_TAG_RE = re.compile(r"\.lt(?P<pid>\d+)-(?P<start>\d+)-(?P<host>[0-9a-f]{8})\.[^.]+\.tmp")
_LEGACY_RE = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp")


def _host() -> str:
    return hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]


def _start_ticks(pid: int) -> int:
    """When process ``pid`` started (clock ticks since boot; 0 where /proc is absent), so
    that a new process that reuses a dead one's pid is not taken for it."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat[stat.rindex(")") + 2:].split()[19])
    except (OSError, ValueError, IndexError):
        return 0


def process_tag() -> str:
    """The tag of this process in temporary names."""
    return f"lt{os.getpid()}-{_start_ticks(os.getpid())}-{_host()}"


def _alive(pid: int, start: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists, another user's
    return start == 0 or _start_ticks(pid) in (0, start)


def is_stale_temporary(path: Path, now: float | None = None) -> bool:
    """A temporary of a process of this machine that has ended (or of an old version,
    older than :data:`LEGACY_STALE_S`)."""
    name = path.name
    if not name.startswith(".") or ".tmp" not in name:
        return False
    m = _TAG_RE.search(name)
    if m:
        return m["host"] == _host() and not _alive(int(m["pid"]), int(m["start"]))
    if _LEGACY_RE.match(name):
        try:
            age = (now or time.time()) - path.lstat().st_mtime
        except OSError:
            return False
        return age > LEGACY_STALE_S
    return False


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporaries that killed runs left in ``folder`` (not below it); returns
    what was removed. A folder that cannot be listed is left as it is."""
    folder = Path(folder)
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    now = time.time()
    for p in entries:
        if is_stale_temporary(p, now):
            with contextlib.suppress(OSError):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed.append(p)
    return removed


def _check_target(path: Path) -> None:
    """Refuse to write over a folder or over what is not a regular file: renaming onto a
    device (``/dev/null``) or a pipe would replace it."""
    if path.is_dir():
        raise IsADirectoryError(21, "is a folder, cannot write a file there", str(path))
    if os.path.lexists(path) and not os.path.islink(path) and not path.is_file():
        raise OutputError(1, "is not a regular file (a device or a pipe); it is not "
                          "replaced", str(path))


def temporary_name(path: Path, suffix: str | None = None) -> tuple[str, str]:
    """(prefix, suffix) for ``tempfile`` beside ``path``."""
    suffix = path.suffix if suffix is None else suffix
    return f".{path.stem}.{process_tag()}.", f".tmp{suffix}"


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success,
    delete it on error.

    ``suffix`` defaults to the target's own (OpenCV picks a video codec by extension).

    Example:
        >>> with atomic_path("out/lanes.jsonl") as tmp:  # doctest: +SKIP
        ...     tmp.write_text("{}\\n")
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _check_target(path)
    prefix, tmp_suffix = temporary_name(path, suffix)
    fd, tmp_name = tempfile.mkstemp(prefix=prefix, suffix=tmp_suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        # mkstemp creates 0600; outputs get the usual permissions of a new file
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class AtomicGroup:
    """Several outputs that appear together or not at all: :meth:`path` hands out a
    temporary beside each target; :meth:`commit` renames them all; leaving the ``with``
    block without a commit (an error, a failed check) removes them all.

    Example:
        >>> with AtomicGroup() as group:  # doctest: +SKIP
        ...     group.path("out/a.mp4").write_bytes(a)
        ...     group.path("out/lanes.jsonl").write_text(lines)
        ...     group.commit()
    """

    def __init__(self, make_folders: bool = True) -> None:
        self._items: list[tuple[Path, Path]] = []
        self.committed = False
        # False: a missing folder is an error, not made again (a writer process whose
        # caller died and removed it must not bring it back)
        self.make_folders = make_folders

    def path(self, target: str | Path, suffix: str | None = None) -> Path:
        target = Path(target)
        if self.make_folders:
            target.parent.mkdir(parents=True, exist_ok=True)
        _check_target(target)
        prefix, tmp_suffix = temporary_name(target, suffix)
        fd, tmp_name = tempfile.mkstemp(prefix=prefix, suffix=tmp_suffix, dir=target.parent)
        os.close(fd)
        tmp = Path(tmp_name)
        self._items.append((tmp, target))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        return tmp

    def discard(self, tmp: Path) -> None:
        """Leave one output out (removed now, never renamed)."""
        self._items = [(t, target) for t, target in self._items if t != tmp]
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()

    def commit(self) -> None:
        for tmp, target in self._items:
            os.replace(tmp, target)
        self.committed = True

    def commit_on_success(self, exc_type, exc, tb) -> bool:
        """For ``ExitStack.push``, after the writers' own exits: commit unless something,
        a writer's final check included, raised."""
        if exc_type is None:
            self.commit()
        return False

    def __enter__(self) -> AtomicGroup:
        return self

    def __exit__(self, *exc) -> None:
        for tmp, _ in self._items:
            with contextlib.suppress(FileNotFoundError):
                if tmp.is_dir():
                    shutil.rmtree(tmp)
                else:
                    tmp.unlink()


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def prepare_output_folder(path: str | Path, what: str = "--out") -> Path:
    """Create ``path`` (and its parents) and make sure a file can be written in it, before
    any work is done; :class:`~lanetorch.errors.InputError` naming it otherwise."""
    from lanetorch.errors import InputError

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{what} {p}: cannot create the folder: {exc.strerror or exc}"
                         ) from exc
    try:
        fd, probe = tempfile.mkstemp(prefix=f".probe.{process_tag()}.", suffix=".tmp", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{what} {p}: cannot write there: {exc.strerror or exc}") from exc
    return p


def check_output_file(path: str | Path, what: str = "--out") -> Path:
    """Make sure the file ``path`` can be written (its folder exists or can be made, is
    writable, and ``path`` is not a folder), before any work is done."""
    from lanetorch.errors import InputError

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} {p}: is a folder; give a file name")
    if os.path.lexists(p) and not os.path.islink(p) and not p.is_file():
        raise InputError(f"{what} {p}: is not a regular file (a device or a pipe); give a "
                         "file name")
    if p.name in ("", ".", ".."):
        raise InputError(f"{what} {p}: give a file name")
    prepare_output_folder(p.parent if str(p.parent) else Path("."), what=f"{what} {p}: folder")
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{what} {p}: exists and cannot be overwritten (read-only)")
    return p
