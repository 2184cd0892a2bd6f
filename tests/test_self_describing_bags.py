"""Every bag carries its run's configuration, and the offline re-run reproduces every run of the
paper scenario from the bag alone (issue: self-describing bags). The README's scenario,
shortened to 1.5 s of sim time: seven runs through the node processes and the recorder, the rig
ones and the observer as printed included."""

import json
import subprocess
import sys

from helpers import ROOT, run_experiment
import pytest
import yaml

from quad_ftc_experiment.bags.reader import load_run

pytestmark = pytest.mark.e2e

RUNS = (
    'ideal/iifc',
    'ideal/iifc_control_law',
    'ideal/smc',
    'rig/iifc',
    'rig/iifc_control_law',
    'rig/smc',
    'rig_without_actuator_model/iifc',
)


def test_each_paper_run_is_reproduced_from_its_bag_within_1e_9_newton(tmp_path, ros_domain):
    out = tmp_path / 'paper'
    res = run_experiment(
        ['paper', '--duration', '1.5', '--jobs', '2', '--out', out, '--no-report'],
        ros_domain,
        timeout=400,
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    for name in RUNS:
        run_dir = out / name
        run = load_run(run_dir / 'bag')
        info = run.run_info
        assert info['scenario'] == 'paper' and info['controller'] == name.split('/')[1]
        # the registered controller the run flew (iifc_control_law is a registration of its own)
        assert (
            info['control_law']
            == info['parameters']['controller']['controller']
            == name.split('/')[1]
        )
        assert info['variant'] == name.split('/')[0] and info['seed'] == (
            0 if name.startswith('ideal') else 1
        )
        assert yaml.safe_load(info['scenario_yaml']) == yaml.safe_load(
            (ROOT / 'scenarios' / 'paper.yaml').read_text()
        )
        assert info['code_version'] not in ('', None)
        for node in ('plant', 'controller', 'injector'):  # what each node was given, complete
            given = yaml.safe_load((run_dir / 'params' / f'{node}.yaml').read_text())[node][
                'ros__parameters'
            ]
            assert info['parameters'][node] == given, (name, node)
        rerun = subprocess.run(
            [
                sys.executable,
                str(ROOT / 'scripts' / 'replay_bag.py'),
                str(run_dir / 'bag'),
                '--rerun-controller',
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        print(name, rerun.stdout.strip().splitlines()[-2:])
        assert rerun.returncode == 0, rerun.stdout + rerun.stderr
        assert (
            "the bag's run configuration" in rerun.stdout
            and 'OK (tolerance 1e-09 N)' in rerun.stdout
        )
        assert ' 0 rejected' in rerun.stdout or '(0 rejected)' in rerun.stdout
    rig = load_run(out / 'rig' / 'iifc' / 'bag').run_info['parameters']['controller']
    assert (
        rig['observer_regressor'] == 'actuator_model' and rig['actuator_time_constant'] == 0.0125
    )
    assert json.loads(json.dumps(rig)) == rig
