"""The conformance kit end to end: it passes the example controller package
(examples/my_controller, run as a plain script with the venv's python, no build) through the
pytest fixture and through the command line in a namespace, and rejects each deliberately broken
node of tests/conform_fixtures/broken_controller.py naming the rule it breaks. No process of the
controller's is left behind. Short flights (2 s of sim time, the faults at 0.8 s and 1.4 s)."""

from __future__ import annotations

import json
import subprocess
import sys

from helpers import ROOT, processes_mentioning, ros_env
import pytest

from quad_ftc_experiment.conform.kit import assert_conforms

pytest_plugins = ['quad_ftc_experiment.conform.pytest_plugin']
pytestmark = pytest.mark.e2e

EXAMPLE = ROOT / 'examples' / 'my_controller' / 'my_controller' / 'hover_node.py'
BROKEN = ROOT / 'tests' / 'conform_fixtures' / 'broken_controller.py'
SHORT = {
    'duration_s': 2.0,
    'fault_times_s': (0.8, 1.4),
    'hold_s': 0.5,
    'resend_at_s': 0.3,
    'answer_timeout_s': 1.5,
    'first_sample_timeout_s': 8.0,
}
SAMPLES = 1000  # 2 s at 500 Hz: the samples the plant steps (the final one is not)


def test_the_example_controller_passes_every_rule_and_gets_table1(conformance):
    report = conformance([sys.executable, EXAMPLE], **SHORT)
    assert_conforms(report)
    assert report.rule('one_answer_per_sample').details['samples'] == SAMPLES
    repeated = report.rule('resend_repeated').details['repeated']
    assert len(repeated) == 1 and repeated[0] >= 300_000_000  # provoked at t >= resend_at_s
    assert [row['name'] for row in report.table1] == [
        '1st MAX offset',
        '2nd MAX offset',
        '1st Regulating time',
        '2nd Regulating time',
        '1st RMS errors',
        '2nd RMS errors',
    ]
    assert [row['fault_time'] for row in report.table1[:2]] == [0.8, 1.4]
    saved = json.loads((report.out / 'report.json').read_text())
    assert saved['passed'] is True and len(saved['rules']) == 8
    assert (report.bag / 'metadata.yaml').is_file()
    assert processes_mentioning(str(EXAMPLE)) == []


BREACHES = [
    ('twice', 'one_answer_per_sample', 't=0.000000000 s (0 ns): 2 answer(s) to 1 delivery'),
    ('own_clock', 'sample_stamps', "answers stamped with no sample's stamp"),
    ('early', 'quiet_before_first_sample', 'the first stamped t=0.000000000 s'),
    ('silent', 'answer_within_timeout', 'no rotors/thrust_cmd for the IMU sample at t=0.000'),
    ('nan', 'finite_thrusts', 't=0.100000000 s (100000000 ns): effort [nan, nan, nan, nan]'),
    ('best_effort', 'qos', 'best effort, volatile (the table: reliable, volatile)'),
]


@pytest.mark.parametrize(
    'fault, rule, evidence', [pytest.param(*case, id=case[0]) for case in BREACHES]
)
def test_a_broken_controller_is_rejected_naming_the_rule(conformance, fault, rule, evidence):
    # each breach shows in the first samples (or before them): a shorter flight and time-outs
    # (a best-effort command publisher never matches the plant: no need to wait long for it)
    quick = {
        **SHORT,
        'duration_s': 1.0,
        'fault_times_s': (0.4, 0.7),
        'resend_at_s': 0.2,
        'hold_s': 0.3,
        'answer_timeout_s': 0.8,
        'first_sample_timeout_s': 3.0 if fault == 'best_effort' else 6.0,
    }
    report = conformance([sys.executable, BROKEN, fault], **quick)
    print('\n'.join(report.lines()))
    assert not report.passed
    got = report.rule(rule)
    assert got.status == 'fail', got.line()
    assert evidence in got.evidence
    assert processes_mentioning(str(BROKEN)) == []


def test_the_command_line_in_a_namespace_exits_0_with_a_line_per_rule(tmp_path, ros_domain):
    out = tmp_path / 'kit'
    cmd = [
        sys.executable,
        str(ROOT / 'scripts' / 'conform.py'),
        '--out',
        str(out),
        '--namespace',
        'conf',
        '--duration',
        '2',
        '--faults-at',
        '0.8,1.4',
        '--hold',
        '0.5',
        '--resend-at',
        '0.3',
        '--',
        sys.executable,
        str(EXAMPLE),
        '--ros-args',
        '-r',
        '__ns:=/conf',
    ]
    proc = subprocess.run(
        cmd, cwd=ROOT, env=ros_env(ros_domain), capture_output=True, text=True, timeout=180
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith('PASS ')]
    assert len(lines) == 8, proc.stdout
    assert '/conf/my_controller: subscribes to /conf/imu, publishes' in proc.stdout
    assert json.loads((out / 'report.json').read_text())['passed'] is True
    assert processes_mentioning(str(EXAMPLE)) == []
