"""The one plant model of the rig: cart drive and pendulum, as pure functions.

Every part of the project that needs the physics calls this module: the simulated rig,
the identifier's output-error fits, the discrepancy workflow's candidate terms and the
LQR design's linearisation. Nothing else writes the equations again.

Equations (the paper's eqs. (1)-(3), in the encoder frame):

    cart drive, eq. (1):  x''     = a (u - x')
    pendulum,   eq. (2):  theta'' = -k sin(theta) - (k/g) x'' cos(theta) - tau(theta') - b

with theta the encoder angle (0 = hanging at rest, pi = upright; positive is
counter-clockwise seen with +x to the right and +y up, so a small positive angle puts the
hanging tip on the +x side), k = m g d / J the stiffness (3g/2l for a uniform bar of
length l), and b a constant torque bias. With alpha = theta - pi this is exactly the
paper's eq. (2) in the upright frame, alpha'' = k sin(alpha) + (k/g) x'' cos(alpha) - tau,
and with the cart clamped (x'' = 0) it is eq. (3). The coupling k/g is not an extra
parameter: for any rigid pendulum it equals m d / J = k / g.

Friction per unit inertia (1/s^2 units of angular acceleration), the sum of the terms

    tau(w) = c_v w + c_c sgn(w) + c_3 w^3 + c_q w|w| + c_s exp(-(w/v_s)^2) sgn(w)

(viscous, Coulomb, cubic, quadratic drag, Stribeck). The paper's models are the special
cases linear (c_v), Coulomb (c_v, c_c) and cubic (c_v, c_3). The Stribeck term adds static
friction c_s above the Coulomb level that fades with speed. While the bar sticks (w = 0)
friction holds it as long as the other torques stay within c_c + c_s.

Parameters travel as one float64 vector, indexed by the constants below, so that the
same code runs as plain Python and compiled (`rig._jit`: ahead of time into an extension
module built once from this file and rig/parameters.py, else numba's just-in-time
compiler; `BACKEND` says which). Each function declares its argument types for that; the
whole simulations release the GIL while they run (`SIMULATIONS_RELEASE_GIL`), the
per-step functions a real-time loop calls keep it.
The order, names, units and bounds of the parameters are `rig.parameters.PARAMETERS`;
`PlantParameters` is the readable form, one field per parameter.

Integration (`step`, `simulate_clamped`): classical RK4 with the sign of the
discontinuous terms held fixed inside a step; a zero crossing of the velocity is located
within the step (regula falsi on the step length), the stick condition is checked
there, and the step is finished in the new mode. So Coulomb friction is integrated
exactly up to RK4's own error, never with a bare sign() in a fixed step.

Failure modes: none at run time beyond NaNs for NaN input; `linearise_upright` raises
`ModelError` when the friction is not differentiable at zero velocity (Coulomb or
Stribeck present), because then there is no linearisation to design on.
"""

from __future__ import annotations

import math

import numpy as np

from rig import parameters
from rig._jit import compile_module, jit, releases_gil
from rig.errors import ModelError

GRAVITY = 9.81
"""Gravitational acceleration in m/s^2 (the value the configs and the paper assume)."""

# Indices into the parameter vector (the order of rig.parameters.PARAMETERS; units there).
K = parameters.BY_NAME["stiffness"].index
DRIVE = parameters.BY_NAME["drive"].index
VISCOUS = parameters.BY_NAME["viscous"].index
COULOMB = parameters.BY_NAME["coulomb"].index
CUBIC = parameters.BY_NAME["cubic"].index
QUADRATIC = parameters.BY_NAME["quadratic_drag"].index
STRIBECK = parameters.BY_NAME["stribeck"].index
STRIBECK_VELOCITY = parameters.BY_NAME["stribeck_velocity"].index
TORQUE_BIAS = parameters.BY_NAME["torque_bias"].index
ANGLE_OFFSET = parameters.BY_NAME["angle_offset"].index
N_PARAMETERS = len(parameters.PARAMETERS)

