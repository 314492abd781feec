"""LQR design for balancing: continuous and discrete gains from the upright linearisation.

`design_lqr(params, rate_hz, q, r)` takes `rig.plant.linearise_upright` (state
[x, x', alpha, alpha'], input u = commanded cart velocity in m/s; the cubic friction
model's slope c1 is the only friction that enters) and returns a `Design` with:

- the continuous LQR gain (python-control `lqr`) and its closed-loop eigenvalues;
- the zero-order-hold discretisation at the loop period T = 1/rate_hz;
- the discrete LQR gain (python-control `dlqr`) for the plant augmented with the
  previous command, z = [x - x_ref, x', alpha, alpha', u_prev]: the command computed from
  the sample taken at tick k reaches the drive one period later, u(t) = u_{k-1} on
  [kT, (k+1)T). The loop therefore applies u_k = -K_d z_k with five gains;
- the closed-loop eigenvalues of that augmented loop (z-plane, and s = ln(z)/T), and a
  plain stable/unstable verdict (all |z| < 1, and all Re(s) < 0 for the continuous one);
- the delay margin: the extra pure delay (s) the loop tolerates before it goes unstable,
  min over gain crossovers of phase margin / crossover frequency of the loop broken at
  the input, L = K (sI - A)^-1 B (continuous) or K_d (zI - A_a)^-1 B_a (discrete);
- `estimator_loop_eigenvalues`: the loop as it really runs, with the balance loop's
  filtered-difference estimate of alpha' (`rig.control.estimator`) in it. The margin at
  the input says nothing about lag in one measurement: with this design a corner below
  about 21 Hz makes a 10 Hz mode unstable (predicted here, seen in simulation), so the
  verdict of `rig lqr` and `rig balance` covers this loop too;
- `design_observer` / `observer_from_config`: the alternative estimator, a steady-state
  Kalman filter on the same ZOH model (measuring x and alpha; the filter DARE by scipy's
  `solve_discrete_are`, the same gain as python-control's `dlqe`), and
  `observer_loop_eigenvalues`, the loop with it (on the design's model the controller's
  and the observer's eigenvalues together; on another plant, the robustness check).

python-control is imported lazily here (it takes seconds to import), never at CLI import.

Failure modes: `ModelError` from the linearisation (Coulomb or Stribeck friction: design
on the cubic fit instead), and `ModelError` when the LQR has no solution (the weights
leave an unstable mode unobserved, or the pair (A, B) is not stabilisable, e.g. a zero
drive constant); `UsageError` for a rate or weights of the wrong shape or sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from rig.errors import ModelError, UsageError
from rig.plant import PlantParameters, linearise_upright

STATE_NAMES = ("x", "x_dot", "alpha", "alpha_dot")
AUGMENTED_NAMES = STATE_NAMES + ("u_prev",)


@dataclass(frozen=True)
class Design:
    """The result of `design_lqr` (arrays in SI units, see the module docstring).

    A, B: continuous model. K_continuous: 1x4. eig_continuous: closed-loop, 1/s.
    Ad, Bd: ZOH model at period_s. Aa, Ba: augmented with the previous command.
    K_discrete: 1x5, u_k = -K_discrete [x - x_ref, x', alpha, alpha', u_{k-1}].
    eig_discrete: closed-loop, z-plane. delay_margin_s / delay_margin_continuous_s: extra
    delay each loop tolerates (inf if no gain crossover).
    """

    params: PlantParameters
    rate_hz: float
    q: tuple[float, ...]
    r: float
    A: np.ndarray
    B: np.ndarray
    K_continuous: np.ndarray
    eig_continuous: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Aa: np.ndarray
    Ba: np.ndarray
    K_discrete: np.ndarray
    eig_discrete: np.ndarray
    delay_margin_s: float
    delay_margin_continuous_s: float

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def eig_discrete_s(self) -> np.ndarray:
        """The discrete eigenvalues mapped to the s-plane, ln(z)/T in 1/s (z = 0, the pure delay, gives -inf)."""
        z = self.eig_discrete.astype(complex)
        out = np.full(z.shape, -np.inf + 0j)
        nonzero = np.abs(z) > 1e-9
        out[nonzero] = np.log(z[nonzero]) / self.period_s
        return out

    @property
    def stable_continuous(self) -> bool:
        return bool(np.all(self.eig_continuous.real < 0.0))

    @property
    def stable(self) -> bool:
        """The verdict on the loop as it runs: the discrete, delay-augmented one."""
        return bool(np.all(np.abs(self.eig_discrete) < 1.0)) and self.stable_continuous

    @property
    def verdict(self) -> str:
        return "stable" if self.stable else "unstable"

    @property
    def slowest_decay_per_s(self) -> float:
        """The decay rate of the slowest discrete closed-loop mode, -ln|z|max / T, 1/s."""
        return -math.log(float(np.max(np.abs(self.eig_discrete)))) / self.period_s

    # python-control views of the same matrices (built on use: control is slow to import).
    # States are named [x, x_dot, alpha, alpha_dot(, u_prev)], alpha from upright; the
    # outputs are the whole state (C = I, D = 0), the input the commanded velocity u.

    @property
    def plant_continuous(self):
        """The linearised plant as a continuous `control.StateSpace` (A, B, I, 0)."""
        return _state_space(self.A, self.B, 0, STATE_NAMES, "plant")

    @property
    def plant_discrete(self):
        """The plant the discrete gain was designed on: the ZOH model at ``period_s`` with
        the one-sample delay as a fifth state (Aa, Ba), a `control.StateSpace` with dt."""
        return _state_space(self.Aa, self.Ba, self.period_s, AUGMENTED_NAMES, "plant (ZOH, delayed)")

    @property
    def closed_loop_continuous(self):
        """The continuous loop u = -K_continuous x: (A - B K, B, I, 0); its poles are
        ``eig_continuous``."""
        return _state_space(self.A - self.B @ self.K_continuous, self.B, 0, STATE_NAMES, "closed loop")

    @property
    def closed_loop_discrete(self):
        """The loop as it runs, u_k = -K_discrete z_k on the delayed ZOH plant:
        (Aa - Ba K_d, Ba, I, 0) with dt = ``period_s``; its poles are ``eig_discrete``."""
        return _state_space(self.Aa - self.Ba @ self.K_discrete, self.Ba, self.period_s, AUGMENTED_NAMES, "closed loop (discrete)")


def _state_space(A: np.ndarray, B: np.ndarray, dt: float, states: tuple[str, ...], name: str):
    import control

    n = A.shape[0]
    return control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1])), dt, states=list(states), inputs=["u"], outputs=list(states), name=name)


def zoh(A: np.ndarray, B: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: Ad = e^{AT}, Bd = int_0^T e^{As} ds B."""
    n, m = A.shape[0], B.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    exp = scipy.linalg.expm(block * period_s)
    return exp[:n, :n], exp[:n, n:]


