"""End-to-end tests of the launcher with the link node (a scenario's ``link:`` key or
``run_experiment --link FILE``): with a link of pure delay and with 10 % Bernoulli loss both
ways the lockstep flight is the local one without a link, bit for bit (every decoded topic,
stamp for stamp, a re-sent sample's repetitions included), also with ``--hosts split`` (the link
node on the plant's side); the bag says what the link did (``link/events``: each relayed and
lost message) and was configured to do (run_info parameters, ``<run>/params/link.yaml``); a link
with nothing impaired starts no link node; a bad link key is a one-line error; nothing is left
running, after a normal end, Ctrl-C or the link node's death (which fails the run naming it).
A short smoke flight (1.2 s, the fault at 1 s in it) keeps them quick.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal

from helpers import (
    ROOT,
    launch_until_stepping,
    processes_mentioning,
    run_experiment,
    write_scenario,
)
import pytest
import yaml

from quad_ftc_experiment.analysis.compare import compare_runs
from quad_ftc_experiment.bags.reader import bag_dir_and_mcap, iter_mcap_tolerant, load_run
from quad_ftc_experiment.host import netns

pytestmark = pytest.mark.e2e

COMMON = ['--controller', 'iifc', '--duration', '1.2', '--no-report']
DELAY_S = 0.002  # each way [s wall]
DELAY = {'imu': {'delay_s': DELAY_S}, 'thrust_cmd': {'delay_s': DELAY_S}}
LOSSY = {'loss_model': 'bernoulli', 'loss_prob': 0.1}
LOSS = {'seed': 3, 'imu': dict(LOSSY), 'thrust_cmd': dict(LOSSY)}
RESEND_MARGIN_S = 0.05  # config.scenario.LINK_RESEND_MARGIN_S, restated: the test's own number


@pytest.fixture(scope='module')
def baseline(tmp_path_factory):
    """The local flight without a link, once for the module (on a domain of its own)."""
    from quad_ftc_experiment.host import domains

    out = tmp_path_factory.mktemp('link_run') / 'local'
    domain = domains.allocate(*domains.TEST_RANGE)
    try:
        proc = run_experiment(['smoke', *COMMON, '--out', out], domain, timeout=180)
    finally:
        domains.release(domain)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def link_events(run_dir) -> dict:
    """``{topic: [(stamp_ns, delay, drawn_delay), ...]}`` of the bag's link/events (NaN delay:
    lost)."""
    from quad_ftc_common.conversions import ns_from_stamp

    _bag, mcap = bag_dir_and_mcap(run_dir / 'iifc' / 'bag')
    out: dict = {}
    for topic, _type, _log, msg, _raw in iter_mcap_tolerant(mcap):
        if topic.rstrip('/').endswith('link/events'):
            delay, drawn, _received, _seq = msg.position
            out.setdefault(msg.header.frame_id, []).append(
                (ns_from_stamp(msg.header.stamp), delay, drawn)
            )
    return out


def assert_same_flight(run_dir, baseline) -> None:
    rows = compare_runs(run_dir, baseline, faults=True)
    assert len(rows) >= 10 and [r for r in rows if not r.identical] == []
    assert load_run(run_dir / 'iifc' / 'bag').fault_times == [1.0]  # the fault is in it


def linked_run(tmp_path, name, domain, link: dict, *extra):
    """A run with ``--link`` of ``link``; its directory, wall time [s] and run_info."""
    link_file = tmp_path / f'{name}.yaml'
    link_file.write_text(yaml.safe_dump(link))
    out = tmp_path / name
    proc = run_experiment(
        ['smoke', *COMMON, '--link', link_file, *extra, '--out', out], domain, timeout=300
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'through the link node' in proc.stdout
    assert processes_mentioning(str(out)) == []
    return out, wall_of(out), json.loads((out / 'iifc' / 'run_info.json').read_text())


def offered_reliability(bag_dir) -> dict:
    """``{topic: {reliability of each offered QoS profile}}`` of a bag's metadata.yaml."""
    meta = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    out = {}
    for entry in meta['topics_with_message_count']:
        md = entry['topic_metadata']
        out[md['name']] = {p['reliability'] for p in md['offered_qos_profiles']}
    return out


def wall_of(out) -> float:
    return json.loads((out / 'summary.json').read_text())['runs'][0]['wall_s']


def assert_link_configured(out, info, flat: dict, resend_s: float) -> None:
    """run_info and the params files say what the link was configured to do."""
    params = info['parameters']
    for key, value in flat.items():
        assert params['link'][key] == value, key
    assert params['plant']['lockstep_resend_s'] == pytest.approx(resend_s, abs=1e-9)
    written = yaml.safe_load((out / 'iifc' / 'params' / 'link.yaml').read_text())
    nested = written['link']['ros__parameters']
    for key, value in flat.items():
        prefix, _, name = key.partition('.')
        assert (nested[prefix][name] if name else nested[key]) == value, key
    assert load_run(out / 'iifc' / 'bag').run_info['parameters']['link'] == params['link']


