"""Writing files so that a crash never leaves a torn one: the one definition.

Every file faultbed writes (recordings, score files, Teachers, Students, checkpoints,
datasets, reports, figures) goes through :func:`atomic_path`: the content is written to
a hidden temporary file in the target's folder, ``.<name>.<pid>.<random>.tmp``, which is
then renamed onto the target (``os.replace`` is atomic on POSIX). A reader sees the old
file or the complete new one, never half of one; a writer killed half-way leaves at
most a hidden temporary file whose name says which process wrote it, so that
:func:`remove_stale_temp_files` can tell it from a live writer's. New files get the mode
``open()`` would give them (``0o666`` less the umask): ``mkstemp``'s ``0600`` would hide
a shared dataset from the rest of the team.

A folder that one process must own while it writes (an online run's output, a dataset
being built) is held with :class:`FolderLock`, an OS lock that dies with its holder.

This module imports nothing of faultbed's, so every layer may use it.

Examples
--------
>>> import tempfile
>>> from pathlib import Path
>>> folder = Path(tempfile.mkdtemp())
>>> write_text(folder / "a.txt", "hello")
PosixPath('...a.txt')
>>> (folder / "a.txt").read_text(), sorted(p.name for p in folder.iterdir())
('hello', ['a.txt'])
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "atomic_path",
    "ensure_writable_dir",
    "file_mode",
    "fsync_dir",
    "remove_stale_temp_files",
    "temp_name_prefix",
    "write_bytes",
    "write_text",
]

_TEMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[^.]+\.tmp$")


def file_mode() -> int:
    """Mode of a new file under the current umask (``0o666 & ~umask``)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def temp_name_prefix(path: str | os.PathLike, pid: int | None = None) -> str:
    """Prefix of the temporary files that stand for ``path`` while being written.

    Examples
    --------
    >>> temp_name_prefix(Path("out/a.parquet"), 42)
    '.a.parquet.42.'
    """
    return f".{Path(path).name}.{os.getpid() if pid is None else pid}."


def fsync_dir(path: str | os.PathLike) -> None:
    """Flush a folder's entries (a rename inside it) to disk, where the OS allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # some filesystems do not open directories; the rename still holds
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(
    path: str | os.PathLike, *, what: str = "the file", durable: bool = False
) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    Parameters
    ----------
    path : path-like
        The file to write. Its folder must exist.
    what : str
        What the file is, for error messages (``"the Student"``).
    durable : bool
        Also ``fsync`` the file before and its folder after the rename, so that the new
        content survives a power cut (checkpoints, datasets).

    Raises
    ------
    OSError
        One line naming ``path`` when the folder is missing or the file cannot be
        written. On any failure (Ctrl-C and SIGTERM included) the temporary file is
        removed and an existing ``path`` is left untouched.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OSError(f"{path}: folder {folder} does not exist")
    try:
        fd, name = tempfile.mkstemp(prefix=temp_name_prefix(path), suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OSError(f"{path}: cannot write {what} there ({exc.strerror or exc})") from None
    tmp = Path(name)
    try:
        os.fchmod(fd, file_mode())
    finally:
        os.close(fd)
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not str(exc).startswith(str(path)):
            raise OSError(f"{path}: cannot write {what} ({exc.strerror or exc})") from None
        raise
    if durable:
        fsync_dir(folder)


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create the folder ``path`` if needed and check that files can be written into it.

    Raises
    ------
    OSError
        One line naming the folder, when it cannot be created or written.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".faultbed-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"{path}: cannot write there ({exc.strerror or exc})") from None
    return path


def write_bytes(
    path: str | os.PathLike, data: bytes, *, what: str = "the file", durable: bool = True
) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`); returns the path."""
    path = Path(path)
    with atomic_path(path, what=what, durable=durable) as tmp:
        tmp.write_bytes(data)
    return path


def write_text(
    path: str | os.PathLike, text: str, *, what: str = "the file", durable: bool = True
) -> Path:
    """UTF-8 text version of :func:`write_bytes`."""
    return write_bytes(path, text.encode("utf-8"), what=what, durable=durable)


def remove_stale_temp_files(
    folder: str | os.PathLike, names: Iterable[str], pids: Iterable[int] | None = None
) -> list[Path]:
    """Remove temporary files for ``names`` in ``folder`` that no live process writes.

    A temporary file is ``.<name>.<pid>.<random>.tmp`` (:func:`temp_name_prefix`). With
    ``pids`` only files of those (stopped) writers are removed; without, files whose
    writer no longer exists. Returns the files removed.
    """
    wanted = set(names)
    only = None if pids is None else set(pids)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry.name)
        if m is None or m["name"] not in wanted:
            continue
        pid = int(m["pid"])
        if (only is not None and pid not in only) or (only is None and _alive(pid)):
            continue
        try:
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except FileNotFoundError:
            pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


class FolderLock:
    """An exclusive OS lock on a run's folder, held for the life of the run.

    ``flock`` on a small lock file in the folder (which holds the owner's pid, for the
    message). The kernel releases the lock when the process ends in any way, ``kill -9``
    included, so a lock is never stale and never needs breaking by hand. The file
    descriptor is not inherited by child processes.

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> a, b = FolderLock(f"{d}/.lock"), FolderLock(f"{d}/.lock")
    >>> a.acquire()
    >>> try:
    ...     b.acquire()
    ... except ValueError as e:
    ...     print(str(e).split(":")[1].strip())
    in use by another faultbed process (pid ...
    >>> a.release(); b.acquire(); b.release()
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock now, or refuse.

        Raises
        ------
        ValueError
            When another live process holds it (one line naming the folder and pid).
        OSError
            When the lock file cannot be created.
        """
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise OSError(f"{self.path}: cannot create the lock ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise OSError(f"{self.path}: cannot lock ({exc.strerror or exc})") from None
            try:
                owner = self.path.read_text().strip() or "?"
            except OSError:
                owner = "?"
            raise ValueError(
                f"{self.path.parent}: in use by another faultbed process (pid {owner}); "
                "wait for it to end or use another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        """Give the lock back (the file stays; an unlocked file means nothing)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
