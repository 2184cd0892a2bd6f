"""Scenario files and the effective parameters of a run (quad_ftc_experiment.config.scenario),
pure."""

from helpers import RIG_CTRL, RIG_PLANT, load_params
import pytest
from test_launcher_variants import SCENARIO
import yaml

from quad_ftc_control.params import ControllerParams
from quad_ftc_experiment.config import scenario
from quad_ftc_sim.plant import PlantParams

pytestmark = pytest.mark.unit


def test_paper_scenario_plans_seven_runs_each_named_for_what_it_is():
    """The README's first command: the held-thrust observer, the observer as printed (beta through
    the control law) and the SMC on both profiles, and the held-thrust observer on the rig without
    its actuator model. ``--controller`` narrows every variant."""
    paper = scenario.load_scenario('paper')
    variants = scenario.scenario_variants(paper)
    plan = [
        (name, c)
        for name, sc in variants
        for c in scenario.variant_controllers(sc, list(paper['controllers']), False)
    ]
    assert plan == [
        ('ideal', 'iifc'),
        ('ideal', 'iifc_control_law'),
        ('ideal', 'smc'),
        ('rig', 'iifc'),
        ('rig', 'iifc_control_law'),
        ('rig', 'smc'),
        ('rig_without_actuator_model', 'iifc'),
    ]
    by_name = dict(variants)
    no_model = by_name['rig_without_actuator_model']
    assert no_model['nodes']['controller']['observer_regressor'] == 'commanded'
    assert no_model['params_files'] == by_name['rig']['params_files']
    assert no_model['seed'] == by_name['rig']['seed']
    params = {
        c: scenario.effective_parameters(by_name['rig'], c)['controller']
        for c in ('iifc', 'iifc_control_law', 'smc')
    }
    assert [params[c]['controller'] for c in params] == ['iifc', 'iifc_control_law', 'smc']
    assert [params[c]['observer_beta'] for c in params] == [
        'held_thrust',
        'control_law',
        'held_thrust',
    ]
    # the rig profile kept
    assert params['iifc_control_law']['observer_regressor'] == 'actuator_model'
    no_model_controller = scenario.effective_parameters(no_model, 'iifc')['controller']
    assert no_model_controller['observer_regressor'] == 'commanded'
    only_smc = [
        (name, c) for name, sc in variants for c in scenario.variant_controllers(sc, ['smc'], True)
    ]
    assert only_smc == [('ideal', 'smc'), ('rig', 'smc')]


def test_variant_controllers_must_be_known(tmp_path):
    bad = dict(SCENARIO, variants={'rig': {'controllers': ['no_such']}})
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(
        scenario.ScenarioError, match=r"variant 'rig': controllers must be .*'no_such'"
    ):
        scenario.load_scenario(str(path))


def test_effective_parameters_are_every_declared_parameter_with_profiles_then_overrides():
    """Defaults, then the profile files in order, then the scenario's overrides and the launcher's:
    compared with the shipped files read independently (helpers.load_params)."""
    sc = dict(scenario.scenario_variants(scenario.load_scenario('paper')))['rig']
    params = scenario.effective_parameters(sc, 'iifc', realtime=False, recording=True)
    for node in scenario.NODE_NAMES:
        # every declared one, no other
        assert set(params[node]) == set(scenario.node_defaults(node)), node
    plant, ctrl, schedule = scenario.core_parameters(params)
    assert plant == load_params(
        PlantParams, *RIG_PLANT, seed=1, control_rate=500.0, plant_rate=1000.0
    )
    assert ctrl == load_params(
        ControllerParams,
        *RIG_CTRL,
        controller='iifc',
        q_desired_wxyz=[1.0, 0.0, 0.0, 0.0],
        omega_desired=[0.0, 0.0, 0.0],
    )
    assert schedule.transition_times() == [80.0, 125.0]
    p = params['plant']
    assert (p['duration'], p['time_mode'], p['min_imu_subscribers'], p['clock_every']) == (
        170.0,
        'lockstep',
        2,
        5,
    )
    rt = scenario.effective_parameters(sc, 'smc', realtime=True, recording=False)
    assert rt['controller']['observer_regressor'] == 'actuator_model'
    assert rt['controller']['actuator_delay_steps'] == 2  # the rig profile's 1, plus the latch's
    assert rt['plant']['time_mode'] == 'realtime' and rt['plant']['min_imu_subscribers'] == 1


