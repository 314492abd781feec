"""Small signal tools for the identifier, in plain numpy (SciPy's signal module costs about
a second to import, more than a whole fit): Savitzky-Golay smoothing and derivatives,
a rolling standard deviation, and the chi-square tail probability for whiteness tests.

Failure modes: `UsageError` for a window longer than the data or an order too high for it.
"""

from __future__ import annotations

import math

import numpy as np

from rig.errors import UsageError


def savgol(values: np.ndarray, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay filter (like scipy.signal.savgol_filter with mode="interp").

    ``window`` odd number of samples, polynomial ``order``, derivative ``deriv`` for a
    sample spacing ``delta`` (s). At the ends the polynomial fitted to the first/last
    window is evaluated, so the output has the input's length.
    """
    n = values.shape[0]
    if window % 2 == 0 or window > n or order >= window:
        raise UsageError(f"Savitzky-Golay window {window} (order {order}) does not fit {n} samples")
    half = window // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(x, order + 1, increasing=True)
    pinv = np.linalg.pinv(vander)  # (order + 1, window): polynomial coefficients from samples
    scale = math.factorial(deriv) / delta**deriv
    out = np.empty(n, dtype=np.float64)
    out[half : n - half] = np.convolve(values, pinv[deriv][::-1], mode="valid") * scale
    # Ends: differentiate the polynomial fitted to the first and last windows.
    for segment, positions, target in (
        (values[:window], x[:half], slice(0, half)),
        (values[n - window :], x[half + 1 :], slice(n - half, n)),
    ):
        coefficients = pinv @ segment
        derived = np.polynomial.polynomial.polyder(coefficients, deriv) if deriv else coefficients
        out[target] = np.polynomial.polynomial.polyval(positions, derived) / delta**deriv
    return out


def rolling_std(values: np.ndarray, width: int) -> np.ndarray:
    """Standard deviation over a centred window of ``width`` samples (ends: edge values repeated)."""
    width = max(1, int(width))
    left = width // 2
    right = width - 1 - left
    centred = values - values.mean()
    padded = np.concatenate([np.full(left, centred[0]), centred, np.full(right, centred[-1])])
    s1 = np.concatenate([[0.0], np.cumsum(padded)])
    s2 = np.concatenate([[0.0], np.cumsum(padded * padded)])
    mean = (s1[width:] - s1[:-width]) / width
    square = (s2[width:] - s2[:-width]) / width
    return np.sqrt(np.clip(square - mean * mean, 0.0, None))


def chi2_survival(q: float, dof: int) -> float:
    """P(X > q) for X chi-square with ``dof`` degrees of freedom (regularised gamma Q)."""
    a, x = dof / 2.0, q / 2.0
    if x <= 0.0:
        return 1.0
    log_prefix = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        # Series for the lower function P, then Q = 1 - P.
        term = total = 1.0 / a
        ap = a
        for _ in range(1000):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * 1e-15:
                break
        return max(0.0, 1.0 - total * math.exp(log_prefix))
    # Continued fraction for Q (modified Lentz).
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return min(1.0, math.exp(log_prefix) * h)


def crossing_period(t: np.ndarray, theta: np.ndarray) -> float | None:
    """The dominant period (s) from the zero crossings of the mean-free angle (twice the
    median time between crossings); None when there are fewer than three crossings."""
    centred = theta - np.median(theta)
    crossings = np.flatnonzero(np.diff(np.signbit(centred)))
    if crossings.size < 3:
        return None
    return 2.0 * float(np.median(np.diff(t[crossings])))
