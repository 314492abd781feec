"""rig.files: inputs must be regular files (refused without blocking), whole outputs are
written to a unique temporary name and renamed, special outputs are written through.

Device nodes are made with mknod under tmp_path (as root; skipped where not permitted),
never the machine's own: the real /dev/null is checked to stay a character device."""

from __future__ import annotations

import errno
import os
import stat
import threading

import pytest

from rig.errors import ConfigError, DataError, LogPathError
from rig.files import check_input, open_input, open_output, output_kind, read_input, writing
from tests.special import block_device, fifo, null_device, unix_socket, zero_device


def test_a_regular_file_is_read(tmp_path):
    path = tmp_path / "x.csv"
    path.write_bytes(b"t,alpha\n")
    with open_input(path) as stream:
        assert stream.read() == b"t,alpha\n"
    assert read_input(path, max_bytes=8) == b"t,alpha\n"


@pytest.mark.parametrize("make, words", [
    (fifo, "a FIFO (named pipe)"),
    (zero_device, "a character device"),
    (block_device, "a block device"),
    (unix_socket, "a socket"),
    (lambda tmp: tmp, "a folder"),
])
def test_an_input_that_is_not_a_regular_file_is_refused_at_once(tmp_path, make, words):
    path = make(tmp_path)
    for read in (open_input, read_input, check_input):
        with pytest.raises(ConfigError) as caught:
            read(path, "config", ConfigError)
        message = str(caught.value)
        assert message.startswith(f"{path}: {words}, not a config file") and "\n" not in message


def test_a_fifo_with_a_writer_is_still_refused_and_the_writer_is_not_read(tmp_path):
    path = fifo(tmp_path)
    writer = os.open(path, os.O_RDWR | os.O_NONBLOCK)  # a writer holding the FIFO open
    try:
        os.write(writer, b"t,alpha\n")
        with pytest.raises(DataError, match="a FIFO"):
            open_input(path)
        assert os.read(writer, 100) == b"t,alpha\n"  # nothing was taken out of it
    finally:
        os.close(writer)


def test_a_missing_input_raises_the_os_error_for_the_reader_to_word(tmp_path):
    with pytest.raises(FileNotFoundError):
        open_input(tmp_path / "missing.csv")
    check_input(tmp_path / "missing.csv")  # passes: the reader says it is missing


def test_an_input_over_its_size_limit_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"x" * 1001)
    with pytest.raises(ConfigError, match=r"1,001 bytes, more than a config file can hold \(1,000 at most\)"):
        read_input(path, "config", ConfigError, max_bytes=1000)


def test_writing_keeps_the_old_file_until_the_new_one_is_whole(tmp_path):
    target = tmp_path / "out.csv"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with writing(target) as stream:
            stream.write(b"half of the new")
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    with writing(target) as stream:
        stream.write(b"new")
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_the_temporary_name_is_new_and_never_a_file_that_exists(tmp_path):
    """OUT.tmp (an input of the same run, or anything else) is never touched."""
    target = tmp_path / "z.yaml"
    taken = {name: f"keep {name}".encode() for name in ("z.yaml.tmp", ".z.yaml.tmp", ".z.yaml.writing-1.tmp")}
    for name, data in taken.items():
        (tmp_path / name).write_bytes(data)
    seen = []
    with writing(target) as stream:
        seen = [p.name for p in tmp_path.iterdir() if p.name not in taken]
        stream.write(b"results")
    assert len(seen) == 1 and seen[0].startswith(".z.yaml.") and seen[0].endswith(".tmp")
    assert target.read_bytes() == b"results"
    for name, data in taken.items():
        assert (tmp_path / name).read_bytes() == data


def test_writing_durably_syncs_every_byte_before_the_rename(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(os.fstat(fd).st_size) or real_fsync(fd))
    target = tmp_path / "out.mcap"
    with writing(target, durable=True) as stream:
        stream.write(b"x" * 1000)  # stays in the 64 KiB buffer unless flushed
    assert synced == [1000] and target.stat().st_size == 1000


