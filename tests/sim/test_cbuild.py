"""The C firmware core's build for the simulator: once per source version, into the cache;
one clear line when it cannot be built (no compiler, no sources, a compile error)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rig.sim import cbuild
from tests.conftest import require_c_compiler

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """A process that has not loaded the library, with an empty cache."""
    monkeypatch.setenv("RIG_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(cbuild, "_loaded", None)
    monkeypatch.setattr(cbuild, "_failure", None)
    return tmp_path


def copy_of_the_firmware(tmp_path: Path) -> Path:
    copy = tmp_path / "firmware"
    for directory in cbuild.HEADER_DIRECTORIES:
        shutil.copytree(cbuild.FIRMWARE_DIRECTORY / directory, copy / directory)
    return copy


def test_builds_once_into_the_cache_and_loads(fresh):
    require_c_compiler()
    library = cbuild.load_library()
    built = list((fresh / "cache" / "cfirmware").glob("librigsim-*.so"))
    assert [p.name for p in built] == [cbuild.build_name()]
    assert cbuild.load_library() is library  # once per process
    assert library.rig_sim_size() > 0


def test_the_name_follows_every_source_and_header(tmp_path):
    copy = copy_of_the_firmware(tmp_path)
    names = {cbuild.build_name(copy)}
    assert cbuild.build_name(copy) in names  # the same sources, the same name
    for changed in ("src/rig_device.c", "src/rig_hal.h", "sim/rig_sim.c", "sim/rig_sim.h"):
        path = copy / changed
        path.write_text(path.read_text() + "\n/* edited */\n")
        names.add(cbuild.build_name(copy))
    assert len(names) == 5


def test_no_compiler_is_one_line_that_says_what_to_do(fresh, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(cbuild.CFirmwareUnavailable) as caught:
        cbuild.load_library()
    message = str(caught.value)
    assert "\n" not in message
    assert "needs a C compiler" in message and "$CC (/nonexistent/cc)" in message and "install gcc" in message
    assert "Python device" in message
    with pytest.raises(cbuild.CFirmwareUnavailable, match="needs a C compiler"):
        cbuild.load_library()  # remembered in this process, not retried


def test_missing_sources_are_named(fresh, monkeypatch):
    monkeypatch.setattr(cbuild, "FIRMWARE_DIRECTORY", fresh / "nowhere")
    with pytest.raises(cbuild.CFirmwareUnavailable, match=r"sources are not at .*nowhere .*pip install -e"):
        cbuild.load_library()


def test_a_compile_error_names_the_first_error_and_keeps_the_output(fresh, monkeypatch):
    require_c_compiler()
    copy = copy_of_the_firmware(fresh)
    broken = copy / "src" / "rig_device.c"
    broken.write_text(broken.read_text() + "\nthis is not C;\n")
    monkeypatch.setattr(cbuild, "FIRMWARE_DIRECTORY", copy)
    with pytest.raises(cbuild.CFirmwareUnavailable) as caught:
        cbuild.load_library()
    message = str(caught.value)
    assert "did not compile" in message and "error" in message and "\n" not in message
    log = fresh / "cache" / "cfirmware" / (cbuild.build_name(copy) + ".failed")
    assert log.is_file() and "rig_device.c" in log.read_text()
    assert not list((fresh / "cache" / "cfirmware").glob("*.so"))  # nothing half-built is left


def test_processes_that_start_together_share_one_build(fresh):
    require_c_compiler()
    env = {"RIG_CACHE_DIR": str(fresh / "cache"), "PATH": __import__("os").environ["PATH"]}
    script = "from rig.sim import cbuild; print(cbuild.load_library().rig_sim_size())"
    runs = [subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outputs = [run.communicate(timeout=120) for run in runs]
    assert [run.returncode for run in runs] == [0, 0, 0], outputs
    assert len({out for out, _err in outputs}) == 1
    assert sum("compiling the C firmware core" in err for _out, err in outputs) == 1  # one built, two waited
    assert len(list((fresh / "cache" / "cfirmware").glob("*.so"))) == 1


def test_old_builds_are_pruned(fresh):
    require_c_compiler()
    directory = fresh / "cache" / "cfirmware"
    directory.mkdir(parents=True)
    for i in range(6):
        (directory / f"librigsim-{i:016x}.so").write_bytes(b"old")
    cbuild.load_library()
    assert len(list(directory.glob("librigsim-*.so"))) == 4  # this one and the three newest others


def test_a_compiler_that_fails_without_a_word_says_its_exit_status(fresh, monkeypatch):
    monkeypatch.setenv("CC", "false")
    with pytest.raises(cbuild.CFirmwareUnavailable) as caught:
        cbuild.load_library()
    message = str(caught.value)
    assert "did not compile with false (exit status 1 and no output; all of it in " in message and "\n" not in message


def test_a_stale_failure_record_goes_with_the_next_good_build(fresh):
    require_c_compiler()
    directory = fresh / "cache" / "cfirmware"
    directory.mkdir(parents=True)
    stale = directory / (cbuild.build_name() + ".failed")
    stale.write_text("an earlier compiler's complaint")
    cbuild.load_library()
    assert not stale.exists()


@pytest.mark.parametrize("folder", ["cache", "cache/cfirmware"])
def test_a_cache_others_can_write_to_is_refused_before_anything_is_built(fresh, folder):
    directory = fresh / "cache" / "cfirmware"
    directory.mkdir(parents=True)
    (fresh / folder).chmod(0o777)
    try:
        with pytest.raises(cbuild.CFirmwareUnavailable, match=rf"not building or loading .*: others can write in {fresh / folder} \(chmod go-w it\)"):
            cbuild.load_library()
        assert list(directory.iterdir()) == []
    finally:
        (fresh / folder).chmod(0o755)


def test_a_cache_of_another_user_is_refused_naming_the_owner(fresh, monkeypatch):
    import os

    directory = fresh / "cache" / "cfirmware"
    directory.mkdir(parents=True)
    if os.getuid() == 0:
        os.chown(directory, 12345, -1)  # root can give it away
        owner = 12345
    else:
        monkeypatch.setattr("os.getuid", lambda: 12345)  # as if this process were another user's
        owner = directory.stat().st_uid
    with pytest.raises(cbuild.CFirmwareUnavailable, match=rf"belongs to another user \(uid {owner}\)"):
        cbuild.load_library()
    assert list(directory.iterdir()) == []
