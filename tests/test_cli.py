"""The command line's entry point: help lists every command, a run imports only its own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "identify" in capsys.readouterr().out


def test_an_unknown_command_is_one_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["identfy"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "identify" in err


def test_a_command_imports_only_what_it_needs():
    code = (
        "import json, sys\n"
        "from rig.cli import main\n"
        "try:\n"
        "    main(['lqr', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('rig.commands.'))))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    imported = json.loads(done.stdout.strip().splitlines()[-1])
    assert "rig.commands.lqr" in imported
    assert "rig.commands.record" not in imported and "rig.commands.demo" not in imported


@pytest.mark.parametrize("preset, expected", [(None, "1"), ("2", "2")])
def test_openblas_runs_one_thread_unless_the_user_says_otherwise(preset, expected):
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    code = (
        "import os, rig.cli, numpy\n"
        "try:\n"
        "    from threadpoolctl import threadpool_info\n"
        "    threads = [i['num_threads'] for i in threadpool_info() if i['internal_api'] == 'openblas']\n"
        "except ImportError:\n"
        "    threads = []\n"
        "print(os.environ['OPENBLAS_NUM_THREADS'], *threads)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    setting, *threads = done.stdout.split()
    assert setting == expected
    assert all(count == expected for count in threads)  # OpenBLAS itself, where threadpoolctl can ask
