"""The controller node takes the reference parameters from its params file and tracks: a short
doublet through the three node processes (lockstep, recorder) flies the flight the headless loop
computes from the bag's own effective parameters, and the recorded truth follows q_d(t)."""

from helpers import run_experiment
import numpy as np
import pytest
import yaml

from quad_ftc_experiment.analysis import metrics
from quad_ftc_experiment.bags.reader import load_run
from quad_ftc_experiment.config.scenario import controller_core, core_parameters
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant

pytestmark = pytest.mark.e2e

SCENARIO = {
    'description': 'tracking: a 10 deg roll doublet, then a pitch doublet, on the ideal plant',
    'duration': 3.0,
    'seed': 0,
    'controllers': ['iifc', 'pid'],
    'record': True,
    'fault_schedule': {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 2.5, 'lambda': 0.9}]},
    'nodes': {
        'controller': {
            'reference_kind': 'doublet',
            'reference_amplitude': [0.1745, 0.1745, 0.0],
            'reference_start': [0.2, 1.4, 0.0],
            'reference_duration': [1.2, 1.2, 0.0],
            'reference_transition': 0.3,
        }
    },
}


def test_the_node_tracks_the_reference_of_its_params_file(tmp_path, ros_domain):
    scenario = tmp_path / 'tracking.yaml'
    scenario.write_text(yaml.safe_dump(SCENARIO))
    out = tmp_path / 'out'
    res = run_experiment([scenario, '--out', out], ros_domain)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    # the paper's law within hundredths of a degree (tests/test_tracking.py derives the bound);
    # pid lags by degrees through its missing acceleration feed-forward (docs/tracking.md)
    for name, max_error_deg in (('iifc', 0.01), ('pid', 3.0)):
        run = load_run(out / name / 'bag')
        params = run.run_info['parameters']
        given = yaml.safe_load((out / name / 'params' / 'controller.yaml').read_text())
        assert given['controller']['ros__parameters']['reference_kind'] == 'doublet'
        plant_params, core_params, schedule = core_parameters(params)
        assert core_params.reference_amplitude == (0.1745, 0.1745, 0.0)
        flight = run_closed_loop(
            Plant(plant_params, schedule), controller_core(params), SCENARIO['duration'], 500.0
        )
        k = min(len(run.imu.t), len(flight['t']))
        assert k >= len(flight['t']) - 1
        # the node's flight is the headless one (tests/test_equivalence.py's tolerance)
        np.testing.assert_allclose(run.imu.q_wxyz[:k], flight['imu_q_wxyz'][:k], atol=1e-9)
        kc = min(len(run.thrust_cmd.t), k)
        np.testing.assert_allclose(
            run.thrust_cmd.thrust[:kc], flight['thrust_cmd'][:kc], atol=1e-9
        )
        # and it tracked: the truth follows q_d(t) (10 deg away from the base at the plateaus)
        truth = run.truth
        q_d = metrics.desired_attitudes_wxyz(params['controller'], truth.t)
        error = metrics.quat_error_angle_deg(metrics.error_quaternion_wxyz(truth.q_wxyz, q_d))
        assert error.max() < max_error_deg, name
        assert metrics.quat_error_angle_deg(truth.q_wxyz).max() > 9.0