def augment_delay(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The one-sample input delay as an extra state: z = [x; u_prev], u_k enters at k+1."""
    n, m = Ad.shape[0], Bd.shape[1]
    Aa = np.zeros((n + m, n + m))
    Aa[:n, :n] = Ad
    Aa[:n, n:] = Bd
    Ba = np.zeros((n + m, m))
    Ba[n:, :] = np.eye(m)
    return Aa, Ba


def continuous_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, closed-loop eigenvalues) of the continuous LQR, via python-control's `lqr`."""
    import control

    try:
        K, _S, E = control.lqr(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument):
        raise ModelError(
            "continuous LQR has no solution: the Riccati equation has no stabilising solution (is every unstable "
            "mode weighted in design.q and reachable by the cart, and the plant finite?)"
        ) from None
    return np.asarray(K, dtype=float), np.asarray(E)


def discrete_lqr(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, closed-loop eigenvalues) of the discrete LQR, via python-control's `dlqr`."""
    import control

    try:
        K, _S, E = control.dlqr(Ad, Bd, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument):
        raise ModelError(
            "discrete LQR has no solution: the Riccati equation has no stabilising solution at this rate (is every "
            "unstable mode weighted in design.q and reachable by the cart, and the rate within 200 to 10000 Hz?)"
        ) from None
    return np.asarray(K, dtype=float), np.asarray(E)


def _crossover_delay_margin(loop, w_max: float) -> float:
    """min over |L(jw)| = 1 of phase margin / w, for the loop frequency response ``loop``."""
    w = np.logspace(-3, math.log10(w_max), 4000)
    w[-1] = w_max * (1 - 1e-9)
    magnitude = np.abs(loop(w)) - 1.0
    margin = math.inf
    crossings = np.nonzero(np.sign(magnitude[:-1]) != np.sign(magnitude[1:]))[0]
    for i in crossings:
        wc = scipy.optimize.brentq(lambda x: abs(loop(np.array([x]))[0]) - 1.0, w[i], w[i + 1])
        phase = np.angle(loop(np.array([wc]))[0])
        # delay tau rotates L by -w tau; it reaches -1 after (phase + pi) mod 2 pi
        lag = (phase + math.pi) % (2.0 * math.pi)
        margin = min(margin, lag / wc)
    return margin


def delay_margin_continuous(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> float:
    """Extra input delay (s) the continuous loop u = -Kx tolerates (inf: no crossover)."""
    n = A.shape[0]

    def loop(w):
        return np.array([(K @ np.linalg.solve(1j * wi * np.eye(n) - A, B))[0, 0] for wi in w])

    return _crossover_delay_margin(loop, 1e4)


def delay_margin_discrete(Aa: np.ndarray, Ba: np.ndarray, K: np.ndarray, period_s: float) -> float:
    """Extra delay (s) the sampled loop u_k = -K z_k tolerates, frequencies up to Nyquist."""
    n = Aa.shape[0]

    def loop(w):
        return np.array([(K @ np.linalg.solve(np.exp(1j * wi * period_s) * np.eye(n) - Aa, Ba))[0, 0] for wi in w])

    return _crossover_delay_margin(loop, math.pi / period_s)


def design_lqr(params: PlantParameters, rate_hz: float, q, r: float) -> Design:
    """The LQR design described in the module docstring, at loop rate ``rate_hz`` (Hz)."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"rate must be a positive number of Hz, got {rate_hz!r}")
    q = tuple(float(v) for v in q)
    if len(q) != 4 or any(not v >= 0 for v in q):
        raise UsageError(f"Q must be 4 non-negative weights (x, x', alpha, alpha'), got {q!r}")
    if not r > 0:
        raise UsageError(f"R must be positive, got {r!r}")
    A, B = linearise_upright(params)
    Q = np.diag(q)
    R = np.array([[float(r)]])
    K_c, eig_c = continuous_lqr(A, B, Q, R)
    period = 1.0 / rate_hz
    Ad, Bd = zoh(A, B, period)
    Aa, Ba = augment_delay(Ad, Bd)
    Qa = scipy.linalg.block_diag(Q, np.zeros((1, 1)))
    K_d, eig_d = discrete_lqr(Aa, Ba, Qa, R)
    return Design(
        params=params,
        rate_hz=float(rate_hz),
        q=q,
        r=float(r),
        A=A,
        B=B,
        K_continuous=K_c,
        eig_continuous=eig_c,
        Ad=Ad,
        Bd=Bd,
        Aa=Aa,
        Ba=Ba,
        K_discrete=K_d,
        eig_discrete=eig_d,
        delay_margin_s=delay_margin_discrete(Aa, Ba, K_d, period),
        delay_margin_continuous_s=delay_margin_continuous(A, B, K_c),
    )


def closed_loop_eigenvalues(design: Design, true_params: PlantParameters) -> np.ndarray:
    """z-plane eigenvalues of the design's discrete gain on another (true) plant.

    For robustness checks: the gain stays, the plant changes.
    """
    A, B = linearise_upright(true_params)
    Ad, Bd = zoh(A, B, design.period_s)
    Aa, Ba = augment_delay(Ad, Bd)
    return np.linalg.eigvals(Aa - Ba @ design.K_discrete)


def estimator_loop_eigenvalues(design: Design, velocity_filter_hz: float) -> np.ndarray:
    """z-plane eigenvalues of the discrete loop with the filtered-difference alpha' estimate.

    The loop state is [x, x', alpha, alpha', u_prev, alpha_prev, w_prev]: the estimator
    keeps the previous angle and its previous estimate w, and each tick forms
    w_k = (1 - g) w_{k-1} + (g/T)(alpha_k - alpha_{k-1}), g = T / (tau + T),
    tau = 1 / (2 pi f_c); the controller uses w_k in place of alpha'. Samples are taken at
    the loop period and x' is the drive's own measurement, as on the simulated rig.
    """
    if not velocity_filter_hz > 0:
        raise UsageError(f"velocity_filter_hz must be positive, got {velocity_filter_hz!r}")
    T = design.period_s
    tau = 1.0 / (2.0 * math.pi * velocity_filter_hz)
    g = T / (tau + T)
    n = 7
    estimate = np.zeros(n)  # w_k as a row acting on the loop state
    estimate[2] = g / T
    estimate[5] = -g / T
    estimate[6] = 1.0 - g
    k = np.asarray(design.K_discrete, dtype=float).ravel()
    command = np.zeros(n)  # u_k = -command @ s_k
    command[:3] = k[:3]
    command += k[3] * estimate
    command[4] += k[4]
    M = np.zeros((n, n))
    M[:4, :4] = design.Ad
    M[:4, 4] = design.Bd.ravel()
    M[4, :] = -command
    M[5, 2] = 1.0
    M[6, :] = estimate
    return np.linalg.eigvals(M)


def z_to_s(eigenvalues: np.ndarray, period_s: float) -> np.ndarray:
    """ln(z)/T in 1/s for the nonzero z (pure-delay poles at z = 0 are left out)."""
    z = np.asarray(eigenvalues).astype(complex)
    return np.log(z[np.abs(z) > 1e-9]) / period_s



MEASURED = (0, 2)
"""The observer's measurements: x and alpha (indices into [x, x', alpha, alpha'])."""


@dataclass(frozen=True)
class Observer:
    """A steady-state Kalman filter on the design's ZOH model (see `design_observer`).

    Ad, Bd: the design's model. C: 2x4, picks x and alpha. Q: 4x4 per-sample process
    noise covariance, R: 2x2 measurement noise covariance. P: the steady-state predicted
    (a priori) error covariance, the DARE's solution. M: 4x2 gain of the current-estimator
    form, x_k = x_k^- + M (y_k - C x_k^-), x_{k+1}^- = Ad x_k + Bd u_{k-1}. eig: the
    error dynamics' eigenvalues, those of Ad (I - M C) (z-plane).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    M: np.ndarray
    eig: np.ndarray
    period_s: float

    @property
    def stable(self) -> bool:
        return bool(np.all(np.abs(self.eig) < 1.0))


def steady_state_kalman(Ad: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, M): the steady-state a priori covariance and the current-estimator gain.

    P solves the filter DARE P = Ad P Ad' - Ad P C' (C P C' + R)^-1 C P Ad' + Q (the dual
    of the control DARE, scipy's `solve_discrete_are(Ad', C', Q, R)`), and
    M = P C' (C P C' + R)^-1; the predictor-form gain of `control.dlqe` is Ad M.
    """
    try:
        P = scipy.linalg.solve_discrete_are(Ad.T, C.T, Q, R)
    except (ValueError, np.linalg.LinAlgError):
        raise ModelError(
            "the Kalman filter has no steady state: its Riccati equation has no solution (is every unstable mode "
            "measured and excited by the process noise in kalman:?)"
        ) from None
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return P, M


def design_observer(
    design: Design,
    *,
    angle_noise_rad: float,
    position_noise_m: float,
    angle_accel_noise_rad_s2: float,
    cart_accel_noise_m_s2: float,
) -> Observer:
    """The steady-state Kalman filter for ``design``'s model, measuring x and alpha.

    Measurement noise: standard deviations of x (m) and alpha (rad), white and
    independent. Process noise: white accelerations (m/s^2 on x'', rad/s^2 on alpha''),
    constant over a sample, so Q = G diag(cart^2, angle^2) G' with G the ZOH of the
    acceleration inputs. They stand for what the linear model leaves out (Coulomb
    friction, errors in a, l, c1) rather than for a physical noise.
    """
    for name, value in (
        ("angle_noise_rad", angle_noise_rad),
        ("position_noise_m", position_noise_m),
        ("angle_accel_noise_rad_s2", angle_accel_noise_rad_s2),
        ("cart_accel_noise_m_s2", cart_accel_noise_m_s2),
    ):
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"observer {name} must be positive, got {value!r}")
    C = np.zeros((2, 4))
    C[0, MEASURED[0]] = 1.0
    C[1, MEASURED[1]] = 1.0
    G_c = np.zeros((4, 2))
    G_c[1, 0] = 1.0
    G_c[3, 1] = 1.0
    _Ad, G = zoh(design.A, G_c, design.period_s)
    Q = G @ np.diag([cart_accel_noise_m_s2**2, angle_accel_noise_rad_s2**2]) @ G.T
    R = np.diag([position_noise_m**2, angle_noise_rad**2])
    P, M = steady_state_kalman(design.Ad, C, Q, R)
    eig = np.linalg.eigvals(design.Ad @ (np.eye(4) - M @ C))
    return Observer(Ad=design.Ad, Bd=design.Bd, C=C, Q=Q, R=R, P=P, M=M, eig=eig, period_s=design.period_s)


def observer_loop_eigenvalues(design: Design, observer: Observer, true_params: PlantParameters | None = None) -> np.ndarray:
    """z-plane eigenvalues of the discrete loop with the Kalman estimate in it.

    Loop state s_k = [x_k, u_{k-1}, xh_k] (4 + 1 + 4): the plant (the design's model, or
    ``true_params``'s), the command in flight and the estimate after the correction with
    y_k = C x_k. Each tick: u_k = -K [xh_k, u_{k-1}] (x_ref = 0);
    x_{k+1} = Ad' x_k + Bd' u_{k-1}; xh_{k+1} = (I - M C)(Ad xh_k + Bd u_{k-1}) + M C x_{k+1}.
    On the design's own model these are the controller's and the observer's eigenvalues
    together (separation); on another plant they are the robustness check.
    """
    if true_params is None:
        Ap, Bp = design.Ad, design.Bd
    else:
        Ap, Bp = zoh(*linearise_upright(true_params), design.period_s)
    Ad, Bd, M, C = observer.Ad, observer.Bd, observer.M, observer.C
    k = np.asarray(design.K_discrete, dtype=float).ravel()
    I_MC = np.eye(4) - M @ C
    S = np.zeros((9, 9))
    S[:4, :4] = Ap
    S[:4, 4] = Bp.ravel()
    S[4, 4] = -k[4]
    S[4, 5:] = -k[:4]
    S[5:, :4] = M @ C @ Ap
    S[5:, 4] = (I_MC @ Bd + M @ C @ Bp).ravel()
    S[5:, 5:] = I_MC @ Ad
    return np.linalg.eigvals(S)


DEFAULT_COUNTS_PER_TURN = 16384
"""The encoder resolution assumed when no rig says otherwise (`rig lqr`): 14 bits."""


def observer_from_config(design: Design, kalman, counts_per_turn: int = DEFAULT_COUNTS_PER_TURN) -> Observer:
    """`design_observer` with the noise model of a `KalmanConfig` and the encoder's quantum."""
    quantum = 2.0 * math.pi / counts_per_turn
    return design_observer(
        design,
        angle_noise_rad=math.hypot(kalman.angle_noise_rad, quantum / math.sqrt(12.0)),
        position_noise_m=kalman.position_noise_m,
        angle_accel_noise_rad_s2=kalman.angle_accel_noise_rad_s2,
        cart_accel_noise_m_s2=kalman.cart_accel_noise_m_s2,
    )


def loop_verdict(design: Design, config) -> tuple[bool, np.ndarray]:
    """(stable, z-eigenvalues) of the loop as it runs: ``design`` plus the estimator of
    the balance ``config`` (the alpha' filter, or the Kalman observer with the default
    encoder's quantum)."""
    if config.estimator == "kalman":
        eig = observer_loop_eigenvalues(design, observer_from_config(design, config.kalman))
    else:
        eig = estimator_loop_eigenvalues(design, config.velocity_filter_hz)
    return design.stable and bool(np.all(np.abs(eig) < 1.0)), eig
