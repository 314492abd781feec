"""Signals and exit codes (issue 23, section 5): SIGTERM at any moment of start-up stops the
program with 143 and leaves nothing half-written; 143, not 130, wherever SIGTERM stops a
command; a swallowed stop signal is sent again; `rig status` exits 1 for a rig that goes
silent after the handshake."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rig.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


# -- a stop signal swallowed by Python's own callbacks is sent again ------------------------

SWALLOWED = """
import sys, time
from rig import cli
from rig.errors import Terminated
cli.install_stop_handlers()
class Bomb:
    def __del__(self):
        raise {exception}()
try:
    Bomb()  # raised inside __del__: Python only prints it ("Exception ignored in ...")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        sum(range(1000))
    print("ran on")
except {exception}:
    print("stopped")
"""


@pytest.mark.parametrize("exception", ["Terminated", "KeyboardInterrupt"])
def test_a_stop_signal_swallowed_in_a_callback_is_sent_again(exception):
    done = subprocess.run([sys.executable, "-c", SWALLOWED.format(exception=exception)], env=ENV, capture_output=True, text=True, timeout=60)
    assert done.stdout == "stopped\n", done.stderr
    assert "Exception ignored" not in done.stderr


@pytest.mark.parametrize("signum, code, line", [(signal.SIGTERM, 143, "rig: terminated (SIGTERM)\n"), (signal.SIGINT, 130, "rig: interrupted\n")])
def test_a_stop_that_a_library_turns_into_its_own_error_is_still_the_stop(monkeypatch, capsys, signum, code, line):
    """NumPy's import turns an exception raised inside its C initialisation into
    "ImportError: numpy._core.umath failed to import" (seen in 1 of 300 start-up trials)."""
    from rig import cli

    def build(_only=None):
        try:
            signal.raise_signal(signum)
        except KeyboardInterrupt:
            raise ImportError("numpy._core.umath failed to import") from None

    monkeypatch.setattr(cli, "build_parser", build)
    assert main(["identify", "x.csv"]) == code
    assert capsys.readouterr().err == line


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stop_a_library_swallows_while_the_command_imports_ends_the_run(monkeypatch, tmp_path, capsys, signum, code):
    """PyYAML's import catches what its C part raises (seen: a SIGTERM lost, the recording
    run to its end and exit 0)."""
    from rig import cli

    real = cli.build_parser

    def build(only=None):
        try:
            signal.raise_signal(signum)
        except KeyboardInterrupt:
            pass  # swallowed
        return real(only)

    monkeypatch.setattr(cli, "build_parser", build)
    out = tmp_path / "never.mcap"
    assert main(["record", "--sim", "--duration", "5", "--out", str(out)]) == code
    assert not out.exists()


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stop_swallowed_before_a_job_starts_it_as_stopped(monkeypatch, tmp_path, capsys, signum, code):
    from rig.commands import record as command

    real = command.open_live

    def swallowing(spec, **kwargs):  # called before the job's StopSignals
        try:
            signal.raise_signal(signum)
        except KeyboardInterrupt:
            pass
        return real(spec, **kwargs)

    monkeypatch.setattr(command, "open_live", swallowing)
    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "5", "--out", str(out)]) == code
    assert "stopped before the pendulum was released" in capsys.readouterr().err and not out.exists()


def test_an_error_without_a_stop_keeps_its_traceback(monkeypatch):
    from rig import cli

    def build(_only=None):
        raise ImportError("a bug")

    monkeypatch.setattr(cli, "build_parser", build)
    with pytest.raises(ImportError, match="a bug"):
        main(["identify", "x.csv"])


# -- SIGTERM at random moments of start-up ----------------------------------------------------


@pytest.fixture(scope="module")
def long_recording(tmp_path_factory):
    """A 60 s free vibration: identify takes seconds on it, long after start-up."""
    path = tmp_path_factory.mktemp("long") / "free.mcap"
    assert main(["record", "--sim", "--duration", "60", "--out", str(path), "--json"]) == 0
    return path


def _finished_or_absent(path: Path) -> None:
    if not path.exists():
        return
    if path.suffix == ".mcap":
        from mcap.reader import make_reader

        with open(path, "rb") as stream:
            assert make_reader(stream).get_summary() is not None, f"{path} is not finished"
    else:
        yaml.safe_load(path.read_text())["plant"]


def _trials(command: str, recording: Path, folder: Path, trials: int, latest_s: float, seed: int) -> dict:
    rng = random.Random(seed)
    outcomes: dict = {}
    for i in range(trials):
        out = folder / (f"r{i}.mcap" if command == "record" else f"r{i}.yaml")
        argv = {
            "record": ["record", "--sim", "--duration", "60", "--out", str(out)],
            "identify": ["identify", str(recording), "--out", str(out)],
        }[command]
        process = subprocess.Popen([sys.executable, "-m", "rig.cli", *argv], env=ENV, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(rng.uniform(0.0, latest_s))
        assert process.poll() is None, "the command ended before the signal: the trial proves nothing"
        process.send_signal(signal.SIGTERM)
        _out, err = process.communicate(timeout=60)
        text = err.decode()
        assert process.returncode in (143, -signal.SIGTERM), (process.returncode, text)
        assert "Traceback" not in text and "Exception ignored" not in text, text
        assert text == "" or text.count("\n") == 1, text  # killed before rig ran, or one line
        _finished_or_absent(out)
        outcomes[process.returncode] = outcomes.get(process.returncode, 0) + 1
    return outcomes


@pytest.mark.parametrize("command", ["record", "identify"])
def test_sigterm_during_start_up_stops_the_program_with_143(command, long_recording, tmp_path):
    outcomes = _trials(command, long_recording, tmp_path, trials=6, latest_s=0.5, seed=1)
    assert sum(outcomes.values()) == 6


@pytest.mark.slow
@pytest.mark.parametrize("command", ["record", "identify"])
def test_sigterm_at_random_moments_of_start_up_over_many_trials(command, long_recording, tmp_path):
    outcomes = _trials(command, long_recording, tmp_path, trials=150, latest_s=0.7, seed=2)
    assert outcomes.get(143, 0) > 100  # most land once rig runs; the rest kill the interpreter before it (-15)


# -- 143, not 130 -----------------------------------------------------------------------------


def _signal_at(monkeypatch, t_s: float, signum: int) -> None:
    """The in-process simulated rig's clock raises ``signum`` once it passes ``t_s``."""
    from rig.sim import inprocess

    real = inprocess.InProcessLink.__init__

    def init(self, device, clock=None):
        real(self, device, clock)
        fired = []

        def pump(now):
            if now >= t_s and not fired:
                fired.append(now)
                signal.raise_signal(signum)

        self.clock.attach(pump)

    monkeypatch.setattr(inprocess.InProcessLink, "__init__", init)


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_rig_record_stopped_before_the_release_gives_the_signals_status(monkeypatch, tmp_path, capsys, signum, code):
    _signal_at(monkeypatch, 0.2, signum)  # the bar is held until 1 s (sim_hold_s)
    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "10", "--out", str(out)]) == code
    assert "stopped before the pendulum was released; nothing recorded" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_rig_check_sim_stopped_while_recording_gives_the_signals_status(monkeypatch, tmp_path, capsys, signum, code):
    base = tmp_path / "base.mcap"
    assert main(["record", "--sim", "--duration", "6", "--out", str(base), "--json"]) == 0
    results = tmp_path / "base.yaml"
    assert main(["identify", str(base), "--out", str(results)]) == 0
    capsys.readouterr()
    _signal_at(monkeypatch, 3.0, signum)
    db = tmp_path / "h.sqlite"
    out = tmp_path / "check.mcap"
    assert main(["check", "--sim", "--baseline", str(results), "--history", str(db), "--out", str(out)]) == code
    _finished_or_absent(out)
    from rig.history.store import open_history

    with open_history(db) as history:
        assert history.sessions() == []  # no verdict from a check that was stopped


