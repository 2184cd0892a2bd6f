"""Sweep specs and their cases (quad_ftc_experiment.sweep.spec): one-line validation errors, the
case counts of the shipped specs, the rules that drop axes which do not apply (seeds on a
noise-free plant, the actuator model of a controller without one), the model overrides, case
identity, random sampling, and that a case's ROS scenario gives the nodes exactly the case's
parameters. Pure: no Dask, no ROS."""

import copy
import math

from helpers import ROOT, write_scenario
import numpy as np
import pytest

from quad_ftc_control import builtin_controllers
from quad_ftc_control.plugin import Registration
from quad_ftc_experiment.config import scenario
from quad_ftc_experiment.sweep.case import fly_headless
from quad_ftc_experiment.sweep.spec import (
    SweepSpecError,
    actuator_model_overrides,
    case_id,
    generate_cases,
    load_spec,
    ros_scenario,
)

pytestmark = pytest.mark.unit

SWEEPS = ROOT / 'scenarios' / 'sweeps'

VALID = {
    'description': 'test spec',
    'base_scenario': 'paper',
    'duration': {'after_last_fault': 1.5},
    'plant_profiles': {
        'ideal': {'params_files': {'plant': ['plant.yaml'], 'controller': ['controller.yaml']}},
        'rig': {'variant': 'rig'},
    },
    'controllers': {'iifc': {'controller': 'iifc'}, 'smc': {'controller': 'smc'}},
    'fault': {'pattern': 'loe', 'rotor': [1, 3], 'lambda': [0.5, 1.0], 'onset_s': 0.5},
    'seeds': [1, 2, 3],
    'success': {'recovery_within_s': 1.0},
}


def mutated(**changes):
    doc = copy.deepcopy(VALID)
    for dotted, value in changes.items():
        keys = dotted.split('__')
        target = doc
        for k in keys[:-1]:
            target = target[k]
        if value is KeyError:
            del target[keys[-1]]
        else:
            target[keys[-1]] = value
    return doc


BAD = [  # (mutation, words the one-line message must hold)
    ({'colour': 'red'}, ['unknown key', 'colour']),
    ({'seeds': KeyError}, ['missing key', 'seeds']),
    ({'fault__rotor': [1, 5]}, ['fault.rotor', '5']),
    ({'fault__lambda': [0.5, 1.5]}, ['fault.lambda', '1.5']),
    (
        {'fault__lambda': {'from': 0.2, 'to': 1.0, 'step': 0.3}},
        ['fault.lambda', 'multiple of step'],
    ),
    ({'fault__pattern': 'melt'}, ['fault.pattern', 'melt']),
    ({'fault__onset': 1.0}, ['fault', 'unknown key', 'onset']),
    ({'fault__lambda': {'uniform': [0.2, 1.0]}}, ['fault.lambda', 'random']),
    ({'controllers__x': {'k_s': [1.0, 1.0, 1.0]}}, ['controllers.x', 'controller:']),
    ({'controllers__x': {'controller': 'iifc', 'k_z': 1.0}}, ['controllers.x', 'k_z']),
    ({'plant_profiles__rig': {'variant': 'moon'}}, ['plant_profiles.rig', 'moon']),
    (
        {'plant_profiles__rig': {'params_files': {'plant': ['nowhere.yaml']}}},
        ['nowhere.yaml', 'plant_profiles.rig'],
    ),
    (
        {'plant_profiles__rig': {'nodes': {'plant': {'motor_lag': 0.1}}}},
        ['plant_profiles.rig', 'motor_lag'],
    ),
    ({'duration': {'after_last_fault': 0.5}}, ['duration.after_last_fault', 'recovery_within_s']),
    ({'duration': -1.0}, ['duration', '> 0']),
    ({'success': {'max_error': 3.0}}, ['success', 'max_error_deg']),
    ({'metrics': ['max_error_deg', 'joy']}, ['metrics', 'joy']),
    ({'sampling': {'mode': 'random', 'cases': 10}}, ['sampling', 'seed']),
    ({'report': {'compare': ['iifc', 'pid']}}, ['report.compare', 'pid']),
    ({'seeds': [1, 1]}, ['seeds', 'twice']),
    ({'actuator_model': {'shape': ['round']}}, ['actuator_model.shape', 'round']),
    ({'base_scenario': 'no_such_scenario'}, ['base_scenario', 'no_such_scenario']),
]


