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
  verdict of `rig lqr` and `rig balance` covers this loop too.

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
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise ModelError(f"continuous LQR has no solution: {exc} (is every unstable mode weighted and reachable?)") from None
    return np.asarray(K, dtype=float), np.asarray(E)


def discrete_lqr(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, closed-loop eigenvalues) of the discrete LQR, via python-control's `dlqr`."""
    import control

    try:
        K, _S, E = control.dlqr(Ad, Bd, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise ModelError(f"discrete LQR has no solution: {exc} (is every unstable mode weighted and reachable?)") from None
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

