"""A scenario with variants (the paper's: each controller on the ideal and the rig plant profile) runs
every controller on every variant, keeps the bags apart and ends with one report holding a column per
(controller, variant) beside the paper's Table 1."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = {
    'description': 'variants: ideal and rig profiles, short', 'duration': 0.6, 'seed': 0,
    'controllers': ['iifc'], 'record': True,
    'fault_schedule': {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 0.3, 'lambda': 0.9}]},
    'variants': {'ideal': {}, 'rig': {'seed': 1, 'params_files': {'plant': ['plant_rig.yaml'],
                                                                   'controller': ['controller_rig.yaml']}}},
}


def test_variants_run_apart_and_share_one_report(tmp_path):
    scenario = tmp_path / 'variants.yaml'
    scenario.write_text(yaml.safe_dump(SCENARIO))
    out = tmp_path / 'out'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'run_experiment.py'), str(scenario),
                          '--out', str(out)], capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    for variant in ('ideal', 'rig'):
        assert (out / variant / 'iifc' / 'bag' / 'metadata.yaml').is_file()
    summary = json.loads((out / 'summary.json').read_text())
    assert [r['variant'] for r in summary['runs']] == ['ideal', 'rig']
    metrics = json.loads((out / 'report' / 'metrics.json').read_text())
    assert set(metrics['runs']) == {'iifc-ideal', 'iifc-rig'}
    report = (out / 'report' / 'report.md').read_text()
    assert 'IIFC, proposed [ideal]: this run' in report and 'IIFC, proposed [rig]: this run' in report
    # noise and lag make the rig flight differ from the ideal one
    ideal = metrics['runs']['iifc-ideal']['table1'][0]['value']
    rig = metrics['runs']['iifc-rig']['table1'][0]['value']
    assert rig > 10 * ideal


def _launcher():
    sys.path.insert(0, str(ROOT / 'scripts'))
    from hils import launcher
    return launcher


def test_paper_scenario_plans_five_runs_with_the_remedy_taken_away_once():
    """The README's first command: iifc and smc on both profiles, and iifc with the commanded-thrust
    regressor on the rig (issue: rig realism, point 6). ``--controller`` narrows every variant."""
    launcher = _launcher()
    scenario = launcher.load_scenario('paper')
    variants = launcher.scenario_variants(scenario)
    plan = [(name, c) for name, sc in variants
            for c in launcher.variant_controllers(sc, list(scenario['controllers']), False)]
    assert plan == [('ideal', 'iifc'), ('ideal', 'smc'), ('rig', 'iifc'), ('rig', 'smc'),
                    ('rig_commanded', 'iifc')]
    by_name = dict(variants)
    assert by_name['rig_commanded']['nodes']['controller']['observer_regressor'] == 'commanded'
    assert by_name['rig_commanded']['params_files'] == by_name['rig']['params_files']
    assert by_name['rig_commanded']['seed'] == by_name['rig']['seed']
    only_smc = [(name, c) for name, sc in variants for c in launcher.variant_controllers(sc, ['smc'], True)]
    assert only_smc == [('ideal', 'smc'), ('rig', 'smc')]


def test_variant_controllers_must_be_known(tmp_path):
    launcher = _launcher()
    bad = dict(SCENARIO, variants={'rig': {'controllers': ['pid']}})
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(launcher.LaunchError, match=r"variant 'rig': controllers must be .*'pid'"):
        launcher.load_scenario(str(path))
