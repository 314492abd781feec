"""Estimating the drive constant and the bar's friction while the loop runs.

`DriveEstimator`: the drive constant a of eq. (1), x'' = a (u - x'), from every run's
own motion (the swing-up's, the LQR's command noise while balancing). Integrated over a
window [t0, t1] of telemetry samples, eq. (1) is linear in a and needs no derivative:

    v(t1) - v(t0) = a ( int u dt - (x(t1) - x(t0)) )

v the drive's measured velocity, x the position, u the command the drive follows (the
device reports it in every sample: after its own clip, zero while clamped or faulted).
Each window of `window_s` is one equation; least squares over the windows gives a and
its standard error (from the residuals: white residuals assumed, so it is the error of
a well-behaved estimate, not a bound). Only the command at the samples is known, not
when between two samples it changed: over an interval a fraction lambda of the period
(the command's latency after the sample) ran on the previous command. lambda is 0 on
the in-process simulator and near 1 over a serial link, and ignoring it biases a by
about lambda a T (2% at a = 20 1/s and 1 kHz), so it is estimated with a, as a second
unknown b = a lambda of the same equations: the window's command integral is
sum c_j dt_j + lambda sum (c_{j-1} - c_j) dt_j. When the drive reports no velocity
(NaN in telemetry, `None` in a `Sample`), v and x are the mean velocity and position
over each sample interval (position differences), which obey the same equation between
interval midpoints. Windows without excitation (|int (u - v) dt| below
`min_excitation_m`), with a gap in the samples, or with the drive not following (a
fault, the clamp) are left out.

`FrictionEstimator`: viscous c1 and Coulomb c2 of tau(w) = c1 w + c2 sgn(w) while the bar
swings (swinging up or letting down: the motion covers the whole velocity range). From
eq. (2) the bar's energy E = w^2/2 + k (1 - cos theta) changes as
dE/dt = -(k/g) x'' w cos(theta) - tau(w) w, so between two turning points of the swing

    E(t1) - E(t0) + (k/g) int x'' cos(theta) dtheta = -c1 int w^2 dt - c2 int |dtheta|

with the integrals summed from the angle increments (int w^2 dt = sum dtheta^2/dt), x''
from the measured velocity's differences (or a (u - x') with the drive estimate when the
drive reports none) and E at the turning points, where w is near zero and E is
nearly the angle's alone. Each half swing is one equation in (c1, c2); least squares
again, with standard errors from the residuals.

Every estimate has ``value``, ``stderr`` and ``windows`` (the equations so far); NaN
until two (drive) or three (friction) equations are in. `DriveEstimator.converged`: at
least `min_windows` and a relative standard error at most `converged_rel`: the
hand-over points of the loop (`rig.control.machine`) use the estimate only then.

Failure modes: none raised; `update` allocates nothing beyond Python floats (it runs in
the loop's tick). An estimator that cannot run says why in ``status``.
"""

from __future__ import annotations

import math

from firmware_protocol.messages import Status

GRAVITY = 9.81
TWO_PI = 2.0 * math.pi

NOT_FOLLOWING = Status.CLAMPED
"""Status bits under which the drive does not follow eq. (1) (a latched fault too)."""


class _LeastSquares2:
    """y = p0 f0 + p1 f1 over equations added one by one, in plain floats."""

    def __init__(self) -> None:
        self.n = 0
        self.s00 = self.s01 = self.s11 = self.s0y = self.s1y = self.syy = 0.0

    def add(self, f0: float, f1: float, y: float) -> None:
        self.n += 1
        self.s00 += f0 * f0
        self.s01 += f0 * f1
        self.s11 += f1 * f1
        self.s0y += f0 * y
        self.s1y += f1 * y
        self.syy += y * y

    def solve(self):
        """(p0, p1, stderr0, stderr1), NaN where not determined."""
        det = self.s00 * self.s11 - self.s01 * self.s01
        if self.n < 3 or not det > 1e-12 * self.s00 * self.s11:
            return math.nan, math.nan, math.nan, math.nan
        p0 = (self.s11 * self.s0y - self.s01 * self.s1y) / det
        p1 = (self.s00 * self.s1y - self.s01 * self.s0y) / det
        sse = self.syy - p0 * self.s0y - p1 * self.s1y
        variance = max(sse, 0.0) / (self.n - 2)
        return p0, p1, math.sqrt(variance * self.s11 / det), math.sqrt(variance * self.s00 / det)

    def solve_first(self):
        """(p0, stderr0) of y = p0 f0 alone."""
        if self.n < 2 or not self.s00 > 0.0:
            return math.nan, math.nan
        p0 = self.s0y / self.s00
        sse = self.syy - p0 * self.s0y
        return p0, math.sqrt(max(sse, 0.0) / (self.n - 1) / self.s00)


