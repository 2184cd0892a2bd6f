"""Clean exits, as a user sees them (docs/robustness.md, "Exit codes"): every node stopped by
Ctrl-C (SIGINT to its process group) or SIGTERM exits 0 without a traceback, in lockstep and in
real time, in the middle of a run and alone waiting for its peers; the bag player too; the
launcher interrupted mid-run stops its nodes and exits 130 (143 for SIGTERM) with one line. (That a
successful run with ``--jobs 2`` and its report prints no traceback is checked with the variants
run of tests/test_launcher_variants.py.)

Every process is started in a session of its own and signalled as a group, as a terminal's Ctrl-C
or a supervisor would; the tests check that none is left afterwards.
"""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
import time

from helpers import ROOT, RUN_EXPERIMENT, processes_mentioning, ros_env
import pytest

from quad_ftc_common.status import read_status
from quad_ftc_experiment.config import paths
from quad_ftc_experiment.config.scenario import load_scenario
from quad_ftc_experiment.host import placement, processes
from quad_ftc_experiment.runner import launcher

pytestmark = pytest.mark.e2e

SIGNALS = [pytest.param(signal.SIGINT, id='SIGINT'), pytest.param(signal.SIGTERM, id='SIGTERM')]


def prepared_run(tmp_path: Path, realtime: bool, record: bool = True) -> list:
    """The smoke scenario's nodes (smc) for a run that does not end by itself: real time forever,
    lockstep 60 s of sim time; params files and logs under ``tmp_path``."""
    scenario = load_scenario('smoke')
    scenario['duration'] = 0.0 if realtime else 60.0
    return launcher.prepare_run(
        scenario, 'smc', tmp_path / 'run', realtime, record, 0, placement.Placement('free')
    )


def wait_for_status(status_path: Path, phase: str, min_t: float = 0.0, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = read_status(status_path)
        if status is not None and status['phase'] == phase and status.get('t', 0.0) >= min_t:
            return status
        time.sleep(0.05)
    raise AssertionError(
        f'{status_path}: no phase {phase!r} with t >= {min_t} in {timeout} s '
        f'(last: {read_status(status_path)})'
    )


def stop_and_check(children: list, sig: int) -> None:
    """``sig`` to every child's group; each must exit 0 by itself, quietly; none is left."""
    try:
        for c in children:
            c.signal_group(sig)
        for c in children:
            c.proc.wait(timeout=20)
    finally:
        launcher.stop_all(children, grace_int=5.0, grace_term=2.0)
    for c in children:
        c.reader.join(timeout=5)
        log = c.log_path.read_text()
        assert c.proc.returncode == 0, f'{c.name} exited {c.proc.returncode}:\n{log[-3000:]}'
        assert 'Traceback' not in log, f'{c.name}:\n{log[-3000:]}'
        assert not c.group_alive(), c.name


# each mode with one of the signals: a node handles both signals on one path in either mode (the
# plant alone below takes each signal in turn)
@pytest.mark.parametrize(
    'mode, sig',
    [('lockstep', signal.SIGTERM), ('realtime', signal.SIGINT)],
    ids=['lockstep-SIGTERM', 'realtime-SIGINT'],
)
def test_every_node_stopped_mid_run_by_a_signal_exits_0_quietly(tmp_path, ros_domain, mode, sig):
    children = prepared_run(tmp_path, mode == 'realtime')
    env = launcher.child_env(ros_domain, tmp_path / 'run')
    try:
        for c in children:
            c.start(env, ROOT)
        wait_for_status(tmp_path / 'run' / 'status' / 'plant.json', 'running', min_t=0.5)
    finally:
        stop_and_check(children, sig)
    assert {c.name for c in children} == {'recorder', 'injector', 'controller', 'plant'}
    assert (tmp_path / 'run' / 'bag' / 'metadata.yaml').is_file()  # the recorder closed it


@pytest.mark.parametrize(
    'name,sig',
    [
        ('plant', signal.SIGINT),
        ('plant', signal.SIGTERM),
        ('controller', signal.SIGINT),
        ('injector', signal.SIGINT),
        ('recorder', signal.SIGINT),
    ],
)
def test_a_node_alone_in_real_time_stopped_by_a_signal_exits_0_quietly(
    tmp_path, ros_domain, name, sig
):
    """``ros2 run quad_ftc_sim plant_node`` and the others by themselves: the plant waits for its
    peers, the controller for samples, the injector publishes, the recorder waits for topics."""
    (child,) = [c for c in prepared_run(tmp_path, realtime=True) if c.name == name]
    child.start(launcher.child_env(ros_domain, tmp_path / 'run'), ROOT)
    try:
        if name == 'plant':
            wait_for_status(tmp_path / 'run' / 'status' / 'plant.json', 'waiting')
        time.sleep(1.5)  # past rclpy's start-up: the node is in its loop
        assert child.proc.poll() is None, child.log_path.read_text()
    finally:
        stop_and_check([child], sig)


def small_bag(path: Path) -> Path:
    """Two seconds of /clock at 100 Hz."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    from quad_ftc_experiment.bags.writer import write_bag

    messages = []
    for k in range(200):
        ns = k * 10_000_000
        messages.append(('/clock', ns, Clock(clock=Time(sec=ns // 10**9, nanosec=ns % 10**9))))
    write_bag(path, messages)
    return path


@pytest.mark.parametrize('sig', SIGNALS)
def test_the_bag_player_stopped_by_a_signal_exits_0_quietly(tmp_path, ros_domain, sig):
    bag = small_bag(tmp_path / 'bag')
    cmd = [str(paths.executable('quad_ftc_experiment', 'replay')), str(bag), '--loop']
    proc = processes.start(
        cmd,
        env=ros_env(ros_domain),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().startswith('replay: 1 topics from')
        time.sleep(2.5)  # into the second pass
        processes.signal_group(proc, sig)
        out, err = proc.communicate(timeout=20)
    finally:
        processes.stop_group(proc)
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and err == ''
    published = [ln for ln in out.splitlines() if ln.startswith('replay: published')]
    assert len(published) == 1 and ' in 2 pass(es)' in published[0], out


@pytest.mark.parametrize(
    'sig,code,word', [(signal.SIGINT, 130, 'interrupted'), (signal.SIGTERM, 143, 'terminated')]
)
def test_run_experiment_interrupted_mid_run_stops_its_nodes_with_one_line(
    tmp_path, ros_domain, sig, code, word
):
    out = tmp_path / 'out'
    cmd = [
        sys.executable,
        str(RUN_EXPERIMENT),
        'smoke',
        '--controller',
        'smc',
        '--duration',
        '60',
        '--out',
        str(out),
    ]
    proc = processes.start(
        cmd,
        env=ros_env(ros_domain),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_status(out / 'smc' / 'status' / 'plant.json', 'running', min_t=0.3)
        processes.signal_group(proc, sig)  # Ctrl-C reaches the launcher, not its nodes
        _, err = proc.communicate(timeout=60)
    finally:
        processes.stop_group(proc)
    assert proc.returncode == code, err
    assert err.strip().splitlines() == [f'run_experiment: {word}; all nodes stopped']
    assert processes_mentioning(str(out)) == []
    stopped = (out / 'smc' / 'logs' / 'stop.json').read_text()
    assert '"recorder": "exit 0, ' in stopped and 'SIGKILL' not in stopped
    for log in (out / 'smc' / 'logs').glob('*.log'):
        assert 'Traceback' not in log.read_text(), log
    assert (out / 'smc' / 'bag' / 'metadata.yaml').is_file()
    assert not (out / 'report').exists()  # no report after an interrupt
