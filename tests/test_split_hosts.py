"""End-to-end tests of ``scripts/run_experiment.py --hosts split``: the controller in a network
namespace of its own, the plant, injector and recorder in the plant side's, DDS over the veth pair
between them (quad_ftc_experiment.host.netns).

Without the capabilities the launcher refuses in one line (simulated as root by dropping them from
the bounding set with ``setpriv``). As root: a short lockstep flight across the link is the local
one bit for bit; while a run goes every node is on its side, with no Fast DDS shared memory mapped;
and after a normal end, Ctrl-C or SIGTERM of the launcher and a node's death no namespace, link or
process of the run is left. The run's namespaces and links carry its ROS domain id
(``-d<domain>-``), which the ``ros_domain`` fixture holds for the test alone.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys

from helpers import (
    ROOT,
    RUN_EXPERIMENT,
    launch_until_stepping,
    processes_mentioning,
    ros_env,
    run_experiment,
)
import pytest
import yaml

from quad_ftc_experiment.analysis.compare import compare_runs
from quad_ftc_experiment.bags.reader import load_run
from quad_ftc_experiment.host import netns

pytestmark = pytest.mark.e2e

needs_caps = pytest.mark.skipif(
    bool(netns.missing_capabilities()) or shutil.which('ip') is None,
    reason='needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN) and iproute2 to make network namespaces',
)
SIDES = {'recorder': 'plant', 'injector': 'plant', 'plant': 'plant', 'controller': 'controller'}
NODE_OF_EXE = {
    'recorder': 'recorder',
    'injector_node': 'injector',
    'plant_node': 'plant',
    'controller_node': 'controller',
}


def left_behind(domain: int, out) -> dict:
    """The run's namespaces, the root namespace's links of the run, its processes still there."""
    links = subprocess.run(['ip', '-o', 'link'], capture_output=True, text=True).stdout
    return {
        'namespaces': [n for n in netns.namespace_names() if f'-d{domain}-' in n],
        'links': [ln for ln in links.splitlines() if f'{domain}-' in ln and ' qf' in ln],
        'processes': processes_mentioning(str(out)),
    }


NOTHING = {'namespaces': [], 'links': [], 'processes': []}


def test_without_the_capabilities_split_is_a_one_line_error(tmp_path, ros_domain):
    scenario = yaml.safe_load((ROOT / 'scenarios' / 'smoke.yaml').read_text())
    (tmp_path / 'split.yaml').write_text(yaml.safe_dump({**scenario, 'hosts': 'split'}))
    (tmp_path / 'bad.yaml').write_text(yaml.safe_dump({**scenario, 'hosts': 'cloud'}))
    prefix = [sys.executable, str(RUN_EXPERIMENT)]
    if not netns.missing_capabilities():  # root: take them away from the launcher's process
        prefix = ['setpriv', '--bounding-set', '-net_admin,-sys_admin', *prefix]
    for args in (['smoke', '--hosts', 'split'], [tmp_path / 'split.yaml']):
        out = tmp_path / 'out'
        proc = subprocess.run(
            [*prefix, *map(str, args), '--out', str(out)],
            cwd=ROOT,
            env=ros_env(ros_domain),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert proc.stderr.strip().splitlines() == [
            'run_experiment: error: --hosts split needs root or CAP_NET_ADMIN and CAP_SYS_ADMIN '
            '(network namespaces and a veth pair); run as root, or with --hosts local'
        ]
        assert not out.exists()  # refused before anything was made
    bad = run_experiment([tmp_path / 'bad.yaml'], ros_domain, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"run_experiment: error: {tmp_path / 'bad.yaml'}: hosts: 'cloud'; accepted: local, split"
    ]


@needs_caps
def test_split_lockstep_flight_is_the_local_one_and_leaves_nothing(tmp_path, ros_domain):
    common = ['smoke', '--controller', 'iifc', '--duration', '1.2', '--no-report']
    local = run_experiment([*common, '--out', tmp_path / 'local'], ros_domain, timeout=180)
    assert local.returncode == 0, local.stdout + local.stderr
    split = run_experiment(
        [*common, '--hosts', 'split', '--out', tmp_path / 'split'], ros_domain, timeout=180
    )
    assert split.returncode == 0, split.stdout + split.stderr
    assert left_behind(ros_domain, tmp_path / 'split') == NOTHING
    rows = compare_runs(tmp_path / 'split', tmp_path / 'local', faults=True)
    assert len(rows) >= 10 and [r for r in rows if not r.identical] == []
    # the fault at 1 s is in the compared flight
    assert load_run(tmp_path / 'split' / 'iifc' / 'bag').fault_times == [1.0]
    info = json.loads((tmp_path / 'split' / 'iifc' / 'run_info.json').read_text())
    hosts = info['hosts']
    assert hosts['mode'] == 'split' and hosts['sides'] == SIDES
    plant_addr, controller_addr = netns.subnet_for(ros_domain)
    assert hosts['addresses'] == {
        'plant': f'{plant_addr}/30',
        'controller': f'{controller_addr}/30',
    }
    assert load_run(tmp_path / 'split' / 'iifc' / 'bag').hosts == hosts
    local_hosts = load_run(tmp_path / 'local' / 'iifc' / 'bag').hosts
    assert local_hosts == {'mode': 'local', 'sides': dict.fromkeys(SIDES, 'local')}
    for side, address in (('plant', plant_addr), ('controller', controller_addr)):
        profile = (tmp_path / 'split' / 'iifc' / f'fastdds_profile_{side}.xml').read_text()
        assert f'<address>{address}</address>' in profile


def start_split_run(tmp_path, ros_domain, out) -> subprocess.Popen:
    """A long split run, returned once it is stepping (its first progress line)."""
    args = ['smoke', '--controller', 'smc', '--hosts', 'split', '--duration', '120', '--out', out]
    return launch_until_stepping(args, ros_domain, 'smc')


def node_processes(out) -> dict[str, int]:
    """``{node: pid}`` of the run's node processes (by executable)."""
    found = {}
    for pid, cmd in processes_mentioning(str(out)):
        exe = os.path.basename(cmd.split()[1] if 'python' in cmd.split()[0] else cmd.split()[0])
        if exe in NODE_OF_EXE:
            found[NODE_OF_EXE[exe]] = pid
    return found


