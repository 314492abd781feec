"""The one rule for opening the files rig reads and writes, applied where they are opened.

Reading (`open_input`, `read_input`, `check_input`): every file rig reads as data or
settings (a recording, a CSV, a config, a results file, a history database) must be a
regular file. A FIFO, a device (``/dev/zero``, a serial port), a socket or a folder is
refused with one line, without blocking and without opening a device at all: a FIFO
that nobody writes to would be waited on forever, ``/dev/zero`` never ends, and opening
a serial port can reset the board behind it. A file that changes into something else
between the check and the open is caught again on the open descriptor.

Writing a whole file (`writing`): the content goes to a temporary file with a new,
unique name in the target's folder (created with ``O_EXCL``, so it never replaces a
file that exists, an input included) and is renamed onto the target only when it is
complete; on any failure (a full disk, Ctrl-C, an exception of the caller's) the
temporary file is removed and the target is as it was. A target that did not exist is
put in place without replacing anything that appeared meanwhile. A symbolic link is
followed: the file it points to is replaced and the link stays. A target that is not a
regular file is never renamed over: a character device (``/dev/null``, ``/dev/full``,
a terminal) or a FIFO is written through (opened and written; the node stays what it
was; a FIFO that no process reads is refused instead of waited on), anything else (a
block device, a socket, a folder) is refused. `open_output` opens a log that is written
as a stream (the recorder, the balance loop) by the same rule, without the temporary
file: such a log must reach the disk as it grows.

Failure modes: the reader's own error class (``error``, default `DataError`; always a
`UsageError`, exit 2) for an input that is not a regular file or is larger than the
caller's limit; the OS's `OSError` for a missing or unreadable input (each reader
words that itself); `LogPathError` naming the output for every output problem, with the
likely cause from the errno (`path_error`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import secrets
import stat
from pathlib import Path
from typing import BinaryIO, Iterator

from rig.errors import DataError, LogPathError

WRITE_THROUGH = "write-through"
"""What `output_kind` says of a target that is written through (a character device, a FIFO)."""


def special_kind(mode: int) -> str | None:
    """What a file of st_mode ``mode`` is, in words, when it is not a regular file (None if it is)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _refusal(path, kind: str, what: str) -> str:
    if kind == "a folder":
        return f"{os.fspath(path)}: a folder, not a {what} file: give the file itself"
    return (
        f"{os.fspath(path)}: {kind}, not a {what} file: rig reads {what}s only from regular files "
        "(a FIFO or a device can block or never end: copy the data into a file first)"
    )


def check_input(path: str | os.PathLike, what: str = "recording", error: type[Exception] = DataError) -> None:
    """``error`` if ``path`` exists and is not a regular file (nothing is opened); a missing
    path passes (the reader says it is missing, in its own words)."""
    try:
        st = os.stat(path)
    except OSError:
        return
    kind = special_kind(st.st_mode)
    if kind is not None:
        raise error(_refusal(path, kind, what))


def open_input(path: str | os.PathLike, what: str = "recording", error: type[Exception] = DataError) -> BinaryIO:
    """``path`` opened for reading in binary, if it is a regular file (module docstring).

    what: the file's role in messages ("recording", "config", "results"). error: the
    exception class for a refusal. A missing or unreadable file raises the OS's error.
    """
    st = os.stat(path)
    kind = special_kind(st.st_mode)
    if kind is not None:
        raise error(_refusal(path, kind, what))
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    try:
        kind = special_kind(os.fstat(fd).st_mode)
        if kind is not None:  # swapped for a FIFO or a device after the check
            raise error(_refusal(path, kind, what))
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_input(
    path: str | os.PathLike, what: str = "recording", error: type[Exception] = DataError, *, max_bytes: int | None = None
) -> bytes:
    """The whole content of the regular file ``path`` (`open_input`); ``error`` when it is
    larger than ``max_bytes`` (checked before anything is read)."""
    with open_input(path, what, error) as stream:
        size = os.fstat(stream.fileno()).st_size
        if max_bytes is not None and size > max_bytes:
            raise error(
                f"{os.fspath(path)}: {size:,} bytes, more than a {what} file can hold ({max_bytes:,} at most): "
                f"is it a {what} file?"
            )
        data = stream.read(size + 1 if max_bytes is None else max_bytes + 1)
    if max_bytes is not None and len(data) > max_bytes:  # grew while it was read
        raise error(f"{os.fspath(path)}: grew to more than {max_bytes:,} bytes while it was read: is it a {what} file?")
    return data


