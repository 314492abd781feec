"""A cut-off recording's error points to `rig recover` exactly when recover can rebuild
something (review of main, finding 18: a file cut inside its header was sent to recover,
which then said there was nothing to recover)."""

from __future__ import annotations

import pytest

from rig import cli
from tests.logio.helpers import write_log


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("whole") / "free.mcap", 20000).path.read_bytes()  # several chunks


@pytest.mark.parametrize("fraction", [8, 12, 20, 40, 60, 100, 200, 400, 1000, 0.25, 0.5, 0.9])
def test_the_advice_for_a_cut_file_agrees_with_recover(tmp_path, capsys, whole, fraction):
    size = int(len(whole) * fraction) if isinstance(fraction, float) else fraction
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[:size])
    assert cli.main(["identify", str(cut)]) == 2
    advice = capsys.readouterr().err
    assert advice.startswith(f"rig identify: error: {cut}: the recording is cut off"), advice
    recovered = cli.main(["recover", str(cut), "--out", str(tmp_path / "fixed.mcap")])
    capsys.readouterr()
    if "rig recover" in advice:
        assert recovered == 0, f"{size} bytes: identify pointed to rig recover, which failed"
    else:
        assert "nothing in it can be recovered" in advice and "record it again" in advice
        assert recovered == 2, f"{size} bytes: identify said nothing can be recovered, recover rebuilt it"


def test_both_advices_are_tried(tmp_path, capsys, whole):
    said = set()
    for size in (20, len(whole) // 2):
        cut = tmp_path / f"cut{size}.mcap"
        cut.write_bytes(whole[:size])
        cli.main(["identify", str(cut)])
        said.add("rig recover" in capsys.readouterr().err)
    assert said == {True, False}
