"""Helpers the tests share (fixtures are in conftest.py). Importable as ``helpers``
(pytest.ini)."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import yaml

from quad_ftc_common.quaternion import error_angle_deg as error_deg  # noqa: F401  (re-exported)

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros2_ws' / 'src'
SCENARIOS = ROOT / 'scenarios'
RUN_EXPERIMENT = ROOT / 'scripts' / 'run_experiment.py'
HOVER = 1.5 * 9.81 / 4.0  # N per rotor: hover of the nominal 1.5 kg vehicle
H = 0.002  # control period [s] at 500 Hz
# the paper's fault schedule, eq. (63), as its home in the fault package writes it
EQ63_FILE = SRC / 'quad_ftc_fault' / 'config' / 'eq63_schedule.yaml'
EQ63 = yaml.safe_load(EQ63_FILE.read_text())['faults']
ROTORS = ['rotor_1', 'rotor_2', 'rotor_3', 'rotor_4']
# the shipped profiles (package config files)
PLANT_IDEAL = ('quad_ftc_sim/config/plant.yaml',)
RIG_PLANT = ('quad_ftc_sim/config/plant.yaml', 'quad_ftc_sim/config/plant_rig.yaml')
PAPER_CTRL = ('quad_ftc_control/config/controller.yaml',)
RIG_CTRL = PAPER_CTRL + ('quad_ftc_control/config/controller_rig.yaml',)


def P(name, value):
    """An rclpy Parameter (for ``parameter_overrides``)."""
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


def quat_about(axis, angle_deg):
    """Unit quaternion wxyz of a rotation by ``angle_deg`` about ``axis``."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    h = math.radians(angle_deg) / 2.0
    return [math.cos(h), *(math.sin(h) * axis)]


def load_params(cls, *files, **overrides):
    """A parameter dataclass from shipped ROS params files (paths below ros2_ws/src, later files
    override), keeping only its fields, then ``overrides``."""
    from quad_ftc_common.params import params_for_node

    names = {f.name for f in dataclasses.fields(cls)}
    merged = {}
    for rel in files:
        doc = yaml.safe_load((SRC / rel).read_text())
        (node,) = doc.keys()
        merged.update(params_for_node(doc, node))
    merged.update(overrides)
    return cls.from_mapping({k: v for k, v in merged.items() if k in names})


def make_executor(context, *nodes):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def spin_until(executor, predicate, timeout: float, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` s pass; returns
    predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=step)
    return True


def destroy(executor, *nodes) -> None:
    executor.shutdown()
    for n in nodes:
        n.destroy_node()


class Responder:
    """Stand-in controller: answers each imu with hover thrusts and the imu's stamp."""

    def __init__(self, context, ignore_first: int = 0, answer: bool = True):
        from rclpy.node import Node

        from quad_ftc_common import qos

        self.node = Node('responder', context=context)
        self.imu = []
        self.ignore = ignore_first
        self.answer = answer
        self.pub = qos.publisher(self.node, 'rotors/thrust_cmd')
        qos.subscription(self.node, 'imu', self._on_imu)

    def _on_imu(self, msg):
        from sensor_msgs.msg import JointState

        self.imu.append(msg)
        if not self.answer:
            return
        if self.ignore > 0:
            self.ignore -= 1
            return
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = list(ROTORS)
        cmd.effort = [HOVER] * 4
        self.pub.publish(cmd)


def ros_env(domain: int, **extra) -> dict:
    """The environment for processes of one test: its own domain for nodes and launchers,
    localhost-only discovery."""
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        QUAD_FTC_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
    )
    env.update({k: str(v) for k, v in extra.items()})
    return env


def run_experiment(
    args, domain: int, timeout: float = 240, **kwargs
) -> subprocess.CompletedProcess:
    """``scripts/run_experiment.py ARGS`` on ``domain``; output captured."""
    return subprocess.run(
        [sys.executable, str(RUN_EXPERIMENT), *map(str, args)],
        cwd=ROOT,
        env=kwargs.pop('env', None) or ros_env(domain),
        capture_output=True,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def write_scenario(tmp_path: Path, name: str, doc: dict) -> Path:
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def smoke_scenario(tmp_path: Path, name: str, **nodes) -> Path:
    """The smoke scenario with per-node overrides merged in, as a file."""
    doc = yaml.safe_load((SCENARIOS / 'smoke.yaml').read_text())
    for node, params in nodes.items():
        doc.setdefault('nodes', {}).setdefault(node, {}).update(params)
    return write_scenario(tmp_path, name, doc)


def processes_mentioning(text: str) -> list[tuple[int, str]]:
    """(pid, cmdline) of every live process whose command line contains ``text``."""
    found = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            raw = Path('/proc', entry, 'cmdline').read_bytes()
            state = Path('/proc', entry, 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        cmd = raw.replace(b'\0', b' ').decode(errors='replace')
        if text in cmd and state != 'Z':
            found.append((int(entry), cmd))
    return found


def plant_status(run_dir: Path) -> dict:
    """The plant's final status of a launcher run (``<run>/status/plant.json``)."""
    from quad_ftc_common.status import read_status

    status = read_status(run_dir / 'status' / 'plant.json')
    assert status is not None, f'{run_dir}: no plant status'
    return status


def fly_headless(
    plant_params,
    ctrl_params,
    faults,
    duration: float,
    control_rate: float = 500.0,
    record_every: int = 1,
):
    """The core closed loop (no ROS) of a plant and a controller under a fault schedule."""
    from quad_ftc_control.controller import AttitudeController
    from quad_ftc_fault.faults import FaultSchedule
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant

    schedule = faults if isinstance(faults, FaultSchedule) else FaultSchedule.from_entries(faults)
    plant = Plant(plant_params, schedule)
    return run_closed_loop(
        plant, AttitudeController(ctrl_params), duration, control_rate, record_every=record_every
    )


def launch_until_stepping(args: list, domain: int, controller: str, timeout_s: float = 90.0):
    """``run_experiment ARGS`` in a session of its own, returned once it is stepping (its first
    ``[CONTROLLER] sim t`` progress line); killed, with its output in the error, if it is not by
    ``timeout_s`` [s wall] or ends first."""
    import signal

    proc = subprocess.Popen(
        [sys.executable, str(RUN_EXPERIMENT), *map(str, args)],
        cwd=ROOT,
        env=ros_env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    line = ''
    deadline = time.monotonic() + timeout_s
    while f'[{controller}] sim t' not in line:
        if time.monotonic() > deadline or (not line and proc.poll() is not None):
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f'launcher never reported progress: {proc.communicate()}')
        line = proc.stdout.readline()
    return proc