STUCK = 4
"""Index of the stick flag in the 5-element state vector [theta, omega, x, v, stuck]."""


@parameters.with_parameter_fields
class PlantParameters:
    """The plant's parameters with names and SI units: one field per record of
    `rig.parameters.PARAMETERS`, in its order (its ``field`` names; meaning and unit there).

    stiffness_per_s2: k = m g d / J in 1/s^2 (3g/(2 l) for a uniform bar of length l).
    drive_per_s: the drive constant a of eq. (1), 1/s.
    viscous_per_s, coulomb_rad_s2, cubic_s_rad2, quadratic_per_rad, stribeck_rad_s2,
    stribeck_velocity_rad_s: the friction terms of tau (see the module docstring).
    torque_bias_rad_s2: a constant torque per inertia, rad/s^2.
    angle_offset_rad: the encoder's zero error, measured angle = true angle + offset.
    """

    @classmethod
    def for_uniform_bar(cls, length_m: float, **kwargs: float) -> "PlantParameters":
        """Parameters for a uniform bar of ``length_m`` metres (k = 3g/2l)."""
        return cls(stiffness_per_s2=stiffness_from_length(length_m), **kwargs)

    @property
    def equivalent_length_m(self) -> float:
        """The length of the uniform bar with this stiffness, 3g/(2k), in metres."""
        return length_from_stiffness(self.stiffness_per_s2)

    def vector(self) -> np.ndarray:
        """The parameter vector indexed by the module's constants."""
        return np.array([getattr(self, p.field) for p in parameters.PARAMETERS], dtype=np.float64)

    @classmethod
    def from_vector(cls, p: np.ndarray) -> "PlantParameters":
        """Inverse of :meth:`vector`."""
        values = np.asarray(p, dtype=np.float64)
        return cls(**{q.field: float(values[q.index]) for q in parameters.PARAMETERS})


def stiffness_from_length(length_m: float) -> float:
    """k = 3g/(2l) in 1/s^2 for a uniform bar of length ``length_m`` metres."""
    if not length_m > 0:
        raise ModelError(f"pendulum length must be positive, got {length_m!r} m")
    return 3.0 * GRAVITY / (2.0 * length_m)


def length_from_stiffness(stiffness_per_s2: float) -> float:
    """The equivalent uniform-bar length 3g/(2k) in metres."""
    if not stiffness_per_s2 > 0:
        raise ModelError(f"stiffness must be positive, got {stiffness_per_s2!r} 1/s^2")
    return 3.0 * GRAVITY / (2.0 * stiffness_per_s2)


@jit("f8", "f8[::1]", returns="f8")
def smooth_friction(omega, p):
    """The continuous part of tau(omega): viscous, cubic and quadratic drag, rad/s^2."""
    return p[VISCOUS] * omega + p[CUBIC] * omega**3 + p[QUADRATIC] * omega * abs(omega)


@jit("f8", "f8", "f8[::1]", returns="f8")
def sliding_friction(omega, sign, p):
    """tau(omega) while sliding in direction ``sign`` (+1 or -1), rad/s^2.

    The discontinuous terms (Coulomb, Stribeck) use ``sign`` rather than sgn(omega), so
    that they stay constant within an integration step that ends at a zero crossing.
    """
    vs = p[STRIBECK_VELOCITY]
    stribeck = p[STRIBECK] * math.exp(-((omega / vs) ** 2)) if vs > 0.0 else 0.0
    return smooth_friction(omega, p) + (p[COULOMB] + stribeck) * sign


@jit("f8", "f8[::1]", returns="f8")
def friction(omega, p):
    """tau(omega) with sgn(0) = 0, rad/s^2 (for plots and residual analysis)."""
    sign = 1.0 if omega > 0.0 else (-1.0 if omega < 0.0 else 0.0)
    return sliding_friction(omega, sign, p)


@jit("f8[::1]", returns="f8")
def static_friction_limit(p):
    """The largest torque per inertia friction can hold at rest, c_c + c_s, rad/s^2."""
    return max(p[COULOMB] + p[STRIBECK], 0.0)


