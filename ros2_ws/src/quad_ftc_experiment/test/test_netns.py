"""Plumbing without ROS: quad_ftc_experiment.host.netns (``run_experiment --hosts split``): the
names and addresses of a run's two sides, the capability check, the sides' Fast DDS profile, what
run_info and the bag record; as root, that the topology is made and removed (also when the block
fails, and a killed launcher's by the next one) and that a launcher child runs in its side's
namespace."""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest

from quad_ftc_experiment.bags import run_info
from quad_ftc_experiment.host import fastdds_profile, netns
from quad_ftc_experiment.runner.launcher import Child

pytestmark = pytest.mark.unit

MAX_PID = 4194304  # /proc/sys/kernel/pid_max's ceiling on 64-bit Linux
needs_caps = pytest.mark.skipif(
    bool(netns.missing_capabilities()),
    reason='needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN) to make network namespaces',
)


def test_every_domain_has_its_own_link_local_30_with_the_two_sides_on_it():
    subnets = set()
    for domain in range(233):
        plant, controller = map(ipaddress.IPv4Address, netns.subnet_for(domain))
        net = ipaddress.IPv4Network(f'{plant}/30', strict=False)
        assert net.subnet_of(ipaddress.IPv4Network('169.254.0.0/16'))
        # neither the network nor the broadcast address; not RFC 3927's reserved first or last /24
        assert {plant, controller} == set(net.hosts())
        assert 1 <= plant.packed[2] <= 254
        subnets.add(net)
    assert len(subnets) == 233
    with pytest.raises(ValueError):
        netns.subnet_for(233)


def test_names_are_unique_per_run_and_interfaces_fit_ifnamsiz():
    runs = [netns.SplitTopology(d, p) for d in (0, 99, 232) for p in (1, 4242, MAX_PID)]
    names = [n for t in runs for n in (*t.namespaces.values(), *t.interfaces.values())]
    assert len(set(names)) == len(names) == 4 * len(runs)
    assert max(len(n) for t in runs for n in t.interfaces.values()) <= 15
    topo = netns.SplitTopology(7, 123)
    assert topo.namespaces == {'plant': 'qfh-123-d7-plant', 'controller': 'qfh-123-d7-ctl'}
    assert all(netns.NAME_RE.match(n) for n in topo.namespaces.values())
    assert topo.to_dict()['addresses'] == {
        'plant': '169.254.1.29/30',
        'controller': '169.254.1.30/30',
    }


def test_missing_capabilities_reads_the_effective_set(tmp_path, monkeypatch):
    monkeypatch.delenv(netns.ENV_FORCE_MISSING, raising=False)
    status = tmp_path / 'status'
    both = (1 << 12) | (1 << 21)
    for eff, missing in (
        (0x1FFFEFFFFFF, []),
        (both, []),
        (1 << 12, ['CAP_SYS_ADMIN']),
        (1 << 21, ['CAP_NET_ADMIN']),
        (0, ['CAP_NET_ADMIN', 'CAP_SYS_ADMIN']),
    ):
        status.write_text(f'Name:\tx\nCapPrm:\t{both:016x}\nCapEff:\t{eff:016x}\n')
        assert netns.missing_capabilities(str(status)) == missing, hex(eff)
    monkeypatch.setenv(netns.ENV_FORCE_MISSING, '1')
    assert netns.missing_capabilities(str(status)) == ['CAP_NET_ADMIN', 'CAP_SYS_ADMIN']


def test_split_profile_has_one_udp_transport_on_the_address_and_no_builtin_ones(tmp_path):
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ElementTree.fromstring(fastdds_profile.profile_text(interface_address='169.254.1.5'))
    descriptors = root.findall('p:transport_descriptors/p:transport_descriptor', ns)
    assert len(descriptors) == 1
    assert descriptors[0].findtext('p:type', namespaces=ns) == 'UDPv4'
    assert [a.text for a in descriptors[0].findall('p:interfaceWhiteList/p:address', ns)] == [
        '169.254.1.5'
    ]
    participant = root.find('p:participant', ns)
    assert participant.get('is_default_profile') == 'true'
    assert participant.findtext('p:rtps/p:useBuiltinTransports', namespaces=ns) == 'false'
    used = participant.findtext('p:rtps/p:userTransports/p:transport_id', namespaces=ns)
    assert used == descriptors[0].findtext('p:transport_id', namespaces=ns)
    # the writers' heartbeat stays; the local profile has no transport at all
    assert root.find('p:data_writer', ns) is not None
    local = ElementTree.fromstring(fastdds_profile.profile_text())
    assert [child.tag.split('}')[1] for child in local] == ['data_writer']
    # a split side replaces the user's profile (it could let the sides use shared memory)
    env = {var: '/user/profile.xml' for var in fastdds_profile.ENV_VARS}
    assert fastdds_profile.apply(dict(env), path=tmp_path / 'l.xml') == '/user/profile.xml'
    got = fastdds_profile.apply(env, path=tmp_path / 's.xml', interface_address='169.254.1.6')
    assert got == str(tmp_path / 's.xml') and env[fastdds_profile.ENV_VARS[0]] == got
    assert '<address>169.254.1.6</address>' in Path(got).read_text()


