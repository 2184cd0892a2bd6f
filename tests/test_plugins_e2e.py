"""The launcher flies registered cores other than iifc and smc by name (``--controller
pid,oracle``): node processes in lockstep, recorded. The pid run is the headless flight of the
configuration its bag carries, command for command (as tests/test_equivalence.py shows for
iifc); the oracle's too until the first fault, after which the node's lambda comes from
``fault/lambda`` (sampled by the injector) instead of the plant. Each bag holds the telemetry its
core gives, and the recorder waited for no topic that has no publisher."""

from helpers import run_experiment, write_scenario
import numpy as np
import pytest

from quad_ftc_experiment.analysis import metrics
from quad_ftc_experiment.bags.reader import load_run
from quad_ftc_experiment.config.scenario import controller_core, core_parameters
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant

pytestmark = pytest.mark.e2e

FAULT_AT = 0.6  # [s]
SCENARIO = {
    'description': 'registered cores by name: 1.5 s, rotor 3 LOE 0.7 at 0.6 s',
    'duration': 1.5,
    'seed': 0,
    'controllers': ['iifc', 'smc'],
    'record': True,
    'fault_schedule': {
        'faults': [{'rotor': 3, 'pattern': 'loe', 'start': FAULT_AT, 'lambda': 0.7}]
    },
    'nodes': {
        'plant': {'initial_attitude_wxyz': [0.9990482215818578, 0.043619387365336, 0.0, 0.0]}
    },
}


def headless(run):
    params = run.run_info['parameters']
    plant_params, _, schedule = core_parameters(params)
    rate = float(params['plant']['control_rate'])
    return run_closed_loop(
        Plant(plant_params, schedule), controller_core(params), SCENARIO['duration'], rate
    )


def test_the_launcher_flies_pid_and_the_oracle_by_name(tmp_path, ros_domain):
    path = write_scenario(tmp_path, 'plugins', SCENARIO)
    out = tmp_path / 'out'
    res = run_experiment(
        [path, '--controller', 'pid,oracle', '--jobs', '2', '--out', out], ros_domain
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    runs = {name: load_run(out / name / 'bag') for name in ('pid', 'oracle')}
    for name, run in runs.items():
        assert run.run_info['parameters']['controller']['controller'] == name
        log = (out / name / 'logs' / 'recorder.log').read_text()
        assert 'no publisher matched' not in log, log[-1000:]
        assert len(run.torque_cmd) > 700 and len(run.attitude_error) > 700
        assert len(run.lambda_hat) == 0 and len(run.scaling) == 0  # no observer
        e = metrics.error_quaternion_wxyz(run.truth.q_wxyz, [1.0, 0.0, 0.0, 0.0])
        assert metrics.quat_error_angle_deg(e).max() < 10.0, name  # neither diverges
    assert len(runs['pid'].sliding_surface) == 0 and len(runs['oracle'].sliding_surface) > 700

    pid, flight = runs['pid'], headless(runs['pid'])
    k = min(len(pid.thrust_cmd.t), len(flight['t']))
    assert k >= len(flight['t']) - 1
    np.testing.assert_allclose(pid.thrust_cmd.t[:k], flight['t'][:k], atol=1e-9)
    np.testing.assert_allclose(pid.thrust_cmd.thrust[:k], flight['thrust_cmd'][:k], atol=1e-9)

    oracle, flight = runs['oracle'], headless(runs['oracle'])
    before = flight['t'] < FAULT_AT
    n = int(before.sum())
    np.testing.assert_allclose(oracle.thrust_cmd.thrust[:n], flight['thrust_cmd'][:n], atol=1e-9)
    # after the onset the node's oracle used the injector's lambda: rotor 3 asked for about
    # 1 / 0.7 times what it was asked before, as the headless one (the plant's lambda) does
    late = oracle.thrust_cmd.t > FAULT_AT + 0.4
    late_headless = flight['t'] > FAULT_AT + 0.4
    ratio = oracle.thrust_cmd.thrust[late, 2].mean() / oracle.thrust_cmd.thrust[:n, 2].mean()
    assert ratio == pytest.approx(1 / 0.7, rel=0.05)
    np.testing.assert_allclose(
        oracle.thrust_cmd.thrust[late].mean(axis=0),
        flight['thrust_cmd'][late_headless].mean(axis=0),
        atol=0.05,
    )