@pytest.mark.parametrize(
    'changes, words', BAD, ids=[next(iter(c)) + f'-{i}' for i, (c, _) in enumerate(BAD)]
)
def test_an_invalid_spec_is_refused_with_one_line_naming_the_file_and_the_key(
    tmp_path, changes, words
):
    path = write_scenario(tmp_path, 'spec', mutated(**changes))
    with pytest.raises(SweepSpecError) as err:
        generate_cases(load_spec(str(path)))
    msg = str(err.value)
    assert '\n' not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_a_model_delay_below_zero_is_refused_when_the_cases_are_made(tmp_path):
    # the rig's plant has command_delay_steps 1: an offset of -2 would make the model's delay -1
    # steps
    doc = mutated(actuator_model={'delay_offset_steps': [-2, 0]})
    path = write_scenario(tmp_path, 'spec', doc)
    with pytest.raises(
        SweepSpecError,
        match=r'delay_offset_steps=-2 gives a model delay of -1 steps on '
        r'profile rig',
    ):
        generate_cases(load_spec(str(path)))


def test_invalid_yaml_is_one_line_with_its_line_number(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('base_scenario: paper\nfault: [unclosed\n')
    with pytest.raises(SweepSpecError) as err:
        load_spec(str(path))
    assert '\n' not in str(err.value) and 'invalid YAML at line' in str(err.value)


def test_a_range_is_the_listed_grid_with_both_ends(tmp_path):
    grid = {'from': 0.2, 'to': 1.0, 'step': 0.1}
    spec = load_spec(str(write_scenario(tmp_path, 'spec', mutated(fault__lambda=grid))))
    assert spec.fault['lambda'] == [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]


def test_the_shipped_specs_make_the_cases_their_axes_say():
    loe_spec = load_spec(str(SWEEPS / 'loe_severity.yaml'))
    loe = generate_cases(loe_spec)
    # its controller axis: every built-in controller (setup.py's entry points), each by its name
    builtin = [v for v in vars(builtin_controllers).values() if isinstance(v, Registration)]
    names = [registration.name for registration in builtin]
    assert sorted(loe_spec.controllers) == sorted(names)
    assert all(over == {'controller': name} for name, over in loe_spec.controllers.items())
    n_ctl = len(names)
    # ideal: 4 rotors x 12 lambdas x 2 onsets x n_ctl controllers, once (no noise:
    # seed-independent); rig: the same x 5 seeds
    assert len(loe) == 4 * 12 * 2 * n_ctl * 1 + 4 * 12 * 2 * n_ctl * 5
    assert {c['law'] for c in loe} == set(loe_spec.controllers)
    assert {c['axes']['seed'] for c in loe if c['axes']['profile'] == 'ideal'} == {1}
    assert all(not c['seed_dependent'] for c in loe if c['axes']['profile'] == 'ideal')
    assert all(c['seed_dependent'] for c in loe if c['axes']['profile'] == 'rig')
    lambdas = {c['axes']['fault_lambda'] for c in loe}
    assert {0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0} <= lambdas
    assert {c['duration_s'] - c['axes']['fault_onset_s'] for c in loe} == {8.0}
    mm = generate_cases(load_spec(str(SWEEPS / 'model_mismatch.yaml')))
    faults = 1 * 3 * 5  # rotors x lambdas x seeds
    models = 9 * 2 * 3  # factors x shapes x delay offsets
    by_ctl = {
        n: [c for c in mm if c['axes']['controller'] == n]
        for n in ('iifc', 'iifc_commanded', 'smc')
    }
    assert len(by_ctl['iifc']) == faults * models
    # no actuator model in these two: flown once per fault and seed, model columns empty
    for name in ('iifc_commanded', 'smc'):
        assert len(by_ctl[name]) == faults
        assert all(c['axes']['model_time_constant_factor'] is None for c in by_ctl[name])
    assert len(mm) == sum(map(len, by_ctl.values()))
    assert len({c['case_id'] for c in loe + mm}) == len(loe) + len(mm)


def test_a_noise_free_profile_flies_the_same_flight_for_every_seed_and_a_noisy_one_does_not(
    tmp_path,
):
    """What makes flying the ideal cases once honest: two seeds, identical rows; on the rig they
    differ."""
    doc = mutated(fault__rotor=[3], fault__lambda=[0.5])
    spec = load_spec(str(write_scenario(tmp_path, 'spec', doc)))
    cases = generate_cases(spec)
    ideal = [
        c for c in cases if c['axes']['profile'] == 'ideal' and c['axes']['controller'] == 'iifc'
    ]
    assert len(ideal) == 1
    forced = copy.deepcopy(ideal[0])
    forced['parameters']['plant']['seed'] = 2  # what seed 2 would have flown
    a, b = fly_headless(ideal[0]), fly_headless(forced)
    assert a == b
    rig = [c for c in cases if c['axes']['profile'] == 'rig' and c['axes']['controller'] == 'iifc']
    assert [c['axes']['seed'] for c in rig] == [1, 2, 3]
    r1, r2 = fly_headless(rig[0]), fly_headless(rig[1])
    assert r1['max_error_deg'] != r2['max_error_deg']


def test_the_model_axis_scales_the_plants_lag_and_shifts_its_delay():
    plant = {
        'motor_time_constant': 0.0125,
        'motor_time_constant_down': 0.025,
        'command_delay_steps': 1,
    }
    assert actuator_model_overrides(plant, 2.0, 'up_down', 1) == {
        'observer_regressor': 'actuator_model',
        'actuator_time_constant': 0.025,
        'actuator_time_constant_down': 0.05,
        'actuator_delay_steps': 2,
    }
    sym = actuator_model_overrides(plant, 0.5, 'symmetric', -1)
    assert sym['actuator_time_constant'] == 0.00625 and sym['actuator_delay_steps'] == 0
    assert sym['actuator_time_constant_down'] < 0  # the parameter's "spin-down = spin-up"
    no_lag = actuator_model_overrides({**plant, 'motor_time_constant': 0.0}, 1.0, 'up_down', 0)
    assert no_lag['actuator_time_constant'] == 0.0 and no_lag['actuator_time_constant_down'] < 0


def test_the_model_axis_reaches_the_controller_parameters_of_the_cases(tmp_path):
    doc = mutated(
        plant_profiles={'rig': {'variant': 'rig'}},
        seeds=[1],
        fault__rotor=[3],
        fault__lambda=[0.7],
        actuator_model={
            'time_constant_factor': [0.5, 2.0],
            'shape': ['up_down', 'symmetric'],
            'delay_offset_steps': [0, 1],
        },
    )
    cases = generate_cases(load_spec(str(write_scenario(tmp_path, 'spec', doc))))
    iifc = [c for c in cases if c['axes']['controller'] == 'iifc']
    assert len(iifc) == 8
    for c in iifc:
        ax, ctl = c['axes'], c['parameters']['controller']
        factor = ax['model_time_constant_factor']
        assert ctl['actuator_time_constant'] == pytest.approx(factor * 0.0125)
        down = factor * 0.025 if ax['model_shape'] == 'up_down' else -1.0
        assert ctl['actuator_time_constant_down'] == pytest.approx(down)
        assert ctl['actuator_delay_steps'] == 1 + ax['model_delay_offset_steps']
        assert ctl['observer_regressor'] == 'actuator_model'
    smc = [c for c in cases if c['axes']['controller'] == 'smc']
    assert len(smc) == 1 and smc[0]['parameters']['controller']['controller'] == 'smc'


def test_a_case_id_changes_with_anything_that_changes_its_row_and_only_then(tmp_path):
    path = write_scenario(tmp_path, 'spec', VALID)
    a, b = generate_cases(load_spec(str(path))), generate_cases(load_spec(str(path)))
    assert [c['case_id'] for c in a] == [c['case_id'] for c in b]
    c = copy.deepcopy(a[0])
    assert case_id(c) == c['case_id']
    c['parameters']['controller']['rho0'] = 0.41
    assert case_id(c) != a[0]['case_id']
    c = copy.deepcopy(a[0])
    c['success']['max_error_deg'] = 11.0
    assert case_id(c) != a[0]['case_id']


def test_random_sampling_is_reproducible_from_its_seed_and_stays_in_its_ranges(tmp_path):
    doc = mutated(
        sampling={'mode': 'random', 'cases': 40, 'seed': 7},
        fault__lambda={'uniform': [0.3, 0.9]},
        fault__onset_s=[0.5, 1.0],
    )
    path = write_scenario(tmp_path, 'spec', doc)
    one, two = generate_cases(load_spec(str(path))), generate_cases(load_spec(str(path)))
    assert [c['case_id'] for c in one] == [c['case_id'] for c in two]
    reseeded = {**doc, 'sampling': {**doc['sampling'], 'seed': 8}}
    other = generate_cases(load_spec(str(write_scenario(tmp_path, 'b', reseeded))))
    assert [c['case_id'] for c in one] != [c['case_id'] for c in other]
    assert 20 <= len(one) <= 40  # duplicates (ideal: every seed the same case) appear once
    lams = [c['axes']['fault_lambda'] for c in one]
    assert all(0.3 <= x <= 0.9 for x in lams) and len(set(lams)) > 10
    assert {c['axes']['fault_onset_s'] for c in one} <= {0.5, 1.0}


def test_the_ros_scenario_of_a_case_gives_the_nodes_exactly_its_parameters(tmp_path):
    """A worker flying a case through the launcher recomputes the nodes' parameters from
    ros_scenario(): they must be the case's (which the headless path flies), but for what the
    launcher adds."""
    for case in generate_cases(load_spec(str(write_scenario(tmp_path, 'spec', VALID))))[:6]:
        params = scenario.effective_parameters(
            ros_scenario(case, 'test'), case['law'], realtime=False, recording=True
        )
        expected = copy.deepcopy(case['parameters'])
        expected['plant']['min_imu_subscribers'] = 2  # the recorder reads imu too
        assert params == expected


def test_a_case_flies_the_schedule_the_axes_name(tmp_path):
    cases = generate_cases(
        load_spec(
            str(
                write_scenario(
                    tmp_path,
                    'spec',
                    mutated(
                        second_fault={'rotor': [2], 'lambda': [0.8], 'after_s': [1.0]},
                        duration={'after_last_fault': 1.5},
                    ),
                )
            )
        )
    )
    c = cases[0]
    first, second = c['fault_schedule']['faults']
    assert first == {
        'rotor': c['axes']['fault_rotor'],
        'pattern': 'loe',
        'start': 0.5,
        'lambda': c['axes']['fault_lambda'],
    }
    assert second == {'rotor': 2, 'pattern': 'loe', 'start': 1.5, 'lambda': 0.8}
    assert c['axes']['second_onset_s'] == 1.5 and c['duration_s'] == 3.0
    _, _, schedule = scenario.core_parameters(c['parameters'])
    expected = np.ones(4)
    expected[c['axes']['fault_rotor'] - 1] = c['axes']['fault_lambda']
    expected[1] = 0.8
    np.testing.assert_array_equal(schedule.lambda_truth(2.0), expected)
    np.testing.assert_array_equal(schedule.lambda_truth(0.49), np.ones(4))
    assert math.isclose(c['parameters']['plant']['duration'], 3.0)
