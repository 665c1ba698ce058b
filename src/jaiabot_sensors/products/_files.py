"""Writing a product file so that a failure never costs the old one (issue 15.10).

:func:`replacing` gives a temporary name beside the target to write to; when
the writer is done the file is fsync'ed and renamed over the target in one
step (``os.replace``), and the directory fsync'ed. If anything fails the
temporary file is removed and the target is as it was. A replaced file keeps
its permission bits (not its owner, nor its other hard links). Only a new
path or an existing regular file is replaced: a device, a pipe, a directory
or a symbolic link at the target is refused (:func:`check_replaceable`),
never turned into a regular file.

:func:`named_error` turns what a writer raised into an :class:`OSError` that
says what happened: NetCDF reports a full disk as ``NetCDF: HDF error`` or
"Permission denied"; when the file system has no space left it is named
``ENOSPC``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import uuid
from collections.abc import Iterator
from pathlib import Path

__all__ = ["check_replaceable", "describe", "named_error", "replacing"]


def check_replaceable(path: Path) -> None:
    """Raise :class:`FileExistsError` unless ``path`` is new or a regular file."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISREG(mode):
        return
    kind = (
        "a symbolic link"
        if stat.S_ISLNK(mode)
        else "a directory"
        if stat.S_ISDIR(mode)
        else "a device"
        if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
        else "a pipe (FIFO)"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "not a regular file"
    )
    raise FileExistsError(
        errno.EEXIST,
        f"is {kind}; a product is written to a new file or replaces a regular one",
        str(path),
    )


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path``; written, it replaces ``path`` atomically.

    Raises:
        FileExistsError: ``path`` is not new nor a regular file.
        OSError: the temporary file cannot be made, written or renamed (the
            old ``path`` is then untouched and the temporary file removed).
    """
    check_replaceable(path)
    try:
        mode: int | None = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        mode = None
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    # 0o666 and the umask, as a plain open() would give a new file.
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
    try:
        yield tmp
        if mode is not None:  # a replaced file keeps its permissions, as open("w") would
            os.chmod(tmp, mode)
        fd = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
        try:
            os.fsync(fd)  # a full disk may say so only here
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    with contextlib.suppress(OSError):  # the rename itself to disk; not every FS can
        dfd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def _disk_full(directory: Path) -> bool:
    try:
        st = os.statvfs(directory)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < 64 * 1024 or (st.f_files > 0 and st.f_favail == 0)


def named_error(exc: BaseException, path: Path) -> OSError:
    """What writing ``path`` failed with, as an OSError that names a full disk."""
    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
        return exc
    if _disk_full(path.parent):
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    if isinstance(exc, OSError):
        return exc
    return OSError(errno.EIO, f"{type(exc).__name__}: {exc}", str(path))


def describe(exc: OSError) -> str:
    """``no space left on device (ENOSPC)``: the reason, with its errno name."""
    name = errno.errorcode.get(exc.errno or 0)
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason = "no space left on device"
    return f"{reason} ({name})" if name else reason
