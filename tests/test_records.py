"""Tests of rig.records: the CSV reader and its one-line errors."""

import math

import numpy as np
import pytest

from rig.errors import DataError
from rig.records import Record, check_record, load_record


def write_csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in row) for row in rows) + "\n")
    return path


def swing(n=200, rate=100.0):
    t = np.arange(n) / rate
    return t, 0.5 * np.cos(5.4 * t)


def test_reads_t_theta_and_optional_columns_ignoring_others(tmp_path):
    t, a = swing()
    rows = [(ti, ai, 0.1, 0.2, 9.0) for ti, ai in zip(t, a)]
    record = load_record(write_csv(tmp_path / "r.csv", "t,theta,u,x,omega", rows))
    np.testing.assert_allclose(record.t, t)
    np.testing.assert_allclose(record.theta, a)
    assert record.u is not None and record.x is not None and record.v is None
    assert record.source.endswith("r.csv")
    assert record.sample_rate_hz == pytest.approx(100.0)


def test_an_alpha_column_of_earlier_files_is_the_angle_from_hanging(tmp_path):
    """``t,alpha`` CSVs (earlier exports, /work/shared/data/real) load as theta, unshifted."""
    t, a = swing()
    legacy = load_record(write_csv(tmp_path / "old.csv", "t,alpha", zip(t, a)))
    np.testing.assert_array_equal(legacy.theta, load_record(write_csv(tmp_path / "new.csv", "t,theta", zip(t, a))).theta)
    np.testing.assert_allclose(legacy.theta, a)  # not shifted by pi: alpha there meant from hanging


def test_theta_wins_over_an_alpha_column(tmp_path):
    t, a = swing()
    record = load_record(write_csv(tmp_path / "both.csv", "t,alpha,theta", [(ti, ai + 3.0, ai) for ti, ai in zip(t, a)]))
    np.testing.assert_allclose(record.theta, a)


def test_a_record_has_no_alpha_and_says_where_the_angle_is():
    t, a = swing()
    with pytest.raises(AttributeError, match=r"Record\.theta .*theta - pi"):
        _ = Record(t=t, theta=a).alpha
    with pytest.raises(AttributeError, match="no attribute 'omega'"):
        _ = Record(t=t, theta=a).omega


def test_between_cuts_every_column(tmp_path):
    t, a = swing()
    record = Record(t=t, theta=a, u=np.zeros_like(t))
    cut = record.between(0.5, 1.0)
    assert cut.t[0] == pytest.approx(0.5) and cut.t[-1] == pytest.approx(1.0)
    assert cut.u.shape == cut.t.shape == cut.theta.shape


def test_missing_columns_name_the_file_and_the_columns_found(tmp_path):
    path = write_csv(tmp_path / "bad.csv", "time,angle", [(0, 0)] * 30)
    with pytest.raises(DataError, match=r"bad\.csv: missing column\(s\) t, theta \(columns found: time, angle\)"):
        load_record(path)


def test_drive_data_needs_no_angle(tmp_path):
    rows = [(i * 0.01, 0.1, 0.0) for i in range(30)]
    record = load_record(write_csv(tmp_path / "drive.csv", "t,u,x", rows), require_angle=False)
    assert record.theta is None and record.u.shape == (30,)


def test_non_monotonic_time_says_where(tmp_path):
    t, a = swing()
    t[57] = t[55]
    path = write_csv(tmp_path / "r.csv", "t,alpha", zip(t, a))
    with pytest.raises(DataError, match=r"not strictly increasing at sample 57"):
        load_record(path)


def test_nan_says_where_naming_the_files_own_column(tmp_path):
    t, a = swing()
    a[42] = math.nan
    path = write_csv(tmp_path / "r.csv", "t,alpha", zip(t, a))
    with pytest.raises(DataError, match=r"column alpha is NaN or infinite at sample 42 \(t = 0.42 s\)"):
        load_record(path)


def test_text_in_a_number_column(tmp_path):
    path = write_csv(tmp_path / "r.csv", "t,theta", [(0, 0), (0.01, "oops")])
    with pytest.raises(DataError, match=r"line 3: column theta is not a number: 'oops'"):
        load_record(path)


def test_too_short(tmp_path):
    t, a = swing(n=10)
    with pytest.raises(DataError, match="only 10 samples"):
        load_record(write_csv(tmp_path / "r.csv", "t,alpha", zip(t, a)))