def test_hosts_record_goes_into_the_bag_and_back():
    names = ['recorder', 'injector', 'controller', 'plant']
    record = netns.hosts_record(netns.SplitTopology(3, 99), names)
    assert record['mode'] == 'split'
    assert record['sides'] == {
        'recorder': 'plant',
        'injector': 'plant',
        'controller': 'controller',
        'plant': 'plant',
    }
    assert record['namespaces']['controller'] == 'qfh-99-d3-ctl'
    info = {'scenario': 'smoke', 'seed': 0, 'hosts': record}
    entries = run_info.run_info_entries(info)
    assert run_info.decode_hosts(entries) == record
    # the run configuration's copy when the key is missing; None for a bag from before
    del entries[run_info.HOSTS_KEY]
    assert run_info.decode_hosts(entries) == record
    local = netns.hosts_record(None, names)
    assert local == {'mode': 'local', 'sides': dict.fromkeys(names, 'local')}
    assert run_info.decode_hosts(run_info.run_info_entries({'seed': 0})) is None
    assert run_info.HOSTS_KEY not in run_info.run_info_entries({'seed': 0})


def _ours(pid: int) -> list[str]:
    return [n for n in netns.namespace_names() if n.startswith(f'{netns.PREFIX}-{pid}-')]


def _interfaces(namespace: str) -> set[str]:
    out = subprocess.run(
        ['ip', '-n', namespace, '-o', 'link'], capture_output=True, text=True, check=True
    ).stdout
    return {line.split(':')[1].strip().split('@')[0] for line in out.splitlines()}


def _udp_across(topo: netns.SplitTopology) -> None:
    """A datagram from the plant's side reaches the controller's address (over the veth)."""
    port = 47000 + topo.domain_id
    recv = (
        'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); '
        f's.bind(("{topo.addresses["controller"]}", {port})); s.settimeout(10); '
        'print(s.recvfrom(64)[0].decode())'
    )
    send = (
        'import socket, time; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n'
        'for _ in range(50):\n'
        f'    s.sendto(b"across", ("{topo.addresses["controller"]}", {port})); time.sleep(0.1)'
    )
    exec_in = ['ip', 'netns', 'exec']
    receiver = subprocess.Popen(
        [*exec_in, topo.namespaces['controller'], sys.executable, '-c', recv],
        stdout=subprocess.PIPE,
        text=True,
    )
    sender = subprocess.Popen([*exec_in, topo.namespaces['plant'], sys.executable, '-c', send])
    try:
        assert receiver.communicate(timeout=20)[0].strip() == 'across'
    finally:
        sender.kill()
        sender.wait()


@needs_caps
def test_topology_is_made_and_removed_also_when_the_block_fails():
    pid = os.getpid()
    with pytest.raises(RuntimeError, match='inside'):
        with netns.split_topology(201) as topo:
            assert sorted(_ours(pid)) == sorted(topo.namespaces.values())
            for side, name in topo.namespaces.items():
                assert _interfaces(name) == {'lo', topo.interfaces[side]}
                addr = subprocess.run(
                    ['ip', '-n', name, '-o', '-4', 'addr', 'show', topo.interfaces[side]],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
                assert f'{topo.addresses[side]}/30' in addr
            _udp_across(topo)
            raise RuntimeError('inside')
    assert _ours(pid) == []
    links = subprocess.run(['ip', '-o', 'link'], capture_output=True, text=True).stdout
    assert topo.interfaces['plant'] not in links and topo.interfaces['controller'] not in links


@needs_caps
def test_a_dead_launchers_namespaces_are_removed_by_the_next_one_a_live_ones_kept():
    dead = subprocess.Popen([sys.executable, '-c', 'pass'])
    dead.wait()  # its pid no longer runs
    stale = netns.SplitTopology(202, dead.pid)
    live = netns.SplitTopology(203, os.getpid())
    try:
        netns.create(stale)
        netns.create(live)
        removed = netns.remove_stale()
        assert sorted(removed) == sorted(stale.namespaces.values())
        assert _ours(dead.pid) == []
        assert sorted(_ours(os.getpid())) == sorted(live.namespaces.values())
    finally:
        netns.remove(stale)
        netns.remove(live)
    assert _ours(os.getpid()) == []


@needs_caps
def test_a_child_runs_in_its_sides_namespace(tmp_path):
    script = 'import os; print(os.readlink("/proc/self/ns/net"))'
    with netns.split_topology(204) as topo:
        child = Child('controller', [sys.executable, '-c', script], tmp_path / 'c.log')
        child.namespace = topo.namespaces['controller']
        child.start(dict(os.environ), tmp_path)
        assert child.proc.wait(timeout=30) == 0
        child.reader.join(timeout=5)
        inode = os.stat(f'{netns.NETNS_DIR}/{child.namespace}').st_ino
        assert list(child.tail) == [f'net:[{inode}]']
        assert f'net:[{inode}]' != os.readlink('/proc/self/ns/net')
