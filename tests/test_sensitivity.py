"""The sensitivity study (quad_ftc_experiment.sweep.sensitivity): the factors applied to a
profile's parameters as the spec says, Sobol indices of a function whose indices are known in
closed form, the one-line refusals of a bad spec, and the command end to end on a tiny study (two
factors, N = 2: eight flights) whose rows are the headless flights of the same parameters."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from helpers import ROOT
import numpy as np
import pytest
import yaml

from quad_ftc_experiment.sweep.sensitivity import (
    SensitivitySpecError,
    apply_factors,
    load_spec,
    sample_cases,
    samples,
    sobol_indices,
)

SPEC = ROOT / 'scenarios' / 'sensitivity' / 'rig_table1.yaml'


def tiny_spec(tmp_path, **changes) -> dict:
    """rig_table1 on two factors, the iifc alone, N = 2, a shorter flight."""
    doc = yaml.safe_load(SPEC.read_text())
    doc['factors'] = {k: doc['factors'][k] for k in ('motor_lag_scale', 'command_delay_steps')}
    doc['sweep']['controllers'] = {'iifc': {'controller': 'iifc'}}
    doc['sweep']['duration'] = {'after_last_fault': 1.0}
    doc['sweep']['success']['recovery_within_s'] = 0.8
    doc['sweep']['fault']['onset_s'] = [0.5]
    doc['sweep']['second_fault']['after_s'] = [0.5]
    doc['n'] = 2
    doc['metrics'] = ['max_offset_1_deg', 'max_offset_2_deg']  # (no RMS window in 2 s)
    doc.update(changes)
    path = tmp_path / 'tiny.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.unit
def test_a_scale_multiplies_every_parameter_it_sets_and_an_integer_floors():
    factors = {
        'lag': {'bounds': [0.25, 2.0], 'kind': 'scale', 'sets': {'plant': ['a', 'b']}},
        'bias': {'bounds': [0.0, 3.0], 'kind': 'scale', 'sets': {'plant': ['v']}},
        'delay': {'bounds': [0.0, 3.0], 'kind': 'integer', 'sets': {'plant': ['n']}},
    }
    params = {'plant': {'a': 0.0125, 'b': 0.025, 'v': [0.0017, -0.0009, 0.0005], 'n': 1}}
    got = apply_factors(params, factors, [2.0, 0.5, 2.999])
    assert got['plant'] == {'a': 0.025, 'b': 0.05, 'v': [0.00085, -0.00045, 0.00025], 'n': 2}
    assert params['plant']['n'] == 1  # the profile's values are not changed
    with pytest.raises(SensitivitySpecError, match="plant has no parameter 'x'"):
        apply_factors(params, {'f': {**factors['lag'], 'sets': {'plant': ['x']}}}, [1.0])


@pytest.mark.integration
def test_the_indices_of_a_linear_function_are_its_variance_shares(tmp_path):
    """Y = 3 x1 + x2 with x1, x2 uniform on their bounds: S1 = ST = the share of each term's
    variance, a^2 (hi - lo)^2 / 12 over their sum."""
    spec = load_spec(str(tiny_spec(tmp_path, n=1024)), tmp_path / 'out')
    x = samples(spec)
    (lo1, hi1), (lo2, hi2) = spec['factors']['motor_lag_scale']['bounds'], [0.0, 3.0]
    var1, var2 = 9 * (hi1 - lo1) ** 2 / 12, (hi2 - lo2) ** 2 / 12
    rows = [
        {'controller': 'iifc', 'sample': float(i), 'status': 'ok', 'max_offset_1_deg': y}
        for i, y in enumerate(3 * x[:, 0] + x[:, 1])
    ]
    spec['metrics'] = ['max_offset_1_deg']
    s = sobol_indices(spec, x, rows)['iifc']['max_offset_1_deg']
    assert s['motor_lag_scale']['S1'] == pytest.approx(var1 / (var1 + var2), abs=0.03)
    assert s['command_delay_steps']['ST'] == pytest.approx(var2 / (var1 + var2), abs=0.03)
    assert len(x) == 1024 * (2 + 2)
    # the cases: one per sample, the integer factor in their parameters its floor
    small = {**spec, 'n': 16}
    xs, cases = sample_cases(small)
    assert len(cases) == len(xs) == 16 * (2 + 2)
    delays = [c['parameters']['plant']['command_delay_steps'] for c in cases]
    assert delays == [int(v) for v in np.floor(xs[:, 1])] and set(delays) == {0, 1, 2}


@pytest.mark.unit
@pytest.mark.parametrize(
    'changes, message',
    [
        ({'n': 3}, 'n=3 is invalid; accepted: a power of two'),
        (
            {'factors': {'f': {'bounds': [1, 0], 'kind': 'scale', 'sets': {'plant': ['seed']}}}},
            'bounds=[1, 0]',
        ),
        (
            {'factors': {'f': {'bounds': [0, 1], 'kind': 'log', 'sets': {'plant': ['seed']}}}},
            "kind='log'",
        ),
        (
            {'metrics': ['max_offset_1_deg', 'rms_1_deg']},
            'metrics: rms_1_deg has no value: its window starts 5 s after the fault and the '
            'flight gives it 0.5 s',
        ),
    ],
)
def test_a_bad_spec_is_a_one_line_error(tmp_path, changes, message):
    with pytest.raises(
        SensitivitySpecError, match=message.replace('[', r'\[').replace(']', r'\]')
    ):
        load_spec(str(tiny_spec(tmp_path, **changes)), tmp_path / 'out')


@pytest.mark.e2e
def test_the_command_flies_every_sample_and_writes_the_indices(tmp_path):
    from quad_ftc_experiment.sweep.case import fly_headless
    from quad_ftc_experiment.sweep.table import read_rows

    path, out = tiny_spec(tmp_path), tmp_path / 'study'
    res = subprocess.run(
        [
            sys.executable,
            str(ROOT / 'scripts' / 'sensitivity.py'),
            path,
            '--workers',
            '2',
            '--out',
            out,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    _columns, rows = read_rows(out / 'cases.csv')
    assert len(rows) == 2 * (2 + 2) and all(r['status'] == 'ok' for r in rows)
    # a row is the headless flight of its sample's parameters
    spec = load_spec(str(path), tmp_path / 'again')
    _x, cases = sample_cases(spec)
    by_id = {r['case_id']: r for r in rows}
    expected = fly_headless(cases[3])
    assert by_id[cases[3]['case_id']]['max_offset_1_deg'] == pytest.approx(
        expected['max_offset_1_deg'], rel=1e-12
    )
    saved = json.loads((out / 'sobol.json').read_text())
    first = saved['indices']['iifc']['max_offset_1_deg']
    assert set(first) == {'motor_lag_scale', 'command_delay_steps'}
    assert all(math.isfinite(v['ST']) for v in first.values())
    assert '| motor_lag_scale |' in (out / 'report.md').read_text()
    assert (out / 'fig_sobol_iifc.png').stat().st_size > 5000
    assert np.isfinite(expected['max_offset_1_deg'])
    # --reanalyse: the same indices from the rows, without flying (in this process: no workers)
    from quad_ftc_experiment.sweep.sensitivity import main

    assert main([str(path), '--out', str(out), '--reanalyse']) == 0
    assert json.loads((out / 'sobol.json').read_text()) == saved


@pytest.mark.unit
def test_controllers_keeps_some_of_the_specs_controllers_and_refuses_others(tmp_path):
    from quad_ftc_experiment.sweep.sensitivity import keep_controllers

    spec = load_spec(str(SPEC), tmp_path / 'out')
    assert list(spec['sweep'].controllers) == ['iifc', 'smc', 'pid', 'indi', 'oracle']
    keep_controllers(spec, 'pid,oracle')
    spec['n'] = 2
    _x, cases = sample_cases(spec)
    assert sorted({c['axes']['controller'] for c in cases}) == ['oracle', 'pid']
    with pytest.raises(SensitivitySpecError, match='unknown lqr; the spec has pid, oracle'):
        keep_controllers(spec, 'pid,lqr')
