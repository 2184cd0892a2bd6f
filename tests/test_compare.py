"""quad_ftc_experiment.analysis.compare (``scripts/compare_runs.py``) and
bag_io.bag_sequence_gaps: two recordings are the same flight exactly when every decoded topic
has the same stamps and values; a single changed number, a missing sample or a shorter run is
found (and a shorter run passes with ``--prefix``). Synthetic bags, no DDS."""

from __future__ import annotations

import json

import numpy as np
import pytest
from table_stream import SCHEDULE, make_messages

from quad_ftc_experiment.analysis.compare import compare_runs, main
from quad_ftc_experiment.bags.writer import write_bag

pytestmark = pytest.mark.unit


def _run_dir(root, steps=200, edit=None, skip=None, repeat=None):
    """A launcher-like output directory with one run bag ``ideal/iifc/bag`` of ``steps`` control
    steps; ``repeat``: (topic, step, edit or None) records that message a second time (a
    re-send), edited."""
    import copy

    from std_msgs.msg import String

    msgs = [('fault/schedule', 0, String(data=json.dumps(SCHEDULE)))]
    for i, t in enumerate(np.arange(steps) * 0.002):
        for name, m in make_messages(i, float(t)).items():
            if skip == (name, i):
                continue
            if edit is not None and edit[0] == name and edit[1] == i:
                edit[2](m)
            msgs.append((name, int(round(t * 1e9)), m))
            if repeat is not None and repeat[:2] == (name, i):
                again = copy.deepcopy(m)
                if repeat[2] is not None:
                    repeat[2](again)
                msgs.append((name, int(round(t * 1e9)) + 1000, again))
    write_bag(root / 'ideal' / 'iifc' / 'bag', msgs, namespace='')
    return root


def test_the_same_recording_twice_is_identical(tmp_path):
    a, b = _run_dir(tmp_path / 'a'), _run_dir(tmp_path / 'b')
    rows = compare_runs(a, b)
    assert rows and all(r.identical for r in rows)
    assert {'imu', 'rotors/thrust_cmd', 'ground_truth/odometry'} <= {r.topic for r in rows}
    assert main([str(a), str(b)]) == 0


def test_one_changed_number_is_found_with_its_time(tmp_path, capsys):
    def nudge(m):
        m.effort[2] = float(np.nextafter(m.effort[2], np.inf))  # one ulp of one rotor's thrust

    a = _run_dir(tmp_path / 'a')
    b = _run_dir(tmp_path / 'b', edit=('rotors/thrust_cmd', 150, nudge))
    bad = [r for r in compare_runs(a, b) if not r.identical]
    assert [r.topic for r in bad] == ['rotors/thrust_cmd']
    assert 't = 0.300000 s' in bad[0].detail
    assert main([str(a), str(b)]) == 1
    assert 'DIFFERENT rotors/thrust_cmd' in capsys.readouterr().out


def test_a_re_sent_sample_counts_once_only_when_it_repeats_its_values(tmp_path):
    def nudge(m):
        m.angular_velocity.x = float(np.nextafter(m.angular_velocity.x, np.inf))

    a = _run_dir(tmp_path / 'a')
    resent = _run_dir(tmp_path / 'resent', repeat=('imu', 40, None))
    assert all(r.identical for r in compare_runs(resent, a))
    changed = _run_dir(tmp_path / 'changed', repeat=('imu', 40, nudge))
    bad = [r for r in compare_runs(changed, a) if not r.identical]
    assert [r.topic for r in bad] == ['imu']
    assert bad[0].detail.startswith('A: omega of a repeated stamp t = 0.080000 s')
    bad = [r for r in compare_runs(a, changed) if not r.identical]
    assert bad[0].detail.startswith('B: ')


def test_a_missing_sample_and_a_shorter_run(tmp_path):
    a = _run_dir(tmp_path / 'a')
    gap = _run_dir(tmp_path / 'gap', skip=('imu', 77))
    assert [r.topic for r in compare_runs(a, gap) if not r.identical] == ['imu']
    short = _run_dir(tmp_path / 'short', steps=120)
    assert not all(r.identical for r in compare_runs(short, a))
    assert all(
        r.identical for r in compare_runs(short, a, prefix=True)
    )  # the same flight, shorter
    assert not all(r.identical for r in compare_runs(short, gap, prefix=True))


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    assert main([str(tmp_path / 'empty'), str(tmp_path)]) == 2
    assert 'neither a bag nor a directory with run bags' in capsys.readouterr().err
    a = _run_dir(tmp_path / 'a')
    (tmp_path / 'none').mkdir()
    rows = compare_runs(a, tmp_path / 'none')
    assert len(rows) == 1 and not rows[0].identical and 'missing' in rows[0].detail


def test_sequence_gaps_come_from_the_bags_metadata(tmp_path):
    """bag_io.bag_sequence_gaps (what run_experiment --jobs checks, and the report warns about):
    the recorder's per-topic counts from metadata.yaml, zero counts left out; {} when the bag
    has none."""
    from quad_ftc_experiment.bags.reader import bag_sequence_gaps, load_run, sequence_gaps
    from quad_ftc_experiment.bags.run_info import SEQUENCE_GAPS_KEY, encode_by_topic

    write_bag(
        tmp_path / 'gappy',
        [('imu', 0, make_messages(0, 0.0)['imu'])],
        custom_data={SEQUENCE_GAPS_KEY: encode_by_topic({'/imu': 3, '/clock': 0})},
    )
    assert bag_sequence_gaps(tmp_path / 'gappy') == {'/imu': 3}
    assert sequence_gaps(load_run(tmp_path / 'gappy').metadata) == {'/imu': 3}
    write_bag(tmp_path / 'clean', [('imu', 0, make_messages(0, 0.0)['imu'])])
    assert bag_sequence_gaps(tmp_path / 'clean') == {}
    assert bag_sequence_gaps(tmp_path / 'missing') == {}
