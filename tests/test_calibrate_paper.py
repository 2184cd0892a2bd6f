"""``calibrate --target paper`` (quad_ftc_experiment.calibrate.paper_target): the distance's
terms against numbers worked by hand, the factor kinds it adds to the sensitivity's (a value, a
divided scale), the one-line refusals, and the command end to end on a tiny search whose reported
fit is the headless flight of its parameters."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from helpers import ROOT
import pytest
import yaml

from quad_ftc_experiment.calibrate import paper_target as pt
from quad_ftc_experiment.calibrate.parameters import CalibrationError
from quad_ftc_experiment.sweep.sensitivity import apply_factors

SPEC = ROOT / 'scenarios' / 'calibration' / 'paper_target.yaml'


def paper_measures() -> dict:
    """Measures equal to the paper's numbers (a finite 12 s for '>10 s', which counts as not
    settled within the 10 s horizon: inf)."""
    out = {}
    for column, name in pt.CONTROLLERS.items():
        i = 0 if column == 'proposed' else 1
        out[name] = {
            k: (math.inf if v[i] is None else v[i]) for k, v in pt.TABLE1.items()
        }  # fmt: skip
    for k, swings in pt.SECTION4.items():
        for axis, v in zip(('roll', 'pitch', 'yaw'), swings):
            out['iifc'][f'swing_{k}_{axis}_deg'] = v
            out['smc'][f'swing_{k}_{axis}_deg'] = 1.0
    return out


@pytest.mark.unit
def test_the_paper_itself_is_at_distance_zero_and_each_term_is_one_at_the_goals_edge():
    m = paper_measures()
    items = pt.terms(m)
    assert len(items) == 12 + 6 and sum(t.table1 for t in items) == 12
    assert pt.distance(items) == 0.0
    # a factor 1.5 on a MAX, 3 + 1.5 s on the 3 s regulating time, 8 - 3 s on the 8 s one, a
    # finite 7 s against '>10 s' (10 - 7) / 3, and the proposed's 2nd yaw swing at 4 / 1.5
    m['iifc']['max_offset_1_deg'] = 7.0 * 1.5
    m['iifc']['regulating_time_1_s'] = 4.5
    m['smc']['regulating_time_1_s'] = 5.0
    m['smc']['regulating_time_2_s'] = 7.0
    m['iifc']['swing_2_yaw_deg'] = 4.0 / 1.5
    by = {t.label: t for t in pt.terms(m)}
    assert by['proposed: max_offset_1_deg'].error == pytest.approx(1.0)
    assert by['proposed: regulating_time_1_s'].error == pytest.approx(1.0)
    assert by['standard SMC: regulating_time_1_s'].error == pytest.approx(-1.0)
    assert by['standard SMC: regulating_time_2_s'].error == pytest.approx(1.0)
    assert by['proposed: swing_2_yaw_deg (Section 4)'].error == pytest.approx(-1.0)
    # weights: 12 Table 1 terms at 1, 6 text terms at 1/2
    assert pt.distance(list(by.values())) == pytest.approx((4 * 1.0 + 0.5 * 1.0) / (12 + 3))
    # not settled against 3 s counts as 10 + 1.5 s: (11.5 - 3) / 1.5
    m['iifc']['regulating_time_1_s'] = math.inf
    assert pt.terms(m)[2].error == pytest.approx(8.5 / 1.5)


@pytest.mark.unit
def test_a_value_sets_every_element_and_a_slash_divides_by_the_scale():
    factors = {
        'unit': {'bounds': [1e-6, 1.0], 'kind': 'scale',
                 'sets': {'controller': ['observer_gamma', '/observer_c']}},
        'friction': {'bounds': [0.0, 0.05], 'kind': 'value',
                     'sets': {'plant': ['gimbal_coulomb_friction', 'mu']}},
    }  # fmt: skip
    params = {
        'controller': {'observer_gamma': 1.0, 'observer_c': 2.5},
        'plant': {'gimbal_coulomb_friction': [0.0, 0.0, 0.0], 'mu': 0.0},
    }
    got = apply_factors(params, factors, [0.01, 0.02])
    assert got['controller'] == {'observer_gamma': 0.01, 'observer_c': 250.0}
    # c gamma, the quantity of Theorem 1 (c >= 3 / (2 gamma)), is kept
    assert got['controller']['observer_gamma'] * got['controller']['observer_c'] == 2.5
    assert got['plant'] == {'gimbal_coulomb_friction': [0.02, 0.02, 0.02], 'mu': 0.02}


@pytest.mark.unit
def test_the_objective_maps_log_coordinates_and_writes_the_overlays_of_what_it_sets(tmp_path):
    target = pt.load_target(str(SPEC), tmp_path)
    objective = pt.PaperObjective(target)
    names = objective.names
    i = names.index('observer_unit_scale')
    assert (objective.lower[i], objective.upper[i], objective.start[i]) == (-6.0, 0.0, 0.0)
    j = names.index('gimbal_coulomb_friction')
    assert (objective.lower[j], objective.upper[j]) == (0.0, 0.05)
    x = objective.start.copy()
    x[i] = -3.0
    cases = objective.cases(x)
    assert set(cases) == {'iifc', 'smc'}
    controller = cases['iifc']['parameters']['controller']
    assert controller['observer_gamma'] == pytest.approx(1e-3)
    assert controller['observer_c'] == pytest.approx(2500.0)
    values = objective.node_values(x)
    assert set(values) == {'plant', 'controller'}
    assert values['plant']['command_delay_steps'] == 1
    assert values['controller']['actuator_delay_steps'] == 1


def _spec(tmp_path, **changes):
    doc = yaml.safe_load(SPEC.read_text())
    for key, value in changes.items():
        if value is None:
            doc.pop(key)
        else:
            doc[key] = value
    path = tmp_path / 'spec.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _parameters(**change):
    doc = yaml.safe_load(SPEC.read_text())['parameters']
    doc['motor_lag_scale'] = {**doc['motor_lag_scale'], **change}
    return doc


@pytest.mark.unit
@pytest.mark.parametrize(
    'changes,message',
    [
        ({'parameters': None}, 'expected the keys'),
        ({'parameters': _parameters(start=9.0)}, 'start 9 is outside the bounds [0.5, 8]'),
        ({'parameters': _parameters(kind='cube')}, "parameters.motor_lag_scale: kind='cube'"),
        ({'parameters': _parameters(bounds=[0.0, 8.0])}, 'log needs bounds > 0'),
        (
            {'parameters': _parameters(sets={'plant': ['motor_lag']})},
            "parameters.motor_lag_scale: plant has no parameter 'motor_lag'",
        ),
        (
            {'parameters': _parameters(start=-0.5, bounds=[-1.0, 1.0], kind='value', log=False)},
            'at the start: controller: actuator_time_constant=-0.5 is invalid',
        ),
    ],
)
def test_a_bad_target_spec_is_a_one_line_error(tmp_path, capsys, changes, message):
    from quad_ftc_experiment.calibrate.command import main

    path = _spec(tmp_path, **changes)
    assert main(['--target', 'paper', '--spec', str(path), '--out', str(tmp_path / 'o')]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('calibrate: error: '), lines
    assert message in lines[0]
    with pytest.raises(CalibrationError):
        pt.load_target(str(path), tmp_path / 'again')


@pytest.mark.e2e
def test_the_command_fits_and_reports_the_headless_flights_of_its_fit(tmp_path):
    """A tiny search (two parameters, one generation of two, a 12.5 s flight): the report's
    numbers are those of the fitted parameters flown again, and the overlays load as params."""
    doc = yaml.safe_load(SPEC.read_text())
    doc['parameters'] = {
        k: doc['parameters'][k] for k in ('observer_unit_scale', 'motor_lag_scale')
    }
    doc['sweep']['fault']['onset_s'] = [0.5]
    doc['sweep']['second_fault']['after_s'] = [6.0]  # (the RMS window: 5 s after a fault on)
    doc['sweep']['duration'] = {'after_last_fault': 6.0}
    doc['sweep']['success']['recovery_within_s'] = 2.0
    path = tmp_path / 'tiny.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / 'fit'
    args = [sys.executable, str(ROOT / 'scripts' / 'calibrate.py'), '--target', 'paper',
            '--spec', str(path), '--generations', '1', '--popsize', '2', '--workers', '1',
            '--out', str(out)]  # fmt: skip
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    fit = json.loads((out / 'fit.json').read_text())
    assert fit['evaluations'] == 2 and fit['generations'] == 1
    assert fit['cost'] <= fit['start_cost']
    # the fit's terms are the flight of its parameters, flown here again
    target = pt.load_target(str(path), tmp_path / 'again')
    objective = pt.PaperObjective(target)
    values = [fit['parameters'][n]['value'] for n in objective.names]
    again = pt.terms(objective.measures(objective.coordinates(values)))
    assert [t.error for t in again] == pytest.approx([t['error'] for t in fit['terms']], rel=1e-9)
    assert pt.distance(again) == pytest.approx(fit['cost'], rel=1e-9)
    from quad_ftc_control.params import ControllerParams
    from quad_ftc_sim.plant import PlantParams

    plant = yaml.safe_load((out / 'plant_fit.yaml').read_text())['plant']['ros__parameters']
    controller = yaml.safe_load((out / 'controller_fit.yaml').read_text())
    controller = controller['controller']['ros__parameters']
    assert plant['motor_time_constant'] == controller['actuator_time_constant']
    PlantParams.from_mapping(plant)
    ControllerParams.from_mapping(controller)
    report = (out / 'report.md').read_text()
    assert '| max_offset_1_deg | 7 |' in report and '![terms.png](terms.png)' in report


@pytest.mark.unit
def test_the_paper_rig_profile_lies_within_the_fits_ranges_and_loads(tmp_path):
    """plant_paper_rig.yaml and controller_paper_rig.yaml: every value the fit set inside the
    range the target spec allows (the profile files cite the same), the observer's unit change
    keeping c gamma of Theorem 1, the actuator model the plant's, and the paper_rig scenario's
    parameters valid for every controller it flies."""
    from quad_ftc_experiment.config import scenario as sc

    def ros_params(package: str, name: str) -> dict:
        path = ROOT / 'ros2_ws' / 'src' / package / 'config' / name
        return next(iter(yaml.safe_load(path.read_text()).values()))['ros__parameters']

    plant, rig = (
        ros_params('quad_ftc_sim', 'plant_paper_rig.yaml'),
        ros_params('quad_ftc_sim', 'plant_rig.yaml'),
    )
    ctl = ros_params('quad_ftc_control', 'controller_paper_rig.yaml')
    base = ros_params('quad_ftc_control', 'controller.yaml')
    bounds = {n: f['bounds'] for n, f in yaml.safe_load(SPEC.read_text())['parameters'].items()}
    implied = {
        'observer_unit_scale': ctl['observer_gamma'] / base['observer_gamma'],
        'motor_lag_scale': plant['motor_time_constant'] / rig['motor_time_constant'],
        'command_delay_steps': plant['command_delay_steps'],
        'gimbal_viscous_friction': plant['gimbal_viscous_friction'][0],
        'gimbal_coulomb_friction': plant['gimbal_coulomb_friction'][0],
        'hover_thrust_scale': plant['initial_rotor_thrust'] / (1.5 * 9.81 / 4),
        'boundary_layer_width': ctl['boundary_layer_width'],
    }
    assert set(implied) == set(bounds)
    for name, value in implied.items():
        lo, hi = bounds[name]
        assert lo <= value <= hi, (name, value, bounds[name])
    assert ctl['observer_gamma'] * ctl['observer_c'] == pytest.approx(2.5, rel=0.01)
    assert ctl['actuator_time_constant'] == plant['motor_time_constant']
    assert ctl['actuator_time_constant_down'] == plant['motor_time_constant_down']
    assert ctl['actuator_delay_steps'] == plant['command_delay_steps']
    assert ctl['collective_thrust'] == pytest.approx(4 * plant['initial_rotor_thrust'], rel=1e-3)
    scenario = sc.load_scenario('paper_rig')
    variant = dict(sc.scenario_variants(scenario))['paper_rig']
    assert scenario['controllers'] == ['iifc', 'smc', 'pid', 'indi', 'oracle']
    for name in scenario['controllers']:
        params = sc.effective_parameters(variant, name)
        plant_params, _, _ = sc.core_parameters(params)  # (a ParamError if not valid)
        sc.controller_core(params)
        assert (
            plant_params.command_delay_steps == 2 and plant_params.gimbal_viscous_friction[0] > 0
        )


@pytest.mark.unit
def test_an_unreadable_or_invalid_spec_file_is_a_one_line_error(tmp_path):
    from quad_ftc_experiment.config.scenario import ScenarioError, load_link_file
    from quad_ftc_experiment.sweep.sensitivity import SensitivitySpecError, load_spec

    bad = tmp_path / 'bad.yaml'
    bad.write_text('sweep: [unclosed\n')
    missing = tmp_path / 'missing.yaml'
    for load, error in (
        (lambda p: pt.load_target(str(p), tmp_path / 'o'), CalibrationError),
        (lambda p: load_spec(str(p), tmp_path / 'o'), SensitivitySpecError),
        (load_link_file, ScenarioError),
    ):
        with pytest.raises(error, match=r'bad\.yaml: invalid YAML: ') as exc:
            load(bad)
        assert '\n' not in str(exc.value)
        with pytest.raises(error, match=r'missing\.yaml: No such file or directory'):
            load(missing)
