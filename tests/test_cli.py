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


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["balance", "--sim", "--rate", "1e9"], "argument --rate: 1e+09 is outside its range: 200 to 10000 Hz"),
        (["balance", "--sim", "--rate", "nan"], "argument --rate: nan is not a finite number (allowed: 200 to 10000 Hz"),
        (["balance", "--sim", "--rate", "150"], "argument --rate: 150 is outside its range"),
        (["balance", "--sim", "--start-angle", "nan"], "argument --start-angle: nan is not a finite number"),
        (["balance", "--sim", "--start-angle", "inf"], "argument --start-angle: inf is not a finite number"),
        (["balance", "--sim", "--start-angle", "1e9"], "argument --start-angle: 1e+09 is outside its range"),
        (["balance", "--sim", "--duration", "-1"], "argument --duration: -1 is outside its range: above 0"),
        (["balance", "--sim", "--duration", "inf"], "argument --duration: inf is not a finite number"),
        (["lqr", "--rate", "1e9"], "argument --rate: 1e+09 is outside its range: 200 to 10000 Hz"),
        (["lqr", "--rate=-inf"], "argument --rate: -inf is not a finite number"),
        (["sim", "--pty", "--start-angle", "nan"], "argument --start-angle: nan is not a finite number"),
        (["identify", "x.csv", "--length", "nan"], "argument --length: nan is not a finite number"),
        (["identify", "x.csv", "--length", "-0.5"], "argument --length: -0.5 is outside its range: above 0 and at most 100 m"),
        (["identify", "x.csv", "--start", "nan"], "argument --start: nan is not a finite number"),
        (["identify", "x.csv", "--end", "half"], "argument --end: 'half' is not a number"),
        (["diagnose", "x.csv", "--length", "inf"], "argument --length: inf is not a finite number"),
        (["record", "--sim", "--duration", "nan"], "argument --duration: nan is not a finite number"),
        (["record", "--sim", "--duration", "1e9"], "argument --duration: 1e+09 is outside its range"),
        (["demo", "--balance-seconds", "-1"], "argument --balance-seconds: -1 is outside its range"),
    ],
)
def test_a_number_option_is_checked_where_it_is_read(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rig {argv[0]}: error: ") and fragment in err, err
    assert f"(rig {argv[0]} --help)" in err


def test_ctrl_c_during_start_up_is_one_line(tmp_path):
    """Ctrl-C while the plant model compiles (a fresh cache): one line, exit 130."""
    import os
    import signal

    env = {**os.environ, "RIG_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "lqr"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        first = process.stderr.readline().decode()
        os.killpg(process.pid, signal.SIGINT)
        _out, rest = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert first.startswith("rig: compiling the plant model ahead of time")
    assert process.returncode == 130 and rest.decode() == "rig: interrupted\n"


def test_ctrl_c_while_the_parser_is_built_is_one_line(monkeypatch, capsys):
    from rig import cli

    def interrupted(_only=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert main(["identify", "x.csv"]) == 130
    assert capsys.readouterr().err == "rig: interrupted\n"