def flat(link: dict) -> dict:
    out = {}
    for key, value in link.items():
        if isinstance(value, dict):
            out.update({f'{key}.{k}': v for k, v in value.items()})
        else:
            out[key] = value
    return out


def test_a_delaying_link_flies_the_local_flight_and_records_each_message(
    tmp_path, ros_domain, baseline
):
    out, wall, info = linked_run(tmp_path, 'delay', ros_domain, DELAY)
    assert_same_flight(out, baseline)
    assert_link_configured(out, info, flat(DELAY), 2 * DELAY_S + RESEND_MARGIN_S)
    assert info['hosts']['sides']['link'] == 'local'
    run = load_run(out / 'iifc' / 'bag')
    events = link_events(out)
    # every imu the plant sent crossed the link, every command the plant got came over it
    assert len(events['imu']) == run.counts['imu']
    assert len(events['rotors/thrust_cmd']) == run.counts['rotors/thrust_cmd']
    for topic, rows in events.items():
        for _stamp, delay, drawn in rows:
            assert drawn == pytest.approx(DELAY_S, abs=1e-12) and delay >= drawn - 1e-9, topic
    print(f'wall time: local {wall_of(baseline):.1f} s, delay link {wall:.1f} s')


def test_a_lossy_best_effort_link_flies_the_local_flight_each_loss_recovered_by_a_re_send(
    tmp_path, ros_domain, baseline
):
    """With ``--control-qos best_effort`` (every endpoint of imu and rotors/thrust_cmd best
    effort, as the bag's offered QoS says): a loss is not retransmitted, the lockstep re-send
    recovers it."""
    out, wall, info = linked_run(
        tmp_path, 'loss', ros_domain, LOSS, '--control-qos', 'best_effort'
    )
    assert_same_flight(out, baseline)
    assert_link_configured(out, info, flat(LOSS), RESEND_MARGIN_S)
    params = info['parameters']
    assert {params[n]['control_qos'] for n in ('plant', 'controller', 'link')} == {'best_effort'}
    run = load_run(out / 'iifc' / 'bag')
    offered = offered_reliability(out / 'iifc' / 'bag')
    assert offered['/imu'] == offered['/rotors/thrust_cmd'] == {'best_effort'}
    assert offered['/control/torque_cmd'] == {'reliable'}  # the other topics keep theirs
    events = link_events(out)
    lost = {t: sum(math.isnan(d) for _s, d, _dr in rows) for t, rows in events.items()}
    assert min(lost.values()) >= 1, lost  # both directions lost messages
    imu_stamps = len(set(run['imu'].ns))
    resent = run.counts['imu'] - imu_stamps  # the recorded repetitions of a sample
    assert resent >= lost['imu'] + lost['rotors/thrust_cmd']  # one re-send per loss at least
    assert len(events['imu']) == run.counts['imu']
    delivered = len(events['rotors/thrust_cmd']) - lost['rotors/thrust_cmd']
    assert delivered == run.counts['rotors/thrust_cmd']
    # each loss costs about one re-send period of wall time (0.05 s here), far from the default
    # half second (which would add resent * 0.5 s)
    assert wall - wall_of(baseline) < resent * 0.25, (wall, wall_of(baseline), resent)
    print(
        f'wall time: local {wall_of(baseline):.1f} s, 10 % loss both ways {wall:.1f} s '
        f'({lost} lost, {resent} re-sends)'
    )


def test_a_real_time_run_over_the_link_is_reproduced_headless_from_its_records(
    tmp_path, ros_domain
):
    """Real time across a link that delays both ways (more than a period of round trip, so every
    answer is late), jitters the commands and loses 10 % of the samples: the run's flight, from
    the plant's latch record and the bag's link events (quad_ftc_experiment.analysis.
    realtime_replay), is the recorded ground truth."""
    from quad_ftc_experiment.analysis.realtime_replay import replay_run

    link = {
        'seed': 3,
        'imu': {'delay_s': 0.001, **LOSSY},
        'thrust_cmd': {'delay_s': 0.001, 'jitter_s': 0.0005},
    }
    out, _wall, info = linked_run(tmp_path, 'realtime', ros_domain, link, '--realtime')
    assert info['parameters']['plant']['time_mode'] == 'realtime'
    replay = replay_run(out / 'iifc')
    record, events = replay['record'], link_events(out)
    lost = sorted(round(s * 1e-9 * 500) for s, d, _dr in events['imu'] if math.isnan(d))
    assert lost and set(lost) <= set(record.unstepped)  # the lost samples were never stepped
    assert record.late  # late answers acted (how many depends on the host)
    # bit for bit: each sample given as the node gives it (stamp time, renormalised q)
    assert replay['max_q_error'] == 0.0 and replay['max_omega_error_rad_s'] == 0.0, replay
    print(
        f'real time over the link: {record.steps} deadlines, {len(record.missed)} missed, '
        f'{len(record.late)} late answers acted, {len(record.unstepped)} samples unstepped; '
        f'replay error q {replay["max_q_error"]:.1e}, omega {replay["max_omega_error_rad_s"]:.1e}'
    )


