"""State estimate for the balance loop: [x, x', alpha, alpha'] from telemetry samples.

Which, by default: a filtered difference, not an observer. alpha is the encoder angle moved to the
upright frame (alpha = theta - pi, wrapped to [-pi, pi], times the configured encoder
sign); alpha' is the angle differenced over the *device* timestamps of consecutive new
samples and passed through a first-order low-pass with corner `velocity_filter_hz`; x is
the cart position; x' is the drive's own velocity measurement, or (if the drive sends
none) the filtered difference of the position.

Why: the design model is the cubic-friction linearisation while the real friction is
Coulomb (and the +-20 % sweep changes a, l and c1): an observer builds those model
errors into the velocity it feeds back, whereas a difference only knows the sensor. With
a 14-bit encoder, 2e-4 rad of noise and a 1 ms sample, the raw difference is noisy
(about 0.3 rad/s); a 40 Hz corner brings that to 0.05 rad/s (0.12 m/s of command noise
through the design's gain) at a lag of 4 ms. The corner cannot go much lower: lag in the
alpha' channel is not covered by the input delay margin, and below about 21 Hz the loop
with this design oscillates at about 10 Hz (`rig.control.design.
estimator_loop_eigenvalues` predicts it, the simulated rig shows it, `rig lqr` checks
it). Device timestamps make repeated samples (loop faster than telemetry) and dropped
samples harmless: nothing is differenced twice, and a gap is divided by its true length.

The alternative, `KalmanEstimator` (``estimator: kalman``): the steady-state Kalman
filter of `rig.control.design.design_observer` on the design's own ZOH model, measuring
x and alpha, with the sent command as input and the one-sample delay in the prediction.
On the simulated rig it cuts the command noise at rest from 0.12 to about 0.05 m/s and
recovers from a push sooner, but the push's peak angle is about 12 % higher: the
filtered difference's lag in alpha' happens to soften the saturated response to the
push (a 25 Hz corner lowers the peak further, 200 Hz raises it towards the observer's),
and the observer's estimate is close to the true state there. So the difference stays
the default (README, balance section, has the figures).

Failure modes: none raised. Neither estimator allocates per update (plain floats), so
both are safe inside the loop's tick. Both offer the same attributes (x, x_dot, alpha,
alpha_dot, alpha_measured, updates) and calls (update, start at the catch, release when the controller lets go,
command after each send), so the loop treats them alike.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def upright_angle(theta_rad: float, sign: float = 1.0) -> float:
    """alpha = theta - pi wrapped to [-pi, pi], times ``sign`` (encoder frame in, upright out)."""
    return math.remainder(sign * theta_rad - math.pi, TWO_PI)


class DifferenceEstimator:
    """The filtered-difference estimator of the module docstring."""

    def __init__(self, velocity_filter_hz: float, encoder_sign: float = 1.0):
        self.tau_s = 1.0 / (2.0 * math.pi * velocity_filter_hz)
        self.sign = encoder_sign
        self.x = 0.0
        self.x_dot = 0.0
        self.alpha = 0.0
        self.alpha_dot = 0.0
        self.alpha_measured = 0.0
        self._last_time_us = -1
        self._last_alpha = 0.0
        self._last_x = 0.0
        self.updates = 0

    def update(self, device_time_us: int, theta_rad: float, x_m: float, x_dot_m_s: float | None) -> bool:
        """Take one sample; returns False (and changes nothing) if it is not new."""
        if device_time_us == self._last_time_us:
            return False
        alpha = upright_angle(theta_rad, self.sign)
        if self._last_time_us < 0 or device_time_us < self._last_time_us:
            self.alpha_dot = 0.0
            self.x_dot = 0.0 if x_dot_m_s is None else x_dot_m_s
        else:
            dt = (device_time_us - self._last_time_us) * 1e-6
            gain = dt / (self.tau_s + dt)
            raw = math.remainder(alpha - self._last_alpha, TWO_PI) / dt
            self.alpha_dot += gain * (raw - self.alpha_dot)
            if x_dot_m_s is None:
                self.x_dot += gain * ((x_m - self._last_x) / dt - self.x_dot)
            else:
                self.x_dot = x_dot_m_s
        self._last_time_us = device_time_us
        self._last_alpha = alpha
        self._last_x = x_m
        self.alpha = alpha
        self.alpha_measured = alpha
        self.x = x_m
        self.updates += 1
        return True

    def command(self, sent_m_s: float) -> None:
        """The command the loop sent (unused: the difference knows only the sensors)."""

    def start(self) -> None:
        """The catch (nothing changes here)."""

    def release(self) -> None:
        """The controller let go (a fall, or the let-down; nothing changes here)."""


class KalmanEstimator:
    """The steady-state Kalman filter of `rig.control.design.design_observer`, in plain floats.

    Same outputs as `DifferenceEstimator` (x, x_dot, alpha, alpha_dot, updates), plus
    alpha_measured: the encoder angle itself, which the supervisor and the catch judge.
    Until `start` (the catch) the outputs are those of an inner `DifferenceEstimator`
    (the linear model means nothing far from upright); `start` initialises the filter
    from them. Then every `update` is one tick of the design's model: predict with the
    command that acts over the last period (the one sent two ticks ago, for the
    one-sample delay: the loop reports each sent command with `command`), then, if the
    sample is new, correct with its x and alpha. When the device clock says more
    periods passed than ticks were predicted (overruns), the missing steps are predicted
    with the newest command, which the drive was holding.
    """

    def __init__(self, observer, velocity_filter_hz: float, encoder_sign: float = 1.0):
        self.inner = DifferenceEstimator(velocity_filter_hz, encoder_sign)
        Ad = observer.Ad
        self.F = tuple(tuple(float(v) for v in row) for row in Ad)
        self.g = tuple(float(v) for v in observer.Bd.ravel())
        self.M = tuple(tuple(float(v) for v in row) for row in observer.M)
        self.period_us = 1e6 * float(observer.period_s)
        self.running = False
        self.x = self.x_dot = self.alpha = self.alpha_dot = 0.0
        self.alpha_measured = 0.0
        self.updates = 0
        self._u1 = 0.0  # the newest command sent
        self._u2 = 0.0  # the one before: acting over the last period
        self._since = 0  # predictions since the last correction
        self._last_time_us = -1

    def command(self, sent_m_s: float) -> None:
        """The command the loop just sent (it reaches the cart one period later)."""
        self._u2 = self._u1
        self._u1 = sent_m_s

    def start(self) -> None:
        """Initialise the filter from the difference estimate and run it from now on."""
        inner = self.inner
        self.x, self.x_dot, self.alpha, self.alpha_dot = inner.x, inner.x_dot, inner.alpha, inner.alpha_dot
        self._last_time_us = inner._last_time_us
        self._since = 0
        self.running = True

    def release(self) -> None:
        """Back to the difference estimate (a fall or the let-down: far from upright the model means nothing)."""
        self.running = False

    def _predict(self, u: float) -> None:
        F, g = self.F, self.g
        s0, s1, s2, s3 = self.x, self.x_dot, self.alpha, self.alpha_dot
        r = F[0]
        self.x = r[0] * s0 + r[1] * s1 + r[2] * s2 + r[3] * s3 + g[0] * u
        r = F[1]
        self.x_dot = r[0] * s0 + r[1] * s1 + r[2] * s2 + r[3] * s3 + g[1] * u
        r = F[2]
        self.alpha = r[0] * s0 + r[1] * s1 + r[2] * s2 + r[3] * s3 + g[2] * u
        r = F[3]
        self.alpha_dot = r[0] * s0 + r[1] * s1 + r[2] * s2 + r[3] * s3 + g[3] * u
        self._since += 1

    def update(self, device_time_us: int, theta_rad: float, x_m: float, x_dot_m_s: float | None) -> bool:
        """One tick with the newest sample; returns whether the sample was new (corrected)."""
        inner = self.inner
        new = inner.update(device_time_us, theta_rad, x_m, x_dot_m_s)
        if new:
            self.alpha_measured = inner.alpha
            self.updates = inner.updates
        if not self.running:
            self.x, self.x_dot, self.alpha, self.alpha_dot = inner.x, inner.x_dot, inner.alpha, inner.alpha_dot
            return new
        self._predict(self._u2)
        if not new:
            return False
        if self._last_time_us >= 0 and device_time_us > self._last_time_us:
            missing = int((device_time_us - self._last_time_us) / self.period_us + 0.5) - self._since
            for _ in range(min(missing, 64)):
                self._predict(self._u1)
        self._last_time_us = device_time_us
        self._since = 0
        e_x = x_m - self.x
        e_a = math.remainder(inner.alpha - self.alpha, TWO_PI)
        M = self.M
        self.x += M[0][0] * e_x + M[0][1] * e_a
        self.x_dot += M[1][0] * e_x + M[1][1] * e_a
        self.alpha += M[2][0] * e_x + M[2][1] * e_a
        self.alpha_dot += M[3][0] * e_x + M[3][1] * e_a
        return True

