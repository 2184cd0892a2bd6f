"""The pieces of ``calibrate --bag`` against independent numbers: the shooting model against the
plant itself (quad_ftc_sim.plant.Plant), the covariance against the textbook variance of a
regression slope, the noise statistics against the noise that was drawn, the parameter catalogue
and its one-line errors."""

import math

import numpy as np
import pytest

from quad_ftc_common.params import as_mapping
from quad_ftc_experiment.calibrate import parameters, statistics, uncertainty
from quad_ftc_experiment.calibrate.parameters import CalibrationError, parse_fit
from quad_ftc_experiment.calibrate.shooting import (
    ShootingProblem,
    rotor_chain,
    rotor_chain_stepwise,
)
from quad_ftc_fault.faults import FaultSchedule
from quad_ftc_sim.plant import Plant, PlantParams

pytestmark = pytest.mark.unit

RATE = 500.0  # control rate [Hz]
FAULTS = [
    {'rotor': 3, 'pattern': 'loe', 'start': 0.3, 'lambda': 0.8},
    {'rotor': 1, 'pattern': 'stuck', 'start': 0.5},
]


def plant_flight(params: PlantParams, schedule: FaultSchedule, steps: int = 400, seed: int = 1):
    """(commands, true rates, actual thrusts) at each t_k of the plant under random commands."""
    rng = np.random.default_rng(seed)
    cmd = 3.67875 + rng.normal(0.0, 0.4, (steps, 4))
    plant = Plant(params, schedule)
    omega, thrust = [], []
    for k in range(steps):
        omega.append(plant.omega)
        thrust.append(plant.rotor_thrust)
        plant.step(cmd[k], 1.0 / RATE)
    return cmd, np.array(omega), np.array(thrust)


LAGGED = PlantParams(
    motor_time_constant=0.015,
    motor_time_constant_down=0.03,
    command_delay_steps=2,
    thrust_scale=(1.02, 0.97, 1.0, 1.01),
    disturbance_torque=(0.01, -0.005, 0.002),
    inertia=(0.015, 0.012, 0.03),
)


@pytest.mark.parametrize(
    'params,faults',
    [
        (LAGGED, FAULTS[:1]),  # the fast path: fault maps that do not depend on the thrust
        (LAGGED, FAULTS),  # with a stuck rotor: sub-step after sub-step
        (PlantParams(command_delay_steps=1, thrust_scale=(1.0, 1.1, 0.9, 1.0)), FAULTS[:1]),
    ],
)
def test_one_long_horizon_is_the_plants_flight(params, faults):
    schedule = FaultSchedule.from_entries(faults)
    cmd, omega, thrust = plant_flight(params, schedule)
    problem = ShootingProblem(
        cmd, omega, thrust, as_mapping(params), schedule.to_json(), RATE, horizon=len(cmd) - 1
    )
    pred = problem.predictions({})
    assert np.abs(omega).max() > 1.0  # the commands do turn it
    np.testing.assert_allclose(pred['omega'][0], omega[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred['rotor_thrust'], thrust, rtol=0, atol=1e-12)
    residuals, clusters = problem.residuals({})
    assert float(residuals @ residuals) < 1e-20
    assert len(clusters) == len(residuals)


def test_the_fast_rotor_chain_is_the_stepwise_one():
    schedule = FaultSchedule.from_entries(FAULTS[:1])
    cmd, omega, thrust = plant_flight(LAGGED, schedule, steps=200)
    problem = ShootingProblem(cmd, omega, thrust, as_mapping(LAGGED), schedule.to_json(), RATE)
    chain = problem.chain({})
    for fast, slow in zip(rotor_chain(cmd, chain, schedule.to_json()),
                          rotor_chain_stepwise(cmd, chain, schedule.to_json())):  # fmt: skip
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)


def test_the_cost_grows_away_from_the_true_lag_and_delay():
    schedule = FaultSchedule()
    cmd, omega, thrust = plant_flight(LAGGED, schedule, steps=300)
    problem = ShootingProblem(cmd, omega, None, as_mapping(LAGGED), schedule.to_json(), RATE)
    assert problem.cost({}) < 1e-20
    assert problem.cost({'motor_time_constant': 0.0165}) > 1e-6
    assert problem.cost({'command_delay_steps': 1}) > problem.cost({'motor_time_constant': 0.0165})