class DriveEstimator:
    """The drive constant a of eq. (1), online (see the module docstring).

    ``window_s``: the length of one equation. ``min_excitation_m``: a window's
    |int (u - v) dt| below this carries no information and is left out. ``gap_factor``:
    a sample interval above this many times the first one is a gap (the window restarts).
    ``min_windows``, ``converged_rel``: when `converged` says yes.
    """

    def __init__(
        self,
        *,
        window_s: float = 0.02,
        min_excitation_m: float = 2e-4,
        gap_factor: float = 2.5,
        min_windows: int = 20,
        converged_rel: float = 0.01,
    ):
        self.window_s = float(window_s)
        self.min_excitation_m = float(min_excitation_m)
        self.gap_factor = float(gap_factor)
        self.min_windows = int(min_windows)
        self.converged_rel = float(converged_rel)
        self.value = math.nan
        self.stderr = math.nan
        self.lag_fraction = math.nan
        self.windows = 0
        self.motion_s = 0.0
        self.status = "waiting for motion"
        self._fit = _LeastSquares2()
        self._nominal_dt = 0.0
        self._last_us = -1
        self._last_x = 0.0
        self._last_c = 0.0
        self._measured = True
        self._open = False  # a window is open from (_t0, _x0, _v0)
        self._t0 = 0.0
        self._x0 = 0.0
        self._v0 = 0.0
        self._u = 0.0  # int c dt, the command at each interval's end
        self._du = 0.0  # sum (c_prev - c) dt: the lag's share
        self._half_u = 0.0  # position differences: the second half of the last interval
        self._half_du = 0.0

    @property
    def converged(self) -> bool:
        return bool(self.windows >= self.min_windows and self.stderr <= self.converged_rel * self.value)

    def update(self, device_time_us: int, x_m: float, v_m_s: float | None, commanded_m_s: float, following: bool = True) -> bool:
        """One telemetry sample (a repeated one is ignored); True when it closed a window.

        ``following``: False while the drive does not follow eq. (1) (clamped, a fault latched).
        """
        if device_time_us == self._last_us:
            return False
        last_us, self._last_us = self._last_us, device_time_us
        last_x, self._last_x = self._last_x, x_m
        last_c, self._last_c = self._last_c, commanded_m_s
        if last_us < 0 or device_time_us < last_us or not following:
            self._open = False
            if not following:
                self._last_us = -1
            return False
        dt = (device_time_us - last_us) * 1e-6
        if self._nominal_dt == 0.0:
            self._nominal_dt = dt
        if dt > self.gap_factor * self._nominal_dt:
            self._open = False  # nothing is known about the gap's commands: start again after it
            return False
        measured = v_m_s is not None and v_m_s == v_m_s
        if measured != self._measured:
            self._measured = measured
            self._open = False
        if measured:
            if not self._open:
                return self._open_at(device_time_us * 1e-6, x_m, v_m_s)
            self._u += commanded_m_s * dt
            self._du += (last_c - commanded_m_s) * dt
            return self._maybe_close(device_time_us * 1e-6, x_m, v_m_s)
        # position differences: the point is the interval's midpoint
        mean_v = (x_m - last_x) / dt
        mean_x = 0.5 * (x_m + last_x)
        t_mid = device_time_us * 1e-6 - 0.5 * dt
        if not self._open:
            self._half_u = 0.5 * commanded_m_s * dt
            self._half_du = 0.5 * (last_c - commanded_m_s) * dt
            return self._open_at(t_mid, mean_x, mean_v)
        # from the previous midpoint to this one: the rest of the previous interval, half of this
        self._u += self._half_u + 0.5 * commanded_m_s * dt
        self._du += self._half_du + 0.5 * (last_c - commanded_m_s) * dt
        self._half_u = 0.5 * commanded_m_s * dt
        self._half_du = 0.5 * (last_c - commanded_m_s) * dt
        return self._maybe_close(t_mid, mean_x, mean_v)

    def _open_at(self, t_s: float, x_m: float, v_m_s: float) -> bool:
        self._open = True
        self._t0, self._x0, self._v0 = t_s, x_m, v_m_s
        self._u = self._du = 0.0
        return False

    def _maybe_close(self, t_s: float, x_m: float, v_m_s: float) -> bool:
        if t_s - self._t0 < self.window_s - 1e-9:
            return False
        excitation = self._u - (x_m - self._x0)
        closed = False
        if abs(excitation) >= self.min_excitation_m:
            self._fit.add(excitation, self._du, v_m_s - self._v0)
            self.motion_s += t_s - self._t0
            closed = True
            self._solve()
        self._open_at(t_s, x_m, v_m_s)
        return closed

    def _solve(self) -> None:
        fit = self._fit
        self.windows = fit.n
        a, b, stderr_a, _stderr_b = fit.solve()
        lag = b / a if a > 0.0 else math.nan
        if not (0.0 <= lag <= 1.0):
            # the lag out of its range (too little to tell it by): a alone, lag 0
            a, stderr_a = fit.solve_first()
            lag = 0.0 if a == a else math.nan
        self.value, self.stderr, self.lag_fraction = a, stderr_a, lag
        how = "measured velocity" if self._measured else "position differences (the drive reports no velocity)"
        self.status = f"from {how}, {fit.n} windows of {self.window_s * 1e3:.0f} ms"

    def summary(self) -> dict:
        """{value, stderr, windows, motion_s, lag_fraction, converged, status} (1/s, s)."""
        return {
            "value": _finite(self.value), "stderr": _finite(self.stderr), "windows": self.windows,
            "motion_s": self.motion_s, "lag_fraction": _finite(self.lag_fraction), "converged": self.converged,
            "status": self.status,
        }


