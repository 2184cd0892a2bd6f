"""The gimbal's friction in the plant (issue 23, item 4: a non-ideality the paper_rig fit may
need): against closed-form solutions of the single-axis rate equation, and the plant's hot path
against its readable reference integrator, bit for bit."""

import math

import numpy as np
import pytest

from quad_ftc_common.params import ParamError
from quad_ftc_sim.plant import FRICTION_SMOOTHING_RATE, HOVER_THRUST_PER_ROTOR, Plant, PlantParams

pytestmark = pytest.mark.unit

PERIOD = 0.002  # [s] control period
HOVER = [HOVER_THRUST_PER_ROTOR] * 4  # equal thrusts: no rotor torque (eq. 3)


def _spin_down(axis: int, omega0: float, duration: float, **friction) -> tuple[np.ndarray, list]:
    """Rates [rad/s] of a plant spun about one body axis at ``omega0`` under hover thrust (no
    rotor torque; one axis: no gyroscopic torque), every control period for ``duration``."""
    rate = [0.0, 0.0, 0.0]
    rate[axis] = omega0
    plant = Plant(PlantParams.from_mapping({'initial_rate': rate, **friction}))
    times, rates = [], []
    for _ in range(round(duration / PERIOD)):
        plant.step(HOVER, PERIOD)
        times.append(plant.t)
        rates.append(plant.omega[axis])
    return np.array(times), rates


@pytest.mark.parametrize('axis', [0, 1, 2])
def test_viscous_friction_decays_the_rate_exponentially(axis):
    b = 0.004  # [N m s/rad]
    friction = [0.0, 0.0, 0.0]
    friction[axis] = b
    t, omega = _spin_down(axis, 0.5, 2.0, gimbal_viscous_friction=friction)
    j = PlantParams().inertia[axis]
    # J omega' = -b omega: omega(t) = omega0 exp(-b t / J)
    np.testing.assert_allclose(omega, 0.5 * np.exp(-b * t / j), rtol=1e-9)


def test_coulomb_friction_follows_the_smoothed_sign_solution():
    c = 0.002  # [N m]
    t, omega = _spin_down(0, 0.3, 3.0, gimbal_coulomb_friction=[c, 0.0, 0.0])
    j, s = PlantParams().inertia[0], FRICTION_SMOOTHING_RATE
    # J omega' = -c tanh(omega / s) has sinh(omega / s) = sinh(omega0 / s) exp(-c t / (J s))
    exact = s * np.arcsinh(np.sinh(0.3 / s) * np.exp(-c * t / (j * s)))
    np.testing.assert_allclose(omega, exact, atol=1e-9)
    # far from rest it is the sign's linear spin-down (omega0 - c t / J), and it does stop
    fast = np.asarray(omega) > 20 * s
    np.testing.assert_allclose(np.asarray(omega)[fast], 0.3 - c * t[fast] / j, atol=1e-3 * 0.3)
    assert abs(omega[-1]) < 1e-3


@pytest.mark.parametrize(
    'friction',
    [{}, {'gimbal_viscous_friction': [0.004, 0.002, 0.003],
          'gimbal_coulomb_friction': [0.01, 0.02, 0.005]}],
    ids=['frictionless', 'friction'],
)  # fmt: skip
def test_the_hot_path_is_the_general_integrator_bit_for_bit(friction):
    """The plant's hot path (``_integrate``, written out on floats) against its readable
    reference (``_integrate_general``, helper functions): the same flight to the last bit, with
    rotor lag, delay, a fault and random commands, with and without the gimbal's friction."""
    from quad_ftc_fault.faults import FaultSchedule

    params = PlantParams.from_mapping(
        {'initial_rate': [0.3, -0.2, 0.1], 'motor_time_constant': 0.0125,
         'motor_time_constant_down': 0.025, 'command_delay_steps': 1, **friction}
    )  # fmt: skip
    schedule = FaultSchedule.from_json(
        '{"faults": [{"rotor": 3, "pattern": "loe", "start": 0.3, "lambda": 0.9}]}'
    )
    frictionless = PlantParams.from_mapping(
        {'initial_rate': [0.3, -0.2, 0.1], 'motor_time_constant': 0.0125,
         'motor_time_constant_down': 0.025, 'command_delay_steps': 1}
    )  # fmt: skip
    fast, general = Plant(params, schedule), Plant(params, schedule)
    general._integrate = general._integrate_general
    plain = Plant(frictionless, schedule)
    rng = np.random.default_rng(3)
    for _ in range(400):
        u = HOVER_THRUST_PER_ROTOR + rng.normal(0.0, 0.5, 4)
        for plant in (fast, general, plain):
            plant.step(u, PERIOD)
    assert fast.true_state == general.true_state
    assert fast.rotor_thrust.tolist() == general.rotor_thrust.tolist()
    # with friction it acted: the rates differ from the frictionless flight's
    assert (np.max(np.abs(fast.omega - plain.omega)) > 1e-3) == bool(friction)


@pytest.mark.parametrize(
    'value', [[-0.001, 0.0, 0.0], [0.0, 0.0], [math.nan, 0.0, 0.0], [0.0, math.inf, 0.0]]
)
@pytest.mark.parametrize('name', ['gimbal_viscous_friction', 'gimbal_coulomb_friction'])
def test_bad_friction_is_a_clear_error(name, value):
    with pytest.raises(ParamError, match=name):
        PlantParams.from_mapping({name: value})