def test_the_covariances_give_the_textbook_variance_of_a_slope():
    # y = a + b x + e, e ~ N(0, s^2): Var(b) = s^2 / sum (x - mean x)^2
    rng = np.random.default_rng(0)
    x = np.linspace(-1.0, 1.0, 4000)
    s = 0.3
    r = rng.normal(0.0, s, len(x))  # the residuals at the fit
    jac = np.column_stack([np.ones_like(x), x])  # d r / d (a, b) up to a sign
    found = uncertainty.covariances(r, jac, np.arange(len(x)))
    expected = s / math.sqrt(np.sum((x - x.mean()) ** 2))
    for name in ('gauss_newton', 'sandwich'):
        assert math.sqrt(found[name][1, 1]) == pytest.approx(expected, rel=0.05)


def test_the_sandwich_sees_a_shared_error_in_a_cluster_that_gauss_newton_does_not():
    # clusters of m residuals sharing one error (correlation 1): the mean's variance is s^2 / G,
    # not s^2 / (G m)
    rng = np.random.default_rng(1)
    groups, m, s = 500, 8, 0.2
    r = np.repeat(rng.normal(0.0, s, groups), m)
    jac = np.ones((groups * m, 1))
    found = uncertainty.covariances(r, jac, np.repeat(np.arange(groups), m))
    assert math.sqrt(found['sandwich'][0, 0]) == pytest.approx(s / math.sqrt(groups), rel=0.1)
    assert math.sqrt(found['gauss_newton'][0, 0]) == pytest.approx(
        s / math.sqrt(groups * m), rel=0.1
    )


def _noisy_sensor(rng, n, sigma_g, bias, sigma_a, period):
    """A rotation about one fixed axis, angle phi(t) = sin 3t (body rate phi' along the axis),
    and the plant's sensor model on it (Plant.measure)."""
    t = np.arange(n) * period
    axis = np.array([0.48, 0.6, 0.64])
    phi = np.sin(3.0 * t)
    omega = (3.0 * np.cos(3.0 * t))[:, None] * axis
    q = np.column_stack([np.cos(phi / 2), np.sin(phi / 2)[:, None] * axis])
    nu = rng.normal(0.0, sigma_a, (n, 3))
    angle = np.linalg.norm(nu, axis=1)
    exp_nu = np.column_stack([np.cos(angle / 2), (np.sin(angle / 2) / angle)[:, None] * nu])
    gyro = omega + bias + rng.normal(0.0, sigma_g, (n, 3))
    return q, omega, statistics.quat_product_rows(q, exp_nu), gyro


def test_the_sensor_statistics_find_the_noise_that_was_drawn():
    rng = np.random.default_rng(2)
    period, n = 1.0 / RATE, 10000
    sigma_g, bias, sigma_a = 2e-3, np.array([2e-3, -1e-3, 5e-4]), 8.7e-4
    q, omega, q_meas, gyro = _noisy_sensor(rng, n, sigma_g, bias, sigma_a, period)
    density = sigma_g * math.sqrt(period)
    found = statistics.with_truth(q_meas, gyro, q, omega, period)
    # the model's one-step prediction from the gyro, exact but for the gyro's own noise and bias
    one_step = gyro[:-1] + (omega[1:] - omega[:-1])
    alone = statistics.without_truth(q_meas, gyro, one_step, period)
    for stats, bias_tol in ((found, 4), (alone, 4)):
        value, se, _ = stats['gyro_noise_density']
        assert abs(value - density) < 4 * se and se < 0.05 * density
        value, se, _ = stats['attitude_noise_std']
        assert abs(value - sigma_a) < 4 * se and se < 0.05 * sigma_a
        value, se, _ = stats['gyro_bias']
        assert np.all(np.abs(value - bias) < bias_tol * se), (value, se)


