"""The balance controller's configuration (configs/balance.yaml), as typed dataclasses.

`load_balance_config(path)` reads the YAML through `rig.configuration.load`, so unknown keys,
missing keys and wrong types are `ConfigError`s naming the file and the dotted key.
Values that parse but make no sense (a negative rate, a catch window wider than the
angle limit, an R that is not positive) are `ConfigError`s too, raised by the
dataclasses' checks. All quantities in SI units: s, Hz, m, m/s, rad, rad/s.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from rig import configuration
from rig.configuration import PlantConfig, check_numbers, number


@dataclasses.dataclass(frozen=True)
class NominalPlantConfig(PlantConfig):
    """The plant the LQR is designed on when no identified results file is given.

    The defaults are the paper's cubic fit (c1 = 0.2107 1/s, c2 = -0.1116 s/rad^2) on a
    uniform bar of 0.5 m and a drive constant of 20 1/s; only c1 enters the linearisation.
    The keys and their checks are `rig.configuration.PlantConfig`'s.
    """

    viscous_per_s: float = 0.2107
    cubic_s_rad2: float = -0.1116

@dataclasses.dataclass(frozen=True)
class DesignConfig:
    """LQR weights: cost sum of z' Q z + R u^2, z = [x - x_ref, x', alpha, alpha'].

    q: the diagonal of Q in the units 1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2. r: the weight on
    the commanded cart velocity, s^2/m^2. The discrete design uses the same Q and R per
    sample (the scaling by the period cancels in the gain).
    """

    q: tuple[float, ...] = number((100.0, 0.0, 10.0, 0.0), 0, 1e12)
    r: float = number(1.0, 0, 1e12, low_open=True, unit="s^2/m^2")

    def __post_init__(self) -> None:
        if len(self.q) != 4:
            raise ValueError(f"design.q must list 4 weights (x, x', alpha, alpha'), got {len(self.q)}")
        check_numbers(self)

@dataclasses.dataclass(frozen=True)
class KalmanConfig:
    """The state observer's noise model (`estimator: kalman`; rig.control.design.design_observer).

    angle_noise_rad: white noise on the encoder angle; the encoder's quantum (2 pi /
    counts_per_turn, uniform: quantum^2/12) is added to it in quadrature. position_noise_m:
    white noise on the cart position. angle_accel_noise_rad_s2, cart_accel_noise_m_s2: the
    process noise, white accelerations on alpha'' and x'' that stand for what the linear
    model leaves out (Coulomb friction, errors in a, l, c1); larger trusts the model less
    (a faster, noisier observer).
    """

    angle_noise_rad: float = number(2e-4, 0, 1, unit="rad")
    position_noise_m: float = number(1e-5, 0, 1, low_open=True, unit="m")
    angle_accel_noise_rad_s2: float = number(20.0, 0, 1e6, low_open=True, unit="rad/s^2")
    cart_accel_noise_m_s2: float = number(3.0, 0, 1e6, low_open=True, unit="m/s^2")

    def __post_init__(self) -> None:
        check_numbers(self)

ESTIMATORS = ("filtered", "kalman")
"""The balance loop's state estimates: the filtered difference, or the Kalman observer."""

@dataclasses.dataclass(frozen=True)
class SupervisorConfig:
    """When the safety supervisor stops a run (each stop has a named reason).

    angle_limit_rad: |alpha| beyond this once engaged is a fall. travel_margin_m: stop
    this close to a travel limit (None: the rig config's travel_margin_m). stale_ticks: a
    stop when no new telemetry sample arrived for this many ticks. link_timeout_s: after a
    stale stop, no sample for this long (counted from the last one) means the link is
    lost. frozen_encoder_s: the angle reading unchanged for this long while the cart moved
    more than frozen_encoder_travel_m means a frozen encoder. clamp_on_stop: clamp the
    cart after zeroing the velocity.
    """

    angle_limit_rad: float = number(0.5, 0, math.pi, low_open=True, unit="rad")
    travel_margin_m: float | None = number(None, 0, 5, unit="m")
    stale_ticks: int = number(20, 1, 1_000_000, unit="ticks")
    link_timeout_s: float = number(0.1, 0, 60, low_open=True, unit="s")
    frozen_encoder_s: float = number(0.08, 0, 60, low_open=True, unit="s")
    frozen_encoder_travel_m: float = number(0.003, 0, 1, low_open=True, unit="m")
    clamp_on_stop: bool = True

    def __post_init__(self) -> None:
        check_numbers(self)