class FrictionEstimator:
    """Viscous c1 (1/s) and Coulomb c2 (rad/s^2) while the bar swings (see the module docstring).

    ``stiffness_per_s2``: k of the plant the loop runs on. ``min_window_s``: a half swing
    shorter than this is noise around a turning point, not an equation.
    """

    def __init__(self, stiffness_per_s2: float, *, min_window_s: float = 0.1, gap_factor: float = 2.5):
        self.k = float(stiffness_per_s2)
        self.coupling = self.k / GRAVITY
        self.min_window_s = float(min_window_s)
        self.gap_factor = float(gap_factor)
        self.viscous = self.viscous_stderr = math.nan
        self.coulomb = self.coulomb_stderr = math.nan
        self.windows = 0
        self.status = "waiting for a swing"
        self._fit = _LeastSquares2()
        self._nominal_dt = 0.0
        self._last_us = -1
        self._open = False
        self.reset()

    def reset(self) -> None:
        """Forget the half swing in progress (the loop changed phase)."""
        self._open = False
        self._last_us = -1
        self._sign = 0.0

    def update(self, device_time_us: int, theta_rad: float, omega_rad_s: float, cart_accel_m_s2: float) -> bool:
        """One new sample while the bar swings: its angle (encoder frame, 0 hanging), the
        rate estimate and the cart's acceleration over the last interval. True when it
        closed a half swing."""
        if device_time_us == self._last_us:
            return False
        last_us, self._last_us = self._last_us, device_time_us
        last_theta, self._last_theta = (self._last_theta if last_us >= 0 else theta_rad), theta_rad
        sign = 1.0 if omega_rad_s > 0.0 else (-1.0 if omega_rad_s < 0.0 else 0.0)
        if last_us < 0 or device_time_us < last_us:
            self._sign = sign
            return False
        dt = (device_time_us - last_us) * 1e-6
        if self._nominal_dt == 0.0:
            self._nominal_dt = dt
        if dt > self.gap_factor * self._nominal_dt:
            self._open = False
            self._sign = sign
            return False
        step = math.remainder(theta_rad - last_theta, TWO_PI)
        closed = False
        if self._open:
            self._phi1 += step * step / dt
            self._phi2 += abs(step)
            self._work += cart_accel_m_s2 * math.cos(last_theta + 0.5 * step) * step
        if sign != 0.0 and self._sign != 0.0 and sign != self._sign:
            # a turning point: the energy is (nearly) the angle's alone
            energy = 0.5 * omega_rad_s * omega_rad_s + self.k * (1.0 - math.cos(theta_rad))
            if self._open and (device_time_us * 1e-6 - self._t0) >= self.min_window_s:
                y = energy - self._e0 + self.coupling * self._work
                self._fit.add(-self._phi1, -self._phi2, y)
                closed = True
                self._solve()
            self._open = True
            self._t0 = device_time_us * 1e-6
            self._e0 = energy
            self._phi1 = self._phi2 = self._work = 0.0
        if sign != 0.0:
            self._sign = sign
        return closed

    def _solve(self) -> None:
        fit = self._fit
        self.windows = fit.n
        c1, c2, s1, s2 = fit.solve()
        self.viscous, self.coulomb, self.viscous_stderr, self.coulomb_stderr = c1, c2, s1, s2
        self.status = f"from {fit.n} half swings"

    def summary(self) -> dict:
        return {
            "viscous_per_s": {"value": _finite(self.viscous), "stderr": _finite(self.viscous_stderr)},
            "coulomb_rad_s2": {"value": _finite(self.coulomb), "stderr": _finite(self.coulomb_stderr)},
            "windows": self.windows,
            "status": self.status,
        }


def _finite(value: float):
    return float(value) if math.isfinite(value) else None