def output_kind(path: str | os.PathLike) -> str | None:
    """None for a regular file or a missing path (written by rename), `WRITE_THROUGH` for a
    character device or a FIFO; `LogPathError` for anything else (a block device, a
    socket, a folder): rig writes no such output."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    if stat.S_ISREG(st.st_mode):
        return None
    if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        return WRITE_THROUGH
    kind = special_kind(st.st_mode)
    if kind == "a folder":
        raise LogPathError(f"{os.fspath(path)}: is a folder; give a file name")
    raise LogPathError(f"{os.fspath(path)}: {kind}: rig never writes one (give a regular file, or a character device such as /dev/null)")


def _open_through(path: Path, shown: Path) -> BinaryIO:
    """A character device or FIFO opened for writing in place (no create, no truncate); a
    FIFO without a reader is refused (ENXIO) instead of blocking."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise LogPathError(f"{shown}: a FIFO (named pipe) that no process is reading: start the reader first") from None
        raise path_error(shown, exc) from None
    try:
        kind = special_kind(os.fstat(fd).st_mode)
        if kind not in ("a character device", "a FIFO (named pipe)"):
            raise LogPathError(f"{shown}: changed into {kind or 'a regular file'} while it was opened: give it again")
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        return os.fdopen(fd, "wb", buffering=1 << 16)
    except BaseException:
        os.close(fd)
        raise


def open_output(path: str | os.PathLike, overwrite: bool, *, shown_as: str | os.PathLike | None = None) -> BinaryIO:
    """``path`` opened to be written as a stream (a log): a new regular file (an existing
    one only with ``overwrite``, then truncated), or a character device or FIFO written
    through; anything else refused. Every OS error is a `LogPathError` naming ``shown_as``
    (default ``path``)."""
    path = Path(path)
    shown = Path(shown_as) if shown_as is not None else path
    if path.is_dir():
        raise LogPathError(f"{shown}: is a directory; give a file name ending in .mcap")
    try:
        through = output_kind(path) == WRITE_THROUGH
    except LogPathError as exc:
        raise LogPathError(str(exc).replace(os.fspath(path), os.fspath(shown), 1)) from None
    if through:
        if not overwrite:
            raise LogPathError(f"{shown}: already exists; refusing to overwrite it")
        return _open_through(path, shown)
    flags = os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        if path.is_dir():
            raise LogPathError(f"{shown}: is a directory; give a file name ending in .mcap") from None
        raise LogPathError(f"{shown}: already exists; refusing to overwrite it") from None
    except OSError as exc:
        raise path_error(shown, exc) from None
    return os.fdopen(fd, "wb", buffering=1 << 16)


@contextlib.contextmanager
def writing(path: str | os.PathLike, *, overwrite: bool = True, durable: bool = False) -> Iterator[BinaryIO]:
    """Write a whole new ``path`` (module docstring): yields a binary stream; the file is in
    place, complete, when the block ends without an exception, else untouched.

    overwrite: False refuses a target that exists (also one that appears while the block
    runs). durable: fsync before the rename, so a power cut leaves the old file or the
    whole new one. Every OS error is a `LogPathError` naming ``path`` (never the
    temporary file).
    """
    shown = Path(path)
    target = Path(os.path.realpath(path))
    if output_kind(target) == WRITE_THROUGH:
        if not overwrite:
            raise LogPathError(f"{shown}: already exists; refusing to overwrite it")
        stream = _open_through(target, shown)
        try:
            with stream:
                yield stream
                stream.flush()
        except OSError as exc:
            raise path_error(shown, exc) from None
        return
    try:
        existing = os.stat(target)
    except FileNotFoundError:
        existing = None
    except OSError as exc:
        raise path_error(shown, exc) from None
    if existing is not None and not overwrite:
        raise LogPathError(f"{shown}: already exists; refusing to overwrite it")
    temporary, stream = _new_temporary(target, shown)
    try:
        try:
            with stream:
                if existing is not None:
                    os.fchmod(stream.fileno(), stat.S_IMODE(existing.st_mode))
                yield stream
                stream.flush()
                if durable:
                    os.fsync(stream.fileno())
            _put_in_place(temporary, target, shown, overwrite)
        except OSError as exc:
            raise path_error(shown, exc) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def _new_temporary(target: Path, shown: Path) -> tuple[Path, BinaryIO]:
    """A new file with a unique name next to ``target`` (``.NAME.RANDOM.tmp``, ``O_EXCL``)."""
    for _attempt in range(100):
        temporary = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise path_error(shown, exc) from None
        return temporary, os.fdopen(fd, "wb", buffering=1 << 16)
    raise LogPathError(f"{shown}: cannot find a free temporary name in {target.parent}")  # pragma: no cover


