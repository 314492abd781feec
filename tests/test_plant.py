"""Tests of rig.plant against known answers."""

import math

import numpy as np
import pytest

from rig import plant
from rig.errors import ModelError


def paper_coulomb(**overrides):
    values = dict(viscous_per_s=0.06151, coulomb_rad_s2=0.04273)
    values.update(overrides)
    return plant.PlantParameters.for_uniform_bar(0.5, **values)


def test_stiffness_of_uniform_bar():
    assert plant.stiffness_from_length(0.5) == pytest.approx(3 * 9.81 / 1.0)
    assert plant.length_from_stiffness(plant.stiffness_from_length(0.37)) == pytest.approx(0.37)
    with pytest.raises(ModelError, match="length must be positive"):
        plant.stiffness_from_length(0.0)


def test_vector_round_trip():
    params = paper_coulomb(torque_bias_rad_s2=0.01, angle_offset_rad=0.002)
    assert plant.PlantParameters.from_vector(params.vector()) == params
    assert params.vector()[plant.COULOMB] == 0.04273


def test_small_oscillation_frequency_without_friction():
    params = plant.PlantParameters.for_uniform_bar(0.5)
    k = params.stiffness_per_s2
    t = np.arange(0.0, 5.0, 1e-3)
    theta = plant.simulate_clamped(t, 1e-4, 0.0, params.vector(), 1)
    np.testing.assert_allclose(theta, 1e-4 * np.cos(math.sqrt(k) * t), atol=1e-10)


def test_viscous_decay_is_exponential():
    c = 0.3
    params = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=c)
    t = np.arange(0.0, 4.0, 1e-3)
    theta = plant.simulate_clamped(t, 1e-3, 0.0, params.vector(), 1)
    k = params.stiffness_per_s2
    wd = math.sqrt(k - c * c / 4)
    expected = 1e-3 * np.exp(-c * t / 2) * (np.cos(wd * t) + c / (2 * wd) * np.sin(wd * t))
    np.testing.assert_allclose(theta, expected, atol=1e-9)


def test_coulomb_decrement_per_half_cycle_and_sticking():
    # Pure Coulomb friction, small angle: the amplitude drops by 2 c/k per half cycle
    # and the bar sticks once k |theta| <= c.
    coulomb = 0.5
    params = plant.PlantParameters.for_uniform_bar(0.5, coulomb_rad_s2=coulomb)
    k = params.stiffness_per_s2
    t = np.arange(0.0, 6.0, 1e-3)
    theta0 = 0.1
    theta = plant.simulate_clamped(t, theta0, 0.0, params.vector(), 1)
    half_period = math.pi / math.sqrt(k)
    i = int(round(half_period / 1e-3))
    # linearised exact solution: theta(T/2) = -(theta0 - 2c/k) (sin makes it slightly off)
    assert theta[i] == pytest.approx(-(theta0 - 2 * coulomb / k), rel=2e-3)
    final = theta[-1]
    assert abs(k * math.sin(final)) <= coulomb + 1e-12
    assert np.all(theta[-500:] == final)  # stuck: not creeping


def test_stick_position_matches_event_located_reference():
    from scipy.integrate import solve_ivp

    params = paper_coulomb(coulomb_rad_s2=0.4)
    p = params.vector()
    k = params.stiffness_per_s2
    t = np.arange(0.0, 3.0, 1e-3)
    ours = plant.simulate_clamped(t, 0.8, 0.0, p, 1)

    # Reference: solve_ivp with events at omega = 0 per sliding phase, tight tolerances.
    def rhs(_t, y, sign):
        return [y[1], -k * math.sin(y[0]) - 0.06151 * y[1] - 0.4 * sign]

    t0, y0, sign = 0.0, [0.8, 0.0], -1.0
    ref = np.full_like(t, np.nan)
    for _phase in range(50):

        def zero_velocity(_t, y, _sign):
            return y[1]

        zero_velocity.terminal = True
        zero_velocity.direction = -sign  # sliding with `sign`: omega returns to 0 from that side
        sol = solve_ivp(rhs, (t0, t[-1]), y0, args=(sign,), events=zero_velocity,
                        rtol=1e-11, atol=1e-12, dense_output=True)
        mask = (t >= t0) & (t <= sol.t[-1])
        if mask.any():
            ref[mask] = sol.sol(t[mask])[0]
        if sol.status != 1:
            break
        t0, theta = sol.t[-1], sol.y[0, -1]
        drive = -k * math.sin(theta)
        if abs(drive) <= 0.4:
            ref[t > t0] = theta
            break
        sign = math.copysign(1.0, drive)
        y0 = [theta, 0.0]
    assert not np.isnan(ref).any()
    np.testing.assert_allclose(ours, ref, atol=2e-7)


def test_cart_push_direction_matches_eq2():
    # Eq. (2) upright frame: a positive cart acceleration makes alpha'' positive.
    params = plant.PlantParameters.for_uniform_bar(0.5)
    p = params.vector()
    alpha_dd = plant.pendulum_acceleration(math.pi, 0.0, 1.0, 0.0, p)
    assert alpha_dd == pytest.approx(params.stiffness_per_s2 / plant.GRAVITY)
    # Hanging: the same push swings the bar to negative angles.
    assert plant.pendulum_acceleration(0.0, 0.0, 1.0, 0.0, p) < 0


