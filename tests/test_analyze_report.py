"""analyze_bag.py, the command, on a synthetic run of both controllers: report, metrics.json and
every figure (integration tier: it draws 18 figures, tens of seconds)."""

import json
import math
import subprocess
import sys

from helpers import ROOT
import numpy as np
from numpy.testing import assert_allclose
import pytest
from synthetic_flight import synthetic_flight

from quad_ftc_experiment.analysis import metrics
from quad_ftc_experiment.bags.run_info import CONTROLLER_KEY
from quad_ftc_experiment.bags.writer import write_bag

pytestmark = pytest.mark.integration


def check_paper_rows_end_the_summary(report: str) -> None:
    """The paper's two rows follow the runs, as the paper prints them (Table 1)."""
    summary = report.split('## Summary')[1].split('## Table 1')[0]
    assert summary.index('| smc | - |') < summary.index('| paper: Proposed controller |')
    for row in (
        '| paper: Proposed controller | Table 1 | 7° / 22° | 0.7350° / 2.1701° | 3 s / >10 s |',
        '| paper: Standard SMC | Table 1 | 15° / 25° | 2.0677° / 3.7611° | 8 s / >10 s |',
    ):
        assert row in summary


def test_analyze_two_controllers_report_metrics_and_figures(tmp_path):
    run_dir = tmp_path / 'paperlike_run'
    truth = {}
    for c in ('iifc', 'smc'):
        t, pitch, msgs = synthetic_flight(c)
        write_bag(run_dir / c / 'bag', msgs, custom_data={CONTROLLER_KEY: c})
        truth[c] = (t, pitch)
    proc = subprocess.run(
        [sys.executable, str(ROOT / 'scripts' / 'analyze_bag.py'), str(run_dir)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = (run_dir / 'report.md').read_text()
    doc = json.loads((run_dir / 'metrics.json').read_text())
    assert set(doc['runs']) == {'iifc', 'smc'}
    for c, (t, pitch) in truth.items():
        r = doc['runs'][c]
        assert r['fault_times'] == [5.0, 12.0]  # read from fault/schedule
        assert r['attitude_error_source'].startswith('ground truth')
        true_rows = {row['name']: row for row in r['table1']}
        a, k = (2.0, 1.5) if c == 'iifc' else (6.0, 0.3)
        assert_allclose(true_rows['1st MAX offset']['value'], a / 2, rtol=1e-6)  # the truth
        rows = {row['name']: row for row in r['table1_measured']}  # the measurement
        assert list(rows) == list(metrics.ROW_NAMES)
        # pitch is the largest axis (roll is half of it): MAX = a (the onset sample)
        assert_allclose(rows['1st MAX offset']['value'], a, rtol=1e-6)
        # error angle ~ sqrt(1.25) * pitch (roll = pitch / 2): enters the 1 deg band at
        # ln(sqrt(1.25) a) / k after the fault (small-angle closed form)
        rt = rows['1st Regulating time']['value']
        assert abs(rt - math.log(a * math.sqrt(1.25)) / k) < 0.05, (c, rt)
        assert rows['1st RMS errors']['window'] == [10.0, 12.0]
        assert rows['2nd RMS errors']['window'] == [17.0, 20.0]
        m = (t >= 10.0) & (t <= 12.0)
        assert_allclose(
            rows['1st RMS errors']['value'], np.sqrt(np.mean(pitch[m] ** 2)), rtol=1e-6
        )
    for c in ('iifc', 'smc'):
        assert f'{metrics.PAPER_TABLE1[c]["1st RMS errors"][2]}' in report
    assert (
        report.index('## Summary')
        < report.index('## Table 1, from the ground truth')
        < report.index('## Table 1, from the measured attitude')
    )
    # the summary: one row per run, truth values, then the measured MAX offsets (a / 2 and a,
    # above)
    assert '| iifc | - | 1.00° / 1.00° |' in report and '| 2.00° / 2.00° |' in report
    assert '| smc | - | 3.00° / 3.00° |' in report and '| 6.00° / 6.00° |' in report
    check_paper_rows_end_the_summary(report)
    truth_part, measured_part = report.split('## Table 1, from the measured attitude')
    assert '| 1st MAX offset | 1.00° | 7° | 3.00° | 15° |' in truth_part
    assert '| 1st MAX offset | 2.00° | 7° | 6.00° | 15° |' in measured_part
    for d in metrics.definitions():
        assert d in report
    assert 'faults at 5 s, 12 s (from `fault/schedule`)' in report
    pngs = sorted(p.name for p in run_dir.glob('*.png'))
    for name in (
        'fig_iifc_attitude_euler.png',
        'fig_iifc_attitude_quaternion.png',
        'fig_iifc_omega_tilde.png',
        'fig_iifc_rotor_thrusts.png',
        'fig_iifc_rotor_speeds.png',
        'fig_iifc_e_omega.png',
        'fig_iifc_lambda_hat.png',
        'fig_iifc_z.png',
        'fig_smc_attitude_euler.png',
        'fig_smc_rotor_speeds.png',
        'fig_overlay_attitude_euler.png',
        'fig_overlay_error_angle.png',
    ):
        assert name in pngs, pngs
        data = (run_dir / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000
        assert f']({name})' in report
    assert 'fig_smc_lambda_hat.png' not in pngs  # no observer in SMC runs
