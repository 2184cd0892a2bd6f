"""``scripts/sweep.py`` on Dask (headless cases): the same table from 1 and from 2 LocalCluster
workers and from an external scheduler with its workers (started and stopped here), each equal to
the cases flown one by one in this process without Dask; resume after a Ctrl-C that leaves no
worker behind; a case that raises is recorded and the others finish. Worker processes, no DDS:
tier ``integration``."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from helpers import ROOT
import pytest
import yaml

from quad_ftc_experiment.sweep.case import run_case
from quad_ftc_experiment.sweep.spec import generate_cases, load_spec
from quad_ftc_experiment.sweep.table import read_rows, result_key

pytestmark = pytest.mark.integration

SWEEP = ROOT / 'scripts' / 'sweep.py'

SMALL = {
    'description': 'test: both profiles, both controllers, two rotors, two severities, 2 s of '
    'flight',
    'base_scenario': 'paper',
    'duration': {'after_last_fault': 1.5},
    'plant_profiles': {
        'ideal': {'params_files': {'plant': ['plant.yaml'], 'controller': ['controller.yaml']}},
        'rig': {'variant': 'rig'},
    },
    'controllers': {'iifc': {'controller': 'iifc'}, 'smc': {'controller': 'smc'}},
    'fault': {'pattern': 'loe', 'rotor': [3], 'lambda': [0.6, 1.0], 'onset_s': 0.5},
    'seeds': [1, 2],
    'success': {'recovery_within_s': 1.0},
}


def write_spec(tmp_path, doc, name):
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def sweep(*args, timeout=180, **kwargs):
    return subprocess.run(
        [sys.executable, str(SWEEP), *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def in_process(spec_path) -> set:
    """The rows of every case, flown one after the other here, without Dask."""
    return {result_key(run_case(c)) for c in generate_cases(load_spec(str(spec_path)))}


def table(out: Path) -> list[dict]:
    return read_rows(out / 'cases.csv')[1]


def descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                ppid = int(Path('/proc', entry, 'stat').read_text().rsplit(')', 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def alive(pid: int) -> bool:
    try:
        state = Path('/proc', str(pid), 'stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def test_two_workers_give_the_table_of_the_cases_flown_one_by_one(tmp_path):
    """(One worker is the same engine with one process: the external-scheduler test below flies
    its cases on other workers again.)"""
    spec = write_spec(tmp_path, SMALL, 'small')
    two = sweep(spec, '--workers', 2, '--out', tmp_path / 'two')
    assert two.returncode == 0, two.stderr[-3000:]
    assert 'LocalCluster, 2 worker processes x 1 thread' in two.stderr
    rows_two = table(tmp_path / 'two')
    # ideal: 2 controllers x 2 lambdas, once (no noise); rig: the same x 2 seeds
    assert len(rows_two) == 4 + 8
    expected = in_process(spec)
    assert {result_key(r) for r in rows_two} == expected
    assert all(r['status'] == 'ok' for r in rows_two)
    import pyarrow.parquet as pq

    parquet = pq.read_table(tmp_path / 'two' / 'cases.parquet').to_pylist()
    assert {result_key(r) for r in parquet} == expected
    report = (tmp_path / 'two' / 'report.md').read_text()
    figures = [
        line.split('](')[1].rstrip(')') for line in report.splitlines() if line.startswith('![')
    ]
    assert {
        'fig_max_error_rig.png',
        'fig_success_rig.png',
        'fig_difference_rig.png',
        'fig_lambda_star.png',
    } <= set(figures)
    assert all((tmp_path / 'two' / f).stat().st_size > 5000 for f in figures)


def test_a_sweep_through_an_external_scheduler_gives_the_same_rows(tmp_path):
    doc = {
        **SMALL,
        'plant_profiles': {'rig': {'variant': 'rig'}},
        'seeds': [4],
        'fault': {**SMALL['fault'], 'rotor': [2], 'lambda': [0.7]},
    }
    spec = write_spec(tmp_path, doc, 'external')
    sched_file = tmp_path / 'scheduler.json'
    procs = []

    def start(*args, name):
        log = open(tmp_path / f'{name}.log', 'w')
        procs.append(
            subprocess.Popen(
                [sys.executable, '-m', *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )

    try:
        start(
            'distributed.cli.dask_scheduler',
            '--host',
            '127.0.0.1',
            '--port',
            '0',
            '--no-dashboard',
            '--scheduler-file',
            sched_file,
            name='scheduler',
        )
        deadline = time.monotonic() + 30
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        import json

        address = json.loads(sched_file.read_text())['address']
        start(
            'distributed.cli.dask_worker',
            address,
            '--nworkers',
            '1',
            '--nthreads',
            '1',
            '--no-dashboard',
            name='worker',
        )
        res = sweep(spec, '--scheduler', address, '--out', tmp_path / 'out', '--no-report')
        assert res.returncode == 0, res.stderr[-3000:]
        assert f'external scheduler {address}' in res.stderr
        rows = table(tmp_path / 'out')
        assert len(rows) == 2 and {r['controller'] for r in rows} == {'iifc', 'smc'}
        assert {result_key(r) for r in rows} == in_process(spec)
        assert all(p.poll() is None for p in procs), (
            'the sweep must leave a cluster it did not start running'
        )
    finally:
        group = {p.pid: descendants(p.pid) for p in procs}
        for p in procs:
            os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    time.sleep(0.5)
    left = [pid for pids in group.values() for pid in pids if alive(pid)]
    assert left == [], f'processes of the test cluster still alive: {left}'


def test_a_sweep_interrupted_by_ctrl_c_stops_its_workers_and_resumes_where_it_stopped(tmp_path):
    doc = {
        **SMALL,
        'plant_profiles': {'rig': {'variant': 'rig'}},
        'controllers': {'iifc': {'controller': 'iifc'}},
        'duration': {'after_last_fault': 5.5},
        'seeds': [1, 2, 3, 4],
        'fault': {**SMALL['fault'], 'rotor': [1, 2], 'lambda': [0.5]},
    }
    spec = write_spec(tmp_path, doc, 'resume')
    out = tmp_path / 'out'
    proc = subprocess.Popen(
        [
            sys.executable,
            str(SWEEP),
            str(spec),
            '--workers',
            '1',
            '--out',
            str(out),
            '--no-report',
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    journal = out / 'cases.csv'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 3:  # header + 2 rows
            break
        time.sleep(0.02)
    workers = descendants(proc.pid)
    assert workers, 'no worker processes seen'
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-3000:]
    assert 'interrupted' in err and '--resume' in err
    time.sleep(0.5)
    assert [p for p in workers if alive(p)] == [], 'worker processes left behind after Ctrl-C'
    first = table(out)
    assert 2 <= len(first) < 8, len(first)
    res = sweep(spec, '--workers', 1, '--out', out, '--resume', '--no-report')
    assert res.returncode == 0, res.stderr[-3000:]
    assert f'({len(first)} done before, {8 - len(first)} to fly' in res.stderr
    rows = table(out)
    assert sorted(r['case_id'] for r in rows) == sorted({r['case_id'] for r in rows})
    assert len(rows) == 8
    assert {result_key(r) for r in rows} == in_process(spec)
    again = sweep(spec, '--out', out, '--no-report')
    assert again.returncode == 2 and '--resume' in again.stderr  # never overwritten silently


def test_a_case_that_raises_is_recorded_and_the_others_finish(tmp_path):
    doc = {
        **SMALL,
        'plant_profiles': {'rig': {'variant': 'rig'}},
        'seeds': [1],
        'controllers': {
            'iifc': {'controller': 'iifc'},
            'broken': {'controller': 'smc', 'k_s': [-2.2, 2.5, 4.0]},
        },
    }  # K_s must be > 0
    spec = write_spec(tmp_path, doc, 'failing')
    res = sweep(spec, '--workers', 2, '--out', tmp_path / 'out')
    assert res.returncode == 1, res.stderr[-3000:]
    assert '2 errors' in res.stderr
    rows = table(tmp_path / 'out')
    broken = [r for r in rows if r['controller'] == 'broken']
    assert len(broken) == 2 and all(
        r['status'] == 'error' and 'k_s' in r['message'] and r['success'] is False for r in broken
    )
    good = [r for r in rows if r['controller'] == 'iifc']
    assert len(good) == 2 and all(r['status'] == 'ok' for r in good)
    assert {result_key(r) for r in rows} == in_process(spec)
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '## Errors' in report and broken[0]['case_id'] in report


def test_a_link_sweep_flies_its_link_axes_and_reports_the_margin_and_the_loss_map(tmp_path):
    doc = {
        **SMALL,
        'plant_profiles': {'ideal': SMALL['plant_profiles']['ideal']},
        'controllers': {'iifc': {'controller': 'iifc'}},
        'fault': {**SMALL['fault'], 'lambda': [0.6]},
        'link': {'delay_s': [0.0, 0.004], 'loss': [0.0, 0.2]},
        'seeds': [1],
    }
    spec = write_spec(tmp_path, doc, 'linked')
    refused = sweep(spec, '--through-ros', '--out', tmp_path / 'ros')
    assert refused.returncode == 2 and 'headless only' in refused.stderr, refused.stderr[-3000:]
    assert len(refused.stderr.strip().splitlines()) == 1 and not (tmp_path / 'ros').exists()
    res = sweep(spec, '--workers', 1, '--out', tmp_path / 'out')
    assert res.returncode == 0, res.stderr[-3000:]
    rows = table(tmp_path / 'out')
    assert {(r['link_delay_s'], r['link_loss'], r['link_loss_model']) for r in rows} == {
        (0.0, 0.0, 'none'),
        (0.004, 0.0, 'none'),
        (0.0, 0.2, 'bernoulli'),
        (0.004, 0.2, 'bernoulli'),
    }
    assert {result_key(r) for r in rows} == in_process(spec)
    # the pure delay at 0 is the lockstep flight: the same row as the spec without a link
    unlinked = write_spec(tmp_path, {k: v for k, v in doc.items() if k != 'link'}, 'unlinked')
    (plain,) = [run_case(c) for c in generate_cases(load_spec(str(unlinked)))]
    (zero,) = [r for r in rows if r['link_delay_s'] == 0.0 and r['link_loss'] == 0.0]
    for key in ('max_error_deg', 'recovery_time_s', 'final_error_deg', 'success'):
        assert zero[key] == plain[key], key
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '## Link: delay margin' in report and '## Link: loss map' in report
    assert (tmp_path / 'out' / 'fig_loss_map_ideal_both_jitter0ms.png').stat().st_size > 5000
