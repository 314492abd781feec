"""`rig balance`: hold the pendulum upright with the LQR design, on hardware or the sim.

Designs the discrete LQR (as `rig lqr` does) at the loop rate, connects (``--port`` or
``--sim``), waits for the catch (|alpha| within the configured window; with ``--sim``
the simulated pendulum starts 0.05 rad from upright unless ``--start-angle`` says
otherwise; on a `rig sim --pty` port ``--lift`` has the simulated operator hold it there
and let go as the loop starts; otherwise a line on stderr asks the operator to lift it,
and a run that catches nothing reports "never caught within N s", reason not_caught),
balances for ``--duration`` seconds, stops (zero velocity, then clamp if configured) and
reports. ``--swing-up``: the bar starts hanging (at rest, or swinging: with ``--sim``
``--start-angle`` sets where it is let go, default 0) and is swung up by energy control
(`rig.control.swingup`, designed on the results file's k, a and Coulomb fit), caught by
the LQR, held, and let down again at the end (after ``--duration`` or Ctrl-C) before
the cart is clamped; a failed catch or a fall swings it up again (swing_up.max_attempts
in all). It is refused before anything moves when the identified plant cannot be swung
up within the track and the velocity limit, or when the LQR cannot hold the catch.
``--plots DIR`` draws angle, cart position, energy and phase over time from the log.
``--estimator filtered|kalman`` picks the state estimate (default: the
config's ``estimator``). Every tick is logged to an MCAP file (``--out``, default
``logs/balance-UTCTIME.mcap``, with ``-2``, ``-3``, ... added when that name is taken;
an existing ``--out`` file is refused unless ``--force``). ``--fault NAME@T`` injects
push, link_down, encoder_stuck, estop_button or encoder_error T seconds after the catch (``NAME@start+T``: after the
start of the run; simulated rig only). At a terminal a status
line shows angle, cart position, rate and deadline misses. ``--json`` prints one object:
outcome, reason, rate_hz, achieved_hz, ticks, deadline_misses, period_jitter_us
{p50, p99, max}, max_abs_alpha, max_abs_x, rms_alpha, log, with ``--swing-up``
swing_up {caught, time_s (start to the first catch), max_abs_x_m (the largest |x| while
swinging up), attempts}, and estimates (what the loop estimated while it ran, each value
with its standard error: the drive constant, with --swing-up the friction, and every
re-design it made: `rig.control.loop.BalanceResult.estimates`). ``--live [[HOST:]PORT]``
serves the run to Foxglove while it runs (`rig.live`): the telemetry stream, the ticks and
the events, with the log's schemas; with ``--sim`` the simulated rig then runs at real
speed. What the live view dropped is a note and a ``live`` metadata record in the log.
``--on-device``: the device runs the loop (`rig.control.device_loop`, PROTOCOL.md 5.10):
the host designs the same LQR, loads it with the estimator and the limits (with
``--swing-up`` the swing-up and let-down laws too: they run on the device), arms,
pings, logs the device's reports with the same tick schema and stops it; deadline
misses are the ticks the device missed. A device without the loop says so on stderr
and the run falls back to the host loop. On the host loop (a real rig, not --sim) a
warning comes first when this host's last `rig status --timing` at the rate said it
misses deadlines.

Exit status: 0 when balanced, 1 when the pendulum fell or the run was aborted (the
outcome says which), 2 for bad input, 130 after Ctrl-C and 143 after SIGTERM (the run
still stops the rig, finishes its log and reports: outcome aborted, reason interrupted
or terminated). Failure modes before the run, all raised before the log file is created
(a refused run leaves no file): `UsageError` for a
bad ``--fault`` or one timed at or after the duration, a missing params file, a bad rate
or duration, an existing ``--out`` without ``--force``, ``--lift`` or ``--fault`` on a
port that is not a pseudo-terminal (checked before connecting) or a rig that is not
simulated (checked after), a params file that cannot be linearised (Coulomb or Stribeck
friction, as `rig diagnose --out` may write); `ModelError` when the LQR has no solution;
the connection's errors.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
from pathlib import Path

from rig import configuration
from rig.arguments import config_file_value, config_value, hidden_alias, loaded, shown_default
from rig.configuration import RigConfig, SimConfig, option
from rig.connect import add_connection_arguments, open_rig
from rig.console import Console
from rig.control.config import BalanceConfig
from rig.control.supervisor import Outcome, StopReason
from rig.errors import UsageError
from rig.live.options import open_live
from rig.outputs import FOLDER, INPUT, OUTPUT, FileOption

EXIT_STATUS = {Outcome.BALANCED: 0, StopReason.INTERRUPTED: 130, StopReason.TERMINATED: 143}
"""Exit status by outcome or reason (the shell's 128 + SIGINT / SIGTERM); 1 otherwise."""

SIM_START_OFFSET_RAD = 0.05
"""With --sim the simulated pendulum starts this far from upright (the operator's lift)."""


def add_parser(subparsers):
    from rig.commands.lqr import add_estimator_argument
    from rig.live.options import add_live_argument

    parser = subparsers.add_parser(
        "balance",
        help="balance the pendulum upright with the LQR controller",
        description=(
            "Run the fixed-rate LQR balance loop with a safety supervisor. The controller engages "
            "when the pendulum is lifted to within the catch window of upright. Exit 0 when the "
            "pendulum was held for the whole duration, 1 when it fell or the run was aborted, 130 after "
            "Ctrl-C, 143 after SIGTERM (both still report and finish the log)."
        ),
    )
    add_connection_arguments(parser)
    shown_default(
        parser.add_argument(
            "--params", type=FileOption(INPUT, "results", "results"), metavar="FILE",
            help="identified results file from `rig identify` (default: nominal_plant in %(shown_default)s, or --balance-config's)",
        ),
        config_file_value("balance"),
    )
    shown_default(
        parser.add_argument(
            "--duration", type=option((BalanceConfig, "duration_s")), metavar="S",
            help="seconds to hold after the catch (default: %(shown_default)s)",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "duration_s", "s"),
    )
    shown_default(
        parser.add_argument(
            "--rate", type=option((BalanceConfig, "rate_hz")), metavar="HZ",
            help="loop rate, 200 to 10000 (default: %(shown_default)s; at most the device's fastest telemetry)",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "rate_hz", "Hz"),
    )
    shown_default(
        parser.add_argument(
            "--fault",
            action="append",
            default=[],
            metavar="NAME@T",
            help="simulated rig only: push, link_down, encoder_stuck, estop_button or encoder_error at T s after the catch, "
            "or NAME@start+T: after the start (repeatable; sizes and durations in %(shown_default)s)",
        ),
        config_file_value("balance"),
    )
    parser.add_argument(
        "--swing-up",
        action="store_true",
        help="start from hanging: swing the pendulum up by energy control, catch and hold it, let it down at the end",
    )
    parser.add_argument(
        "--plots", type=FileOption(FOLDER, "folder"), metavar="DIR",
        help="write balance.png (angle, cart position, energy, phase over time) into DIR",
    )
    shown_default(
        parser.add_argument(
            "--balance-config", type=FileOption(INPUT, "config", "config:balance"), metavar="FILE",
            help="balance config YAML (default: %(shown_default)s)",
        ),
        config_file_value("balance"),
    )
    add_estimator_argument(parser)
    parser.add_argument(
        "--on-device",
        action="store_true",
        help="run the balance loop on the device (the host designs, loads, supervises and logs); a device without it "
        "falls back to the host loop, saying so",
    )
    parser.add_argument(
        "--start-angle",
        type=option((SimConfig, "start_angle_rad")),
        metavar="RAD",
        help=f"with --sim: initial encoder angle (default pi - {SIM_START_OFFSET_RAD}; 0, hanging, with --swing-up)",
    )
    parser.add_argument(
        "--lift",
        action="store_true",
        help=(
            f"simulated rig only (a `rig sim --pty` port): the simulated operator holds the bar pi - {SIM_START_OFFSET_RAD} rad "
            "and lets go as the loop starts"
        ),
    )
    out = shown_default(
        parser.add_argument(
            "--out", type=FileOption(OUTPUT, "log", suffix=".mcap"), metavar="FILE.mcap",
            help="the MCAP tick log (default: balance-UTCTIME.mcap in %(shown_default)s); must not exist unless --force",
        ),
        config_value("balance", loaded(BalanceConfig, "balance"), "log_dir"),
    )
    hidden_alias(parser, out, "--log")
    parser.add_argument("--force", action="store_true", help="overwrite the --out file if it exists (never an input file)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    add_live_argument(parser)
    return parser


def _inputs(args) -> list[str | Path | None]:
    """Every file this run reads: the params file and the configs (never written)."""
    named = [(args.balance_config, "balance"), (args.config, "rig")]
    if args.sim:
        named.append((args.sim_config, "sim"))
    return [args.params, *(given or configuration.find_config(name) for given, name in named)]


def _log_path(args, config) -> tuple[Path, str | None]:
    """(path, stem): the --out file (checked by `rig.outputs`: never an input, an existing
    one only with --force; stem None), or the first free default name and its stem."""
    from rig.outputs import OutputPlan

    plan = OutputPlan("balance", _inputs(args))
    if args.plots:  # checked with the log, before anything moves
        plan.folder(args.plots, "--plots", writes=("balance.png",))
    if args.out:
        if Path(args.out).suffix.lower() != ".mcap" and args.out != os.devnull:
            plan.refuse_inputs(args.out, "--out")  # an input by another name is refused as such first
            raise UsageError(f"--out {args.out}: the balance log must be an .mcap file (or {os.devnull}: no log)")
        return plan.file(args.out, "--out", force=args.force).path, None
    from rig.arguments import utc_stamp

    stem = "balance-" + utc_stamp()
    return plan.file(_free_name(Path(config.log_dir), stem), "the log").path, stem


def _free_name(directory: Path, stem: str) -> Path:
    """``directory/stem.mcap``, or ``stem-N.mcap`` for the first N >= 2 not taken."""
    n = 1
    while True:
        path = directory / (f"{stem}.mcap" if n == 1 else f"{stem}-{n}.mcap")
        if not path.exists():
            return path
        n += 1


def _open_log(path: Path, stem: str | None, force: bool, virtual: bool = False, tap=None):
    """The tick log at ``path``; a default name (``stem`` given) taken meanwhile moves on.

    On a virtual clock (--sim) a full log queue waits for its writer instead of dropping.
    ``tap``: the live view's (`rig.live.LiveServer.tap`).
    """
    from rig.control.ticklog import McapTickLog
    from rig.errors import LogPathError

    while True:
        try:
            return McapTickLog(path, overwrite=force and stem is None, when_full="wait" if virtual else "drop", tap=tap)
        except LogPathError:
            if stem is None or not path.exists():
                raise
            path = _free_name(path.parent, stem)


def _close_log(log, result) -> None:
    """Finish the log; a failing write there (disk full) becomes a note on ``result``.

    Without a result an exception is on its way out already and stays the one reported.
    """
    from rig.errors import LogWriteError

    try:
        log.close(result.to_json() if result is not None else {"outcome": "error"})
    except LogWriteError as exc:
        if result is not None:
            result.notes.append(f"the log was not finished: {exc}")


def _may_be_simulator(port: str) -> bool:
    """Whether ``port`` can be a `rig sim --pty` port: a pseudo-terminal, or a pyserial URL
    (which may lead to one; the rig's own answer decides after connecting)."""
    if "://" in port:
        return True
    real = os.path.realpath(port)
    return real.startswith("/dev/pts/") or re.fullmatch(r"/dev/ttys\d+", real) is not None


def _swing_up_plant(args, config):
    """The swing-up's identified plant: --params' k, a and Coulomb fit, or the nominal plant."""
    from rig.control.swingup import swing_up_plant

    if args.params is None:
        return swing_up_plant(nominal=config.nominal_plant.parameters())
    from rig.results import load_results

    return swing_up_plant(load_results(args.params), source=args.params)


def _safe_span(rig, config) -> tuple[float, float]:
    """The cart's safe span (m): the travel less the supervisor's margin."""
    margin = config.supervisor.travel_margin_m
    if margin is None:
        margin = rig.travel_margin_m
    return rig.info.travel_min_m + margin, rig.info.travel_max_m - margin


def _half_span(rig, config) -> float:
    """The safe span's half width around the cart's set point (m)."""
    low, high = _safe_span(rig, config)
    centre = config.x_ref_m if config.x_ref_m is not None else 0.5 * (rig.info.travel_min_m + rig.info.travel_max_m)
    return min(high - centre, centre - low)


def _preflight(args, rig, design, config, swing_plant) -> None:
    """Say what is identified and what a plausible error would do (stderr); refuse (UsageError)
    a design whose default parameter puts the margin at risk (`rig.control.preflight`)."""
    from rig.control.preflight import run_preflight
    from rig.control.schedule import schedule_for

    results = None
    if args.params is not None:
        from rig.results import load_results

        results = load_results(args.params)
    preflight = run_preflight(
        design, config, half_span_m=_half_span(rig, config), velocity_limit_m_s=rig.safe_max_velocity_m_s, results=results,
        source=args.params, swing_up=args.swing_up, swing_plant=swing_plant, schedule=schedule_for(design, config) if args.swing_up else None,
    )
    for line in preflight.lines():
        print(f"rig balance: {line}", file=sys.stderr, flush=True)
    reason = preflight.refusal()
    if reason is not None:
        raise UsageError(reason)


def _check_swing_up(rig, design, config, swing_plant) -> None:
    """Refuse (UsageError) a plant that cannot be swung up here, or whose catch the LQR cannot hold."""
    from rig.control.swingup import check_catch, check_swing_up, predict

    half_span = _half_span(rig, config)
    limit = min(config.swing_up.max_velocity_m_s, rig.safe_max_velocity_m_s)
    prediction = predict(swing_plant, config.swing_up, rate_hz=config.rate_hz, half_span_m=half_span, velocity_limit_m_s=limit)
    check_swing_up(prediction, swing_plant, config.swing_up, half_span_m=half_span, velocity_limit_m_s=limit)
    check_catch(
        design, swing_plant, config.swing_up, angle_limit_rad=config.supervisor.angle_limit_rad, half_span_m=half_span,
        velocity_limit_m_s=rig.safe_max_velocity_m_s,
    )


def _plot(args, result, design, config, swing_plant, span) -> None:
    from rig.control.swingup_plots import plot_run
    from rig.plant import upright_energy

    params = swing_plant.vector if swing_plant is not None else design.params.vector()
    title = f"rig balance{' --swing-up' if swing_plant is not None else ''}: {result.outcome} ({result.reason})"
    for path in plot_run(
        result.log, args.plots, upright_energy_rad2_s2=float(upright_energy(params)), span_m=span,
        energy_cap_fraction=config.swing_up.energy_limit_fraction if swing_plant is not None else None, title=title,
        angle_limit_rad=config.supervisor.angle_limit_rad,
    ):
        print(f"rig balance: plot {path}", file=sys.stderr)


def _estimates_text(estimates: dict) -> str:
    """One line on what the loop estimated while it ran and what it loaded."""
    parts = []
    drive = estimates.get("drive_per_s") or {}
    if drive.get("value") is not None:
        parts.append(f"drive {drive['value']:.4g} +- {drive['stderr']:.2g} 1/s (designed on {estimates['design_drive_per_s']:.4g})")
    else:
        parts.append(f"drive: no estimate ({drive.get('status', 'off')})")
    when = {"swinging": "while swinging", "catch": "at the catch", "balancing": "while balancing"}
    loaded = [f"{r['drive_per_s_loaded']:.4g} 1/s {when.get(r['at'], r['at'])}" for r in estimates.get("redesigns", [])]
    if loaded:
        parts.append("re-designed for " + ", ".join(loaded))
    friction = estimates.get("friction") or {}
    viscous, coulomb = friction.get("viscous_per_s") or {}, friction.get("coulomb_rad_s2") or {}
    if viscous.get("value") is not None and coulomb.get("value") is not None:
        parts.append(
            f"friction: viscous {viscous['value']:.3g} +- {viscous['stderr']:.2g} 1/s, coulomb {coulomb['value']:.3g} +- {coulomb['stderr']:.2g} "
            f"rad/s^2 ({friction['windows']} half swings)"
        )
    put_off = sum((estimates.get("catches_put_off") or {}).values())
    if put_off:
        parts.append(f"catch put off on {put_off} ticks (its transient would not have held)")
    return "online: " + "; ".join(parts)


def run(args) -> int:
    from rig.commands.lqr import numerics_checked
    from rig.control.design import loop_verdict
    from rig.control.faults import check_within, parse_fault
    from rig.control.loop import check_run, run_balance, run_limit_s
    from rig.control.params import design_from_files

    faults = [parse_fault(text) for text in args.fault]
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration:g}: must be a positive number of seconds")
    if not args.sim and args.start_angle is not None:
        raise UsageError("--start-angle needs --sim (it sets the simulated rig's initial angle)")
    if args.swing_up and args.lift:
        raise UsageError("--swing-up starts from hanging: leave out --lift")
    with numerics_checked(args.params):
        design, config, _source = design_from_files(args.params, args.balance_config, rate_hz=args.rate, estimator=args.estimator)
        stable = loop_verdict(design, config)[0]
    if not stable:
        raise UsageError(
            f"the loop at {design.rate_hz:g} Hz is unstable (see `rig lqr`): change design.q/r, velocity_filter_hz or the rate"
        )
    duration = float(config.duration_s if args.duration is None else args.duration)

    rig_config = configuration.load(args.config, RigConfig, default_name="rig")
    sim_config = None
    if args.sim:
        sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
        start = args.start_angle if args.start_angle is not None else (0.0 if args.swing_up else math.pi - SIM_START_OFFSET_RAD)
        sim_config = dataclasses.replace(sim_config, start_angle_rad=start)
    port = args.port or (None if args.sim else rig_config.port)
    if not args.sim and (args.lift or faults) and not _may_be_simulator(str(port)):
        what = "--lift" if args.lift else "--fault"
        raise UsageError(
            f"{what} works only on the simulated rig (--sim, or a `rig sim --pty` port), and {port or 'the configured port'} is not a "
            "pseudo-terminal: on hardware, lift the pendulum by hand and leave out --lift and --fault"
        )
    swing_plant = _swing_up_plant(args, config) if args.swing_up else None
    check_within(faults, duration, run_limit_s(config, duration, args.swing_up))
    log_path, log_stem = _log_path(args, config)
    console = Console() if sys.stderr.isatty() else None
    source = str(args.config or configuration.find_config("rig") or "the rig config (defaults)")
    live = open_live(args.live, command="balance")
    try:
        with open_rig(port, sim=args.sim, rig_config=rig_config, sim_config=sim_config, rig_config_source=source,
                      sim_firmware=args.sim_firmware) as rig:
            if args.lift and rig.simulator is None:
                raise UsageError(f"--lift works only on the simulated rig, and {port} is not `rig sim --pty`: lift the pendulum by hand")
            on_device = args.on_device and rig.info.has_controller
            if args.on_device and not on_device:
                print(
                    f"rig balance: {rig.info.port} has no balance loop on the device (its firmware does not announce "
                    "it): balancing on the host loop instead",
                    file=sys.stderr, flush=True,
                )
            if on_device:
                from rig.control.device_loop import check_device_run

                reports = check_device_run(rig, design, config, faults=faults)
                check_run(rig, design, dataclasses.replace(config, telemetry_rate_hz=reports), duration_s=duration,
                          swing_up=args.swing_up)
            else:
                check_run(rig, design, config, duration_s=duration, faults=faults, swing_up=args.swing_up)
                if not rig.clock.is_virtual:
                    from rig.control.timing import warning_for

                    warning = warning_for(config.rate_hz)
                    if warning is not None:
                        print(f"rig balance: warning: {warning}", file=sys.stderr, flush=True)
            if swing_plant is not None:
                _check_swing_up(rig, design, config, swing_plant)
            _preflight(args, rig, design, config, swing_plant)
            simulated = rig.simulator is not None
            feed = None
            if live is not None:
                from rig.live.feeds import RigTelemetryFeed
                from rig.live.pace import pace_to_wall_clock

                if pace_to_wall_clock(rig.clock):
                    print("rig balance: --live with --sim: the simulated rig runs at real speed", file=sys.stderr, flush=True)
                feed = RigTelemetryFeed(live, rig)
            log = _open_log(log_path, log_stem, args.force, virtual=rig.clock.is_virtual, tap=live.tap() if live else None)
            result = None
            try:
                if args.lift:
                    rig.simulator.hold(math.pi - SIM_START_OFFSET_RAD)
                elif not args.sim and not args.swing_up and simulated:
                    print(
                        f"rig balance: {port} is the simulated rig, whose pendulum nobody can lift by hand: give --lift to "
                        f"have its operator hold it upright; waiting for a catch as it stands",
                        file=sys.stderr,
                        flush=True,
                    )
                elif not args.sim and not args.swing_up:
                    print(
                        f"rig balance: lift the pendulum upright by hand; the controller engages within {config.catch_angle_rad:g} rad",
                        file=sys.stderr,
                        flush=True,
                    )
                remote_stop = None
                if live is not None:
                    from rig.control.loop import RemoteStop

                    remote_stop = RemoteStop()
                    live.on_estop(remote_stop.request)
                if on_device:
                    from rig.control.device_loop import run_device_balance

                    result = run_device_balance(
                        rig, design, config, duration_s=duration, log=log, console=console, swing_up=swing_plant,
                        remote_stop=remote_stop,
                    )
                else:
                    result = run_balance(
                        rig, design, config, duration_s=duration, faults=faults, log=log, console=console, swing_up=swing_plant,
                        remote_stop=remote_stop,
                    )
            finally:
                if live is not None:
                    live.on_estop(None)
                if feed is not None:
                    feed.stop()
                _close_log(log, result)
            span = _safe_span(rig, config)
    finally:
        if live is not None:
            live.close()
    if args.plots:
        _plot(args, result, design, config, swing_plant, span)
    if live is not None:
        result.notes += live.notes + [live.summary()]
    for note in result.notes:
        print(f"rig balance: note: {note}", file=sys.stderr)
    if args.json and result.outcome != Outcome.BALANCED:
        print(f"rig balance: {result.outcome}: {result.reason}: {result.message}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        j = result.period_jitter_us
        print(f"{result.outcome}: {result.reason} ({result.message})")
        print(
            f"  {result.ticks} ticks at {result.achieved_hz:.1f} of {result.rate_hz:g} Hz, {result.deadline_misses} deadline misses, "
            f"period jitter p50 {j['p50']:.0f} us, p99 {j['p99']:.0f} us, max {j['max']:.0f} us"
        )
        said = [f"{f['fault']} at {f['t_s']:.2f} s after the {f['counted_from']}" for f in result.faults_injected]
        said += [f"{label} not injected (the run ended first)" for label in result.faults_not_injected]
        if said:
            print(f"  faults: {'; '.join(said)}")
        if result.caught:
            print(
                f"  held {result.engaged_s:.2f} s: max |alpha| {result.max_abs_alpha:.4f} rad, rms {result.rms_alpha:.4f} rad, "
                f"max |x| {result.max_abs_x:.3f} m"
            )
        elif result.reason == "not_caught":
            hint = "; on the simulated rig --lift lifts it" if not args.sim and not args.lift and simulated else ""
            print(f"  never caught within {config.catch_timeout_s:g} s (|alpha| never within {config.catch_angle_rad:g} rad of upright{hint})")
        else:
            print("  never caught: the run stopped before the pendulum came upright")
        if result.swing_up is not None:
            su = result.swing_up
            when = f"caught {su['time_s']:.2f} s after the start" if su["caught"] else "never caught"
            print(f"  swing-up: {when}, {su['attempts']} attempt(s), max |x| {su['max_abs_x_m']:.3f} m while swinging")
        if result.estimates:
            print(f"  {_estimates_text(result.estimates)}")
        print(f"  log {result.log}")
    return EXIT_STATUS.get(result.outcome, EXIT_STATUS.get(result.reason, 1))
