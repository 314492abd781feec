"""Tests of `rig identify` through the CLI entry point."""

import json
import math
import time

import numpy as np
import pytest

from rig import plant
from rig.cli import main
from rig.results import load_results
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


def write(path, record, columns=("t", "theta")):
    data = np.column_stack([record.t, record.theta])
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.9g")
    return str(path)


@pytest.fixture(scope="module")
def coulomb_csv(tmp_path_factory):
    record = make_record(TRUTH, duration_s=5.0, rate_hz=200.0, theta0=1.2, rest_s=0.5, seed=11)
    return write(tmp_path_factory.mktemp("data") / "release.csv", record)


def run_json(capsys, *argv):
    assert main(["identify", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_names_every_parameter_as_rig_parameters_does(coulomb_csv, capsys):
    out = run_json(capsys, coulomb_csv)
    assert set(out) >= {"window", "stiffness", "equivalent_length_m", "initial_conditions", "models"}
    assert out["window"][0] == pytest.approx(0.5, abs=0.03)
    assert out["stiffness"] == pytest.approx(TRUTH.stiffness_per_s2, rel=2e-3)
    assert out["equivalent_length_m"] == pytest.approx(0.5, rel=2e-3)
    assert set(out["initial_conditions"]) == {"theta0", "omega0"}
    assert set(out["models"]) == {"linear", "coulomb", "cubic"}
    assert set(out["models"]["linear"]["params"]) == {"stiffness", "viscous"}
    for name, second in (("coulomb", "coulomb"), ("cubic", "cubic")):
        model = out["models"][name]
        assert set(model["params"]) == {"stiffness", "viscous", second}
        # k was fitted: it has a standard error like the friction terms, under the same name
        assert set(model["stderr"]) == set(model["reliable"]) == {"stiffness", "viscous", second}
        assert model["units"] == {"stiffness": "1/s^2", "viscous": "1/s", second: {"coulomb": "rad/s^2", "cubic": "s/rad^2"}[second]}
        assert model["params"]["stiffness"] == pytest.approx(TRUTH.stiffness_per_s2, rel=2e-3)
    coulomb = out["models"]["coulomb"]
    # A short, coarse record: the truth within three standard errors (test_fit checks 3%).
    assert abs(coulomb["params"]["coulomb"] - TRUTH.coulomb_rad_s2) < 3 * coulomb["stderr"]["coulomb"]
    assert abs(coulomb["params"]["viscous"] - TRUTH.viscous_per_s) < 3 * coulomb["stderr"]["viscous"]
    assert coulomb["sigma"] < out["models"]["linear"]["sigma"]


def test_length_fixes_k_and_out_writes_the_cubic_model(coulomb_csv, tmp_path, capsys):
    results = tmp_path / "results.yaml"
    out = run_json(capsys, coulomb_csv, "--length", "0.5", "--model", "coulomb,cubic", "--out", str(results))
    assert out["stiffness"] == pytest.approx(plant.stiffness_from_length(0.5))
    assert "stiffness" not in out["models"]["cubic"]["stderr"]
    assert out["models"]["cubic"]["params"]["stiffness"] == pytest.approx(plant.stiffness_from_length(0.5))
    written = load_results(results)
    assert written.model == "cubic" and written.drive_identified is False
    assert written.plant.length_m == 0.5 and written.plant.stiffness_per_s2 is None
    assert written.plant.viscous_per_s == pytest.approx(out["models"]["cubic"]["params"]["viscous"])
    assert written.plant.cubic_s_rad2 == pytest.approx(out["models"]["cubic"]["params"]["cubic"])
    assert written.plant.coulomb_rad_s2 == 0.0 and written.plant.drive_per_s == 20.0
    assert "default" in written.fits["drive_note"]


def test_given_window_and_table_output(coulomb_csv, capsys):
    assert main(["identify", coulomb_csv, "--start", "1.0", "--end", "4.0", "--model", "linear"]) == 0
    text = capsys.readouterr().out
    assert "window 1.000 to 4.000 s (given)" in text and "linear" in text


def test_plots_are_written(coulomb_csv, tmp_path, capsys):
    assert main(["identify", coulomb_csv, "--model", "linear,coulomb", "--plots", str(tmp_path / "fig")]) == 0
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == sorted(
        f"release_{n}.png"
        for n in ("motion", "initial", "linear", "coulomb", "linear_residuals", "coulomb_residuals")
    )
    assert all((tmp_path / "fig" / n).stat().st_size > 5000 for n in names)


def test_paper_method_runs_on_a_short_record(tmp_path, capsys):
    # Mid-swing like the paper's record, where its 0.1 s straight line is nearly right.
    record = make_record(TRUTH, duration_s=1.5, rate_hz=200.0, theta0=0.0044, omega0=-1.2693, seed=12)
    path = write(tmp_path / "short.csv", record)
    paper = run_json(capsys, path, "--method", "paper", "--length", "0.5", "--model", "linear")
    ours = run_json(capsys, path, "--length", "0.5", "--model", "linear")
    assert paper["method"] == "paper"
    slope, intercept = np.polyfit(record.t[record.t <= 0.1], record.theta[record.t <= 0.1], 1)
    assert paper["initial_conditions"]["omega0"] == pytest.approx(slope)
    assert paper["initial_conditions"]["theta0"] == pytest.approx(intercept)
    assert 0.0 < paper["models"]["linear"]["params"]["viscous"] < 1.0
    assert ours["models"]["linear"]["sigma"] <= paper["models"]["linear"]["sigma"] * (1 + 1e-9)


def test_several_files_in_a_pool_and_joint(tmp_path, capsys):
    a = write(tmp_path / "a.csv", make_record(TRUTH, duration_s=3.0, rate_hz=200.0, theta0=1.0, seed=13))
    b = write(tmp_path / "b.csv", make_record(TRUTH, duration_s=3.0, rate_hz=200.0, theta0=-0.7, seed=14))
    listed = run_json(capsys, a, b, "--model", "coulomb")
    assert isinstance(listed, list) and [o["source"] for o in listed] == [a, b]
    joint = run_json(capsys, a, b, "--model", "coulomb", "--joint")
    assert joint["source"] == [a, b] and len(joint["initial_conditions_per_source"]) == 2
    assert joint["initial_conditions_per_source"][1]["theta0"] == pytest.approx(-0.7, abs=0.01)
    assert joint["models"]["coulomb"]["params"]["coulomb"] == pytest.approx(TRUTH.coulomb_rad_s2, rel=0.05)


def test_drive_constant(tmp_path, capsys):
    p = plant.PlantParameters.for_uniform_bar(0.5, drive_per_s=17.0).vector()
    t = np.arange(0, 3.0, 2e-3)
    u = np.where((t % 1.0) < 0.5, 0.3, -0.3)
    x, _v = plant.simulate_cart(t, u, 0.0, 0.0, p, 2)
    x = x + np.random.default_rng(0).normal(0, 1e-5, t.shape)
    path = tmp_path / "drive.csv"
    np.savetxt(path, np.column_stack([t, u, x]), delimiter=",", header="t,u,x", comments="")
    out = run_json(capsys, "--drive", str(path))
    assert out["a"] == pytest.approx(17.0, rel=0.01)
    assert out["sigma_m"] < 2e-5


def bad_files(tmp_path):
    t = np.arange(0, 2, 0.01)
    swing = np.cos(5.4 * t)
    files = {}
    (tmp_path / "cols.csv").write_text("time,angle\n" + "\n".join(f"{a},{b}" for a, b in zip(t, swing)))
    files["cols.csv"] = "missing column"
    back = t.copy()
    back[100] = back[98]
    np.savetxt(tmp_path / "time.csv", np.column_stack([back, swing]), delimiter=",", header="t,theta", comments="")
    files["time.csv"] = "not strictly increasing"
    holes = swing.copy()
    holes[50] = math.nan
    np.savetxt(tmp_path / "nan.csv", np.column_stack([t, holes]), delimiter=",", header="t,theta", comments="")
    files["nan.csv"] = "NaN"
    np.savetxt(tmp_path / "short.csv", np.column_stack([t[:8], swing[:8]]), delimiter=",", header="t,theta", comments="")
    files["short.csv"] = "too short"
    np.savetxt(tmp_path / "still.csv", np.column_stack([t, np.full_like(t, 0.2)]), delimiter=",", header="t,theta", comments="")
    files["still.csv"] = "no motion"
    return files


def test_bad_input_gives_one_error_line_and_exit_code_2(tmp_path, capsys):
    for name, expected in bad_files(tmp_path).items():
        code = main(["identify", str(tmp_path / name)])
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert code == 2, name
        assert len(lines) == 1 and lines[0].startswith("rig identify: error: ") and name in lines[0], captured.err
        assert expected in lines[0]
        assert captured.out == ""


@pytest.mark.parametrize(
    "argv, expected",
    [
        ([], "at least one recording"),
        (["x.csv", "--model", "quadratic"], "unknown model 'quadratic'"),
        (["x.csv", "--method", "fast"], "unknown method 'fast'"),
        (["x.csv", "--start", "3", "--end", "2"], "is empty"),
        (["a.csv", "b.csv", "--out", "r.yaml"], "needs --joint"),
        (["missing.csv"], "no such recording"),
    ],
)
def test_bad_arguments(argv, expected, capsys):
    assert main(["identify", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err


def test_drive_alone_updates_an_existing_results_file(coulomb_csv, tmp_path, capsys):
    results = tmp_path / "results.yaml"
    assert main(["identify", coulomb_csv, "--model", "cubic", "--out", str(results)]) == 0
    p = plant.PlantParameters.for_uniform_bar(0.5, drive_per_s=12.0).vector()
    t = np.arange(0, 2.0, 2e-3)
    u = np.where(t < 1.0, 0.2, 0.0)
    x, _v = plant.simulate_cart(t, u, 0.0, 0.0, p, 2)
    drive = tmp_path / "steps.csv"
    np.savetxt(drive, np.column_stack([t, u, x]), delimiter=",", header="t,u,x", comments="")
    assert main(["identify", "--drive", str(drive), "--out", str(results)]) == 0
    updated = load_results(results)
    assert updated.drive_identified and updated.plant.drive_per_s == pytest.approx(12.0, rel=1e-3)
    assert "drive_note" not in updated.fits and updated.model == "cubic"
    capsys.readouterr()
    assert main(["identify", "--drive", str(drive), "--out", str(tmp_path / "none.yaml")]) == 2
    assert "must exist already" in capsys.readouterr().err


def test_a_drive_step_log_is_refused_and_points_to_drive(tmp_path, capsys):
    steps = tmp_path / "steps.mcap"
    assert main(["record", "--sim", "--drive-step", "--out", str(steps)]) == 0
    capsys.readouterr()
    assert main(["identify", str(steps)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert "a drive-step log" in captured.err and f"rig identify --drive {steps}" in captured.err
    out = run_json(capsys, "--drive", str(steps))
    assert out["a"] > 0


def test_drive_constant_from_the_simulated_rig_is_unbiased(tmp_path, capsys):
    """The simulated rig's drive constant (20 1/s) from its own drive steps: the instant
    within a sample interval at which a command took effect is fitted, not assumed."""
    steps = tmp_path / "steps.mcap"
    assert main(["record", "--sim", "--drive-step", "--out", str(steps)]) == 0
    capsys.readouterr()
    out = run_json(capsys, "--drive", str(steps))
    assert out["a"] == pytest.approx(20.0, rel=0.002)
    assert 0.0 <= out["switch_offset_s"] <= 1e-3


def test_drive_constant_with_commands_between_samples(tmp_path, capsys):
    """Commands switching at one instant within each sample interval (0.3 of it), the
    samples reporting the command in effect: a and that instant recovered."""
    p = plant.PlantParameters.for_uniform_bar(0.5, drive_per_s=25.0).vector()
    fine = np.arange(0, 3.0, 1e-4)
    command = np.where(((fine - 0.0006) % 1.0) < 0.5, 0.2, -0.2)
    x_fine, _v = plant.simulate_cart(fine, command, 0.0, 0.0, p, 1)
    every = 20  # samples every 2 ms; the switches sit 0.6 ms (0.3 of an interval) after one
    t, x = fine[::every], x_fine[::every]
    u = command[::every]
    path = tmp_path / "drive.csv"
    np.savetxt(path, np.column_stack([t, u, x]), delimiter=",", header="t,u,x", comments="", fmt="%.12g")
    out = run_json(capsys, "--drive", str(path))
    assert out["a"] == pytest.approx(25.0, rel=1e-3)
    assert out["switch_offset_s"] == pytest.approx(0.0006, abs=5e-5)


def drive_csv(path, a):
    p = plant.PlantParameters.for_uniform_bar(0.5, drive_per_s=a).vector()
    t = np.arange(0, 2.0, 2e-3)
    u = np.where(t < 1.0, 0.2, 0.0)
    x, _v = plant.simulate_cart(t, u, 0.0, 0.0, p, 2)
    np.savetxt(path, np.column_stack([t, u, x]), delimiter=",", header="t,u,x", comments="")
    return str(path)


def test_out_keeps_an_identified_drive_constant_unless_forced(coulomb_csv, tmp_path, capsys):
    results = tmp_path / "results.yaml"
    steps = drive_csv(tmp_path / "steps.csv", 12.0)
    assert main(["identify", coulomb_csv, "--model", "cubic", "--drive", steps, "--out", str(results)]) == 0
    capsys.readouterr()
    assert main(["identify", coulomb_csv, "--model", "linear", "--out", str(results)]) == 0
    err = capsys.readouterr().err
    assert f"{results}: kept the drive constant a = 12" in err and "--force" in err
    kept = load_results(results)
    assert kept.drive_identified and kept.plant.drive_per_s == pytest.approx(12.0, rel=1e-3)
    assert kept.model == "linear" and kept.plant.cubic_s_rad2 == 0.0
    assert set(kept.fits) >= {"linear", "drive"} and "drive_note" not in kept.fits and "cubic" not in kept.fits
    assert kept.sources == [coulomb_csv, steps]
    assert main(["identify", coulomb_csv, "--model", "linear", "--out", str(results), "--force"]) == 0
    assert "kept" not in capsys.readouterr().err
    replaced = load_results(results)
    assert not replaced.drive_identified and replaced.plant.drive_per_s == 20.0 and "drive" not in replaced.fits


def test_out_refuses_to_update_a_file_that_is_not_a_results_file(coulomb_csv, tmp_path, capsys):
    other = tmp_path / "sim.yaml"
    other.write_text("rig:\n  port: /dev/ttyUSB0\n")
    assert main(["identify", coulomb_csv, "--model", "linear", "--out", str(other)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out {other}: exists and is not a results file of rig (rig: unknown key" in err and "--force" in err
    assert other.read_text() == "rig:\n  port: /dev/ttyUSB0\n"


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["x.csv", "--force"], "give --out RESULTS too"),
        (["--drive", "d.csv", "--out", "r.yaml", "--force"], "give a recording FILE"),
    ],
)
def test_force_needs_out_and_a_recording(argv, expected, capsys):
    assert main(["identify", *argv]) == 2
    assert expected in capsys.readouterr().err


def test_table_explains_its_marks_and_its_reasons_are_flat(tmp_path, capsys):
    moving = write(tmp_path / "moving.csv", make_record(TRUTH, duration_s=3.0, rate_hz=200.0, theta0=1.0, seed=15))
    assert main(["identify", moving, "--model", "linear,coulomb"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{moving}: window ") and "start: start of the file, already in motion" in lines[0]
    assert "(" not in lines[0] and ")" not in lines[0]
    assert "LB p" in lines[3] and any(" ?" in line for line in lines[4:])
    assert lines[-3].strip().startswith("LB p = Ljung-Box p-value of the residual: small = residual not white")
    assert lines[-2].strip().startswith("?    = standard error unreliable: the value is at or near its bound")
    assert lines[-1].strip().startswith("!    = physically impossible")


def test_help_states_the_models_default_and_the_out_rule(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["identify", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: linear,coulomb,cubic)" in text
    assert "a drive constant identified earlier is kept" in text and "--force replaces the file outright" in text


# --- irregular sampling (issue 10): gaps handled and said, other units refused ---------------


def _gapped(tmp_path, spans, name="gap.csv"):
    record = make_record(TRUTH, duration_s=10.0, rate_hz=500.0, theta0=1.0, seed=21)
    keep = np.ones(record.t.shape[0], dtype=bool)
    for start, length in spans:
        keep &= ~((record.t > start) & (record.t < start + length))
    path = tmp_path / name
    np.savetxt(path, np.column_stack([record.t[keep], record.theta[keep]]), delimiter=",", header="t,theta", comments="", fmt="%.9g")
    return str(path)


@pytest.mark.parametrize("spans", [[(5.0, 1.0)], [(5.0, 3.0)], [(2.0, 1.0), (6.0, 0.5)]])
def test_a_gap_is_said_and_the_fit_is_as_good(spans, tmp_path, capsys):
    path = _gapped(tmp_path, spans)
    out = run_json(capsys, path, "--length", "0.5", "--model", "coulomb")
    assert out["notes"][0].startswith(f"samples are missing (a gap of {spans[0][1]:.3f} s at t = {spans[0][0]:.3f} s")
    coulomb = out["models"]["coulomb"]
    assert coulomb["params"]["coulomb"] == pytest.approx(TRUTH.coulomb_rad_s2, rel=0.05)
    assert main(["identify", path, "--length", "0.5", "--model", "coulomb"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[1].startswith("  note: samples are missing (a gap of")


@pytest.mark.parametrize(
    "scale, unit", [(1e3, "milliseconds"), (1e6, "microseconds")]
)
def test_time_in_another_unit_is_refused_at_once(scale, unit, tmp_path, capsys):
    record = make_record(TRUTH, duration_s=10.0, rate_hz=1000.0, theta0=1.0, seed=22)
    path = tmp_path / "ms.csv"
    np.savetxt(path, np.column_stack([record.t * scale, record.theta]), delimiter=",", header="t,theta", comments="", fmt="%.12g")
    started = time.monotonic()
    assert main(["identify", str(path)]) == 2
    assert time.monotonic() - started < 30  # refused before any fit (it used to run 166 s)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"time looks like {unit}" in err and "give t in seconds" in err


def test_drive_data_with_a_gap_is_refused(tmp_path, capsys):
    t = np.concatenate([np.arange(0, 1.0, 2e-3), np.arange(1.5, 2.0, 2e-3)])
    u = np.where(t < 0.5, 0.2, 0.0)
    x = np.cumsum(u) * 2e-3
    drive = tmp_path / "steps.csv"
    np.savetxt(drive, np.column_stack([t, u, x]), delimiter=",", header="t,u,x", comments="")
    assert main(["identify", "--drive", str(drive)]) == 2
    err = capsys.readouterr().err
    assert "samples are missing from the drive data (a gap of 0.50" in err and "t = 0.998 s" in err


def test_in_every_figure_the_recorded_and_simulated_curves_look_different(coulomb_csv, tmp_path, monkeypatch):
    from matplotlib.colors import to_rgba

    from rig.identify import plots

    seen = {}

    def capture(fig, path, *args, **kwargs):
        seen[path.name] = [(line.get_label(), to_rgba(line.get_color()), line.get_linewidth()) for ax in fig.axes for line in ax.get_lines()]
        import matplotlib.pyplot as plt

        plt.close(fig)
        return path

    monkeypatch.setattr(plots, "save", capture)
    assert main(["identify", coulomb_csv, "--plots", str(tmp_path / "figs")]) == 0
    compared = 0
    for name, lines in seen.items():
        styles = {label: (colour, width) for label, colour, width in lines}
        simulated = [label for label in styles if label.startswith("simulated")]
        if "recorded θ" in styles and simulated:
            compared += 1
            (c1, w1), (c2, w2) = styles["recorded θ"], styles[simulated[0]]
            assert max(abs(a - b) for a, b in zip(c1[:3], c2[:3])) > 0.3, name  # clearly other colours
            assert abs(w1 - w2) >= 1.0, name  # and widths, where the curves lie on each other
    assert compared == 3  # linear, coulomb, cubic


def test_the_papers_procedure_is_refused_on_a_window_too_long_for_it(tmp_path, capsys, monkeypatch):
    from rig.identify import paper

    long = make_record(TRUTH, duration_s=70.0, rate_hz=100.0, theta0=1.0, seed=23)
    path = write(tmp_path / "long.csv", long)

    def never(*args, **kwargs):
        raise AssertionError("the paper's integrator ran before the refusal")

    monkeypatch.setattr(paper, "simulate_rk45", never)  # refused up front, not after minutes of fitting
    assert main(["identify", path, "--method", "paper", "--length", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--method paper: the window is " in err and "at most 60 s" in err and "--start/--end" in err


def test_drive_given_what_is_not_drive_steps_points_to_rig_record_drive_step(tmp_path, capsys):
    """Review of main, finding 19: --drive with a balance log or a free vibration says what
    --drive takes, not "identify from a free-vibration recording"."""
    from tests.logio.helpers import write_balance_log, write_log
    from tests.test_batch_skip import _free_csv

    for path in (write_balance_log(tmp_path / "balance.mcap"), write_log(tmp_path / "free.mcap", 400).path,
                 _free_csv(tmp_path / "free.csv")):
        assert main(["identify", "--drive", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"rig identify: error: --drive {path}") and err.count("\n") == 1, err
        assert "rig record --drive-step" in err and "identify from a free-vibration recording" not in err, err


@pytest.mark.parametrize("argv, option", [(["--start", "-5"], "--start -5"), (["--end", "1000"], "--end 1000"),
                                          (["--start", "11", "--end", "12"], "--start 11"), (["--end", "-1"], "--end -1")])
def test_a_window_bound_outside_the_record_is_refused(tmp_path, capsys, argv, option):
    """Review of main, finding 23: --start/--end outside the record's span were accepted silently."""
    from tests.test_batch_skip import _free_csv

    path = _free_csv(tmp_path / "free.csv")  # 0 to 4 s
    assert main(["identify", str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig identify: error: {option}: outside the record ({path} spans 0 to "), err


def test_a_window_within_the_record_is_used(tmp_path, capsys):
    from tests.test_batch_skip import _free_csv

    path = _free_csv(tmp_path / "free.csv")
    assert main(["identify", str(path), "--start", "0", "--end", "3.5", "--model", "coulomb"]) == 0
    assert "window 0.000 to 3.500 s (given)" in capsys.readouterr().out
