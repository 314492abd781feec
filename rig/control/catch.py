"""A catch that holds: the LQR's catch transient predicted before the catch is made.

The swing-up hands the bar to the LQR inside the catch window (`in_catch_region`), but
where in the window, and with the cart where and how fast, decides how much track the
transient needs. Measured on the benchmark's randomized rigs (benchmarks/bench_swingup.py),
the catches that ran into the travel margin were all made with the LQR's command at the
velocity clip for the first 0.3 s (the bar crossing the top at 2 rad/s, or the cart
already moving at 0.5 m/s the wrong way): the LQR's gains ask for 5-6 m/s at the edge of
the window, so every catch starts saturated, and the saturated run is what uses the
track.

`CatchPredictor` predicts that transient on the design's linear model (the augmented ZOH
model with the one-sample delay, at the loop rate) with the clip: from the state z_0 of
a candidate catch the command is first saturated at +-V (the sign of -K z_0), where
z_k = A_a^k z_0 + G_k (+-V), until the unclipped command -K z_k is back within V; from
there the loop is linear, z_{m+j} = (A_a - B_a K)^j z_m. The matrices of both phases
are computed once, before the run (the saturated phase tick by tick up to
`max_saturated_s`; the linear one tick by tick for 20 ms, then every 10 ms up to
`horizon_s`), so a prediction is a few small matrix products (tens of microseconds). It
returns the largest |x - x_ref| and |alpha| over both phases, and how long the command
stays saturated; a transient that saturates again in the linear phase (its command
beyond the clip there) or stays saturated past `max_saturated_s` is not predicted
(``None``): the model would not describe it.

`CatchGate` turns the prediction into the decision: catch now only when the transient
is predicted and stays within `track_fraction` of the safe half-span and
`angle_fraction` of the angle limit; otherwise the swing-up goes on and the next tick in
the window, or the next pass, is tried. The reasons a catch was put off are counted
(``refused``).

Failure modes: none raised; `predict` allocates a few small arrays (it runs only on
ticks inside the catch window).
"""

from __future__ import annotations

import math

import numpy as np

from rig.control.design import augment_delay

FINE_TICKS = 20
"""Ticks of the linear phase predicted one by one at its start."""
COARSE_EVERY = 10
"""Then one tick in this many."""
RESATURATION_MARGIN = 1.1
"""A linear phase whose command exceeds the clip by more than this factor saturates again: not predicted."""


class CatchPredictor:
    """The clipped LQR transient from a state, on the linear model (see the module docstring).

    ``gains``: the five discrete gains; ``Ad``, ``Bd``: the ZOH model they were designed
    on (4x4, 4x1) at ``period_s``; ``velocity_limit_m_s``: the clip V.
    """

    def __init__(self, gains, Ad: np.ndarray, Bd: np.ndarray, period_s: float, velocity_limit_m_s: float, *,
                 horizon_s: float = 2.5, max_saturated_s: float = 0.5):
        K = np.asarray(gains, dtype=float).reshape(1, 5)
        Aa, Ba = augment_delay(np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float).reshape(4, 1))
        self.period_s = float(period_s)
        self.limit = float(velocity_limit_m_s)
        # the saturated phase: z_k = E_k z0 + G_k s, s = +-V
        n_sat = int(round(max_saturated_s / period_s)) + 1
        E = np.empty((n_sat, 5, 5))
        G = np.empty((n_sat, 5))
        E[0] = np.eye(5)
        G[0] = 0.0
        b = Ba.ravel()
        for k in range(1, n_sat):
            E[k] = Aa @ E[k - 1]
            G[k] = Aa @ G[k - 1] + b
        self._E, self._G = E, G
        self._x_rows, self._alpha_rows = np.ascontiguousarray(E[:, 0, :]), np.ascontiguousarray(E[:, 2, :])
        self._x_g, self._alpha_g = G[:, 0].copy(), G[:, 2].copy()
        self._command_rows = -(K @ E)[:, 0, :]  # unclipped command -K z_k = rows . z0 + g_k s
        self._command_g = -(G @ K.ravel())
        # the linear phase: z_{m+j} = Phi^j z_m
        phi = Aa - Ba @ K
        ticks = int(round(horizon_s / period_s))
        wanted = list(range(min(FINE_TICKS, ticks))) + list(range(FINE_TICKS, ticks, COARSE_EVERY))
        rows = [[], [], []]
        power = np.eye(5)
        coarse = np.linalg.matrix_power(phi, COARSE_EVERY)
        k = 0
        for target in wanted:
            while k < target:
                step = COARSE_EVERY if target - k >= COARSE_EVERY and k >= FINE_TICKS else 1
                power = (coarse if step == COARSE_EVERY else phi) @ power
                k += step
            rows[0].append(power[0])
            rows[1].append(power[2])
            rows[2].append(-(K @ power)[0])
        self._n = len(wanted)
        self._linear = np.vstack(rows)

    def predict(self, z) -> tuple[float, float, float] | None:
        """(max |x - x_ref| m, max |alpha| rad, saturated s) from z = [x - x_ref, x', alpha,
        alpha', u_prev], or None when the model cannot tell (see the module docstring)."""
        z0 = np.asarray(z, dtype=float)
        limit = self.limit
        command = float(self._command_rows[0] @ z0)
        peak_x = abs(z0[0])
        peak_alpha = abs(z0[2])
        m = 0
        if abs(command) > limit:
            s = limit if command > 0.0 else -limit
            commands = self._command_rows @ z0 + self._command_g * s
            inside = np.nonzero(np.abs(commands) <= limit)[0]
            if inside.size == 0:
                return None
            m = int(inside[0])
            peak_x = float(np.abs(self._x_rows[:m + 1] @ z0 + self._x_g[:m + 1] * s).max())
            peak_alpha = float(np.abs(self._alpha_rows[:m + 1] @ z0 + self._alpha_g[:m + 1] * s).max())
            zm = self._E[m] @ z0 + self._G[m] * s
        else:
            zm = z0
        r = np.abs(self._linear @ zm)
        n = self._n
        if float(r[2 * n:].max()) > RESATURATION_MARGIN * limit:
            return None
        return max(peak_x, float(r[:n].max())), max(peak_alpha, float(r[n:2 * n].max())), m * self.period_s