@dataclasses.dataclass(frozen=True)
class RealtimeConfig:
    """How the loop asks the OS for timing (each step is skipped with a note if refused).

    spin_s: sleep until this long before a deadline, then spin. fifo_priority: the
    SCHED_FIFO priority (0: stay on normal scheduling). lock_memory: mlockall. timer_slack_ns:
    prctl(PR_SET_TIMERSLACK). switch_interval_s: the interpreter's thread switch interval
    during the run, so the driver's reader thread gets the GIL promptly.
    """

    spin_s: float = number(3e-4, 0, 0.01, unit="s")
    fifo_priority: int = number(50, 0, 99)
    lock_memory: bool = True
    timer_slack_ns: int = number(1, 1, 1_000_000_000, unit="ns")
    switch_interval_s: float = number(5e-5, 0, 1, low_open=True, unit="s")

    def __post_init__(self) -> None:
        check_numbers(self)

MAX_RATE_HZ = 10_000.0
"""The fastest loop asked for: the loop runs in Python, and 1 kHz already takes most of a
core (README); the device's fastest telemetry rate is checked after the handshake."""

@dataclasses.dataclass(frozen=True)
class SwingUpConfig:
    """`rig balance --swing-up` (rig.control.swingup): the energy law, the catch, the limits.

    The law: acceleration_m_s2 is the limit A of the wanted cart acceleration, energy_gain
    the gain on the energy error (as a fraction of the upright's), energy_target_fraction the energy
the swing-up aims at (a fraction of the upright's: above 1 the bar arrives at the top
instead of turning back short of it, swing after swing), position_gain_per_s2
    and velocity_gain_per_s the spring and damper that keep the cart near its centre,
    max_velocity_m_s the clip of the swing-up's commands (the rig's safe maximum clips
    too). kick_energy_fraction, rest_rate_rad_s: below this energy (fraction of the
    upright's) and rate the bar counts as at rest and the law pushes to start it.
    The catch: the LQR takes over when |alpha| < catch_angle_rad, |alpha'| <
    catch_rate_rad_s and the energy is within catch_energy_fraction of the upright's;
    catching_s later the phase is balancing. catch_predict: inside the window, catch only
    when the LQR's transient, predicted with the velocity clip (`rig.control.catch`), stays
    within catch_track_fraction of the safe half-span and catch_angle_fraction of the
    angle limit; else wait for a better moment or the next pass. The limits: timeout_s is the cap on one
    swing-up (start or fall to catch), max_attempts the number of swing-ups (a failed
    catch or a fall starts the next), energy_limit_fraction the cap on the energy while
    swinging or letting down (above it the run stops: the bar must never go over the top
    at speed). The end: the let-down's law is x'' = let_down_damping theta' cos(theta)
    (it only takes energy out) with its own spring and damper on the cart
    (let_down_position_gain_per_s2, let_down_velocity_gain_per_s); it lasts until the
    energy is below hanging_energy_fraction of the upright's and the cart is still, at
    most let_down_timeout_s.
    """

    acceleration_m_s2: float = number(4.0, 0, 100, low_open=True, unit="m/s^2")
    energy_gain: float = number(20.0, 0, 1e4, low_open=True)
    energy_target_fraction: float = number(1.04, 1, 2, why="a fraction of the upright's energy: below 1 the bar never gets there")
    position_gain_per_s2: float = number(20.0, 0, 1e4, unit="1/s^2")
    velocity_gain_per_s: float = number(3.0, 0, 1e3, unit="1/s")
    max_velocity_m_s: float = number(1.0, 0, 10, low_open=True, unit="m/s")
    kick_energy_fraction: float = number(0.01, 0, 1, low_open=True)
    rest_rate_rad_s: float = number(0.2, 0, 100, low_open=True, unit="rad/s")
    catch_angle_rad: float = number(0.25, 0, 1, low_open=True, unit="rad")
    catch_rate_rad_s: float = number(3.0, 0, 100, low_open=True, unit="rad/s")
    catch_energy_fraction: float = number(0.2, 0, 1, low_open=True)
    catching_s: float = number(0.5, 0, 60, low_open=True, unit="s")
    catch_predict: bool = True
    catch_track_fraction: float = number(0.85, 0, 1, low_open=True)
    catch_angle_fraction: float = number(0.9, 0, 1, low_open=True)
    timeout_s: float = number(15.0, 0, 3600, low_open=True, unit="s")
    max_attempts: int = number(3, 1, 1000)
    energy_limit_fraction: float = number(1.4, 1, 10, low_open=True, why="above the upright's energy, which the catch needs")
    let_down_damping_m_s2_per_rad_s: float = number(0.6, 0, 100, low_open=True, unit="m/s^2 per rad/s")
    let_down_position_gain_per_s2: float = number(5.0, 0, 1e4, unit="1/s^2")
    let_down_velocity_gain_per_s: float = number(1.0, 0, 1e3, unit="1/s")
    hanging_energy_fraction: float = number(0.002, 0, 1, low_open=True)
    let_down_timeout_s: float = number(15.0, 0, 3600, low_open=True, unit="s")

    def __post_init__(self) -> None:
        check_numbers(self)
        if not self.energy_limit_fraction > 1.0 + self.catch_energy_fraction:
            raise ValueError(
                f"swing_up.energy_limit_fraction ({self.energy_limit_fraction}) must be above 1 + catch_energy_fraction "
                f"({1.0 + self.catch_energy_fraction}): the catch region would be over the cap"
            )