def test_rig_record_stopped_as_it_ends_still_says_the_signal(monkeypatch, tmp_path, capsys):
    from rig.record import session

    real = session.RecordingSession.finish

    def finish(self, summary, ended_at_us):
        signal.raise_signal(signal.SIGTERM)  # the stop arrives while the log is being finished
        return real(self, summary, ended_at_us)

    monkeypatch.setattr(session.RecordingSession, "finish", finish)
    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "2", "--out", str(out)]) == 143
    assert f"stopped by SIGTERM as the recording ended; {out} is complete" in capsys.readouterr().err
    _finished_or_absent(out)


# -- rig status -------------------------------------------------------------------------------


def test_rig_status_exits_1_when_the_device_goes_silent_after_the_handshake(monkeypatch, capsys):
    from firmware_protocol.messages import SimFaultKind
    from rig.driver.protocol_rig import ProtocolRig

    real = ProtocolRig.start_telemetry

    def silent(self, rate_hz):
        self.simulator.fault(SimFaultKind.LINK_DOWN)  # the device says nothing more from here on
        return real(self, rate_hz)

    monkeypatch.setattr(ProtocolRig, "start_telemetry", silent)
    assert main(["status", "--sim"]) == 1
    captured = capsys.readouterr()
    assert "no telemetry sample received" in captured.out
    assert captured.err.count("\n") == 1 and "answered the handshake but sent no telemetry sample within 1 s" in captured.err


def test_rig_status_exits_0_when_the_device_answers(capsys):
    assert main(["status", "--sim"]) == 0
    assert "angle" in capsys.readouterr().out
