"""The link block of a sweep spec (quad_ftc_experiment.sweep.spec, case): one-line validation
errors, the grid it makes (pairs the link model refuses left out, no loss model without loss), the
link parameters of each direction, the seed rule, the case count of scenarios/sweeps/link.yaml, the
refusal of --through-ros, and that a case's flight has the configured delay: with a pure round trip
of N control periods, the command acting at step k is the answer to sample k - N, the flight of a
loop shifted by hand. Pure: no Dask, no ROS."""

import argparse
import copy

from helpers import ROOT, write_scenario
import numpy as np
import pytest

from quad_ftc_common.link import LinkParams
from quad_ftc_experiment.config.scenario import controller_core, core_parameters
from quad_ftc_experiment.sweep import engine
from quad_ftc_experiment.sweep.case import (
    case_link,
    desired_attitude,
    flight_metrics,
    fly_headless,
    fly_through_ros,
)
from quad_ftc_experiment.sweep.spec import (
    LINK_COLUMNS,
    SweepSpecError,
    generate_cases,
    link_direction_params,
    load_spec,
)
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant

pytestmark = pytest.mark.unit

CONTROL_PERIOD_S = 1.0 / 500.0  # the paper scenario's control rate

LINKED = {
    'description': 'test spec with a link',
    'base_scenario': 'paper',
    'duration': {'after_last_fault': 1.5},
    'plant_profiles': {
        'ideal': {'params_files': {'plant': ['plant.yaml'], 'controller': ['controller.yaml']}},
        'rig': {'variant': 'rig'},
    },
    'controllers': {'iifc': {'controller': 'iifc'}, 'smc': {'controller': 'smc'}},
    'fault': {'pattern': 'loe', 'rotor': [3], 'lambda': [0.7], 'onset_s': 0.5},
    'link': {'delay_s': [0.0, 0.002, 0.004], 'jitter_s': [0.0, 0.001], 'loss': [0.0, 0.1]},
    'seeds': [1, 2],
    'success': {'recovery_within_s': 1.0},
}


def with_link(**link):
    doc = copy.deepcopy(LINKED)
    doc['link'] = link
    return doc


BAD_LINKS = [  # (link block, words the one-line message must hold)
    ({'delay': [0.001]}, ['link', 'accepted keys', 'delay_s']),
    ({'direction': 'sideways'}, ['link.direction', 'sideways']),
    ({'delay_s': [0.0, -0.001]}, ['link.delay_s', '-0.001']),
    ({'loss': [0.0, 1.0]}, ['link.loss', '1.0']),
    ({'loss_model': 'rain'}, ['link.loss_model', 'rain']),
    ({'jitter_distribution': 'cauchy'}, ['link.jitter_distribution', 'cauchy']),
    ({'reorder': 'yes'}, ['link.reorder', 'true or false']),
    ({'burst_length': 0.5}, ['link.burst_length', '>= 1']),
    ({'delay_s': [0.0, 0.001], 'jitter_s': [0.001]}, ['link.jitter_s=0.001', '0.00173205']),
    (
        {'loss': [0.6], 'loss_model': 'gilbert_elliott', 'burst_length': 1.0},
        ['link.loss=0.6', 'Gilbert-Elliott', '0.5'],
    ),
    ({'delay_s': [0.001, 0.001]}, ['link.delay_s', 'twice']),
]


@pytest.mark.parametrize('link, words', BAD_LINKS, ids=[f'bad-{i}' for i in range(len(BAD_LINKS))])
def test_an_invalid_link_block_is_one_line_naming_the_file_and_the_key(tmp_path, link, words):
    path = write_scenario(tmp_path, 'spec', with_link(**link))
    with pytest.raises(SweepSpecError) as err:
        generate_cases(load_spec(str(path)))
    msg = str(err.value)
    assert '\n' not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_the_link_grid_leaves_out_what_the_link_model_refuses_and_collapses_no_loss(tmp_path):
    spec = load_spec(str(write_scenario(tmp_path, 'spec', LINKED)))
    # jitter 1 ms (uniform, +-1.73 ms) needs a delay of 1.73 ms: not 0; loss 0 has no model
    expected = [
        ('both', d, j, loss, 'bernoulli' if loss else 'none')
        for d in (0.0, 0.002, 0.004)
        for j in (0.0, 0.001)
        for loss in (0.0, 0.1)
        if not (d == 0.0 and j > 0)
    ]
    assert spec.link['points'] == expected
    assert spec.columns[-len(LINK_COLUMNS) - 1 : -1] == list(LINK_COLUMNS)
    cases = generate_cases(spec)
    points = {tuple(c['axes'][k] for k in LINK_COLUMNS) for c in cases}
    assert points == set(expected)


