"""`rig record`: clamp the cart, log the pendulum's free vibration (or drive steps) to MCAP.

Free vibration (the default): handshake; start telemetry and log every sample; clamp
the cart; on the simulated rig hold the bar at the configured angle and let go (on
hardware, tell the operator to lift it and let go); detect the release *from the angle*
(the bar held still away from hanging, then falling back by more than
``release_drop_rad``; the release time is refined back to the last sample at the held
level); record until the amplitude (half the peak-to-peak angle over the last
``decay_window_s``) has decayed into the noise (``end_noise_factor`` times the noise
measured while held, at least ``end_min_counts`` encoder steps) or ``--duration`` seconds
after the release have passed; unclamp; print a summary. The detection, the amplitudes and
the summary use the angle wrapped to (-pi, pi], so an encoder that has counted a full turn
still reads 0 hanging; the log keeps the angle as measured.

``--drive-step``: with the pendulum hanging and the cart free, command velocity steps
(+v, 0, -v, 0, -v, 0, +v, 0 for ``step_s`` each, so the cart returns to its start) and
log them the same way, for the drive constant a of eq. (1): the telemetry holds the
commanded velocity u and the cart position x, so `load_record` gives t, u, x.

The log layout is in `rig.logio.session` (channels /telemetry, /link, /events; metadata
session, device, software, config.rig, config.record, config.sim; the config YAML files
attached). Events: clamped, sim_hold, lifted, release_detected, recording_ended,
unclamped (drive steps: unclamped, steps_started, step, recording_ended).

Stopping and faults:
- Faults left latched by an earlier session (its watchdog trips once that host stops
  pinging) are cleared before telemetry starts; the summary's ``faults`` are those
  latched during this recording. A fault whose cause is still present cannot be cleared:
  `DeviceFault` before anything is clamped, no file left behind.
- Ctrl-C or SIGTERM: the recording ends ("interrupted"), the file is finished and the
  cart unclamped; exit 130 (143 for SIGTERM). A second Ctrl-C aborts at once.
- The port disappears or the rig falls silent after the release: the file so far is
  finished and valid; `RigConnectionError`, exit 1.
- No release within ``release_timeout_s``: the cart is unclamped and no file is left
  behind; `ReleaseTimeout`, exit 1. Ctrl-C/SIGTERM before the release: the same,
  `RecordingCancelled`, exit 130. Any other error before the release: the same, with
  that error.
- Any other error after the release (a full disk, a second Ctrl-C): the log is closed
  as far as it can be (then `rig recover` it) and the cart unclamped, and the error
  propagates.
- The output exists without --force, is not ``.mcap``, or cannot be created: a
  `UsageError` before anything is clamped (exit 2).
- Drive steps: a cart too near a travel limit for the planned steps is refused
  (`UsageError`) before it moves; reaching the travel margin stops the drive
  (`SafetyStop`); a latched device fault stops it (`DeviceFault`).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from rig import config as configuration
from rig.config import RigConfig, SimConfig
from rig.connect import add_connection_arguments, rig_from_args
from rig.driver.protocol_rig import describe_faults
from rig.errors import DeviceFault, RigConnectionError, RigError, SafetyStop, UsageError
from rig.interface import Rig
from rig.logio import TimeAnchor, link_values, open_session_log, telemetry_values
from rig.logio.writer import LogPathError, McapLog, path_error


@dataclasses.dataclass(frozen=True)
class DriveStepConfig:
    """Velocity steps for the drive constant: ``velocity_m_s`` for ``step_s`` each.

    cycles: repetitions of (+v, 0, -v, 0, -v, 0, +v, 0) (``--duration`` repeats cycles to
    fill it instead). settle_s: time at rest before the first step and after the last.
    """

    velocity_m_s: float = 0.2
    step_s: float = 0.5
    cycles: int = 2
    settle_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("velocity_m_s", "step_s", "cycles"):
            if not getattr(self, name) > 0:
                raise ValueError(f"drive_step.{name} must be positive")
        if self.settle_s < 0:
            raise ValueError("drive_step.settle_s must not be negative")


@dataclasses.dataclass(frozen=True)
class RecordConfig:
    """The recorder's settings (configs/record.yaml); times in s, angles in rad.

    out_dir: where logs go without --out. max_duration_s: the longest free vibration
    without --duration. release_timeout_s: how long to wait for the bar to be lifted and
    released. lift_threshold_rad: a bar farther than this from hanging counts as lifted.
    still_window_s / release_drop_rad: lifted and moving less than release_drop_rad over
    still_window_s counts as held; falling away from the held angle by more than
    release_drop_rad is the release. sim_hold_angle_rad: where the simulated rig's
    "operator" holds the bar (None: the sim config's hold_angle_rad); sim_hold_s: how
    long before letting go. decay_window_s: the window of the amplitude (longer than a
    period). end_noise_factor, end_min_counts: the amplitude that counts as decayed into
    the noise. poll_interval_s: how often samples are fetched and written.
    link_timeout_s: no sample for this long = the rig is gone. progress_interval_s:
    refresh of the progress line (wall time). flush_interval_s: log time between
    flushes (at most 1 s: the crash-loss budget).
    """

    out_dir: str = "logs"
    max_duration_s: float = 300.0
    release_timeout_s: float = 60.0
    lift_threshold_rad: float = 0.1
    still_window_s: float = 0.2
    release_drop_rad: float = 0.02
    sim_hold_angle_rad: float | None = None
    sim_hold_s: float = 0.5
    decay_window_s: float = 2.0
    end_noise_factor: float = 8.0
    end_min_counts: int = 3
    poll_interval_s: float = 0.02
    link_timeout_s: float = 0.5
    progress_interval_s: float = 0.2
    flush_interval_s: float = 0.5
    drive_step: DriveStepConfig = dataclasses.field(default_factory=DriveStepConfig)

    def __post_init__(self) -> None:
        for name in (
            "max_duration_s",
            "release_timeout_s",
            "lift_threshold_rad",
            "still_window_s",
            "release_drop_rad",
            "decay_window_s",
            "end_noise_factor",
            "poll_interval_s",
            "link_timeout_s",
            "progress_interval_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if not 0 < self.flush_interval_s <= 1.0:
            raise ValueError("flush_interval_s must be in (0, 1] s")
        if self.release_drop_rad >= self.lift_threshold_rad:
            raise ValueError("release_drop_rad must be below lift_threshold_rad")


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` in (-pi, pi]: an encoder that counted a full turn still reads 0 hanging."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


class ReleaseTimeout(RigError):
    """The pendulum was not lifted and released in time; nothing was recorded."""


class RecordingCancelled(RigError):
    """Ctrl-C or SIGTERM before the release: the cart was unclamped, nothing was recorded."""

    exit_code = 130


# -- command line --------------------------------------------------------------------


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "record",
        help="log the pendulum's free vibration (cart clamped) or drive steps to MCAP",
        description=(
            "Clamp the cart, have the pendulum lifted and released (the simulated rig does "
            "this itself), detect the release from the angle and log the free vibration to "
            "MCAP until it has decayed into the noise or --duration seconds have passed; "
            "then unclamp and print a summary. With --drive-step, log velocity steps of "
            "the free cart with the pendulum hanging instead (for the drive constant a). "
            "Ctrl-C or SIGTERM finish a valid file. Settings: configs/record.yaml."
        ),
    )
    add_connection_arguments(parser)
    parser.add_argument("--record-config", metavar="FILE", help="recorder config YAML (default configs/record.yaml)")
    parser.add_argument("--duration", type=float, metavar="S", help="seconds to record after the release (drive steps: in total)")
    parser.add_argument("--out", metavar="FILE", help="output .mcap (default logs/free-vibration-UTCTIME.mcap)")
    parser.add_argument("--note", default="", metavar="TEXT", help="operator's note, stored in the log's metadata")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--drive-step", action="store_true", help="record velocity steps of the free cart instead")
    parser.add_argument("--json", action="store_true", help="print only one JSON object (path, samples, rate_hz, duration_s, ...)")
    return parser


def run(args) -> int:
    record_config = configuration.load(args.record_config, RecordConfig, default_name="record")
    kind = "drive_step" if args.drive_step else "free_vibration"
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration!r}")
    out = _output_path(args.out, record_config, kind, args.force)
    rig_config_path = args.config or configuration.find_config("rig")
    sim_config_path = args.sim_config or configuration.find_config("sim")
    record_config_path = args.record_config or configuration.find_config("record")
    rig_config = configuration.load(args.config, RigConfig, default_name="rig")
    interactive = sys.stderr.isatty()
    console = Console(show_progress=interactive and not args.json, speak=not args.json or interactive)
    with StopSignals() as stop:
        rig = rig_from_args(args, need_port_default=True)
        try:
            sim_config = None
            if rig.is_simulated:  # for the hold angle; stored only when it is this process's simulator
                sim_config = configuration.load(args.sim_config, SimConfig, default_name="sim")
            stored_sim = sim_config if args.sim else None
            log, telemetry, link = open_session_log(
                out,
                rig,
                kind=kind,
                note=args.note,
                configs={"rig": rig_config, "record": record_config, **({"sim": stored_sim} if stored_sim else {})},
                config_files={"rig": rig_config_path, "record": record_config_path, "sim": sim_config_path if stored_sim else None},
                overwrite=args.force,
                flush_interval_s=record_config.flush_interval_s,
            )
            session = Session(rig, log, telemetry, link, rig_config, record_config, stop, console)
            if args.drive_step:
                summary = session.drive_steps(args.duration)
            else:
                summary = session.free_vibration(args.duration, sim_config)
        finally:
            rig.close()
    summary["path"] = str(out)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    if summary["ended"] == "interrupted":
        return 143 if stop.signal == signal.SIGTERM else 130
    return 0


def _output_path(given: str | None, config: RecordConfig, kind: str, force: bool) -> Path:
    if given is None:
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
        out = Path(config.out_dir) / f"{kind.replace('_', '-')}-{stamp}.mcap"
    else:
        out = Path(given)
    if out.suffix.lower() != ".mcap":
        raise UsageError(f"--out {out}: the recording must be an .mcap file (export CSV with `rig export`)")
    if out.is_dir():
        raise UsageError(f"--out {out}: is a directory; give a file name ending in .mcap")
    if out.exists() and not force:
        raise UsageError(f"--out {out}: already exists; choose another name or pass --force to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise LogPathError(f"{out}: cannot create it: {out.parent} (or a part of it) is a file, not a directory") from None
    except OSError as exc:
        raise path_error(out, exc) from None
    return out


def _print_summary(s: dict) -> None:
    ended = {
        "decayed": "the amplitude decayed into the noise",
        "duration": "--duration reached",
        "max_duration": "the configured max_duration_s reached",
        "interrupted": "interrupted (the file is complete)",
        "steps_done": "all steps done",
    }.get(s["ended"], s["ended"])
    where = f"simulated rig on {s['port']}" if s["simulated"] and "simulated" not in s["port"] else s["port"]
    print(f"recorded {s['path']}  ({s['kind'].replace('_', ' ')}, {where})")
    print(f"  samples    {s['samples']} at {s['rate_hz']:.1f} Hz over {s['duration_s']:.2f} s; ended: {ended}")
    if s["kind"] == "free_vibration":
        print(
            f"  amplitude  {s['amplitude_start_rad']:.4f} rad at the start, {s['amplitude_end_rad']:.4f} rad at the end "
            f"(noise {s['noise_rad']:.2g} rad; released at {s['release_angle_rad']:+.4f} rad)"
        )
    else:
        print(f"  steps      {s['steps']} of {s['step_velocity_m_s']:g} m/s for {s['step_s']:g} s; cart {s['cart_min_m']:+.3f} .. {s['cart_max_m']:+.3f} m")
    print(
        f"  link       {s['dropped_samples']} dropped samples, {s['crc_errors']} CRC errors, "
        f"{s['sequence_gaps']} sequence gaps, faults: {s['faults']}"
    )
    if s.get("warning"):
        print(f"  warning    {s['warning']}")


# -- stopping ------------------------------------------------------------------------


class StopSignals:
    """While active, SIGINT and SIGTERM set `requested` instead of killing; a second SIGINT aborts."""

    def __init__(self):
        self.requested = False
        self.signal: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum, _frame) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        self.signal = signum

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


# -- output --------------------------------------------------------------------------


class Console:
    """Operator messages and the live progress line, both on stderr."""

    def __init__(self, show_progress: bool, speak: bool, stream=None):
        self.show_progress = show_progress
        self.speak = speak
        self.stream = stream or sys.stderr
        self._last = -math.inf
        self._shown = False

    def say(self, text: str) -> None:
        if self.speak:
            self._clear()
            print(text, file=self.stream, flush=True)

    def progress(self, text: str, interval_s: float) -> None:
        if not self.show_progress:
            return
        now = time.monotonic()
        if now - self._last < interval_s:
            return
        self._last = now
        self.stream.write("\r" + text.ljust(78)[:78])
        self.stream.flush()
        self._shown = True

    def _clear(self) -> None:
        if self._shown:
            self.stream.write("\r" + " " * 78 + "\r")
            self.stream.flush()
            self._shown = False

    def done(self) -> None:
        self._clear()


# -- the recording -------------------------------------------------------------------


class Session:
    """One recording on an open rig into an open log (see the module docstring)."""

    def __init__(self, rig: Rig, log: McapLog, telemetry, link, rig_config: RigConfig, config: RecordConfig, stop: StopSignals, console: Console):
        self.rig = rig
        self.clock = rig.clock
        self.log = log
        self.telemetry = telemetry
        self.link = link
        self.rig_config = rig_config
        self.config = config
        self.stop = stop
        self.console = console
        self.rate_hz = rig_config.telemetry_rate_hz
        self.anchor: TimeAnchor | None = None
        self.t_us: list[int] = []
        self.angle: list[float] = []
        self.cart: list[float] = []
        self.faults_seen = 0
        self.stepping = False
        self.dropped = 0
        self.clamped = False
        self._next_poll = 0.0
        self._next_link_us = 0
        self._progress_text = None

    # -- plumbing ------------------------------------------------------------------
    def start(self) -> None:
        self._clear_faults()
        self.rig.start_telemetry(self.rate_hz)
        self.rig.collect(True)
        first = self.rig.wait_for_sample(max(self.config.link_timeout_s, self.rig_config.answer_timeout_s))
        self.anchor = TimeAnchor.at_sample(first, self.clock)
        self._next_poll = self.clock.now()
        self._next_link_us = first.device_time_us
        self.pump()

    def _clear_faults(self) -> None:
        """Clear what an earlier session left latched (its watchdog trips once the host stops
        pinging); `faults_seen` then counts only faults latched during this recording."""
        try:
            self.rig.clear_faults()
        except DeviceFault as exc:
            latched = f" ({describe_faults(exc.faults)})" if exc.faults else ""
            raise DeviceFault(
                f"{self.rig.info.port}: cannot clear the latched fault{latched}: its cause is still present "
                "(cart at a travel limit, e-stop pressed or encoder disconnected?); remove it and record again",
                exc.faults,
            ) from None
        self.faults_seen = 0

    def now_ns(self) -> int:
        return self.anchor.host_log_time_ns(self.clock.now())

    def event(self, name: str, log_time_ns: int | None = None, **detail) -> None:
        self.log.event(self.now_ns() if log_time_ns is None else log_time_ns, name, **detail)

    def pump(self) -> int:
        """Wait for the next poll, write every new sample; returns how many arrived."""
        self.clock.sleep_until(self._next_poll)
        self._next_poll = max(self._next_poll + self.config.poll_interval_s, self.clock.now())
        batch = self.rig.drain()
        if not batch:
            self.rig.wait_for_sample(self.config.link_timeout_s)
            batch = self.rig.drain()
        anchor, log, channel = self.anchor, self.log, self.telemetry
        period_us = 1e6 / self.rate_hz
        last = self.t_us[-1] if self.t_us else None
        for s in batch:
            t = s.device_time_us
            log.write(channel, anchor.log_time_ns(t), telemetry_values(s), anchor.host_log_time_ns(s.received_s))
            if last is not None and t - last > 1.5 * period_us:
                self.dropped += round((t - last) / period_us) - 1
            last = t
            self.t_us.append(t)
            self.angle.append(wrap_angle(s.angle_rad))
            self.cart.append(s.cart_position_m)
            self.faults_seen |= int(s.faults)
        if last is not None and last >= self._next_link_us:
            log.write(self.link, anchor.log_time_ns(last), link_values(self.rig.counters()))
            self._next_link_us = last + 1_000_000
        if self._progress_text:
            self.console.progress(self._progress_text(), self.config.progress_interval_s)
        return len(batch)

    def _amplitude(self, start: int, end: int | None = None) -> float:
        window = np.asarray(self.angle[start:end])
        return float(np.ptp(window) / 2.0) if window.size else 0.0

    def _index_at(self, device_us: int) -> int:
        return int(np.searchsorted(np.asarray(self.t_us), device_us))

    def _unclamp(self) -> str:
        """Release the cart; returns a warning ('' when fine)."""
        if not self.clamped:
            return ""
        try:
            self.rig.clamp(False)
            self.clamped = False
            self.event("unclamped")
            return ""
        except RigError as exc:
            return f"could not unclamp the cart: {exc}"

    def _discard(self) -> None:
        """Abandon the log: close it and delete the file (nothing worth keeping was recorded)."""
        try:
            self.log.close()
        except RigError:
            pass
        try:
            self.log.path.unlink()
        except OSError:
            pass

    def _common_summary(self, kind: str, start: int, end: int, ended: str) -> dict:
        counters = self.rig.counters()
        samples = max(end - start, 0)
        duration = (self.t_us[end - 1] - self.t_us[start]) * 1e-6 if samples > 1 else 0.0
        return {
            "kind": kind,
            "port": self.rig.info.port,
            "simulated": self.rig.is_simulated,
            "samples": samples,
            "samples_logged": len(self.t_us),
            "rate_hz": (samples - 1) / duration if duration > 0 else 0.0,
            "duration_s": duration,
            "ended": ended,
            "dropped_samples": self.dropped,
            "crc_errors": counters.crc_errors,
            "sequence_gaps": counters.sequence_gaps,
            "faults": describe_faults(self.faults_seen),
        }

    def _finish_after_error(self, kind: str, start: int, ended: str) -> None:
        """Best effort after an error: end the log, unclamp, close the file."""
        self._stop_drive()
        try:
            end = len(self.t_us)
            if end:
                self._finish(self._common_summary(kind, start, end, ended), self.t_us[-1])
        except (RigError, OSError):
            self._unclamp()
            try:
                self.log.close()
            except RigError:
                pass
        self.console.done()

    def _finish(self, summary: dict, ended_at_us: int) -> dict:
        self.event("recording_ended", self.anchor.log_time_ns(ended_at_us), reason=summary["ended"], samples=summary["samples"])
        warning = self._unclamp()
        if warning:
            summary["warning"] = warning
        self.log.add_metadata("summary", summary)
        self.log.close()
        self.console.done()
        return summary

    # -- free vibration ------------------------------------------------------------
    def free_vibration(self, duration_s: float | None, sim_config: SimConfig | None) -> dict:
        config = self.config
        try:
            self.start()
            self.rig.clamp(True)
            self.clamped = True
            self.event("clamped")
            self.rig.keepalive(True)
            release = self._await_release(sim_config)
        except BaseException as exc:
            warning = self._unclamp()
            self._discard()
            self.console.done()
            if isinstance(exc, RigError) and exc.args:
                notes = [] if isinstance(exc, (ReleaseTimeout, RecordingCancelled)) else ["nothing recorded"]
                notes += [warning] if warning else []
                if notes:
                    exc.args = (f"{exc.args[0]}; {'; '.join(notes)}", *exc.args[1:])
            raise
        limit_s = duration_s if duration_s is not None else config.max_duration_s
        return self._record_decay(release, limit_s, "duration" if duration_s is not None else "max_duration")

    def _await_release(self, sim_config: SimConfig | None) -> dict:
        config = self.config
        rpc = self.rig.info.radians_per_count
        simulated = self.rig.is_simulated
        still_n = max(int(config.still_window_s * self.rate_hz), 3)
        if simulated:
            hold = config.sim_hold_angle_rad
            if hold is None:
                hold = (sim_config or SimConfig()).hold_angle_rad
            self.rig.sim_hold(hold)
            self.event("sim_hold", angle_rad=hold)
        else:
            self.console.say(
                f"cart clamped. Lift the pendulum (more than {config.lift_threshold_rad:g} rad, e.g. to 1 rad), hold it still, "
                f"and let go; waiting up to {config.release_timeout_s:g} s (Ctrl-C to cancel)"
            )
        self._progress_text = lambda: f"waiting for the release: angle {self.angle[-1]:+.3f} rad"
        deadline = self.clock.now() + config.release_timeout_s
        lifted_at: int | None = None
        held: float | None = None
        held_since_us = 0
        held_from = 0
        released_by_sim = False
        scan = len(self.angle)
        while True:
            if self.stop.requested:
                raise RecordingCancelled(f"stopped before the pendulum was released; nothing recorded, no {self.log.path} written")
            if self.clock.now() > deadline:
                raise ReleaseTimeout(
                    f"no release detected within {config.release_timeout_s:g} s on {self.rig.info.port}: lift the "
                    f"pendulum more than {config.lift_threshold_rad:g} rad, hold it still for {config.still_window_s:g} s and "
                    f"let go (is the encoder connected? angle now {self.angle[-1]:+.4f} rad); no file written"
                )
            self.pump()
            angle = self.angle
            for j in range(scan, len(angle)):
                a = angle[j]
                if held is None:
                    if abs(a) <= config.lift_threshold_rad:
                        lifted_at = None
                        continue
                    if lifted_at is None:
                        lifted_at = j
                        self.event("lifted", self.anchor.log_time_ns(self.t_us[j]), angle_rad=a)
                    if j - lifted_at + 1 >= still_n:
                        window = angle[j - still_n + 1 : j + 1]
                        if max(window) - min(window) < config.release_drop_rad / 2:
                            held = float(np.median(window))
                            held_since_us = self.t_us[j]
                            held_from = j - still_n + 1
                    continue
                if abs(a - held) <= config.release_drop_rad:
                    continue
                if abs(a) < abs(held):
                    release = self._released(j, held, held_from, still_n, rpc)
                    if release is not None:
                        return release
                held = None  # lifted further, or lowered by hand: wait until it is held still again
                lifted_at = j
            scan = len(angle)
            if simulated and held is not None and not released_by_sim:
                if self.t_us[-1] - held_since_us >= config.sim_hold_s * 1e6:
                    self.rig.sim_release()
                    released_by_sim = True

    def _released(self, trigger: int, held: float, held_from: int, still_n: int, radians_per_count: float) -> dict | None:
        """The release: walk back from the trigger to the last sample at the held level.

        The noise is measured over the still window that established the hold (the
        sample-to-sample differences, so a slow drift of the operator's hand does not count).
        A fall that took longer than ``still_window_s`` to drop ``release_drop_rad`` is a
        hand lowering the bar, not gravity (a bar released at 0.1 rad drops that far in
        about 0.12 s): None. With a shaky hand the start is uncertain by about a quarter of
        the tremor period; the identifier fits the initial state, so a start a few
        milliseconds late costs nothing.
        """
        angle = self.angle
        before = np.asarray(angle[held_from : held_from + still_n])
        noise = float(np.std(np.diff(before)) / math.sqrt(2.0)) if before.size > 3 else radians_per_count
        noise = max(noise, radians_per_count / math.sqrt(12.0))
        tolerance = max(4.0 * noise, 2.0 * radians_per_count)
        k = trigger
        while k > held_from and abs(angle[k - 1] - held) > tolerance:
            k -= 1
        if (self.t_us[trigger] - self.t_us[k]) * 1e-6 > self.config.still_window_s:
            return None
        release = {
            "index": k,
            "device_time_us": self.t_us[k],
            "angle_rad": angle[k],
            "held_angle_rad": held,
            "noise_rad": noise,
            "detected_after_s": (self.t_us[trigger] - self.t_us[k]) * 1e-6,
        }
        self.event(
            "release_detected",
            self.anchor.log_time_ns(self.t_us[k]),
            release_device_time_us=self.t_us[k],
            angle_rad=angle[k],
            held_angle_rad=held,
            noise_rad=noise,
            detected_after_s=release["detected_after_s"],
        )
        return release

    def _record_decay(self, release: dict, limit_s: float, limit_reason: str) -> dict:
        config = self.config
        start = release["index"]
        start_us = release["device_time_us"]
        end_us = start_us + round(limit_s * 1e6)
        window_us = round(config.decay_window_s * 1e6)
        window_n = max(int(config.decay_window_s * self.rate_hz), 2)
        threshold = max(config.end_noise_factor * release["noise_rad"], config.end_min_counts * self.rig.info.radians_per_count)
        amplitude = abs(release["angle_rad"])
        self._progress_text = lambda: (
            f"recording {(self.t_us[-1] - start_us) * 1e-6:6.1f} s  {len(self.t_us) - start:7d} samples  "
            f"amplitude {amplitude:.4f} rad"
        )
        ended = None
        lost: RigConnectionError | None = None
        try:
            while ended is None:
                if self.stop.requested:
                    ended = "interrupted"
                    break
                try:
                    self.pump()
                except RigConnectionError as exc:
                    lost = exc
                    ended = "connection_lost"
                    break
                recent = max(len(self.t_us) - window_n, start)
                amplitude = self._amplitude(recent)
                if self.t_us[-1] >= end_us:
                    ended = limit_reason
                elif self.t_us[-1] - start_us >= window_us and amplitude < threshold:
                    ended = "decayed"
        except BaseException:
            self._finish_after_error("free_vibration", start, "error")
            raise
        end = len(self.t_us)
        if ended == limit_reason:
            end = min(self._index_at(end_us) + 1, len(self.t_us))
        summary = self._common_summary("free_vibration", start, end, ended)
        summary.update(
            {
                "release_angle_rad": release["angle_rad"],
                "amplitude_start_rad": self._amplitude(start, min(start + window_n, end)),
                "amplitude_end_rad": self._amplitude(max(end - window_n, start), end),
                "noise_rad": release["noise_rad"],
                "end_threshold_rad": threshold,
            }
        )
        ended_at_us = self.t_us[end - 1]
        if lost is not None:
            self.event("connection_lost", self.anchor.log_time_ns(ended_at_us), error=str(lost))
            summary["warning"] = "the rig was lost; the cart may still be clamped"
            self.clamped = False
            self._finish(summary, ended_at_us)
            raise RigConnectionError(
                f"{lost} after {summary['duration_s']:.1f} s of recording; {self.log.path} is complete and valid "
                f"with the {summary['samples']} samples received before"
            )
        return self._finish(summary, ended_at_us)

    # -- drive steps ---------------------------------------------------------------
    def drive_steps(self, duration_s: float | None) -> dict:
        steps_config = self.config.drive_step
        try:
            self.start()
            self.rig.clamp(False)
            self.event("unclamped")
            plan = self._plan_steps(duration_s)
        except BaseException:
            self._discard()
            self.console.done()
            raise
        v, step_s = steps_config.velocity_m_s, steps_config.step_s
        command = 0.0
        self._progress_text = lambda: f"drive steps: u {command:+.3f} m/s  cart {self.cart[-1]:+.4f} m  {len(self.t_us)} samples"
        ended = "steps_done"
        start = len(self.t_us)
        lost = None
        try:
            self._hold_velocity(0.0, steps_config.settle_s)
            start = len(self.t_us) - 1  # the last sample before the first step starts the record
            self.event("steps_started", self.anchor.log_time_ns(self.t_us[start]), device_time_us=self.t_us[start], steps=len(plan))
            self.stepping = True
            for command in plan:
                self.event("step", velocity_m_s=command)
                if not self._hold_velocity(command, step_s):
                    ended = "interrupted"
                    break
            command = 0.0
            self.rig.set_velocity(0.0)
            if ended == "steps_done":
                self._hold_velocity(0.0, steps_config.settle_s)
        except RigConnectionError as exc:
            lost = exc
            ended = "connection_lost"
        except (SafetyStop, DeviceFault):
            self._finish_after_error("drive_step", start, "safety_stop")
            raise
        except BaseException:
            self._finish_after_error("drive_step", start, "error")
            raise
        self._stop_drive()
        end = len(self.t_us)
        summary = self._common_summary("drive_step", start, end, ended)
        cart = np.asarray(self.cart[start:end]) if end > start else np.zeros(1)
        summary.update(
            {
                "steps": len(plan),
                "step_velocity_m_s": v,
                "step_s": step_s,
                "cart_min_m": float(cart.min()),
                "cart_max_m": float(cart.max()),
            }
        )
        self._finish(summary, self.t_us[-1])
        if lost is not None:
            raise RigConnectionError(f"{lost}; {self.log.path} is complete and valid with the samples received before")
        return summary

    def _plan_steps(self, duration_s: float | None) -> list[float]:
        steps = self.config.drive_step
        v, step_s = steps.velocity_m_s, steps.step_s
        limit = min(self.rig_config.max_velocity_m_s, self.rig.info.max_velocity_m_s)
        if v > limit:
            raise UsageError(f"drive_step.velocity_m_s = {v:g} m/s is above the safe maximum {limit:g} m/s")
        cycle = [v, 0.0, -v, 0.0, -v, 0.0, v, 0.0]
        cycles = steps.cycles if duration_s is None else max(int(duration_s // (len(cycle) * step_s)), 1)
        x0 = self.cart[-1]
        reach = v * step_s + v / 10.0  # the drive's lag adds about v/a; a >= 10 1/s on any sensible rig
        low = self.rig.info.travel_min_m + self.rig_config.travel_margin_m
        high = self.rig.info.travel_max_m - self.rig_config.travel_margin_m
        if not (low <= x0 - reach and x0 + reach <= high):
            raise UsageError(
                f"the cart is at {x0:+.3f} m; drive steps of {v:g} m/s for {step_s:g} s move it {reach:.3f} m each way, "
                f"past the travel range {low:+.3f} .. {high:+.3f} m (limits less the margin): move the cart to the middle "
                "of the rail or reduce drive_step.velocity_m_s or step_s in configs/record.yaml"
            )
        return cycle * cycles

    def _hold_velocity(self, velocity: float, seconds: float) -> bool:
        """Command ``velocity`` for ``seconds`` (re-sent every poll); False when stopped by a signal."""
        end = self.clock.now() + seconds
        low = self.rig.info.travel_min_m + self.rig_config.travel_margin_m / 2
        high = self.rig.info.travel_max_m - self.rig_config.travel_margin_m / 2
        self.rig.set_velocity(velocity)
        while self.clock.now() < end - 1e-9:
            if self.stop.requested:
                return False
            self.pump()
            x = self.cart[-1]
            if not low <= x <= high:
                raise SafetyStop("travel", f"the cart reached {x:+.3f} m, inside the travel margin of {self.rig.info.port}: drive stopped")
            if self.faults_seen:
                when = "during the drive steps" if self.stepping else "at rest, before the drive steps started"
                raise DeviceFault(f"{self.rig.info.port} latched a fault {when}: {describe_faults(self.faults_seen)}", self.faults_seen)
            self.rig.set_velocity(velocity)
        return True

    def _stop_drive(self) -> None:
        try:
            self.rig.set_velocity(0.0)
        except RigError:
            pass