@jit("f8", "f8", "f8[::1]", returns="f8")
def energy(theta, omega, p):
    """The pendulum's energy per unit inertia, 0.5 theta'^2 + k (1 - cos theta), rad^2/s^2.

    0 hanging at rest, 2k upright at rest (`upright_energy`). With the cart still and no
    friction it is conserved; the cart's push changes it at the rate
    -(k/g) x'' theta' cos(theta), friction at -tau(theta') theta' (the swing-up's law).
    """
    return 0.5 * omega * omega + p[K] * (1.0 - math.cos(theta))


@jit("f8[::1]", returns="f8")
def upright_energy(p):
    """`energy` of the bar at rest upright, 2k in rad^2/s^2."""
    return energy(math.pi, 0.0, p)


@jit("f8", "f8", "f8[::1]", returns="f8")
def cart_acceleration(u, v, p):
    """Eq. (1): x'' = a (u - x') in m/s^2, for commanded velocity u and velocity v (m/s)."""
    return p[DRIVE] * (u - v)


@jit("f8", "f8", "f8[::1]", returns="f8")
def driving_acceleration(theta, cart_accel, p):
    """Every angular acceleration on the bar except friction, rad/s^2.

    Gravity -k sin(theta), the cart's inertial push -(k/g) x'' cos(theta) and the torque
    bias -b. Friction holds the bar at rest while this stays within the static limit.
    """
    return -p[K] * math.sin(theta) - (p[K] / GRAVITY) * cart_accel * math.cos(theta) - p[TORQUE_BIAS]


@jit("f8", "f8", "f8", "f8", "f8[::1]", returns="f8")
def pendulum_acceleration(theta, omega, cart_accel, sign, p):
    """Eq. (2) in the encoder frame, rad/s^2, sliding in direction ``sign``."""
    return driving_acceleration(theta, cart_accel, p) - sliding_friction(omega, sign, p)


@jit("f8", "f8", "f8", "f8", "f8", "f8", "f8", "b1", "f8[::1]", returns="UniTuple(f8, 4)")
def _rk4(theta, omega, x, v, u, h, sign, clamped, p):
    """One RK4 step of length h with the friction's sign held fixed."""
    if clamped:
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        a4 = 0.0
    else:
        a1 = cart_acceleration(u, v, p)
        a2 = cart_acceleration(u, v + 0.5 * h * a1, p)
        a3 = cart_acceleration(u, v + 0.5 * h * a2, p)
        a4 = cart_acceleration(u, v + h * a3, p)
    k1t = omega
    k1w = pendulum_acceleration(theta, omega, a1, sign, p)
    k2t = omega + 0.5 * h * k1w
    k2w = pendulum_acceleration(theta + 0.5 * h * k1t, k2t, a2, sign, p)
    k3t = omega + 0.5 * h * k2w
    k3w = pendulum_acceleration(theta + 0.5 * h * k2t, k3t, a3, sign, p)
    k4t = omega + h * k3w
    k4w = pendulum_acceleration(theta + h * k3t, k4t, a4, sign, p)
    theta_new = theta + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
    omega_new = omega + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
    if clamped:
        return theta_new, omega_new, x, v
    v1 = v
    v2 = v + 0.5 * h * a1
    v3 = v + 0.5 * h * a2
    v4 = v + h * a3
    x_new = x + h / 6.0 * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return theta_new, omega_new, x_new, v_new


@jit("f8", "f8", "f8", "b1", "f8[::1]", returns="f8")
def _stick_or_slip(theta, v, u, clamped, p):
    """At zero velocity: 0.0 if friction holds the bar, else the direction it slides."""
    cart_accel = 0.0 if clamped else cart_acceleration(u, v, p)
    drive = driving_acceleration(theta, cart_accel, p)
    if abs(drive) <= static_friction_limit(p):
        return 0.0
    return 1.0 if drive > 0.0 else -1.0