def test_each_direction_gets_the_points_impairment_and_the_other_none():
    link = {'jitter_distribution': 'normal', 'burst_length': 4.0, 'reorder': True}
    both = link_direction_params(link, ('both', 0.01, 0.002, 0.1, 'bernoulli'))
    assert both['imu'] == both['thrust_cmd']
    imu = LinkParams(**both['imu'])
    assert (imu.delay_s, imu.jitter_s, imu.jitter_distribution, imu.reorder) == (
        0.01,
        0.002,
        'normal',
        True,
    )
    assert imu.loss_model == 'bernoulli' and imu.loss_prob == 0.1
    command = link_direction_params(link, ('command', 0.01, 0.0, 0.0, 'none'))
    assert not LinkParams(**command['imu']).impaired
    assert LinkParams(**command['thrust_cmd']).delay_s == 0.01
    assert (
        link_direction_params(link, ('imu', 0.01, 0.0, 0.0, 'none'))['thrust_cmd']
        == (command['imu'])
    )
    # Gilbert-Elliott: stationary loss p / (p + r) = 0.2 with r = 1 / 4 (mean burst 4 messages)
    ge = LinkParams(
        **link_direction_params(link, ('imu', 0.0, 0.0, 0.2, 'gilbert_elliott'))['imu']
    )
    assert ge.ge_p_bad_good == 0.25 and ge.ge_loss_bad == 1.0 and ge.ge_loss_good == 0.0
    assert ge.ge_p_good_bad == pytest.approx(0.2 * 0.25 / 0.8)
    assert ge.loss_rate() == pytest.approx(0.2)


def test_a_random_link_makes_every_seed_a_case_and_a_pure_delay_does_not(tmp_path):
    cases = generate_cases(load_spec(str(write_scenario(tmp_path, 'spec', LINKED))))
    ideal = [c for c in cases if c['axes']['profile'] == 'ideal']
    for c in ideal:
        random = c['axes']['link_jitter_s'] > 0 or c['axes']['link_loss'] > 0
        assert c['seed_dependent'] == random
    per_point = {}
    for c in ideal:
        key = (c['axes']['controller'], *(c['axes'][k] for k in LINK_COLUMNS))
        per_point.setdefault(key, []).append(c['axes']['seed'])
    for key, seeds in per_point.items():
        random = key[3] > 0 or key[4] > 0  # jitter, loss
        assert seeds == ([1, 2] if random else [1]), key
    assert all(c['seed_dependent'] for c in cases if c['axes']['profile'] == 'rig')
    assert len({c['case_id'] for c in cases}) == len(cases)
    assert all('link' in c for c in cases)


def test_a_link_case_flies_deterministically_from_its_seed(tmp_path):
    doc = with_link(delay_s=[0.003], jitter_s=[0.001], loss=[0.2])
    doc['plant_profiles'] = {'ideal': LINKED['plant_profiles']['ideal']}
    doc['controllers'] = {'iifc': {'controller': 'iifc'}}
    one, two = generate_cases(load_spec(str(write_scenario(tmp_path, 'spec', doc))))
    assert (one['axes']['seed'], two['axes']['seed']) == (1, 2)
    assert fly_headless(one) == fly_headless(copy.deepcopy(one))
    assert fly_headless(one)['max_error_deg'] != fly_headless(two)['max_error_deg']


def shifted_by_hand(case: dict, periods: int) -> dict:
    """The case's flight with every command acting ``periods`` control periods after the sample
    it answers (before that the plant's initial thrust): the loop written out here, no link."""
    plant_params, _, schedule = core_parameters(case['parameters'])
    plant = Plant(plant_params, schedule)
    controller = controller_core(case['parameters'])
    n_steps = int(round(case['duration_s'] / CONTROL_PERIOD_S))
    answers, t, q, applied_log = [], [], [], []
    for k in range(n_steps + 1):
        sample = plant.measure(CONTROL_PERIOD_S)
        answers.append(list(controller.update(sample.t, sample.q_wxyz, sample.omega).thrust))
        applied = answers[k - periods] if k >= periods else [plant_params.initial_rotor_thrust] * 4
        t.append(sample.t)
        q.append(plant.q_wxyz)
        applied_log.append(applied)
        if k < n_steps:
            plant.step(applied, CONTROL_PERIOD_S)
    return {'t': np.array(t), 'q_wxyz': np.array(q), 'thrust_cmd': np.array(applied_log)}


