"""Special files for the tests that feed them to rig: FIFOs, sockets, device nodes made
with mknod under tmp_path (never the machine's own), and a small file system that fills
up. A device node needs root (mknod); without it those cases skip with the reason (they
fail under CI, which runs as root). The real /dev/null is never written by these tests
except through rig's own write-through path, and `assert_dev_null_intact` checks it."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
from pathlib import Path

import pytest


def _mknod(path: Path, kind: int, major: int, minor: int) -> Path:
    try:
        os.mknod(path, kind | 0o666, os.makedev(major, minor))
    except PermissionError:
        if os.environ.get("CI") == "true":
            pytest.fail("mknod is not permitted under CI (the tests run as root there)")
        pytest.skip("mknod is not permitted here (not root): device-node cases need it")
    return path


def fifo(directory: Path, name: str = "fifo") -> Path:
    """A FIFO nobody writes to or reads from."""
    path = Path(directory) / name
    os.mkfifo(path)
    return path


def null_device(directory: Path, name: str = "null") -> Path:
    """A character device like /dev/null (1, 3), made under ``directory``."""
    return _mknod(Path(directory) / name, stat.S_IFCHR, 1, 3)


def zero_device(directory: Path, name: str = "zero") -> Path:
    """A character device like /dev/zero (1, 5): endless zero bytes when read."""
    return _mknod(Path(directory) / name, stat.S_IFCHR, 1, 5)


def block_device(directory: Path, name: str = "disk") -> Path:
    """A block device node of a major number no driver has (240, local use): it cannot be
    opened, so a wrong write cannot reach a disk."""
    return _mknod(Path(directory) / name, stat.S_IFBLK, 240, 0)


def unix_socket(directory: Path, name: str = "s") -> Path:
    """A Unix socket's file (the socket itself closed)."""
    path = Path(directory) / name
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.bind(os.fspath(path))
    return path


SPECIAL_KINDS = {"fifo": fifo, "null": null_device, "zero": zero_device, "block": block_device, "socket": unix_socket}
"""Each kind of special file by name, made in a directory: ``SPECIAL_KINDS[kind](dir)``."""


def assert_dev_null_intact() -> None:
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode), "/dev/null is no longer a character device"
    assert not os.path.exists(os.devnull + "-journal")


@pytest.fixture
def small_disk(tmp_path):
    """A folder on a 256 KiB tmpfs (mount needs root; skipped with the reason where it is
    not permitted, as in an unprivileged container: the RLIMIT_FSIZE cases cover the class
    there)."""
    mount = tmp_path / "small-disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", os.fspath(mount)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({done.stderr.strip() or 'mount failed'}): the file-size-limit cases cover a full disk")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", os.fspath(mount)], capture_output=True)