def test_writing_names_the_target_in_errors_and_leaves_nothing(tmp_path):
    with pytest.raises(LogPathError, match=r"missing/out\.csv: cannot create it: directory .* does not exist"):
        with writing(tmp_path / "missing" / "out.csv") as stream:
            stream.write(b"")
    with pytest.raises(LogPathError, match=r"out\.csv: not written: no space left on the device"):
        with writing(tmp_path / "out.csv") as stream:
            stream.write(b"x")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert list(tmp_path.iterdir()) == []


def test_without_overwrite_an_existing_file_or_one_that_appears_is_never_replaced(tmp_path):
    target = tmp_path / "out.csv"
    target.write_bytes(b"theirs")
    with pytest.raises(LogPathError, match="already exists"):
        with writing(target, overwrite=False) as stream:
            stream.write(b"ours")
    target.unlink()
    with pytest.raises(LogPathError, match="appeared while it was being written"):
        with writing(target, overwrite=False) as stream:
            stream.write(b"ours")
            target.write_bytes(b"someone else's")
    assert target.read_bytes() == b"someone else's"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_a_symbolic_link_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "real.yaml"
    real.write_bytes(b"old")
    real.chmod(0o640)
    link = tmp_path / "link.yaml"
    link.symlink_to(real)
    with writing(link) as stream:
        stream.write(b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640  # the file's own mode is kept


def test_a_character_device_is_written_through_and_stays_a_device(tmp_path):
    device = null_device(tmp_path)
    assert output_kind(device) == "write-through"
    with writing(device) as stream:
        stream.write(b"x" * 100_000)
    assert stat.S_ISCHR(os.stat(device).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == [device.name]
    with open_output(device, overwrite=True) as stream:
        stream.write(b"log")
    assert stat.S_ISCHR(os.stat(device).st_mode)
    with pytest.raises(LogPathError, match="already exists"):
        open_output(device, overwrite=False)
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_a_full_device_is_a_clear_error_and_the_device_stays(tmp_path):
    try:
        os.mknod(tmp_path / "full", stat.S_IFCHR | 0o666, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("mknod is not permitted here (not root)")
    with pytest.raises(LogPathError, match="no space left on the device"):
        with writing(tmp_path / "full") as stream:
            stream.write(b"x" * 200_000)
    assert stat.S_ISCHR(os.stat(tmp_path / "full").st_mode)


def test_a_fifo_is_written_through_to_its_reader_and_refused_without_one(tmp_path):
    path = fifo(tmp_path)
    with pytest.raises(LogPathError, match="a FIFO .* that no process is reading"):
        with writing(path) as stream:
            stream.write(b"lost")
    received = []
    reader = threading.Thread(target=lambda: received.append(open(path, "rb").read()))
    reader.start()
    try:
        for _ in range(200):  # the reader's open() must be in place before the writer's
            try:
                with writing(path) as stream:
                    stream.write(b"t,alpha\n0,1\n")
                break
            except LogPathError:
                threading.Event().wait(0.01)
    finally:
        reader.join(timeout=5)
    assert received == [b"t,alpha\n0,1\n"] and stat.S_ISFIFO(os.stat(path).st_mode)


@pytest.mark.parametrize("make, words", [(block_device, "a block device: rig never writes one"), (unix_socket, "a socket")])
def test_outputs_that_cannot_be_written_through_are_refused(tmp_path, make, words):
    path = make(tmp_path)
    mode = os.stat(path).st_mode
    with pytest.raises(LogPathError, match=words):
        with writing(path) as stream:
            stream.write(b"x")
    with pytest.raises(LogPathError, match=words):
        open_output(path, overwrite=True)
    assert os.stat(path).st_mode == mode


def test_a_full_disk_leaves_no_temporary_file(small_disk):
    target = small_disk / "out.yaml"
    with pytest.raises(LogPathError, match="no space left on the device"):
        with writing(target) as stream:
            stream.write(b"x" * (1 << 20))
    assert list(small_disk.iterdir()) == []