def test_a_scenario_key_no_node_declares_is_kept_for_the_node_to_refuse(tmp_path):
    path = tmp_path / 's.yaml'
    path.write_text(yaml.safe_dump(dict(SCENARIO, nodes={'controller': {'ks': [1.0, 1.0, 1.0]}})))
    params = scenario.effective_parameters(scenario.load_scenario(str(path)), 'iifc')
    assert params['controller']['ks'] == [1.0, 1.0, 1.0]


@pytest.mark.parametrize(
    'doc,needle',
    [
        ({'duratoin': 1.0}, "unknown key(s) ['duratoin']"),
        ({'controllers': ['no_such']}, "unknown controller(s) ['no_such']"),
        (
            {'controller_variants': {'x': {'observer_beta': 'control_law'}}},
            "controller variant 'x': needs",
        ),
        (
            {'controller_variants': {'iifc': {'controller': 'iifc'}}},
            "controller variant 'iifc': needs a new name",
        ),
        ({'nodes': {'plnt': {}}}, 'nodes must map plant/controller/injector'),
        (
            {'params_files': {'plant': ['no_such.yaml']}},
            "params file 'no_such.yaml' for plant not found",
        ),
    ],
)
def test_bad_scenarios_are_one_line_errors(tmp_path, doc, needle):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(scenario.ScenarioError) as exc:
        scenario.load_scenario(str(path))
    assert needle in str(exc.value) and '\n' not in str(exc.value)


def test_control_qos_reaches_plant_controller_and_link_and_conflicts_are_refused(tmp_path):
    from rclpy.qos import ReliabilityPolicy

    from quad_ftc_common.qos import for_topic
    from quad_ftc_experiment.config.scenario import ScenarioError, load_scenario, run_control_qos

    assert for_topic('imu', 'best_effort').reliability == ReliabilityPolicy.BEST_EFFORT
    assert for_topic('rotors/thrust_cmd', 'best_effort').reliability == (
        ReliabilityPolicy.BEST_EFFORT
    )
    # only the control topics: the rest keep the table's reliability
    assert for_topic('control/torque_cmd', 'best_effort').reliability == ReliabilityPolicy.RELIABLE
    assert run_control_qos({}) == 'reliable'
    assert run_control_qos({'link': {'control_qos': 'best_effort'}}) == 'best_effort'
    assert run_control_qos({'control_qos': 'best_effort', 'link': {}}) == 'best_effort'
    with pytest.raises(ScenarioError, match="the scenario says 'reliable' and its link"):
        run_control_qos({'control_qos': 'reliable', 'link': {'control_qos': 'best_effort'}})
    path = tmp_path / 'bad_qos.yaml'
    path.write_text('control_qos: fastest\n')
    with pytest.raises(ScenarioError, match="control_qos: 'fastest'; accepted: reliable"):
        load_scenario(str(path))
    path.write_text('control_qos: best_effort\nduration: 1.0\n')
    params = scenario.effective_parameters(load_scenario(str(path)), 'iifc')
    assert params['plant']['control_qos'] == params['controller']['control_qos'] == 'best_effort'
    path.write_text('duration: 1.0\n')  # the default: no key added
    params = scenario.effective_parameters(load_scenario(str(path)), 'iifc')
    assert params['plant']['control_qos'] == params['controller']['control_qos'] == 'reliable'