def test_rotation_vectors_of_known_rotations():
    half = math.radians(30.0) / 2
    q = np.array([[1.0, 0, 0, 0], [math.cos(half), 0, math.sin(half), 0], [-1.0, 0, 0, 0]])
    np.testing.assert_allclose(
        statistics.rotation_vectors(q), [[0, 0, 0], [0, math.radians(30.0), 0], [0, 0, 0]],
        atol=1e-15,
    )  # fmt: skip


def test_the_catalogue_expands_components_and_lays_them_on_the_bags_plant():
    comps = parse_fit('motor_time_constant,thrust_scale[2],inertia_scale', None, None)
    assert [c.label for c in comps] == [
        'motor_time_constant', 'thrust_scale[2]', 'inertia_scale[1]', 'inertia_scale[2]',
        'inertia_scale[3]',
    ]  # fmt: skip
    base = {'thrust_scale': [1.0, 1.0, 1.0, 1.0], 'inertia': [0.01, 0.02, 0.04]}
    out = parameters.plant_values(comps, [0.02, 0.9, 1.0, 2.0, 0.5], base)
    assert out == {
        'motor_time_constant': 0.02,
        'thrust_scale': [1.0, 0.9, 1.0, 1.0],
        'inertia': [0.01, 0.04, 0.02],
    }


@pytest.mark.parametrize(
    'fit,start,bounds,message',
    [
        ('motor_lag', None, None, "unknown parameter 'motor_lag'"),
        ('thrust_scale[5]', None, None, 'components 1..4'),
        ('motor_time_constant', 'motor_time_constant=0.5', None, 'outside its bounds'),
        ('thrust_scale', None, 'thrust_scale[1]=1.1:1.4', 'outside its bounds [1.1, 1.4]'),
        ('command_delay_steps', None, 'command_delay_steps=0:2.5', 'must be integers'),
        ('gyro_bias', 'thrust_scale=1', None, 'which --fit does not name'),
    ],
)
def test_bad_choices_are_one_line_errors(fit, start, bounds, message):
    with pytest.raises(CalibrationError, match=message.replace('[', r'\[').replace(']', r'\]')):
        parse_fit(fit, start, bounds)


def test_the_plants_thrust_scale_multiplies_the_thrust_before_the_fault():
    # ideal rotors: the actual thrust is fault(s f_cmd): LOE on rotor 2, rotor 3 hard over at
    # the thrust limit (not s times it), stuck rotor 4 keeps s f at its onset; the torque of
    # eq. (3) from rest gives J omega' = L f'
    scale = (1.1, 0.9, 1.2, 1.05)
    faults = [
        {'rotor': 2, 'pattern': 'loe', 'start': 0.0, 'lambda': 0.5},
        {'rotor': 3, 'pattern': 'hard_over', 'start': 0.0, 'level': 'max'},
        {'rotor': 4, 'pattern': 'stuck', 'start': 0.0},
    ]
    plant = Plant(PlantParams(thrust_scale=scale), FaultSchedule.from_entries(faults))
    cmd = np.array([4.0, 3.0, 3.5, 2.0])
    plant.step(cmd, 0.001)
    initial = PlantParams().initial_rotor_thrust
    expected = [1.1 * 4.0, 0.5 * 0.9 * 3.0, 8.0, 1.05 * initial]  # stuck: s f(t_f), f = initial
    np.testing.assert_allclose(plant.rotor_thrust, expected, rtol=0, atol=1e-12)
    lmap = np.array([[-0.225, -0.225, 0.225, 0.225], [-0.225, 0.225, 0.225, -0.225],
                     [-0.25, 0.25, -0.25, 0.25]])  # fmt: skip
    omega_dot = lmap @ np.array(expected) / np.array(PlantParams().inertia)
    # (over the 1 ms step the rate grows to 0.1 rad/s: its -omega x J omega is of order 1e-4 of it)
    np.testing.assert_allclose(plant.omega / 0.001, omega_dot, rtol=1e-3)
    assert PlantParams().thrust_scale == (1.0, 1.0, 1.0, 1.0)