def test_unclamped_cart_follows_first_order_lag():
    params = paper_coulomb()
    p = params.vector()
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(1000):
        plant.step(state, 0.2, 1e-3, False, p)
    # x' = u (1 - exp(-a t)); x = u (t - (1 - exp(-a t)) / a)
    a = params.drive_per_s
    assert state[3] == pytest.approx(0.2 * (1 - math.exp(-a)), rel=1e-9)
    assert state[2] == pytest.approx(0.2 * (1 - (1 - math.exp(-a)) / a), rel=1e-9)


def test_linearise_upright_matches_finite_differences():
    params = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.21, cubic_s_rad2=-0.11)
    A, B = plant.linearise_upright(params)
    p = params.vector()
    a = params.drive_per_s

    def f(state, u):
        x, v, alpha, w = state
        xdd = plant.cart_acceleration(u, v, p)
        sign = 1.0 if w >= 0 else -1.0
        return np.array([v, xdd, w, plant.pendulum_acceleration(alpha + math.pi, w, xdd, sign, p)])

    eps = 1e-6
    x0 = np.zeros(4)
    J = np.column_stack([(f(x0 + eps * e, 0.0) - f(x0 - eps * e, 0.0)) / (2 * eps) for e in list(np.eye(4))])
    Ju = (f(x0, eps) - f(x0, -eps)) / (2 * eps)
    np.testing.assert_allclose(A, J, atol=1e-6)
    np.testing.assert_allclose(B[:, 0], Ju, atol=1e-6)
    assert B[1, 0] == a


def test_linearise_refuses_coulomb():
    with pytest.raises(ModelError, match="Coulomb"):
        plant.linearise_upright(paper_coulomb())


def test_simulate_clamped_batch_matches_single_runs():
    t = np.arange(0.0, 3.0, 1e-3)
    rows = [paper_coulomb().vector(), paper_coulomb(viscous_per_s=0.2, coulomb_rad_s2=0.0).vector()]
    initial = np.array([[1.0, 0.0], [-0.5, 2.0]])
    batch = plant.simulate_clamped_batch(t, initial, np.array(rows), 2)
    for j in range(2):
        np.testing.assert_array_equal(batch[j], plant.simulate_clamped(t, initial[j, 0], initial[j, 1], rows[j], 2))


def test_friction_and_driving_samples_match_the_scalar_functions():
    p = paper_coulomb(cubic_s_rad2=-0.01, torque_bias_rad_s2=0.02).vector()
    omega = np.array([-2.0, -0.1, 0.0, 0.3, 4.0])
    theta = np.array([-1.0, 0.0, 0.5, 2.0, 3.0])
    accel = np.array([0.0, 1.0, -2.0, 0.5, 0.0])
    np.testing.assert_array_equal(plant.friction_samples(omega, p), [plant.friction(w, p) for w in omega])
    np.testing.assert_array_equal(
        plant.driving_samples(theta, accel, p), [plant.driving_acceleration(a, c, p) for a, c in zip(theta, accel)]
    )


def test_simulate_cart_follows_the_first_order_lag_of_eq_1():
    p = paper_coulomb(drive_per_s=15.0).vector()
    t = np.arange(0.0, 0.5, 1e-3)
    u = np.full(t.shape, 0.4)
    x, v = plant.simulate_cart(t, u, 0.1, 0.0, p, 1)
    np.testing.assert_allclose(v, 0.4 * (1 - np.exp(-15.0 * t)), atol=1e-9)
    np.testing.assert_allclose(x, 0.1 + 0.4 * (t - (1 - np.exp(-15.0 * t)) / 15.0), atol=1e-9)


def test_time_reversed_runs_the_free_vibration_backwards():
    p = paper_coulomb(cubic_s_rad2=0.002, quadratic_per_rad=0.01, torque_bias_rad_s2=0.05).vector()
    dt, steps = 2.5e-4, 4000  # 1 s, sliding all the way (no stick at these amplitudes)
    state = np.array([0.6, 0.0, 0.0, 0.0, 0.0])
    forward = [state[0]]
    for _ in range(steps):
        plant.step(state, 0.0, dt, True, p)
        forward.append(state[0])
    times = np.arange(steps + 1) * dt
    backward = plant.simulate_clamped(times, state[0], -state[1], plant.time_reversed(p), 1)
    np.testing.assert_allclose(backward, forward[::-1], atol=1e-9)
    assert backward[-1] == pytest.approx(0.6, abs=1e-9)
    reversed_p = plant.time_reversed(p)
    for index in (plant.K, plant.DRIVE, plant.TORQUE_BIAS, plant.ANGLE_OFFSET, plant.STRIBECK_VELOCITY):
        assert reversed_p[index] == p[index]
    assert np.array_equal(plant.time_reversed(reversed_p), p)