@jit("f8[::1]", "f8", "f8", "b1", "f8[::1]", returns="none", inplace=("state",))
def step(state, u, dt, clamped, p):
    """Advance ``state`` = [theta, omega, x, v, stuck] by ``dt`` seconds, in place.

    u is the commanded cart velocity in m/s (ignored while ``clamped``). Zero crossings of
    the pendulum's velocity are located inside the step; at each one the bar either
    sticks (friction holds it) or carries on sliding the other way.
    """
    theta = state[0]
    omega = state[1]
    x = state[2]
    v = state[3]
    remaining = dt
    for _event in range(8):
        if remaining <= 0.0:
            break
        if state[STUCK] != 0.0 or omega == 0.0:
            sign = _stick_or_slip(theta, v, u, clamped, p)
            if sign == 0.0:
                # Stuck: the bar rests relative to the cart while the cart moves on.
                state[STUCK] = 1.0
                omega = 0.0
                if not clamped:
                    _t, _w, x, v = _rk4(theta, 0.0, x, v, u, remaining, 0.0, clamped, p)
                remaining = 0.0
                break
            state[STUCK] = 0.0
        else:
            sign = 1.0 if omega > 0.0 else -1.0
        t1, w1, x1, v1 = _rk4(theta, omega, x, v, u, remaining, sign, clamped, p)
        if w1 * sign >= 0.0 or p[COULOMB] == 0.0 and p[STRIBECK] == 0.0:
            theta, omega, x, v = t1, w1, x1, v1
            remaining = 0.0
            break
        # The velocity crosses zero inside the step: locate the crossing (Illinois).
        lo = 0.0
        hi = remaining
        f_lo = omega
        f_hi = w1
        side = 0
        h = remaining
        for _iteration in range(60):
            h = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
            if h <= lo or h >= hi:
                h = 0.5 * (lo + hi)
            _t, f_h, _x, _v = _rk4(theta, omega, x, v, u, h, sign, clamped, p)
            if f_h * sign > 0.0:
                lo = h
                f_lo = f_h
                if side == -1:
                    f_hi *= 0.5
                side = -1
            else:
                hi = h
                f_hi = f_h
                if side == 1:
                    f_lo *= 0.5
                side = 1
            if hi - lo <= 1e-12 * remaining or abs(f_h) < 1e-13:
                break
        theta, _w, x, v = _rk4(theta, omega, x, v, u, h, sign, clamped, p)
        omega = 0.0
        remaining -= h
    state[0] = theta
    state[1] = omega
    state[2] = x
    state[3] = v


@jit("f8[::1]", "f8", "f8", "f8[::1]", "i8", nogil=True, returns="f8[::1]")
def simulate_clamped(times, theta0, omega0, p, substeps):
    """Free vibration with the cart clamped (eq. (3)): theta at each of ``times``, rad.

    The motion starts at times[0] from (theta0, omega0); each sample interval is split
    into ``substeps`` equal steps of :func:`step`. Returns the true angle (add
    p[ANGLE_OFFSET] for what the encoder reads).
    """
    n = times.shape[0]
    out = np.empty(n)
    state = np.zeros(5)
    state[0] = theta0
    state[1] = omega0
    out[0] = theta0
    for i in range(1, n):
        h = (times[i] - times[i - 1]) / substeps
        for _s in range(substeps):
            step(state, 0.0, h, True, p)
        out[i] = state[0]
    return out


def time_reversed(p: np.ndarray) -> np.ndarray:
    """The parameter vector whose free vibration is this one's run backwards in time.

    With s = -t the bar obeys theta'' = -k sin(theta) + tau(theta') - b: every friction
    term is odd in the velocity, so running backwards flips its sign; stiffness, torque
    bias and the encoder offset stay. Simulate from (theta, -omega) to trace a recorded
    motion back from a known state (the window search does, to see where a hand was
    still on the bar). The flipped terms feed energy in, so keep such runs short.
    """
    reversed_p = np.array(p, dtype=np.float64)
    for index in (VISCOUS, COULOMB, CUBIC, QUADRATIC, STRIBECK):
        reversed_p[index] = -reversed_p[index]
    return reversed_p


