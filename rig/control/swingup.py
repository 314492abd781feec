"""Swing-up: energy control from hanging to the catch region, and the let-down.

The law (Astrom and Furuta, Automatica 2000, with a spring and damper on the cart as in
Quanser's cart swing-up, which the short track makes necessary). With E the bar's
energy per unit inertia (`rig.plant.energy`: 0 hanging at rest, E_up = 2k upright) and
s = theta' cos(theta), the cart's push changes E at -(k/g) x'' s, so the wanted cart
acceleration is

    x''_E = -A sat(gain (E_target - E) / E_up) sgn(s)
    x''   = sat_A(x''_E - kx (x - x_ref) - kv x')

and the velocity-controlled drive (eq. (1), x'' = a (u - x')) gets u = x' + x'' / a,
clipped to the swing-up's velocity limit. E_target is E_up while swinging up and 0 while
letting down (the same law then takes energy out). From rest (s = 0 hanging) the law
starts with a push of its own (``kick``). A is the acceleration limit, gain the energy
gain; the values shipped in configs/balance.yaml were chosen by measurement in virtual
time (benchmarks/bench_swingup.py; README, swing-up section).

The design uses the identified parameters, not the simulator's truth: k and the drive
constant a of the results file's plant section, and the friction of the Coulomb fit in
its ``fits:`` section (c1 viscous, c2 Coulomb): the plant section's cubic model is the
LQR's, and its negative c2 is anti-damping at the speeds of a swing-up (10 rad/s and
more), so it would predict energy from nowhere. The friction enters the prediction
(`predict`), which is what refuses a plant before it moves.

`predict` runs the law in closed loop on the identified model (`rig.plant.step`, the
loop's rate and one-sample delay, the travel span and the velocity clip) and says when
the bar reaches the catch region, how much track it used and how much energy each
swing added against friction. `check_swing_up` refuses (`UsageError` with the reason)
a plant that does not reach the catch region within the time cap and the span, and
`check_catch` one whose catch is unstable: the LQR started at the corners of the catch
region on the identified model, with the velocity clip, must hold the bar.

Failure modes: `UsageError` from the two checks (the message names the figures);
`ModelError` from `rig.plant` for a non-positive stiffness. `SwingUpController.command`
raises nothing and allocates nothing beyond Python floats (it runs inside the tick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from rig import plant
from rig.errors import UsageError


class Phase(StrEnum):
    """What the balance loop is doing (in this order, the tick log's phase codes 0-5;
    `rig.control.machine` moves between them)."""

    WAITING = "waiting"
    SWINGING = "swinging"
    CATCHING = "catching"
    BALANCING = "balancing"
    LETTING_DOWN = "letting_down"
    STOPPED = "stopped"


PHASES = tuple(Phase)
"""The loop's phases; the tick log stores the index (waiting 0 ... letting_down 4; stopped,
5, comes after the last tick)."""
PHASE_CODE = {name: float(i) for i, name in enumerate(PHASES)}


@dataclass(frozen=True)
class SwingUpPlant:
    """The identified plant the swing-up is designed on, and where each number came from.

    params: `rig.plant.PlantParameters` with k, a and the Coulomb fit's friction (c1 in
    viscous_per_s, c2 in coulomb_rad_s2; no cubic term). source: a sentence for people.
    """

    params: plant.PlantParameters
    source: str

    @property
    def vector(self) -> np.ndarray:
        return self.params.vector()


def swing_up_plant(results=None, nominal=None, source: str = "the results file") -> SwingUpPlant:
    """The swing-up's plant from a results file's contents (`rig.results.IdentifiedParameters`).

    k and a from the plant section; friction from ``fits["coulomb"]["params"]`` (c1, c2)
    when the file has the Coulomb fit, else the plant section's viscous c1 alone (its
    cubic c2 left out: anti-damping at swing-up speeds). ``nominal`` (PlantParameters,
    used without a results file): its k, a and c1, cubic term left out. A Coulomb fit
    that is incomplete or negative is refused (`rig.results.coulomb_friction`, naming
    ``source`` and the key).
    """
    if results is None:
        p = nominal
        params = plant.PlantParameters(stiffness_per_s2=p.stiffness_per_s2, drive_per_s=p.drive_per_s, viscous_per_s=p.viscous_per_s)
        return SwingUpPlant(
            params, "the nominal plant's stiffness, drive and viscous friction (no --params given; its cubic term left out: anti-damping at swing-up speeds)",
        )
    from rig.results import coulomb_friction

    base = results.parameters()
    friction = coulomb_friction(results, source)
    if friction is not None:
        params = plant.PlantParameters(
            stiffness_per_s2=base.stiffness_per_s2,
            drive_per_s=base.drive_per_s,
            viscous_per_s=friction[0],
            coulomb_rad_s2=friction[1],
        )
        return SwingUpPlant(params, "stiffness and drive of the plant section, friction of the Coulomb fit (fits.coulomb: viscous and coulomb)")
    params = plant.PlantParameters(
        stiffness_per_s2=base.stiffness_per_s2,
        drive_per_s=base.drive_per_s,
        viscous_per_s=max(base.viscous_per_s, 0.0),
        coulomb_rad_s2=max(base.coulomb_rad_s2, 0.0),
    )
    return SwingUpPlant(params, "stiffness, drive and viscous friction of the plant section (no Coulomb fit in the file; cubic term left out)")


class SwingUpController:
    """The law of the module docstring in plain floats (safe inside the loop's tick).

    ``config``: a `rig.control.config.SwingUpConfig`. ``x_ref_m``: the cart's centre.
    ``velocity_limit_m_s``: the clip of every command (the smaller of the config's and
    the rig's). `command` returns the velocity to send, and sets ``energy`` (rad^2/s^2).
    """

    def __init__(self, swing_plant: SwingUpPlant, config, *, x_ref_m: float, velocity_limit_m_s: float):
        p = swing_plant.vector
        self._p = p
        self.k = float(p[plant.K])
        self.drive = float(p[plant.DRIVE])
        self.upright = float(plant.upright_energy(p))
        self.target = float(config.energy_target_fraction) * self.upright
        self.acceleration = float(config.acceleration_m_s2)
        self.gain = float(config.energy_gain)
        self.kx = float(config.position_gain_per_s2)
        self.kv = float(config.velocity_gain_per_s)
        self.kick_energy = float(config.kick_energy_fraction) * self.upright
        self.rest_rate = float(config.rest_rate_rad_s)
        self.x_ref = float(x_ref_m)
        self.limit = float(velocity_limit_m_s)
        self.damping = float(config.let_down_damping_m_s2_per_rad_s)
        self.kx_down = float(config.let_down_position_gain_per_s2)
        self.kv_down = float(config.let_down_velocity_gain_per_s)
        self.energy = 0.0
        self._energy = plant.energy

    def energy_of(self, theta: float, omega: float) -> float:
        """`rig.plant.energy` of the identified plant, rad^2/s^2."""
        return self._energy(theta, omega, self._p)

    def let_down(self, theta: float, omega: float, x: float, v: float) -> float:
        """The velocity command (m/s) that takes the energy out: x'' = c theta' cos(theta) (the
        energy then falls at (k/g) c (theta' cos theta)^2, never rises) with a softer spring.

        A bar at rest above the horizontal (friction can hold it upright once the LQR has
        let go) is first tipped over by a push of half the acceleration limit.
        """
        e = self._energy(theta, omega, self._p)
        self.energy = e
        a = self.acceleration
        if abs(omega) < self.rest_rate and e > 0.5 * self.upright:
            wanted = 0.5 * a
        else:
            wanted = self.damping * omega * math.cos(theta) - self.kx_down * (x - self.x_ref) - self.kv_down * v
        return self._velocity(wanted, v)

    def _velocity(self, wanted: float, v: float) -> float:
        """The velocity command (m/s) for the wanted cart acceleration: saturated at the
        acceleration limit, through eq. (1) (u = v + x''/a), clipped to the velocity limit."""
        a = self.acceleration
        if wanted > a:
            wanted = a
        elif wanted < -a:
            wanted = -a
        u = v + wanted / self.drive
        limit = self.limit
        if u > limit:
            return limit
        if u < -limit:
            return -limit
        return u

    def command(self, theta: float, omega: float, x: float, v: float, target_energy: float) -> float:
        """The velocity command (m/s) for angle ``theta`` (encoder frame), rates and cart state."""
        e = self._energy(theta, omega, self._p)
        self.energy = e
        s = omega * math.cos(theta)
        if abs(omega) < self.rest_rate and e < self.kick_energy and target_energy > e:
            direction = 1.0  # at rest: push to start the swing (s is only noise here)
        else:
            direction = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        error = self.gain * (target_energy - e) / self.upright
        if error > 1.0:
            error = 1.0
        elif error < -1.0:
            error = -1.0
        a = self.acceleration
        wanted = -a * error * direction - self.kx * (x - self.x_ref) - self.kv * v
        return self._velocity(wanted, v)


@dataclass(frozen=True)
class Prediction:
    """The swing-up on the identified model (`predict`).

    reached: the catch region was reached within the time and the span. time_s: when
    (inf if never). max_abs_x_m: the largest |x - x_ref| before it. peak_energy_fraction:
    the highest energy reached, as a fraction of the upright's. best_swing_gain: the
    largest energy added from one swing's bottom to the next (rad^2/s^2), and
    friction_loss: what friction takes from a free swing near the catch over half a
    period (rad^2/s^2). left_span: the cart would have left the safe span.
    """

    reached: bool
    time_s: float
    max_abs_x_m: float
    peak_energy_fraction: float
    best_swing_gain: float
    friction_loss: float
    left_span: bool


def in_catch_region(alpha: float, alpha_dot: float, energy_fraction: float, config) -> bool:
    """Whether the LQR may take over: angle, rate and energy (fraction of the upright's) all near upright."""
    return (
        abs(alpha) < config.catch_angle_rad
        and abs(alpha_dot) < config.catch_rate_rad_s
        and abs(energy_fraction - 1.0) < config.catch_energy_fraction
    )


def predict(
    swing_plant: SwingUpPlant,
    config,
    *,
    rate_hz: float,
    half_span_m: float,
    velocity_limit_m_s: float,
    theta0_rad: float = 0.0,
    omega0_rad_s: float = 0.0,
    max_s: float | None = None,
    substeps: int = 4,
) -> Prediction:
    """Run the swing-up law on the identified model until the catch region (see `Prediction`).

    The cart starts at rest at its centre, the bar at (``theta0_rad``, ``omega0_rad_s``);
    each period the law sees the exact state and its command holds for the next period
    (the loop's one-sample delay). ``half_span_m``: the safe span's half width around
    the centre. ``max_s``: default the config's ``timeout_s``.
    """
    p = swing_plant.vector
    controller = SwingUpController(swing_plant, config, x_ref_m=0.0, velocity_limit_m_s=velocity_limit_m_s)
    upright = controller.upright
    period = 1.0 / rate_hz
    h = period / substeps
    ticks = int(round((config.timeout_s if max_s is None else max_s) * rate_hz))
    state = np.array([theta0_rad, omega0_rad_s, 0.0, 0.0, 0.0])
    step = plant.step
    u_in_flight = 0.0
    max_x = 0.0
    peak = 0.0
    bottoms = []
    last_theta = math.remainder(theta0_rad, 2.0 * math.pi)
    reached = left = False
    time_s = math.inf
    for i in range(ticks):
        theta, omega, x, v = float(state[0]), float(state[1]), float(state[2]), float(state[3])
        energy = controller.energy_of(theta, omega)
        fraction = energy / upright
        peak = max(peak, fraction)
        wrapped = math.remainder(theta, 2.0 * math.pi)
        if last_theta * wrapped < 0.0 and abs(wrapped) < 1.0:
            bottoms.append(energy)
        last_theta = wrapped
        if in_catch_region(math.remainder(theta - math.pi, 2.0 * math.pi), omega, fraction, config):
            reached, time_s = True, i * period
            break
        u = controller.command(theta, omega, x, v, controller.target)
        for _ in range(substeps):
            step(state, u_in_flight, h, False, p)
        u_in_flight = u
        max_x = max(max_x, abs(float(state[2])))
        if max_x > half_span_m:
            left = True
            break
    return Prediction(reached, time_s, max_x, peak, _best_gain(bottoms), _friction_loss(p, config), left)


def _best_gain(bottoms) -> float:
    gains = [b - a for a, b in zip(bottoms, bottoms[1:])]
    return max(gains) if gains else 0.0


def _friction_loss(p: np.ndarray, config) -> float:
    """Energy friction takes from the bar swinging free (cart still) from the catch angle to its far turning point, rad^2/s^2."""
    theta0 = math.pi - config.catch_angle_rad
    period = 2.0 * math.pi / math.sqrt(p[plant.K])
    times = np.linspace(0.0, 4.0 * period, 8000)
    theta = plant.simulate_clamped(times, theta0, 0.0, p, 2)
    rising = np.nonzero(np.diff(theta) > 0.0)[0]
    far = abs(float(theta[rising[0]])) if rising.size else 0.0
    return float(plant.energy(theta0, 0.0, p) - plant.energy(far, 0.0, p))


def check_swing_up(prediction: Prediction, swing_plant: SwingUpPlant, config, *, half_span_m: float, velocity_limit_m_s: float) -> None:
    """UsageError with the reason when ``prediction`` says the plant cannot be swung up."""
    if prediction.reached:
        return
    p = swing_plant.params
    plant_text = f"l = {p.equivalent_length_m:.3f} m (k = {p.stiffness_per_s2:.3g} 1/s^2), a = {p.drive_per_s:.3g} 1/s: {swing_plant.source}"
    budget = (
        f"energy per swing at best {prediction.best_swing_gain:+.3g} rad^2/s^2 against a friction loss of "
        f"{prediction.friction_loss:.3g} per swing near upright, {2.0 * p.stiffness_per_s2:.3g} needed in all"
    )
    if prediction.left_span:
        raise UsageError(
            f"swing-up refused: on the plant it is designed on ({plant_text}) the swing-up law needs more track than the safe span "
            f"of +-{half_span_m:.3f} m (the cart reached {prediction.max_abs_x_m:.3f} m at {prediction.peak_energy_fraction:.0%} of "
            f"the upright's energy; {budget}): a longer pendulum swings slower and needs more track for the same energy"
        )
    raise UsageError(
        f"swing-up refused: on the plant it is designed on ({plant_text}) the swing-up law reached only "
        f"{prediction.peak_energy_fraction:.0%} of the upright's energy in {config.timeout_s:g} s with commands within "
        f"{velocity_limit_m_s:g} m/s and +-{half_span_m:.3f} m of track ({budget}): the drive is too slow or the track too short"
    )


def check_catch(
    design, swing_plant: SwingUpPlant, config, *, angle_limit_rad: float, half_span_m: float, velocity_limit_m_s: float, hold_s: float = 3.0
) -> None:
    """UsageError when the LQR ``design`` does not hold the bar from where catches happen.

    On the identified model (Coulomb friction), with the one-sample delay and the
    velocity clip, the cart at rest at its centre, for ``hold_s``: the bar entering the
    region where the catch happens, at alpha = +-catch_angle moving towards upright at
    the catch rate (or the fastest the energy window allows). Anywhere else inside the
    region the bar has entered it already, and was caught there. With
    ``config.catch_predict`` the loop itself catches only where the transient is
    predicted to hold (`rig.control.catch`), so only a catch that cannot be held even
    from the window's edge at rest is refused here: then no catch would ever be made.
    """
    from rig.control.preflight import hold_run

    p = swing_plant.vector
    k = float(p[plant.K])
    angle = config.catch_angle_rad
    top = plant.upright_energy(p) * (1.0 + config.catch_energy_fraction)
    fastest = math.sqrt(max(2.0 * (top - plant.energy(math.pi - angle, 0.0, p)), 0.0))
    rate = 0.0 if config.catch_predict else min(config.catch_rate_rad_s, fastest)
    gains = [float(v) for v in np.asarray(design.K_discrete).ravel()]
    for alpha0, rate0 in ((angle, -rate), (-angle, rate)):
        x, alpha, held = hold_run(
            gains, p, period_s=design.period_s, alpha0_rad=alpha0, rate0_rad_s=rate0, velocity_limit_m_s=velocity_limit_m_s,
            hold_s=hold_s, push_at_s=None, angle_limit_rad=angle_limit_rad, half_span_m=half_span_m,
        )
        if not held:
            raise UsageError(
                f"swing-up refused: the catch is unstable: from alpha {alpha0:+.3f} rad, alpha' {rate0:+.2f} rad/s (where a "
                f"catch happens) the LQR on the identified plant (k = {k:.3g} 1/s^2) with commands within "
                f"{velocity_limit_m_s:g} m/s lets |alpha| reach {alpha:.3f} rad or the cart {x:.3f} m "
                f"(limits {angle_limit_rad:g} rad, +-{half_span_m:.3f} m): narrow swing_up.catch_angle_rad / catch_rate_rad_s "
                "or change design.q/r"
            )