class CatchGate:
    """Whether a catch now would hold (see the module docstring).

    ``half_span_m``: the safe span's half width around x_ref; ``angle_limit_rad``: the
    supervisor's.
    """

    def __init__(self, *, half_span_m: float, angle_limit_rad: float, track_fraction: float, angle_fraction: float):
        self.track_m = float(track_fraction) * float(half_span_m)
        self.angle_rad = float(angle_fraction) * float(angle_limit_rad)
        self.refused = {"unpredictable": 0, "track": 0, "angle": 0}
        self.last = None

    def allows(self, predictor: CatchPredictor, z) -> bool:
        """Predict from ``z``; True when the transient fits, else count why not."""
        prediction = predictor.predict(z)
        self.last = prediction
        if prediction is None:
            self.refused["unpredictable"] += 1
            return False
        x, alpha, _saturated = prediction
        if x > self.track_m:
            self.refused["track"] += 1
            return False
        if alpha > self.angle_rad:
            self.refused["angle"] += 1
            return False
        return True


PREDICTED_RANGE = 0.3
"""Catch predictors are made before the run for the schedule's gains within this fraction of the design's a."""


def catch_predictors(design, schedule, velocity_limit_m_s: float):
    """drive constant -> `CatchPredictor` for the gains a catch may load: the design's, and
    the schedule's within `PREDICTED_RANGE` of its a (an estimate beyond gets the nearest)."""
    a0 = float(design.params.drive_per_s)
    made = {a0: _predictor(tuple(np.asarray(design.K_discrete).ravel()), design.Ad, design.Bd, design.period_s, velocity_limit_m_s)}
    if schedule is not None:
        for point in schedule.points:
            if abs(point.drive_per_s / a0 - 1.0) <= PREDICTED_RANGE and point.drive_per_s not in made:
                made[point.drive_per_s] = _predictor(point.gains, point.Ad, point.Bd, point.period_s, velocity_limit_m_s)
    keys = sorted(made)

    def predictor_for(drive_per_s: float):
        found = made.get(drive_per_s)
        if found is None:
            found = made[min(keys, key=lambda a: abs(math.log(a / drive_per_s)) if drive_per_s > 0 else a)]
        return found

    return predictor_for


def _predictor(gains, Ad, Bd, period_s, velocity_limit_m_s):
    key = (tuple(float(v) for v in gains), Ad.tobytes(), Bd.tobytes(), float(period_s), float(velocity_limit_m_s))
    found = _PREDICTORS.get(key)
    if found is None:
        found = _PREDICTORS[key] = CatchPredictor(gains, Ad, Bd, period_s, velocity_limit_m_s)
        while len(_PREDICTORS) > 256:
            _PREDICTORS.pop(next(iter(_PREDICTORS)))
    return found


_PREDICTORS: dict = {}