def linearise_upright(params: PlantParameters) -> tuple[np.ndarray, np.ndarray]:
    """A, B of eqs. (1)-(2) linearised at upright, state [x, x', alpha, alpha'], input u.

    alpha = theta - pi. With friction slope c = dtau/dw at w = 0 (the cubic model's c1):

        x''     = a (u - x')
        alpha'' = k alpha + (k/g) a (u - x') - c alpha'

    Raises ModelError when the friction has a Coulomb or Stribeck term, which is not
    differentiable at zero velocity (the paper's reason to prefer the cubic model).
    """
    if params.coulomb_rad_s2 != 0.0 or params.stribeck_rad_s2 != 0.0:
        raise ModelError(
            "friction with a Coulomb or Stribeck term has no slope at zero velocity, so it "
            "cannot be linearised at upright; design on the cubic (or linear) model"
        )
    k = params.stiffness_per_s2
    a = params.drive_per_s
    c = params.viscous_per_s
    coupling = k / GRAVITY
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -a, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, -coupling * a, k, -c],
        ]
    )
    B = np.array([[0.0], [a], [0.0], [coupling * a]])
    return A, B


@jit("f8[::1]", "f8[:,::1]", "f8[:,::1]", "i8", nogil=True, returns="f8[:,::1]")
def simulate_clamped_batch(times, initial, params, substeps):
    """Many free vibrations at once: row j of the result is `simulate_clamped` from
    initial[j] = (theta0, omega0) with parameter vector params[j], rad.

    Used by the identifier for finite-difference Jacobians (one call per iteration
    instead of one per parameter).
    """
    m = params.shape[0]
    out = np.empty((m, times.shape[0]))
    for j in range(m):
        out[j, :] = simulate_clamped(times, initial[j, 0], initial[j, 1], params[j], substeps)
    return out


@jit("f8[::1]", "f8[::1]", returns="f8[::1]")
def friction_samples(omega, p):
    """`friction` at every element of the array ``omega`` (rad/s), rad/s^2."""
    out = np.empty(omega.shape[0])
    for i in range(omega.shape[0]):
        out[i] = friction(omega[i], p)
    return out


@jit("f8[::1]", "f8[::1]", "f8[::1]", returns="f8[::1]")
def driving_samples(theta, cart_accel, p):
    """`driving_acceleration` at every element of the arrays ``theta`` (rad) and
    ``cart_accel`` (m/s^2), rad/s^2."""
    out = np.empty(theta.shape[0])
    for i in range(theta.shape[0]):
        out[i] = driving_acceleration(theta[i], cart_accel[i], p)
    return out


@jit("f8[::1]", "f8[::1]", "f8", "f8", "f8[::1]", "i8", nogil=True, returns="Tuple((f8[::1], f8[::1]))")
def simulate_cart(times, u, x0, v0, p, substeps):
    """The cart under eq. (1) with u held between samples: (x in m, v in m/s) at ``times``.

    u[i] (m/s) is the command from times[i] to times[i+1]. The pendulum is carried along
    from rest (hanging) by `step`, unclamped, and not returned.
    """
    n = times.shape[0]
    x = np.empty(n)
    v = np.empty(n)
    state = np.zeros(5)
    state[2] = x0
    state[3] = v0
    x[0] = x0
    v[0] = v0
    for i in range(1, n):
        h = (times[i] - times[i - 1]) / substeps
        for _s in range(substeps):
            step(state, u[i - 1], h, False, p)
        x[i] = state[2]
        v[i] = state[3]
    return x, v


BACKEND = compile_module(globals())
"""How the functions above run: "aot" (compiled ahead of time), "numba" or "python" (`rig._jit`)."""

SIMULATIONS_RELEASE_GIL = releases_gil(simulate_clamped) and releases_gil(simulate_clamped_batch)
"""Whether `simulate_clamped` and `simulate_clamped_batch` run without the GIL here (both
compiled forms; not the plain Python one), so that threads fit on several cores at once."""
