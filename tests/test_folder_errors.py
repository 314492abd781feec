"""A folder an output needs that cannot be made is named with the reason, not the OS's bare errno text."""

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rig.files import folder_error

ROOT = Path(__file__).resolve().parents[1]


def test_a_part_of_the_path_that_is_a_file_is_named(tmp_path):
    blocker = tmp_path / "free.mcap"
    blocker.write_text("x")
    target = blocker / "sub" / "plots"
    with pytest.raises(OSError) as caught:
        target.mkdir(parents=True)
    assert folder_error(target, caught.value) == f"{blocker} is a file, not a folder"


def test_a_place_that_takes_no_new_folders_is_said_so():
    if not Path("/proc").is_dir():
        pytest.skip("no /proc on this system")
    target = Path("/proc/rig-test/plots")
    with pytest.raises(OSError) as caught:
        target.mkdir(parents=True)
    assert folder_error(target, caught.value).startswith("/proc exists but takes no new folders")


def test_permission_and_read_only_are_told_apart(tmp_path):
    assert "permission denied in" in folder_error(tmp_path / "a", OSError(errno.EACCES, "Permission denied"))
    assert "read-only" in folder_error(tmp_path / "a", OSError(errno.EROFS, "Read-only file system"))
    assert folder_error(tmp_path / "a", OSError(errno.ENOSPC, "No space")) == "no space left on the device"


@pytest.mark.parametrize(
    "argv",
    [
        ["identify", "{free}", "--rig", "bench", "--history", "{free}/h.sqlite"],
        ["history", "--history", "{db}", "--plots", "{free}/plots"],
        ["export", "{free}", "--out", "{free}/x/out.csv"],
    ],
    ids=["identify --history", "history --plots", "export --out"],
)
def test_every_command_names_the_file_in_the_way(tmp_path, argv):
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv

    free = tmp_path / "free.csv"
    record_to_csv(hidden_effect_record(base_plant(), rate_hz=200, duration_s=3, theta0_rad=1.0, noise_rad=1e-4, seed=1), free)
    db = tmp_path / "h.sqlite"
    if "history" == argv[0]:
        subprocess.run(
            [sys.executable, "-m", "rig.cli", "identify", str(free), "--rig", "bench", "--history", str(db)],
            cwd=tmp_path,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            capture_output=True,
            check=True,
        )
    args = [a.format(free=free, db=db) for a in argv]
    done = subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1].startswith(f"rig {argv[0]}: error: "), done.stderr
    assert f"{free} is a file, not a folder" in lines[-1], done.stderr
    assert "Traceback" not in done.stderr
