"""End-to-end tests of scripts/run_experiment.py: real processes, as ``ros2 run`` starts them.

Each test gives the launcher its own ROS domain (``QUAD_FTC_DOMAIN_ID``) and checks the process
table afterwards: no process whose command line mentions the run's output directory (every
node's params file and the bag live there) may survive the launcher.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
RUN_EXPERIMENT = ROOT / 'scripts' / 'run_experiment.py'
RECORDING = (ROOT / 'scripts' / 'hils' / 'recorder.py').is_file()
LAUNCHER_DOMAIN_ID = 100 + os.getpid() % 30   # away from conftest's 10..49 and the default 50..99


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


def launcher_env() -> dict:
    env = dict(os.environ)
    env['QUAD_FTC_DOMAIN_ID'] = str(LAUNCHER_DOMAIN_ID)
    return env


def test_smoke_scenario_runs_both_controllers_and_leaves_no_process(tmp_path):
    out = tmp_path / 'smoke'
    env = launcher_env()
    for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        env.pop(var, None)          # no profile of the user's: the launcher applies the rig's
    proc = subprocess.run([sys.executable, str(RUN_EXPERIMENT), 'smoke', '--out', str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert processes_mentioning(str(out)) == []
    summary = json.loads((out / 'summary.json').read_text())
    runs = {r['controller']: r for r in summary['runs']}
    assert sorted(runs) == ['iifc', 'smc']
    for ctl, r in runs.items():
        assert r['sim_time_s'] == 2.0
        assert r['final_attitude_error_deg'] < 1.0          # from 5 deg, with a 10 % LOE at 1 s
        params = yaml.safe_load((out / ctl / 'params' / 'controller.yaml').read_text())
        assert params['controller']['ros__parameters']['controller'] == ctl
        plant = yaml.safe_load((out / ctl / 'params' / 'plant.yaml').read_text())
        assert plant['plant']['ros__parameters']['duration'] == 2.0
        log = (out / ctl / 'logs' / 'plant.log').read_text()
        assert 'done t=2.000 s steps=1000' in log
        # the rig's Fast DDS profile reached the nodes: with its 50 ms heartbeat the controller
        # acknowledges the last IMU samples within a few heartbeats (with Fast DDS's default 3 s
        # heartbeat this took 1.2-2.9 s in 6 of 6 runs)
        assert '<nanosec>50000000</nanosec>' in (out / ctl / 'fastdds_profile.xml').read_text()
        acked = re.search(r'readers acknowledged /imu ([0-9.]+) s', log)
        assert acked and float(acked.group(1)) < 1.0, log[-600:]
        if RECORDING:
            assert (out / ctl / 'bag' / 'metadata.yaml').is_file()
            assert 'table1' in r
    assert f'output in {out}' in proc.stdout
    assert proc.stdout.count('final attitude error') == 2


def test_killed_node_fails_the_run_naming_it_and_leaves_no_orphans(tmp_path):
    out = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, str(RUN_EXPERIMENT), 'smoke', '--controller', 'smc',
                             '--duration', '120', '--out', str(out)],
                            cwd=ROOT, env=launcher_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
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
    if RECORDING:   # the recorder got SIGINT and closed its bag
        assert (out / 'smc' / 'bag' / 'metadata.yaml').is_file()


def test_unknown_scenario_and_bad_controller_are_one_line_errors(tmp_path):
    env = launcher_env()
    p1 = subprocess.run([sys.executable, str(RUN_EXPERIMENT), 'no_such_scenario'], cwd=ROOT, env=env,
                        capture_output=True, text=True, timeout=60)
    assert p1.returncode == 2 and "unknown scenario 'no_such_scenario'" in p1.stderr and 'paper' in p1.stderr
    p2 = subprocess.run([sys.executable, str(RUN_EXPERIMENT), 'smoke', '--controller', 'pid',
                         '--out', str(tmp_path / 'x')], cwd=ROOT, env=env, capture_output=True,
                        text=True, timeout=60)
    assert p2.returncode == 2 and "unknown controller(s) ['pid']" in p2.stderr


def test_launcher_killed_by_sigkill_leaves_no_orphans(tmp_path):
    out = tmp_path / 'launcher_killed'
    proc = subprocess.Popen([sys.executable, str(RUN_EXPERIMENT), 'smoke', '--controller', 'smc',
                             '--duration', '120', '--out', str(out)],
                            cwd=ROOT, env=launcher_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        line = ''
        while '[smc] sim t' not in line:
            assert time.monotonic() < deadline and proc.poll() is None, 'launcher never reported progress'
            line = proc.stdout.readline()
        assert len(processes_mentioning(str(out))) >= 3     # the nodes run in their own sessions
        os.kill(proc.pid, signal.SIGKILL)                   # no chance to clean up itself
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15                    # children get SIGTERM (PDEATHSIG)
        while processes_mentioning(str(out)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert processes_mentioning(str(out)) == []
    finally:
        for pid, _ in processes_mentioning(str(out)):
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
