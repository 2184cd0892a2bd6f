"""The headless closed loop over a link (quad_ftc_sim.closed_loop.run_closed_loop with ``link``):
a link with neither delay nor loss flies the lockstep flight bit for bit; a delay d holds each
command ceil(d / T) periods late; a lost sample steps nothing and a lost command leaves the
previous one acting; overtaken samples are ignored; the same seeds fly the same flight; and the
real-time replay (run_closed_loop with ``missed``, ``late``, ``unstepped``) fed what the plant and
the link record of a flight flies it bit for bit."""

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


def recorded_latches(flight: dict) -> dict:
    """What the real-time plant node records of a flight (its status ``missed_steps`` and
    ``late_latches``) and the samples the controller never stepped, read off a flight over a
    link: a deadline k is missed unless the answer to sample k-1 acts from it on."""
    acting = flight['cmd_sample_k']
    n = len(acting)
    missed = [k for k in range(1, n) if acting[k] != k - 1]
    late = [[k, int(acting[k])] for k in missed if acting[k] != acting[k - 1]]
    unstepped = sorted(set(range(n)) - set(flight['stepped_k'].tolist()))
    return {'missed': missed, 'late': late, 'unstepped': unstepped}


@pytest.mark.parametrize(
    'impairment',
    [
        {'delay_s': 0.0015},  # round trip 3 ms: every answer is one period late
        {'delay_s': 0.003, 'jitter_s': 0.0015, 'loss_model': 'bernoulli', 'loss_prob': 0.15},
        {'delay_s': 0.004, 'jitter_s': 0.002, 'reorder': True},  # overtaken samples
    ],
)
def test_the_real_time_replay_from_the_recorded_latches_flies_the_link_flight(impairment):
    """Two methods, one flight: the sim-time link model, and the real-time replay
    (run_closed_loop with ``missed``, ``late``, ``unstepped``) fed what the plant node and the
    link record of that flight."""
    over_link = rig_flight(0.4, link=link(impairment, impairment, seed=5))
    record = recorded_latches(over_link)
    assert record['late'] and record['missed']
    replay = rig_flight(0.4, **record)
    for key in ('q_wxyz', 'omega', 'thrust_cmd', 'cmd_sample_k', 'stepped_k', 'ctrl_lambda_hat'):
        np.testing.assert_array_equal(replay[key], over_link[key], err_msg=key)


def test_the_real_time_replay_without_misses_is_the_lockstep_flight_one_period_late():
    """No missed deadline: each answer acts one period after its sample, which is a link of one
    period of round trip in the sim-time model."""
    replay = rig_flight(0.3, missed=[])
    one_period = rig_flight(0.3, link=link({'delay_s': T / 2}, {'delay_s': T / 2}))
    np.testing.assert_array_equal(replay['q_wxyz'], one_period['q_wxyz'])
    k = np.arange(len(replay['t']))
    np.testing.assert_array_equal(replay['cmd_sample_k'], k - 1)


def test_a_replay_record_naming_an_answer_never_given_is_an_error():
    with pytest.raises(ValueError, match='deadline 3 applies no answer to sample 2'):
        rig_flight(0.1, missed=[], unstepped=[2])
    with pytest.raises(ValueError, match='deadline 5 applies no answer to sample 7'):
        rig_flight(0.1, missed=[5], late=[[5, 7]])
