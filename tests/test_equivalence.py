"""The ROS lockstep path (three node processes started as `ros2 run` would, DDS, a recorder) and
the
headless path (the same cores in one Python loop) fly the same flight: the recorded IMU attitude
equals
the headless one within 1e-9 rad at every control step, and so do the thrust commands. This proves
the
plumbing drops, reorders and delays no step. The rig profile is used so that lag, delay, seeded
noise
and the actuator-model observer are all in play. The oracle flies the same test: in lockstep
each of its samples waits for the injector's ``fault/lambda`` of its stamp, so the node's oracle
has the lambda the headless loop gives it (``Plant.true_lambda``) at every sample.
"""

from helpers import run_experiment
import numpy as np
import pytest
import yaml

from quad_ftc_experiment.bags.reader import load_run
from quad_ftc_experiment.config.scenario import controller_core, core_parameters
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant

pytestmark = pytest.mark.e2e

SCENARIO = {
    'description': 'equivalence: rig profile, 5 deg initial error, rotor 3 LOE at 1 s',
    'duration': 3.0,
    'seed': 3,
    'controllers': ['iifc'],
    'record': True,
    'fault_schedule': {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 1.0, 'lambda': 0.9}]},
    'params_files': {'plant': ['plant_rig.yaml'], 'controller': ['controller_rig.yaml']},
    'nodes': {
        'plant': {'initial_attitude_wxyz': [0.9990482215818578, 0.043619387365336, 0.0, 0.0]}
    },
}


@pytest.mark.parametrize('controller', ['iifc', 'oracle'])
def test_ros_lockstep_and_headless_paths_fly_the_same_flight(tmp_path, ros_domain, controller):
    scenario = tmp_path / 'equivalence.yaml'
    scenario.write_text(yaml.safe_dump({**SCENARIO, 'controllers': [controller]}))
    out = tmp_path / 'out'
    res = run_experiment([scenario, '--out', out], ros_domain)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    run = load_run(out / controller / 'bag')
    # the headless flight from the configuration the bag carries (every node's effective
    # parameters)
    params = run.run_info['parameters']
    given = yaml.safe_load((out / controller / 'params' / 'controller.yaml').read_text())
    assert (
        given['controller']['ros__parameters'] == params['controller']
    )  # what the node was given
    plant_params, ctrl_params, schedule = core_parameters(params)
    assert (
        plant_params.motor_time_constant > 0 and plant_params.gyro_noise_density > 0
    )  # rig in play
    assert ctrl_params.observer_regressor == 'actuator_model'
    assert params['controller']['controller'] == controller
    rate = float(params['plant']['control_rate'])
    plant = Plant(plant_params, schedule)
    flight = run_closed_loop(plant, controller_core(params), SCENARIO['duration'], rate)
    if controller == 'oracle':  # it had the fault's lambda (the headless loop gives it exact)
        assert np.any(flight['ctrl_lambda_true'][:, 2] == 0.9)

    imu = run.imu
    n = len(flight['t'])
    assert len(imu.t) >= n - 1, f'recorded {len(imu.t)} IMU samples, headless has {n}'
    k = min(n, len(imu.t))
    np.testing.assert_allclose(imu.t[:k], flight['t'][:k], atol=1e-9)  # no step dropped
    # attitude: rotation angle of q_ros^-1 (x) q_headless per step, as 2 atan2(|vector part|,
    # |scalar|)
    # (2 acos of the dot product cannot resolve angles below ~3e-8 rad in float64)
    q_ros, q_hl = imu.q_wxyz[:k], flight['imu_q_wxyz'][:k]
    w = np.sum(q_ros * q_hl, axis=1)
    v = (
        q_ros[:, :1] * q_hl[:, 1:]
        - q_hl[:, :1] * q_ros[:, 1:]
        - np.cross(q_ros[:, 1:], q_hl[:, 1:])
    )
    angle = 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))
    print(
        f'{k} steps compared, max attitude difference {angle.max():.3e} rad, max rate difference '
        f'{np.abs(imu.omega[:k] - flight["imu_omega"][:k]).max():.3e} rad/s'
    )
    assert angle.max() < 1e-9
    np.testing.assert_allclose(imu.omega[:k], flight['imu_omega'][:k], atol=1e-9)
    cmd = run.thrust_cmd
    kc = min(len(cmd.t), n)
    np.testing.assert_allclose(cmd.t[:kc], flight['t'][:kc], atol=1e-9)
    np.testing.assert_allclose(cmd.thrust[:kc], flight['thrust_cmd'][:kc], atol=1e-9)
    assert np.max(np.degrees(angle)) < 1e-6 and flight['t'][-1] >= SCENARIO['duration'] - 1e-9
