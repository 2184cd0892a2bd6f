"""The headless closed loop over a link (quad_ftc_sim.closed_loop.run_closed_loop with ``link``):
a link with neither delay nor loss flies the lockstep flight bit for bit; a delay d holds each
command ceil(d / T) periods late; a lost sample steps nothing and a lost command leaves the
previous one acting; overtaken samples are ignored; and the same seeds fly the same flight."""

from __future__ import annotations

from collections import namedtuple
import math

from helpers import EQ63, HOVER, RIG_CTRL, RIG_PLANT, load_params
import numpy as np
import pytest

from quad_ftc_common.link import LinkDirection, LinkParams
from quad_ftc_control.controller import AttitudeController
from quad_ftc_control.params import ControllerParams
from quad_ftc_fault.faults import FaultSchedule
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant, PlantParams

pytestmark = pytest.mark.unit

RATE = 500.0  # control rate [Hz]
T = 1.0 / RATE  # control period [s]
Q0 = [0.9990482215818578, 0.043619387365336, 0.0, 0.0]  # 5 deg of roll

Output = namedtuple('Output', ['t', 'thrust', 'k'])


class IndexController:
    """Answers sample k (t = k T) with hover thrust plus k micro-newtons on every rotor, so the
    command acting says which sample it answers."""

    def update(self, t, q_wxyz, omega):
        k = round(t / T)
        return Output(t, [HOVER + 1e-6 * k] * 4, k)


def link(imu: dict | None = None, cmd: dict | None = None, seed: int = 0):
    return (
        LinkDirection(LinkParams(**(imu or {})), seed),
        LinkDirection(LinkParams(**(cmd or {})), seed + 1),
    )


def rig_flight(duration: float, **kwargs) -> dict:
    plant = Plant(
        load_params(PlantParams, *RIG_PLANT, initial_attitude_wxyz=Q0),
        FaultSchedule.from_entries(EQ63),
    )
    ctrl = AttitudeController(load_params(ControllerParams, *RIG_CTRL))
    return run_closed_loop(plant, ctrl, duration, RATE, **kwargs)


def index_flight(duration: float, the_link) -> dict:
    plant = Plant(PlantParams(initial_attitude_wxyz=Q0))
    return run_closed_loop(plant, IndexController(), duration, RATE, link=the_link)


def test_a_link_without_delay_or_loss_flies_the_lockstep_flight_bit_for_bit():
    lockstep = rig_flight(0.6)
    linked = rig_flight(0.6, link=link())
    for key in ('t', 'q_wxyz', 'omega', 'imu_q_wxyz', 'imu_omega', 'thrust_cmd', 'rotor_thrust'):
        np.testing.assert_array_equal(linked[key], lockstep[key], err_msg=key)
    np.testing.assert_array_equal(linked['stepped_k'], np.arange(len(lockstep['t'])))
    np.testing.assert_array_equal(linked['ctrl_lambda_hat'], lockstep['ctrl_lambda_hat'])


@pytest.mark.parametrize(
    ('imu_delay', 'cmd_delay', 'periods'),
    [(T, 2 * T, 3), (0.5 * T, 0.0, 1), (0.0017, 0.0031, 3), (0.010, 0.010, 10)],
)
def test_a_delay_holds_each_command_ceil_of_delay_over_period_late(imu_delay, cmd_delay, periods):
    assert periods == math.ceil((imu_delay + cmd_delay) / T - 1e-9)
    flight = index_flight(0.2, link({'delay_s': imu_delay}, {'delay_s': cmd_delay}))
    k = np.arange(len(flight['t']))
    expected = np.where(k >= periods, k - periods, -1)
    np.testing.assert_array_equal(flight['cmd_sample_k'], expected)
    thrust = flight['thrust_cmd'][:, 0]
    np.testing.assert_allclose(thrust[k >= periods], HOVER + 1e-6 * expected[k >= periods])
    assert np.all(thrust[k < periods] == PlantParams().initial_rotor_thrust)


def test_lost_samples_step_nothing_and_lost_commands_leave_the_last_one_acting():
    imu_loss = {'loss_model': 'bernoulli', 'loss_prob': 0.2}
    cmd_loss = {'loss_model': 'gilbert_elliott', 'ge_p_good_bad': 0.1, 'ge_p_bad_good': 0.4}
    flight = index_flight(0.4, link(imu_loss, cmd_loss, seed=4))
    n = len(flight['t'])
    # the same draws, replayed: which samples arrive, and which of their answers
    imu, cmd = link(imu_loss, cmd_loss, seed=4)
    arrived = [imu.transmit(k * T) is not None for k in range(n)]
    stepped = [k for k in range(n) if arrived[k]]
    answered = {k for k in stepped if cmd.transmit(k * T) is not None}
    np.testing.assert_array_equal(flight['imu_lost'], [not a for a in arrived])
    np.testing.assert_array_equal(flight['stepped_k'], stepped)
    newest, expected = -1, []
    for k in range(n):
        newest = k if k in answered else newest
        expected.append(newest)
    np.testing.assert_array_equal(flight['cmd_sample_k'], expected)
    assert len(answered) < len(stepped) < n  # both directions lost some


def test_an_overtaken_sample_is_ignored_by_the_controller():
    # uniform jitter over +-3.5 ms around 4 ms, reordering on: samples overtake each other
    the_link = link({'delay_s': 0.004, 'jitter_s': 0.002, 'reorder': True}, seed=2)
    flight = index_flight(0.4, the_link)
    stepped = flight['stepped_k']
    assert np.all(np.diff(stepped) > 0)  # only ever newer samples
    assert the_link[0].counters['overtaken'] > 0
    assert len(stepped) < len(flight['t'])  # the overtaken ones were not stepped
    assert np.all(np.diff(flight['cmd_sample_k']) >= 0)


def test_the_same_seeds_fly_the_same_flight_and_missed_excludes_a_link():
    impaired = {'delay_s': 0.003, 'jitter_s': 0.001, 'loss_model': 'bernoulli', 'loss_prob': 0.1}
    a = rig_flight(0.3, link=link(impaired, impaired, seed=9))
    b = rig_flight(0.3, link=link(impaired, impaired, seed=9))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    with pytest.raises(ValueError, match='missed and link exclude each other'):
        rig_flight(0.1, link=link(), missed=set())