@dataclasses.dataclass(frozen=True)
class OnlineConfig:
    """What the loop estimates while it runs, and when it re-designs (`rig.control.online`,
    `rig.control.schedule`).

    drive: estimate the drive constant a of eq. (1) from the run's own motion (windows of
    window_s; converged after min_windows windows with a relative standard error at most
    converged_rel). friction: estimate viscous and Coulomb friction while the bar swings.
    redesign: at the hand-over points (the swing-up's drive constant as soon as the
    estimate converged, before the catch; the LQR gains at the catch, and once while
    balancing when it converged only then), load the gains designed for the estimate
    when it differs from the ones in use by more than redesign_threshold (relative).
    The gains come from a schedule designed before the run over schedule_low to
    schedule_high times the design's a, schedule_step apart (relative); an estimate
    outside it is not used (the run goes on with the gains it has, and says so).
    """

    drive: bool = True
    friction: bool = True
    redesign: bool = True
    window_s: float = number(0.02, 0, 1, low_open=True, unit="s")
    min_windows: int = number(20, 2, 100_000)
    converged_rel: float = number(0.01, 0, 1, low_open=True)
    redesign_threshold: float = number(0.02, 0, 1)
    schedule_low: float = number(0.5, 0, 1, low_open=True)
    schedule_high: float = number(2.0, 1, 100)
    schedule_step: float = number(0.03, 0, 1, low_open=True)

    def __post_init__(self) -> None:
        check_numbers(self)