def test_a_link_with_nothing_impaired_starts_no_link_node(tmp_path, ros_domain, baseline):
    doc = yaml.safe_load((ROOT / 'scenarios' / 'smoke.yaml').read_text())
    doc['link'] = {'seed': 4, 'imu': {'delay_s': 0.0}}
    path = write_scenario(tmp_path, 'bypass', doc)
    out = tmp_path / 'bypass'
    proc = run_experiment([path, *COMMON, '--out', out], ros_domain, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'through the link node' not in proc.stdout
    info = json.loads((out / 'iifc' / 'run_info.json').read_text())
    assert 'link' not in info['parameters'] and 'link' not in info['hosts']['sides']
    assert info['parameters']['plant']['lockstep_resend_s'] == 0.5  # today's default
    assert not (out / 'iifc' / 'logs' / 'link.log').exists()
    assert_same_flight(out, baseline)


def test_a_bad_link_key_is_a_one_line_error(tmp_path, ros_domain):
    doc = yaml.safe_load((ROOT / 'scenarios' / 'smoke.yaml').read_text())
    bad_file = tmp_path / 'bad_link.yaml'
    bad_link = {'thrust_cmd': {'loss_model': 'bernoulli', 'loss_prob': 1.5}}
    bad_file.write_text(yaml.safe_dump(bad_link))
    cases = [
        (
            [write_scenario(tmp_path, 'typo', {**doc, 'link': {'imu': {'delay': 0.1}}})],
            "link: unknown key(s) ['imu.delay']; accepted: plant_prefix",
        ),
        (
            [write_scenario(tmp_path, 'neg', {**doc, 'link': {'imu': {'delay_s': -0.001}}})],
            'link: imu.delay_s=-0.001 is invalid; accepted: a number >= 0 [s]',
        ),
        (
            ['smoke', '--link', bad_file],
            f'--link {bad_file}: link: thrust_cmd.loss_prob=1.5 is invalid; accepted: a '
            f'probability in [0, 1]',
        ),
    ]
    for args, message in cases:
        out = tmp_path / 'out'
        proc = run_experiment([*args, *COMMON, '--out', out], ros_domain, timeout=120)
        assert proc.returncode == 2, proc.stdout + proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('run_experiment: error: '), lines
        assert message in lines[0]
        assert not out.exists()  # refused before anything ran


needs_caps = pytest.mark.skipif(
    bool(netns.missing_capabilities()) or shutil.which('ip') is None,
    reason='needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN) and iproute2 to make network namespaces',
)


@needs_caps
def test_split_hosts_with_a_lossy_link_fly_the_local_flight(tmp_path, ros_domain, baseline):
    out, wall, info = linked_run(tmp_path, 'split_loss', ros_domain, LOSS, '--hosts', 'split')
    assert_same_flight(out, baseline)
    hosts = info['hosts']
    assert hosts['mode'] == 'split'
    assert hosts['sides'] == {
        'recorder': 'plant',
        'injector': 'plant',
        'link': 'plant',
        'controller': 'controller',
        'plant': 'plant',
    }
    assert [n for n in netns.namespace_names() if f'-d{ros_domain}-' in n] == []
    events = link_events(out)
    assert min(sum(math.isnan(d) for _s, d, _dr in rows) for rows in events.values()) >= 1
    local = wall_of(baseline)
    print(f'wall time: local {local:.1f} s, split with 10 % loss both ways {wall:.1f} s')


def start_linked_run(tmp_path, ros_domain, out):
    """A long run through a lossy link, returned once it is stepping (its first progress line)."""
    link_file = tmp_path / 'loss.yaml'
    link_file.write_text(yaml.safe_dump(LOSS))
    args = ['smoke', '--controller', 'iifc', '--duration', '120', '--no-report']
    return launch_until_stepping(args + ['--link', link_file, '--out', out], ros_domain, 'iifc')


@pytest.mark.parametrize('how', ['ctrl-c', 'link-dies'])
def test_a_signalled_or_failed_linked_run_stops_the_link_node_and_leaves_nothing(
    tmp_path, ros_domain, how
):
    out = tmp_path / how
    proc = start_linked_run(tmp_path, ros_domain, out)
    try:
        links = [pid for pid, cmd in processes_mentioning(str(out)) if 'link_node' in cmd]
        assert len(links) == 1  # the link node runs, as one child of its own
        if how == 'ctrl-c':
            os.kill(proc.pid, signal.SIGINT)
        else:
            os.kill(links[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert processes_mentioning(str(out)) == []
    if how == 'ctrl-c':
        assert proc.returncode == 130, stdout + stderr
        ended = json.loads((out / 'iifc' / 'logs' / 'stop.json').read_text())['children']
        assert 'after SIGINT' in ended['link'], ended
    else:
        assert proc.returncode == 1, stdout + stderr
        assert "node 'link' was killed by signal 9" in stderr
    assert (out / 'iifc' / 'logs' / 'link.log').read_text().count('loss bernoulli') == 2
