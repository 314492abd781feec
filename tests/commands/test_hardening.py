"""Outputs that lose nothing (issue 23, s.1 and s.6): temporary names that are never an
input or a file that exists, nothing left behind on a full disk, every output checked
before anything moves."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import main
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "rec.csv"
    record = hidden_effect_record(
        with_effects(base_plant(0.5), "coulomb"), rate_hz=250, duration_s=5, theta0_rad=0.9, noise_rad=3e-4, seed=4
    )
    record_to_csv(record, path)
    return path


@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_an_input_named_like_the_outputs_old_temporary_file_survives(command, recording, tmp_path, capsys):
    """`rig identify o/z.yaml.tmp --out o/z.yaml` exited 0 and the recording was gone."""
    folder = tmp_path / "o"
    folder.mkdir()
    given = folder / "z.yaml.tmp"
    given.write_bytes(recording.read_bytes())
    argv = [command, str(given), "--length", "0.5", "--out", str(folder / "z.yaml")]
    assert main(argv + (["--model", "coulomb"] if command == "identify" else ["--jobs", "1"])) == 0, capsys.readouterr()
    assert given.read_bytes() == recording.read_bytes()
    assert sorted(p.name for p in folder.iterdir()) == ["z.yaml", "z.yaml.tmp"]


def test_an_unrelated_temporary_looking_file_is_never_overwritten(recording, tmp_path, capsys):
    (tmp_path / "x.yaml.tmp").write_bytes(b"someone's notes")
    assert main(["identify", str(recording), "--length", "0.5", "--model", "coulomb", "--out", str(tmp_path / "x.yaml")]) == 0
    assert (tmp_path / "x.yaml.tmp").read_bytes() == b"someone's notes"
    capsys.readouterr()


def _fill(folder: Path, leave: int) -> None:
    st = os.statvfs(folder)
    (folder / "filler").write_bytes(b"x" * max(st.f_bavail * st.f_frsize - leave, 0))


@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_a_full_disk_leaves_no_output_and_no_temporary_file(command, recording, small_disk, capsys):
    _fill(small_disk, 1024)
    out = small_disk / "results.yaml"
    argv = [command, str(recording), "--length", "0.5", "--out", str(out)]
    assert main(argv + (["--model", "coulomb"] if command == "identify" else ["--jobs", "1"])) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig {command}: error: {out}: not written: no space left on the device") and err.count("\n") == 1
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def test_a_check_on_a_full_disk_leaves_no_empty_history(recording, small_disk, tmp_path, capsys):
    baseline = tmp_path / "base.yaml"
    assert main(["identify", str(recording), "--length", "0.5", "--model", "coulomb", "--out", str(baseline)]) == 0
    _fill(small_disk, 2048)
    history = small_disk / "history.sqlite"
    assert main(["check", str(recording), "--baseline", str(baseline), "--rig", "lab", "--history", str(history)]) == 2
    assert "no space left on the device" in capsys.readouterr().err
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def _limited(argv: list[str], cwd: Path, limit: int) -> subprocess.CompletedProcess:
    """``rig argv`` with every write past ``limit`` bytes of a file failing (RLIMIT_FSIZE):
    a full disk without a mount, anywhere."""
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
        "from rig.cli import main\n"
        f"sys.exit(main({argv!r}))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_a_write_over_the_file_size_limit_leaves_nothing(command, recording, tmp_path):
    extra = ["--model", "coulomb"] if command == "identify" else ["--jobs", "1"]
    done = _limited([command, str(recording), "--length", "0.5", "--out", "results.yaml", *extra], tmp_path, 512)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done
    assert "results.yaml: not written: the file would exceed the size limit" in done.stderr, done
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def read_only_folder(tmp_path):
    """A folder that takes no writes: a read-only tmpfs as root (permission bits do not
    stop root), else a folder without write permission."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {done.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def test_balance_refuses_a_read_only_plots_folder_before_the_loop_runs(read_only_folder, tmp_path, capsys):
    log = tmp_path / "balance.mcap"
    argv = ["balance", "--sim", "--duration", "0.5", "--out", str(log), "--plots", str(read_only_folder)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig balance: error: --plots {read_only_folder}: cannot write in {read_only_folder}: ") and err.count("\n") == 1
    assert not log.exists()  # refused before the loop: no log written


@pytest.mark.parametrize("command", [["identify", "--model", "coulomb"], ["diagnose", "--jobs", "1"]])
def test_an_output_in_a_read_only_folder_is_refused_before_any_fit(command, recording, read_only_folder, capsys, monkeypatch):
    import rig.diagnose.workflow
    import rig.identify.fit
    import rig.identify.models

    for module in (rig.identify.fit, rig.identify.models, rig.diagnose.workflow):
        monkeypatch.setattr(module, "fit_output_error", lambda *a, **k: pytest.fail("a fit ran before the refusal"))
    argv = [command[0], str(recording), "--length", "0.5", "--out", str(read_only_folder / "r.yaml"), *command[1:]]
    assert main(argv) == 2
    assert "cannot write in" in capsys.readouterr().err


def test_demo_live_on_a_port_in_use_leaves_no_folder(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = tmp_path / "demo"
        assert main(["demo", "--out", str(out), "--live", f"127.0.0.1:{port}"]) == 2
    assert "in use" in capsys.readouterr().err
    assert not out.exists()
