"""A scenario with variants (the paper's: each controller on the ideal and the rig plant profile)
runs every controller on every variant, keeps the bags apart and ends with one report holding a
column per (controller, variant) beside the paper's Table 1."""

import json

from helpers import processes_mentioning, run_experiment
import pytest
import yaml

pytestmark = pytest.mark.e2e

SCENARIO = {
    'description': 'variants: ideal and rig profiles, short',
    'duration': 0.6,
    'seed': 0,
    'controllers': ['iifc'],
    'record': True,
    'fault_schedule': {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 0.3, 'lambda': 0.9}]},
    'variants': {
        'ideal': {},
        'rig': {
            'seed': 1,
            'params_files': {'plant': ['plant_rig.yaml'], 'controller': ['controller_rig.yaml']},
        },
    },
}


def test_variants_run_apart_and_share_one_report(tmp_path, ros_domain):
    """Two variants, two jobs at a time, and the report: also the README's first command in
    small, so nothing prints a traceback (the report's figure workers, a fork pool, end quietly
    when the pool closes) and no process is left."""
    scenario = tmp_path / 'variants.yaml'
    scenario.write_text(yaml.safe_dump(SCENARIO))
    out = tmp_path / 'out'
    res = run_experiment([scenario, '--jobs', '2', '--out', out], ros_domain)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert 'Traceback' not in res.stdout + res.stderr, res.stderr[-3000:]
    assert processes_mentioning(str(out)) == []
    for variant in ('ideal', 'rig'):
        assert (out / variant / 'iifc' / 'bag' / 'metadata.yaml').is_file()
    summary = json.loads((out / 'summary.json').read_text())
    assert [r['variant'] for r in summary['runs']] == ['ideal', 'rig']
    metrics = json.loads((out / 'report' / 'metrics.json').read_text())
    assert set(metrics['runs']) == {'iifc-ideal', 'iifc-rig'}
    report = (out / 'report' / 'report.md').read_text()
    assert 'IIFC, held-thrust observer [ideal]: this run' in report
    assert 'IIFC, held-thrust observer [rig]: this run' in report
    # one panel per plant variant in the error-angle figure
    figure = out / 'report' / 'fig_error_angle_by_variant.png'
    assert figure.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert metrics['figures']['overlay']['error_angle_by_variant'] == figure.name
    # noise and lag make the rig flight differ from the ideal one
    ideal = metrics['runs']['iifc-ideal']['table1'][0]['value']
    rig = metrics['runs']['iifc-rig']['table1'][0]['value']
    assert rig > 10 * ideal