def _put_in_place(temporary: Path, target: Path, shown: Path, overwrite: bool) -> None:
    """Rename ``temporary`` onto ``target``; without ``overwrite`` by a hard link, which
    fails rather than replace a file that appeared meanwhile."""
    if overwrite:
        os.replace(temporary, target)
        return
    try:
        os.link(temporary, target)
    except FileExistsError:
        raise LogPathError(f"{shown}: appeared while it was being written; refusing to overwrite it") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EMLINK, errno.EXDEV):
            raise
        if os.path.lexists(target):  # a file system without hard links (FAT)
            raise LogPathError(f"{shown}: appeared while it was being written; refusing to overwrite it") from None
        os.replace(temporary, target)


def path_error(path: str | os.PathLike, exc: OSError) -> LogPathError:
    """A `LogPathError` naming ``path`` and the likely cause of ``exc`` (from its errno)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if exc.errno == errno.ENOENT:
        if parent.is_dir():  # the directory is there but takes no new files (/proc, a FUSE mount)
            return LogPathError(
                f"{path}: cannot write in {parent}: it exists but refuses new files ({errno.errorcode[exc.errno]}: {_reason(exc)})"
            )
        return LogPathError(f"{path}: cannot create it: directory {parent} does not exist")
    if exc.errno in (errno.EACCES, errno.EPERM):
        return LogPathError(f"{path}: cannot write in {parent}: permission denied (is it writable by you?)")
    if exc.errno == errno.EROFS:
        return LogPathError(f"{path}: cannot write in {parent}: read-only file system")
    if exc.errno == errno.EISDIR:
        return LogPathError(f"{path}: is a directory; give a file name")
    if exc.errno == errno.ENOTDIR:
        return LogPathError(f"{path}: cannot create it: a part of {parent} is a file, not a directory")
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return LogPathError(f"{path}: not written: no space left on the device (nothing partial was left behind)")
    if exc.errno == errno.EFBIG:
        return LogPathError(f"{path}: not written: the file would exceed the size limit (nothing partial was left behind)")
    return LogPathError(f"{path}: cannot write it: {_reason(exc)}")


def folder_error(folder: str | os.PathLike, exc: OSError) -> str:
    """Why ``folder`` could not be made (``exc`` from ``mkdir(parents=True)``), in words: a part
    of it that is a file, a place that takes no new folders, permission, a read-only disk."""
    folder = Path(folder)
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return f"{probe} is a file, not a folder"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"permission denied in {probe} (is it writable by you?)"
    if exc.errno == errno.EROFS:
        return f"{probe} is on a read-only file system"
    if exc.errno == errno.ENOENT and probe.is_dir():
        return f"{probe} exists but takes no new folders ({_reason(exc)})"
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the device"
    return _reason(exc)


def _reason(exc: OSError) -> str:
    """The OS's own words for ``exc``'s errno, lower case ("no such file or directory")."""
    text = exc.strerror or (os.strerror(exc.errno) if exc.errno else str(exc))
    return text[:1].lower() + text[1:]


__all__ = [
    "WRITE_THROUGH",
    "check_input",
    "open_input",
    "open_output",
    "output_kind",
    "path_error",
    "read_input",
    "special_kind",
    "writing",
]