def assert_on_their_sides(out, ros_domain: int, launcher_pid: int) -> None:
    topo = netns.SplitTopology(ros_domain, launcher_pid)
    inode = {
        side: f'net:[{os.stat(f"{netns.NETNS_DIR}/{name}").st_ino}]'
        for side, name in topo.namespaces.items()
    }
    pids = node_processes(out)
    assert sorted(pids) == sorted(SIDES)
    for node, pid in pids.items():
        assert os.readlink(f'/proc/{pid}/ns/net') == inode[SIDES[node]], node
        maps = open(f'/proc/{pid}/maps').read()
        assert '/dev/shm/fastrtps' not in maps, f'{node} maps Fast DDS shared memory'
    for side, name in topo.namespaces.items():
        links = subprocess.run(
            ['ip', '-n', name, '-o', 'link'], capture_output=True, text=True, check=True
        ).stdout
        names = sorted(ln.split(':')[1].strip().split('@')[0] for ln in links.splitlines())
        assert names == sorted(['lo', topo.interfaces[side]])


@needs_caps
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['ctrl-c', 'sigterm'])
def test_a_signalled_split_run_removes_namespaces_links_and_processes(tmp_path, ros_domain, sig):
    out = tmp_path / 'signalled'
    proc = start_split_run(tmp_path, ros_domain, out)
    try:
        assert_on_their_sides(out, ros_domain, proc.pid)
        os.kill(proc.pid, sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + sig, stdout + stderr
    assert left_behind(ros_domain, out) == NOTHING


@needs_caps
def test_a_node_dying_in_a_split_run_fails_it_and_leaves_nothing(tmp_path, ros_domain):
    out = tmp_path / 'killed'
    proc = start_split_run(tmp_path, ros_domain, out)
    try:
        os.kill(node_processes(out)['controller'], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, stdout + stderr
    assert "node 'controller' was killed by signal 9" in stderr
    assert left_behind(ros_domain, out) == NOTHING
    assert (out / 'smc' / 'bag' / 'metadata.yaml').is_file()  # the recorder closed its bag