@pytest.mark.parametrize(
    ('direction', 'delay_s', 'periods'), [('both', 0.004, 4), ('imu', 0.006, 3)]
)
def test_a_link_case_acts_each_command_the_configured_delay_late(
    tmp_path, direction, delay_s, periods
):
    """Round trip 2 x 4 ms (both directions) = 4 periods; 6 ms on the IMU alone = 3 periods."""
    doc = with_link(direction=direction, delay_s=[delay_s])
    doc['plant_profiles'] = {'rig': {'variant': 'rig'}}
    doc['controllers'] = {'iifc': {'controller': 'iifc'}}
    doc['seeds'] = [3]
    (case,) = generate_cases(load_spec(str(write_scenario(tmp_path, 'spec', doc))))
    assert case['axes']['link_delay_s'] == delay_s
    plant_params, _, schedule = core_parameters(case['parameters'])
    plant = Plant(plant_params, schedule)
    flight = run_closed_loop(
        plant,
        controller_core(case['parameters']),
        case['duration_s'],
        1.0 / CONTROL_PERIOD_S,
        link=case_link(case),
    )
    k = np.arange(len(flight['t']))
    np.testing.assert_array_equal(flight['cmd_sample_k'], np.where(k >= periods, k - periods, -1))
    by_hand = shifted_by_hand(case, periods)
    for key in ('t', 'q_wxyz', 'thrust_cmd'):
        np.testing.assert_array_equal(flight[key], by_hand[key], err_msg=key)
    # and the sweep's row of the case is the metrics of that flight
    expected = flight_metrics(
        by_hand['t'],
        by_hand['q_wxyz'],
        desired_attitude(case['parameters']['controller'], by_hand['t']),
        by_hand['t'],
        by_hand['thrust_cmd'],
        (plant_params.thrust_min, plant_params.thrust_max),
        [case['fault_schedule']['faults'][0]['start']],
        case['success'],
        case['metrics'],
    )
    assert fly_headless(case) == expected


def test_the_shipped_link_spec_makes_the_cases_its_axes_say():
    spec = load_spec(str(ROOT / 'scenarios' / 'sweeps' / 'link.yaml'))
    loe = load_spec(str(ROOT / 'scenarios' / 'sweeps' / 'loe_severity.yaml'))
    assert spec.controllers == loe.controllers  # every built-in controller
    delays, losses = spec.link['delay_s'], spec.link['loss']
    assert delays[0] == 0.0 and delays[-1] >= 0.020 and losses[0] == 0.0 and losses[-1] >= 0.2
    cases = generate_cases(spec)
    n_ctl = len(spec.controllers)
    # link points: 10 delays x 3 losses at no jitter, 9 delays (from 1 ms) x 3 losses at 0.5 ms
    points = 10 * 3 + 9 * 3
    random_points = points - 10  # all but the pure delays (no jitter, no loss)
    # rig: every point x 2 seeds; ideal: the pure delays once, the others x 2 seeds
    assert len(cases) == n_ctl * (points * 2 + 10 + random_points * 2)
    assert len(cases) == 1308
    assert {c['duration_s'] for c in cases} == {12.0}
    assert all(len(c['fault_schedule']['faults']) == 2 for c in cases)


def test_through_ros_with_a_link_is_refused_with_one_line(tmp_path, capsys):
    path = write_scenario(tmp_path, 'spec', LINKED)
    args = argparse.Namespace(
        spec=str(path), through_ros=True, workers=None, out=str(tmp_path / 'out'), resume=False
    )
    assert engine.open_sweep(args) is None
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and str(path) in err and '--through-ros' in err, err
    assert not (tmp_path / 'out').exists()
    (case, *_) = generate_cases(load_spec(str(path)))
    with pytest.raises(ValueError, match='headless only'):
        fly_through_ros(case, tmp_path / 'flights', keep_bags=False)


def test_random_sampling_draws_link_points_of_the_grid_reproducibly(tmp_path):
    doc = {**LINKED, 'sampling': {'mode': 'random', 'cases': 30, 'seed': 5}}
    spec = load_spec(str(write_scenario(tmp_path, 'spec', doc)))
    one, two = generate_cases(spec), generate_cases(spec)
    assert [c['case_id'] for c in one] == [c['case_id'] for c in two]
    drawn = {tuple(c['axes'][k] for k in LINK_COLUMNS) for c in one}
    assert drawn <= set(spec.link['points']) and len(drawn) > 3