def test_no_motion(tmp_path):
    t, _a = swing()
    with pytest.raises(DataError, match="no motion"):
        load_record(write_csv(tmp_path / "r.csv", "t,alpha", [(ti, 0.3) for ti in t]))


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(DataError, match="no such recording"):
        load_record(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(DataError, match="empty file"):
        load_record(tmp_path / "empty.csv")


def test_mcap_dispatches_to_logio_or_says_it_is_missing(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rig.logio", None)
    with pytest.raises(DataError, match="MCAP support not installed yet"):
        load_record(tmp_path / "run.mcap")


def test_check_record_rejects_mismatched_lengths():
    with pytest.raises(DataError, match="column theta has"):
        check_record(Record(t=np.arange(30.0), theta=np.zeros(29)))


def test_mcap_goes_through_logio_and_is_checked(tmp_path, monkeypatch):
    import sys
    import types

    t, a = swing()
    seen = []

    def load_mcap_record(path):
        seen.append(path)
        return Record(t=t, theta=a, source=str(path))

    def read_metadata(path):
        return {"session": {"kind": "free_vibration"}}

    logio = types.SimpleNamespace(load_mcap_record=load_mcap_record, read_metadata=read_metadata)
    monkeypatch.setitem(sys.modules, "rig.logio", logio)
    record = load_record(tmp_path / "run.mcap")
    assert seen == [tmp_path / "run.mcap"] and record.theta.shape == a.shape
    a[3] = math.nan
    with pytest.raises(DataError, match="NaN"):
        load_record(tmp_path / "run.mcap")


def test_angles_in_degrees_are_refused(tmp_path):
    t, a = swing()
    path = write_csv(tmp_path / "deg.csv", "t,alpha", zip(t, np.degrees(a)))
    with pytest.raises(DataError, match=r"deg\.csv: the angle spans 57.29 rad.*angles must be radians \(degrees\?\)"):
        load_record(path)


def test_a_full_swing_in_radians_is_accepted(tmp_path):
    t, _a = swing()
    record = load_record(write_csv(tmp_path / "r.csv", "t,alpha", zip(t, 3.1 * np.cos(5.4 * t))))
    assert np.ptp(record.theta) > 2 * 3.0


def test_a_drive_step_mcap_is_refused_as_a_free_vibration(tmp_path, monkeypatch):
    import sys
    import types

    t, a = swing()
    logio = types.SimpleNamespace(
        load_mcap_record=lambda path: Record(t=t, theta=a, u=np.zeros_like(t), x=np.zeros_like(t), source=str(path)),
        read_metadata=lambda path: {"session": {"kind": "drive_step"}},
    )
    monkeypatch.setitem(sys.modules, "rig.logio", logio)
    with pytest.raises(DataError, match=r"steps\.mcap: a drive-step log.*`rig identify --drive .*steps\.mcap`"):
        load_record(tmp_path / "steps.mcap")
    assert load_record(tmp_path / "steps.mcap", require_angle=False).x.shape == t.shape


def test_a_byte_order_mark_is_not_part_of_the_first_column(tmp_path):
    t, a = swing()
    path = tmp_path / "excel.csv"
    path.write_text("t,alpha\n" + "\n".join(f"{ti},{ai}" for ti, ai in zip(t, a)) + "\n", encoding="utf-8-sig")
    assert path.read_bytes().startswith(b"\xef\xbb\xbft,alpha")
    np.testing.assert_allclose(load_record(path).t, t)


# --- sampling: units, gaps, jitter (issue 10) --------------------------------------------


def _decay(rate=1000.0, duration=10.0):
    t = np.arange(int(duration * rate) + 1) / rate
    return t, 0.8 * np.cos(5.4 * t) * np.exp(-0.05 * t)


@pytest.mark.parametrize(
    "scale, unit, rate",
    [(1e3, "milliseconds", 1000), (1e6, "microseconds", 1000), (1e3, "milliseconds", 100), (1e6, "microseconds", 50)],
)
def test_time_that_cannot_be_seconds_is_refused_naming_its_unit(scale, unit, rate):
    t, a = _decay(rate=rate)
    with pytest.raises(DataError, match=rf"ms\.csv: time looks like {unit}: .*{rate:g} Hz if that is {unit}.*give t in seconds"):
        check_record(Record(t * scale, a, source="ms.csv"))


@pytest.mark.parametrize("rate, scale", [(1000, 1 / 3600), (500, 1 / 3600), (20000, 1 / 60)])
def test_time_far_too_fast_for_seconds_is_refused(rate, scale):
    t, a = _decay(rate=rate, duration=2.0)
    with pytest.raises(DataError, match=r"h\.csv: the median time step is .*which no encoder logs: is t in minutes or hours"):
        check_record(Record(t * scale, a, source="h.csv"))


def test_sampling_too_slow_for_a_swing_is_refused():
    t = np.arange(60) / 5.0  # 5 Hz in seconds: neither plausible nor milliseconds of a lab logger
    with pytest.raises(DataError, match=r"sampled at 5 Hz .*too slow"):
        check_record(Record(t, np.cos(t), source="slow.csv"))


@pytest.mark.parametrize("rate", [20.0, 100.0, 1000.0, 10000.0, 500000.0])
def test_plausible_rates_in_seconds_pass(rate):
    t, a = _decay(rate=rate, duration=min(10.0, 2e5 / rate))
    check_record(Record(t, a))


def _without(t, a, *spans):
    keep = np.ones(t.shape[0], dtype=bool)
    for start, length in spans:
        keep &= ~((t > start) & (t < start + length))
    return t[keep], a[keep]


def test_gaps_are_found_and_said_where():
    from rig.records import describe_gaps, find_gaps

    t, a = _without(*_decay(), (5.0, 1.0), (7.5, 0.25))
    gaps = find_gaps(t)
    assert [(g.start_s, round(g.length_s, 3)) for g in gaps] == [(5.0, 1.0), (7.5, 0.25)]
    assert gaps[0].text() == "a gap of 1.000 s at t = 5.000 s"
    note = describe_gaps(t)
    assert note.startswith("samples are missing (a gap of 1.000 s at t = 5.000 s; a gap of 0.250 s at t = 7.500 s)")
    assert "own segment" in note and "friction shared" in note
    check_record(Record(t, a))  # gaps are handled, not refused
    assert describe_gaps(_decay()[0]) is None


def test_dropped_frames_are_not_gaps():
    from rig.records import find_gaps

    t, a = _decay()
    keep = np.ones(t.shape[0], dtype=bool)
    keep[[100, 2000, 2001, 2002, 7000]] = False  # one and three frames lost at 1 kHz
    assert find_gaps(t[keep]) == []
    check_record(Record(t[keep], a[keep]))


def test_too_many_gaps_is_not_one_recording():
    t, a = _decay()
    t, a = _without(t, a, *[(0.3 + 0.4 * i, 0.05) for i in range(21)])
    with pytest.raises(DataError, match=r"21 gaps in the time column \(the first: a gap of 0.05\d s at t = 0.300 s\)"):
        check_record(Record(t, a, source="many.csv"))


def test_jittering_time_stamps_are_refused_and_mild_jitter_passes():
    rng = np.random.default_rng(0)
    step = np.full(10000, 1e-3)
    mild = np.concatenate([[0.0], np.cumsum(step * rng.uniform(0.8, 1.2, step.shape))])
    check_record(Record(mild, np.cos(5.4 * mild)))
    wild = np.concatenate([[0.0], np.cumsum(step * rng.uniform(0.1, 2.5, step.shape))])
    with pytest.raises(DataError, match=r"irregular sampling: \d+% of the time steps differ from the median"):
        check_record(Record(wild, np.cos(5.4 * wild), source="jitter.csv"))


def test_a_huge_quoted_field_is_one_line_not_a_csv_error(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text('t,alpha\n0,"' + "1" * 200_000 + '"\n')
    with pytest.raises(DataError, match=r"line 2: a field of more than 131,072 characters \(a quote left open\?\)"):
        load_record(path)
    path.write_text('t,alpha\n0,"0.1\n' + "0.2,0.3\n" * 30_000)  # a quote left open runs to the end of the file
    with pytest.raises(DataError, match="a field of more than"):
        load_record(path)


def test_a_file_without_line_breaks_is_refused_before_it_fills_the_memory(tmp_path):
    path = tmp_path / "sparse.csv"
    with open(path, "wb") as stream:
        stream.truncate(3 << 30)  # 3 GB of holes: NUL bytes, no line break
    with pytest.raises(DataError, match=r"line 1 is longer than 1,048,576 characters: not a CSV recording"):
        load_record(path)
    path.write_bytes(b"t,alpha\n0,\x00\n")
    with pytest.raises(DataError, match=r"line 2: (a NUL byte|column alpha is not a number)"):
        load_record(path)


def test_a_recording_that_is_a_fifo_or_a_device_is_refused_without_blocking(tmp_path):
    from tests.special import fifo, zero_device

    for make, suffix in ((fifo, ".csv"), (zero_device, ".csv"), (fifo, ".mcap"), (zero_device, ".mcap")):
        path = make(tmp_path, f"{make.__name__}{suffix}")
        with pytest.raises(DataError, match=rf"^{path}: a (FIFO|character device).*, not a recording file"):
            load_record(path)


def test_a_long_csv_is_read_in_the_memory_of_its_columns(tmp_path):
    """200,000 rows: the columns (3.2 MB) and little else, not the whole text and a Python
    float per cell (36 MB traced that way, 11 MB now)."""
    import tracemalloc

    n = 200_000
    t = np.arange(n) / 1000.0
    np.savetxt(tmp_path / "long.csv", np.column_stack([t, 0.5 * np.cos(5 * t)]), delimiter=",", header="t,alpha", comments="", fmt="%.9g")
    tracemalloc.start()
    try:
        record = load_record(tmp_path / "long.csv")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert record.t.shape == (n,)
    assert peak < 20e6, f"{peak / 1e6:.0f} MB to read {2 * n * 8 / 1e6:.1f} MB of data"


def _csv_cases():
    """Files a lab writes, and broken ones, each with its problem in a different place."""
    t = np.arange(0.0, 3.0, 1e-3)
    alpha = 0.5 * np.exp(-0.2 * t) * np.cos(5.4 * t)
    plain = "t,theta\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, alpha))
    lines = plain.splitlines(keepends=True)

    def replaced(at, line):
        return "".join(lines[:at] + [line] + lines[at + 1 :])

    return {
        "plain": plain,
        "extra columns, spaces": "t, alpha ,u,note\n" + "".join(f" {float(a)!r} ,{float(b)!r},0.1,x\n" for a, b in zip(t, alpha)),
        "blank rows": replaced(5, "\n") .replace(lines[2000], " , \n" + lines[2000]),
        "a lab's exponents": plain.replace("e-05", "E-5"),
        "text late": replaced(2500, "2.5,oops\n"),
        "text early, a short row later": replaced(3, "0.002,x\n").replace(lines[2900], "2.9\n"),
        "an underscore": replaced(1200, "1.199,1_0\n"),
        "non-ASCII digits": replaced(4100 % len(lines), "\u0661.0,0.5\n"),
        "a short row": replaced(4099 % len(lines), "1.0\n"),
        "nan in the middle": replaced(800, "0.799,nan\n"),
        "a NUL after a bad cell": replaced(10, "0.009,bad\n").replace(lines[2000], "2.0,\x000.1\n"),
        "a NUL": replaced(2000, "2.0,\x000.1\n"),
    }


@pytest.mark.parametrize("chunk", [3, 4096])
def test_the_fast_path_reads_what_the_row_by_row_reader_reads(tmp_path, monkeypatch, chunk):
    """Numbers to the last bit, and the same first error (its line, its words), whether a
    chunk goes the plain way or row by row."""
    import rig.records as records

    monkeypatch.setattr(records, "_CHUNK_ROWS", chunk)
    for name, text in _csv_cases().items():
        path = tmp_path / "r.csv"
        path.write_text(text)
        outcomes = []
        for plain_allowed in (True, False):
            if not plain_allowed:
                monkeypatch.setattr(records, "_append_plain", lambda *a: False)  # the row-by-row reader alone
            try:
                r = load_record(path)
                outcomes.append(("ok", r.t.tobytes(), r.theta.tobytes(), None if r.u is None else r.u.tobytes()))
            except DataError as exc:
                outcomes.append(("error", str(exc)))
        monkeypatch.undo()
        monkeypatch.setattr(records, "_CHUNK_ROWS", chunk)
        assert outcomes[0] == outcomes[1], name
    assert records._append_plain is not None


def test_the_first_problem_is_reported_even_with_a_worse_one_later_in_the_chunk(tmp_path):
    t = np.arange(0.0, 3.0, 1e-3)
    rows = [f"{float(a)!r},{float(0.5 * np.cos(5 * a))!r}" for a in t]
    rows[100] = "0.1,oops"
    rows[200] = '0.2,"open quote\x00'
    path = tmp_path / "r.csv"
    path.write_text("t,alpha\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"line 102: column alpha is not a number: 'oops'"):
        load_record(path)
