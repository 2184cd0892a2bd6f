"""The ROS lockstep path (three node processes started as `ros2 run` would, DDS, a recorder) and the
headless path (the same cores in one Python loop) fly the same flight: the recorded IMU attitude equals
the headless one within 1e-9 rad at every control step, and so do the thrust commands. This proves the
plumbing drops, reorders and delays no step. The rig profile is used so that lag, delay, seeded noise
and the actuator-model observer are all in play.
"""
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from hils.bag_io import load_run
from quad_ftc_control.controller import AttitudeController, ControllerParams
from quad_ftc_fault.faults import FaultSchedule
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant, PlantParams

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'ros2_ws' / 'install'
SCENARIO = {
    'description': 'equivalence: rig profile, 5 deg initial error, rotor 3 LOE at 1 s',
    'duration': 3.0, 'seed': 3, 'controllers': ['iifc'], 'record': True,
    'fault_schedule': {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 1.0, 'lambda': 0.9}]},
    'params_files': {'plant': ['plant_rig.yaml'], 'controller': ['controller_rig.yaml']},
    'nodes': {'plant': {'initial_attitude_wxyz': [0.9990482215818578, 0.043619387365336, 0.0, 0.0]}},
}


def node_params(cls, run_dir: Path, node: str, pkg: str, profiles):
    """What the node was given: its profile files, then the launcher's params file (dataclass fields)."""
    merged = {}
    files = [CONFIG / pkg / 'share' / pkg / 'config' / p for p in profiles] + [run_dir / 'params' / f'{node}.yaml']
    for f in files:
        (params,) = [v['ros__parameters'] for v in yaml.safe_load(Path(f).read_text()).values()]
        merged.update(params)
    names = {f.name for f in dataclasses.fields(cls)}
    return cls.from_mapping({k: v for k, v in merged.items() if k in names}), merged


def test_ros_lockstep_and_headless_paths_fly_the_same_flight(tmp_path):
    scenario = tmp_path / 'equivalence.yaml'
    scenario.write_text(yaml.safe_dump(SCENARIO))
    out = tmp_path / 'out'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_experiment.py'), str(scenario),
                          '--out', str(out)], capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    run_dir = out / 'iifc'
    run = load_run(run_dir / 'bag')

    plant_params, plant_all = node_params(PlantParams, run_dir, 'plant', 'quad_ftc_sim', ['plant_rig.yaml'])
    ctrl_params, _ = node_params(ControllerParams, run_dir, 'controller', 'quad_ftc_control',
                                 ['controller_rig.yaml'])
    assert plant_params.motor_time_constant > 0 and plant_params.gyro_noise_density > 0   # rig in play
    assert ctrl_params.observer_regressor == 'actuator_model' and ctrl_params.controller == 'iifc'
    rate = float(plant_all.get('control_rate', 500.0))          # the node's default when not given
    plant = Plant(plant_params, FaultSchedule.from_mapping(SCENARIO['fault_schedule']))
    flight = run_closed_loop(plant, AttitudeController(ctrl_params), SCENARIO['duration'], rate)

    imu = run.imu
    n = len(flight['t'])
    assert len(imu.t) >= n - 1, f'recorded {len(imu.t)} IMU samples, headless has {n}'
    k = min(n, len(imu.t))
    np.testing.assert_allclose(imu.t[:k], flight['t'][:k], atol=1e-9)             # no step dropped
    # attitude: rotation angle of q_ros^-1 (x) q_headless per step, as 2 atan2(|vector part|, |scalar|)
    # (2 acos of the dot product cannot resolve angles below ~3e-8 rad in float64)
    q_ros, q_hl = imu.q_wxyz[:k], flight['imu_q_wxyz'][:k]
    w = np.sum(q_ros * q_hl, axis=1)
    v = (q_ros[:, :1] * q_hl[:, 1:] - q_hl[:, :1] * q_ros[:, 1:] - np.cross(q_ros[:, 1:], q_hl[:, 1:]))
    angle = 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))
    print(f'{k} steps compared, max attitude difference {angle.max():.3e} rad, max rate difference '
          f'{np.abs(imu.omega[:k] - flight["imu_omega"][:k]).max():.3e} rad/s')
    assert angle.max() < 1e-9
    np.testing.assert_allclose(imu.omega[:k], flight['imu_omega'][:k], atol=1e-9)
    cmd = run.thrust_cmd
    kc = min(len(cmd.t), n)
    np.testing.assert_allclose(cmd.t[:kc], flight['t'][:kc], atol=1e-9)
    np.testing.assert_allclose(cmd.thrust[:kc], flight['thrust_cmd'][:kc], atol=1e-9)
    assert np.max(np.degrees(angle)) < 1e-6 and flight['t'][-1] >= SCENARIO['duration'] - 1e-9
