"""`rig.connect`: what the device reports is held against the rig config right after the
handshake, before anything moves, on both simulated rigs (in-process and pty)."""

from __future__ import annotations

import dataclasses

import pytest

from rig.cli import main
from rig.configuration import RigConfig, SimConfig
from rig.connect import open_rig
from rig.errors import ProtocolError, UsageError


def _open(kind: str, rig_config: RigConfig, sim_config: SimConfig | None = None):
    sim_config = sim_config or SimConfig()
    if kind == "inprocess":
        return open_rig(sim=True, rig_config=rig_config, sim_config=sim_config, rig_config_source="rig.yaml"), None
    from rig.sim.pty_server import PtyServer

    server = PtyServer(sim_config).start()
    try:
        return open_rig(port=server.port, rig_config=rig_config, rig_config_source="rig.yaml"), server
    except BaseException:
        server.stop()
        raise


@pytest.fixture(params=["inprocess", "pty"])
def kind(request):
    return request.param


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"max_velocity_m_s": 3.0}, r"rig.yaml: max_velocity_m_s: 3 m/s is above the maximum of .* \(1.5 m/s\), so the clip would silently"),
        ({"max_velocity_m_s": 1.5000001}, r"max_velocity_m_s: 1.5 m/s is above the maximum"),
        ({"telemetry_rate_hz": 300}, r"rig.yaml: telemetry_rate_hz: .* offers 100, 200, 500, 1000 Hz, not 300"),
        ({"travel_margin_m": 5.0}, r"rig.yaml: travel_margin_m: 5 m is not below half the travel of .* \(-0.4 to 0.4 m, half 0.4 m\)"),
        ({"travel_margin_m": 0.4}, r"travel_margin_m: 0.4 m is not below half the travel"),
    ],
)
def test_a_rig_config_the_device_cannot_honour_is_refused_after_the_handshake(kind, changes, message):
    with pytest.raises(UsageError, match=message):
        rig, server = _open(kind, dataclasses.replace(RigConfig(), **changes))
        rig.close()
        if server is not None:
            server.stop()


@pytest.mark.parametrize("changes", [{"max_velocity_m_s": 1.5}, {"travel_margin_m": 0.399}, {"telemetry_rate_hz": 100}])
def test_the_exact_limits_are_allowed(kind, changes):
    rig, server = _open(kind, dataclasses.replace(RigConfig(), **changes))
    try:
        assert rig.safe_max_velocity_m_s == min(1.5, RigConfig(**changes).max_velocity_m_s)
    finally:
        rig.close()
        if server is not None:
            server.stop()


def _reporting(**fields) -> SimConfig:
    """A simulator config whose handshake reports ``fields`` (past the config's own checks,
    as a misconfigured firmware would)."""
    config = SimConfig()
    for name, value in fields.items():
        object.__setattr__(config, name, value)
    return config


@pytest.mark.parametrize(
    "fields, fragment",
    [
        ({"max_velocity_m_s": 0.0}, "max_velocity_m_s 0.0"),
        ({"travel_min_m": 0.4}, "travel 0.4 to 0.4 m"),
    ],
)
def test_a_device_reporting_impossible_limits_is_a_protocol_error(fields, fragment):
    with pytest.raises(ProtocolError, match=rf"reports limits no rig has \(.*{fragment}"):
        open_rig(sim=True, sim_config=_reporting(**fields))


def test_the_commands_refuse_before_anything_moves_and_leave_no_log(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "rig.yaml"
    config.write_text("max_velocity_m_s: 2.0\n")
    for argv in (["balance", "--sim", "--duration", "1"], ["record", "--sim", "--duration", "1"]):
        assert main([*argv, "--config", str(config), "--out", "x.mcap"]) == 2
        err = capsys.readouterr().err
        assert err == (
            f"rig {argv[0]}: error: {config}: max_velocity_m_s: 2 m/s is above the maximum of in-process simulated rig "
            "(1.5 m/s), so the clip would silently be the device's: set it to at most 1.5\n"
        )
        assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("supervisor:\n  travel_margin_m: 0.5\n", "supervisor.travel_margin_m: 0.5 m is not below half the travel"),
        ("x_ref_m: 0.38\n", "x_ref_m: 0.38 m is not inside the travel of in-process simulated rig less its margins (-0.35 to 0.35 m)"),
    ],
)
def test_balance_settings_that_depend_on_the_travel_are_checked_against_the_device(tmp_path, capsys, text, message):
    path = tmp_path / "balance.yaml"
    path.write_text(text)
    assert main(["balance", "--sim", "--balance-config", str(path), "--out", str(tmp_path / "b.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "b.mcap").exists()
