"""End-to-end tests of scripts/run_experiment.py: real processes, as ``ros2 run`` starts them.

Each test gives the launcher its own ROS domain (the ``ros_domain`` fixture) and checks the process
table afterwards: no process whose command line mentions the run's output directory (every node's
params file and the bag live there) may survive the launcher. Results are read from the plant's
status file and the bags, never from log lines.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from helpers import (
    ROOT,
    RUN_EXPERIMENT,
    error_deg,
    plant_status,
    processes_mentioning,
    ros_env,
    run_experiment,
)
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.e2e


def test_smoke_scenario_runs_both_controllers_and_leaves_no_process(tmp_path, ros_domain):
    out = tmp_path / 'smoke'
    env = ros_env(ros_domain)
    for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        env.pop(var, None)  # no profile of the user's: the launcher applies the rig's
    proc = run_experiment(['smoke', '--out', out], ros_domain, timeout=150, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert processes_mentioning(str(out)) == []
    summary = json.loads((out / 'summary.json').read_text())
    runs = {r['controller']: r for r in summary['runs']}
    assert sorted(runs) == ['iifc', 'smc']
    for ctl, r in runs.items():
        assert r['sim_time_s'] == 2.0
        assert r['final_attitude_error_deg'] < 1.0  # from 5 deg, with a 10 % LOE at 1 s
        params = yaml.safe_load((out / ctl / 'params' / 'controller.yaml').read_text())
        assert params['controller']['ros__parameters']['controller'] == ctl
        plant = yaml.safe_load((out / ctl / 'params' / 'plant.yaml').read_text())
        assert plant['plant']['ros__parameters']['duration'] == 2.0
        status = plant_status(out / ctl)
        assert status['phase'] == 'done' and status['t'] == 2.0 and status['steps'] == 1000
        # the rig's Fast DDS profile reached the nodes: with its 50 ms heartbeat the readers
        # acknowledge the last IMU samples within a few heartbeats (Fast DDS's default is 3 s)
        assert '<nanosec>50000000</nanosec>' in (out / ctl / 'fastdds_profile.xml').read_text()
        assert status['acknowledged_s']['/imu'] < 1.0, status['acknowledged_s']
        assert (out / ctl / 'bag' / 'metadata.yaml').is_file()
        assert 'table1' in r
        # lockstep default: plant and controller share one CPU, the launcher read the affinity back
        where = json.loads((out / ctl / 'run_info.json').read_text())['placement']
        assert where['mode'] == 'pair' and len(where['pair_cpus']) == 1, where
    assert proc.stdout.count('placement pair: plant, controller on CPU') == 2
    assert 'not applied' not in proc.stdout
    assert f'output in {out}' in proc.stdout
    assert proc.stdout.count('final attitude error') == 2


def test_killed_node_fails_the_run_naming_it_and_leaves_no_orphans(tmp_path, ros_domain):
    out = tmp_path / 'killed'
    proc = subprocess.Popen(
        [
            sys.executable,
            str(RUN_EXPERIMENT),
            'smoke',
            '--controller',
            'smc',
            '--duration',
            '120',
            '--out',
            str(out),
        ],
        cwd=ROOT,
        env=ros_env(ros_domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        # wait until the lockstep is stepping (first progress line), then kill the controller
        line = ''
        deadline = time.monotonic() + 60
        while '[smc] sim t' not in line:
            assert time.monotonic() < deadline, 'launcher never reported progress'
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        victims = [pid for pid, cmd in processes_mentioning(str(out)) if 'controller_node' in cmd]
        assert len(victims) == 1
        os.kill(victims[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode not in (0, None)
    assert "node 'controller' was killed by signal 9" in stderr
    assert processes_mentioning(str(out)) == []
    # the recorder got SIGINT and closed its bag
    assert (out / 'smc' / 'bag' / 'metadata.yaml').is_file()


def test_unknown_scenario_and_bad_controller_are_one_line_errors(tmp_path, ros_domain):
    p1 = run_experiment(['no_such_scenario'], ros_domain, timeout=60)
    assert p1.returncode == 2 and "unknown scenario 'no_such_scenario'" in p1.stderr
    assert 'paper' in p1.stderr
    p2 = run_experiment(
        ['smoke', '--controller', 'no_such', '--out', tmp_path / 'x'], ros_domain, timeout=60
    )
    assert p2.returncode == 2 and "unknown controller(s) ['no_such']" in p2.stderr


def test_launcher_killed_by_sigkill_leaves_no_orphans(tmp_path, ros_domain):
    out = tmp_path / 'launcher_killed'
    proc = subprocess.Popen(
        [
            sys.executable,
            str(RUN_EXPERIMENT),
            'smoke',
            '--controller',
            'smc',
            '--duration',
            '120',
            '--out',
            str(out),
        ],
        cwd=ROOT,
        env=ros_env(ros_domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        line = ''
        while '[smc] sim t' not in line:
            assert time.monotonic() < deadline and proc.poll() is None, (
                'launcher never reported progress'
            )
            line = proc.stdout.readline()
        assert len(processes_mentioning(str(out))) >= 3  # the nodes run in their own sessions
        os.kill(proc.pid, signal.SIGKILL)  # no chance to clean up itself
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15  # children get SIGTERM (PDEATHSIG)
        while processes_mentioning(str(out)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert processes_mentioning(str(out)) == []
    finally:
        for pid, _ in processes_mentioning(str(out)):
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_realtime_launcher_run_is_stable_and_deterministic(tmp_path, ros_domain):
    """Real time through the launcher (three node processes; plant and controller SCHED_FIFO when
    permitted), 3 s of the smoke scenario (5 deg initial error, LOE 10 % on rotor 3 at 1.5 s),
    both controllers. The plant latches the answer to sample k-1 at D_k and the launcher gives the
    controller actuator_model with one more actuator_delay_steps. Asserted: no divergence, every
    deadline accounted for, and the flight is exactly the headless one with the same deadlines
    missed (the plant's status lists them; none missed is the lockstep flight with one more sample
    of command delay). Nothing about speed or how many deadlines were met (that depends on the
    load)."""
    from quad_ftc_control.controller import AttitudeController
    from quad_ftc_control.params import ControllerParams
    from quad_ftc_fault.faults import FaultSchedule
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant, PlantParams

    q0 = [0.9990482215818578, 0.043619387365336, 0.0, 0.0]
    faults = {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 1.5, 'lambda': 0.9}]}
    scenario = tmp_path / 'rt.yaml'
    scenario.write_text(
        yaml.safe_dump(
            {
                'description': 'real-time test',
                'duration': 3.0,
                'seed': 0,
                'controllers': ['iifc', 'smc'],
                'record': False,
                'fault_schedule': faults,
                'nodes': {
                    'plant': {'initial_attitude_wxyz': q0},
                    'controller': {'telemetry_every': 1000000},
                },
            }
        )
    )
    res = run_experiment([scenario, '--realtime', '--out', tmp_path / 'out'], ros_domain)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    for ctl in ('iifc', 'smc'):
        status = plant_status(tmp_path / 'out' / ctl)
        st, q = status['realtime'], status['q_wxyz']
        print(
            f'{ctl}: missed {st["missed_deadlines"]} of {st["steps"]}, late ticks '
            f'{st["late_ticks"]}, latency p50/p99 {st["imu_to_command_latency_us"]["p50"]:.0f}/'
            f'{st["imu_to_command_latency_us"]["p99"]:.0f} us, final error '
            f'{error_deg(q):.4f} deg'
        )
        assert st['steps'] == 1500 and st['samples'] == 1501
        assert st['commands_applied'] + st['missed_deadlines'] == 1500 == status['steps']
        assert len(st['missed_steps']) == st['missed_deadlines']
        assert error_deg(q) < 5.0  # from 5 deg: converging, not diverging
        params_file = tmp_path / 'out' / ctl / 'params' / 'controller.yaml'
        ctl_params = yaml.safe_load(params_file.read_text())['controller']['ros__parameters']
        assert ctl_params['observer_regressor'] == 'actuator_model'
        assert ctl_params['actuator_delay_steps'] == 1
        ref = Plant(
            PlantParams(initial_attitude_wxyz=tuple(q0)), FaultSchedule.from_mapping(faults)
        )
        ctrl = AttitudeController(
            ControllerParams.from_mapping(
                {
                    'controller': ctl,
                    'observer_regressor': 'actuator_model',
                    'actuator_delay_steps': 1,
                }
            )
        )
        run_closed_loop(ref, ctrl, 3.0, 500.0, missed=st['missed_steps'], late=st['late_latches'])
        np.testing.assert_allclose(q, ref.q_wxyz, rtol=0, atol=1e-12)
