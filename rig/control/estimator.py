"""State estimate for the balance loop: [x, x', alpha, alpha'] from telemetry samples.

Which: a filtered difference, not an observer. alpha is the encoder angle moved to the
upright frame (alpha = theta - pi, wrapped to [-pi, pi], times the configured encoder
sign); alpha' is the angle differenced over the *device* timestamps of consecutive new
samples and passed through a first-order low-pass with corner `velocity_filter_hz`; x is
the cart position; x' is the drive's own velocity measurement, or (if the drive sends
none) the filtered difference of the position.

Why: the design model is the cubic-friction linearisation while the real friction is
Coulomb (and the +-20 % sweep changes a, l and c1): an observer would build exactly those
model errors into the velocity it feeds back, whereas a difference only knows the
sensor. With a 14-bit encoder, 2e-4 rad of noise and a 1 ms sample, the raw difference is
noisy (about 0.3 rad/s); a 40 Hz corner brings that to 0.05 rad/s (0.12 m/s of command
noise through the design's gain) at a lag of 4 ms. The corner cannot go much lower: lag
in the alpha' channel is not covered by the input delay margin, and below about 21 Hz
the loop with this design oscillates at about 10 Hz (`rig.control.design.
estimator_loop_eigenvalues` predicts it, the simulated rig shows it, `rig lqr` checks
it). An observer would cut the noise further at the price of the model errors above;
it is the next step if the drive complains about the command noise. Device timestamps make repeated
samples (loop faster than telemetry) and dropped samples harmless: nothing is differenced
twice, and a gap is divided by its true length.

Failure modes: none raised. The estimator never allocates per update (plain floats), so
it is safe inside the loop's tick.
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
        self.x = x_m
        self.updates += 1
        return True