@dataclasses.dataclass(frozen=True)
class BalanceConfig:
    """The balance loop (configs/balance.yaml).

    rate_hz: loop rate (200 to 10,000). telemetry_rate_hz: asked of the device (None: the
    smallest offered rate at or above rate_hz). duration_s: how long to hold once caught.
    catch_angle_rad: the controller engages when |alpha| is within this of upright.
    catch_timeout_s: give up when nothing was caught within this. x_ref_m: cart set point
    (None: the middle of the travel). velocity_filter_hz: corner of the first-order filter
    on the differenced angle. estimator: "kalman" (the steady-state Kalman filter on the
    design's model, noise model in `kalman`) or "filtered" (the filtered difference; the
    Kalman filter also uses it until the catch). encoder_sign: +1, or -1 for an encoder mounted reversed.
    push_rad_s, link_down_s, encoder_stuck_s: sizes of the simulated faults (0 s: for the
    rest of the run). estop_button_s, encoder_error_s: how long the simulated e-stop button
    is held, or the encoder signals an error (0 s: until the simulator is powered off). status_interval_s: how often the terminal status line is redrawn.
    swing_up: `rig balance --swing-up` (`SwingUpConfig`). online: the estimates made while
    running and the re-design (`OnlineConfig`).
    """

    rate_hz: float = number(1000.0, 200, MAX_RATE_HZ, unit="Hz", why="at least 200 to hold the bar; the loop runs in Python")
    telemetry_rate_hz: int | None = number(None, 1, 100_000, unit="Hz")
    duration_s: float = number(
        10.0, 0, 86_400, low_open=True, unit="s",
        why="a day at most, as rig record; the loop runs in constant memory, its log grows about 0.12 MB per second of run",
    )
    catch_angle_rad: float = number(0.15, 0, 1, low_open=True, unit="rad")
    catch_timeout_s: float = number(30.0, 0, 3600, low_open=True, unit="s")
    x_ref_m: float | None = number(None, -10, 10, unit="m")
    velocity_filter_hz: float = number(40.0, 0, 1e5, low_open=True, unit="Hz")
    estimator: str = "filtered"
    kalman: KalmanConfig = dataclasses.field(default_factory=KalmanConfig)
    encoder_sign: float = 1.0
    push_rad_s: float = number(0.5, 0, 100, unit="rad/s")
    link_down_s: float = number(0.0, 0, 3600, unit="s")
    encoder_stuck_s: float = number(0.0, 0, 3600, unit="s")
    estop_button_s: float = number(0.5, 0, 3600, unit="s")
    encoder_error_s: float = number(0.5, 0, 3600, unit="s")
    status_interval_s: float = number(0.2, 0, 60, low_open=True, unit="s")
    log_dir: str = "logs"
    nominal_plant: NominalPlantConfig = dataclasses.field(default_factory=NominalPlantConfig)
    design: DesignConfig = dataclasses.field(default_factory=DesignConfig)
    supervisor: SupervisorConfig = dataclasses.field(default_factory=SupervisorConfig)
    realtime: RealtimeConfig = dataclasses.field(default_factory=RealtimeConfig)
    swing_up: SwingUpConfig = dataclasses.field(default_factory=SwingUpConfig)
    online: OnlineConfig = dataclasses.field(default_factory=OnlineConfig)

    def __post_init__(self) -> None:
        check_numbers(self)
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {self.estimator!r}")
        if self.encoder_sign not in (1.0, -1.0):
            raise ValueError(f"encoder_sign must be 1 or -1, got {self.encoder_sign!r}")
        if not self.catch_angle_rad < self.supervisor.angle_limit_rad:
            raise ValueError(
                f"catch_angle_rad ({self.catch_angle_rad}) must be below supervisor.angle_limit_rad "
                f"({self.supervisor.angle_limit_rad})"
            )
        if not self.swing_up.catch_angle_rad < self.supervisor.angle_limit_rad:
            raise ValueError(
                f"swing_up.catch_angle_rad ({self.swing_up.catch_angle_rad}) must be below supervisor.angle_limit_rad "
                f"({self.supervisor.angle_limit_rad})"
            )

def load_balance_config(path: str | Path | None) -> BalanceConfig:
    """configs/balance.yaml (or ``path``), validated; ConfigError naming the file otherwise."""
    return configuration.load(path, BalanceConfig, default_name="balance")
