"""Start-up validation of the three nodes, run as ``ros2 run`` would.

Each case runs the installed executable ``lib/<pkg>/<exe>`` (found through the ament index, as ros2
run finds it) with ``--ros-args --params-file F`` in a subprocess on the test's own ROS domain
(localhost discovery) and asserts exit code 2 and exactly one line on stderr naming the parameter
(or
file), the bad value and what is accepted. The subprocesses run a few at a time (each is mostly
interpreter start-up). The pure params-file checker is tested in tests/test_params.py. The
recorder, whose options are its own command line, is held to the same: one line, exit 2, no bag
left.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
import re
import subprocess

from helpers import ros_env
import pytest
import yaml

from quad_ftc_experiment.config import paths

pytestmark = pytest.mark.node

EXE = {
    'controller': ('quad_ftc_control', 'controller_node'),
    'injector': ('quad_ftc_fault', 'injector_node'),
    'plant': ('quad_ftc_sim', 'plant_node'),
}


def params_text(node: str, params: dict) -> str:
    return yaml.safe_dump({node: {'ros__parameters': params}}, sort_keys=False)


# (id, node, params file text, regex the single stderr line must match)
CASES = [
    # --- controller ---
    (
        'ctl-gain',
        'controller',
        params_text('controller', {'k_s': [2.2, -2.5, 4.0]}),
        r'k_s=\(2\.2, -2\.5, 4\.0\) is invalid; accepted: three gains > 0',
    ),
    (
        'ctl-gamma',
        'controller',
        params_text('controller', {'gamma_s': [1.86, 0.0, 3.05]}),
        r'gamma_s=\(1\.86, 0\.0, 3\.05\) is invalid; accepted: three gains > 0',
    ),
    (
        'ctl-inertia',
        'controller',
        params_text('controller', {'inertia': [0.0134, -0.0131, 0.0254]}),
        r'inertia=\(0\.0134, -0\.0131, 0\.0254\) is invalid; accepted: three positive moments',
    ),
    (
        'ctl-inertia-len',
        'controller',
        params_text('controller', {'inertia': [0.0134, 0.0131]}),
        r'inertia=\[0\.0134, 0\.0131\] must be a list of 3 numbers',
    ),
    (
        'ctl-limits',
        'controller',
        params_text('controller', {'thrust_min': 9.0}),
        r'thrust_max=8\.0 is invalid; accepted: > thrust_min = 9\.0 N',
    ),
    (
        'ctl-qd',
        'controller',
        params_text('controller', {'q_desired_wxyz': [1.0, 0.1, 0.0, 0.0]}),
        r'q_desired_wxyz=\(1\.0, 0\.1, 0\.0, 0\.0\) is invalid; accepted: a unit quaternion',
    ),
    (
        'ctl-lambda-guard',
        'controller',
        params_text('controller', {'lambda_hat_min': 0.0}),
        r'lambda_hat_min=0\.0 is invalid; accepted: 0 < lambda_hat_min <= 1 <= lambda_hat_max',
    ),
    (
        'ctl-mode',
        'controller',
        params_text('controller', {'controller': 'no_such'}),
        r"unknown controller 'no_such'; registered: iifc, iifc_control_law, indi, oracle, pid",
    ),
    (
        'ctl-rate',
        'controller',
        params_text('controller', {'diagnostics_period': 0.0}),
        r'diagnostics_period=0\.0 is invalid; accepted: a number > 0 s',
    ),
    (
        'ctl-timeout',
        'controller',
        params_text('controller', {'imu_timeout_s': -1.0}),
        r'imu_timeout_s=-1\.0 is invalid; accepted: a number > 0 s',
    ),
    (
        'ctl-unknown',
        'controller',
        params_text('controller', {'ks': [1.0, 1.0, 1.0]}),
        r"unknown parameter\(s\) \['ks'\]; accepted: \[.*'k_s'",
    ),
    (
        'ctl-type',
        'controller',
        params_text('controller', {'rho0': 'large'}),
        r"rho0='large' must be a finite number",
    ),
    (
        'ctl-yaml',
        'controller',
        'controller:\n  ros__parameters:\n    k_s: [2.2, 2.5\n',
        r"params file '.*ctl-yaml\.yaml': invalid YAML at line \d+",
    ),
    (
        'ctl-mixed-list',
        'controller',
        'controller:\n  ros__parameters:\n    k_s: [2.2, 2.5, 4]\n',
        r'controller\.k_s=\[2\.2, 2\.5, 4\] is invalid; accepted: a non-empty list of one type',
    ),
    (
        'ctl-section-typo',
        'controller',
        params_text('controlr', {'k_s': [1.0, 1.0, 1.0]}),
        r"no section for node '/controller' \(sections: \['controlr'\]\); accepted: 'controller'",
    ),
    (
        'ctl-layout',
        'controller',
        'controller:\n  k_s: [1.0, 1.0, 1.0]\n',
        r'controller/k_s=\[1\.0, 1\.0, 1\.0\] is outside a ros__parameters mapping',
    ),
    # --- injector ---
    (
        'inj-rate',
        'injector',
        params_text('injector', {'publish_rate': 0.0}),
        r'publish_rate=0\.0 is invalid; accepted: a number > 0 \[Hz\]',
    ),
    (
        'inj-rate-type',
        'injector',
        params_text('injector', {'publish_rate': 'fast'}),
        r"publish_rate='fast' must be a finite number",
    ),
    (
        'inj-unknown',
        'injector',
        params_text('injector', {'rate': 5.0}),
        r"unknown parameter\(s\) \['rate'\]; accepted: \['publish_at_start', 'publish_rate', "
        r"'schedule_file', 'schedule_yaml'\]",
    ),
    (
        'inj-pattern',
        'injector',
        params_text(
            'injector', {'schedule_yaml': 'faults: [{rotor: 3, pattern: explode, start: 1.0}]'}
        ),
        r"fault entry 1: pattern='explode' is unknown; accepted: none, loe, loe_ramp",
    ),
    (
        'inj-lambda',
        'injector',
        params_text(
            'injector',
            {'schedule_yaml': 'faults: [{rotor: 3, pattern: loe, start: 1.0, lambda: 1.5}]'},
        ),
        r'fault entry 1 \(loe\): lambda=1\.5 must be in \(0, 1\]',
    ),
    (
        'inj-order',
        'injector',
        params_text(
            'injector',
            {
                'schedule_yaml': 'faults: [{rotor: 1, pattern: loe, start: 2.0, lambda: 0.9}, '
                '{rotor: 2, pattern: loe, start: 1.0, lambda: 0.9}]'
            },
        ),
        r'fault entry 2 \(loe\): start=1\.0 is before the previous entry start=2\.0; entries must '
        r'be in '
        r'ascending start order',
    ),
    (
        'inj-key',
        'injector',
        params_text(
            'injector',
            {'schedule_yaml': 'faults: [{rotor: 3, pattern: loe, start: 1.0, lamda: 0.9}]'},
        ),
        r"fault entry 1 \(loe\): unknown key\(s\) \['lamda'\]; accepted for loe",
    ),
    (
        'inj-schedule-yaml',
        'injector',
        None,  # schedule_file set below to a file with bad YAML
        r'fault schedule: invalid YAML',
    ),
    (
        'inj-schedule-missing',
        'injector',
        params_text('injector', {'schedule_file': '/nonexistent/s.yaml'}),
        r'fault schedule: cannot read /nonexistent/s\.yaml: No such file or directory',
    ),
    (
        'inj-yaml',
        'injector',
        'injector:\n  ros__parameters: {publish_rate: 50.0\n',
        r"params file '.*inj-yaml\.yaml': invalid YAML",
    ),
    # --- plant (validation is the plant node's; tested here) ---
    (
        'plant-rate',
        'plant',
        params_text('plant', {'plant_rate': 0.0}),
        r'plant: plant_rate=0\.0 is invalid; accepted: > 0 Hz',
    ),
    (
        'plant-control-rate',
        'plant',
        params_text('plant', {'control_rate': -500.0}),
        r'plant: control_rate=-500\.0 is invalid; accepted: a number > 0',
    ),
    (
        'plant-inertia',
        'plant',
        params_text('plant', {'inertia': [0.0134, 0.0, 0.0254]}),
        r'plant: inertia=\(0\.0134, 0\.0, 0\.0254\) is invalid; accepted: three positive moments',
    ),
    (
        'plant-limits',
        'plant',
        params_text('plant', {'thrust_min': 9.0}),
        r'plant: thrust_min/thrust_max=\(9\.0, 8\.0\) is invalid; accepted: 0 <= thrust_min < '
        r'thrust_max',
    ),
    (
        'plant-q0',
        'plant',
        params_text('plant', {'initial_attitude_wxyz': [0.9, 0.0, 0.0, 0.0]}),
        r'plant: initial_attitude_wxyz=\(0\.9, 0\.0, 0\.0, 0\.0\) is invalid; accepted: a unit '
        r'quaternion',
    ),
    (
        'plant-unknown',
        'plant',
        params_text('plant', {'inertai': [1.0, 1.0, 1.0]}),
        r"plant: unknown parameter\(s\) \['inertai'\]",
    ),
    (
        'plant-yaml',
        'plant',
        'plant:\n  ros__parameters:\n    inertia: [0.0134, 0.0131\n',
        r'params file .*plant-yaml\.yaml.*invalid YAML|plant-yaml\.yaml',
    ),
    (
        'plant-mixed-list',
        'plant',
        'plant:\n  ros__parameters:\n    inertia: [0.0134, 0.0131, 1]\n',
        r'inertia.*\[0\.0134, 0\.0131, 1\]',
    ),
]


def run_exe(
    node: str, params_file: Path, domain: int, timeout: float = 60.0
) -> subprocess.CompletedProcess:
    pkg, exe = EXE[node]
    cmd = [str(paths.executable(pkg, exe)), '--ros-args', '--params-file', str(params_file)]
    try:
        return subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=ros_env(domain),
            start_new_session=True,
        )
    except subprocess.TimeoutExpired as exc:  # the node started instead of failing: it was killed
        return subprocess.CompletedProcess(
            cmd,
            -9,
            exc.stdout or '',
            (exc.stderr or b'').decode() if isinstance(exc.stderr, bytes) else (exc.stderr or ''),
        )


@pytest.fixture(scope='module')
def results(tmp_path_factory):
    """Run every case once, four at a time; {case id: CompletedProcess}."""
    from quad_ftc_experiment.host import domains

    domain = domains.allocate(*domains.TEST_RANGE)
    d = tmp_path_factory.mktemp('startup')
    bad_schedule = d / 'bad_schedule.yaml'
    bad_schedule.write_text('faults:\n  - {rotor: 3, pattern: loe, start: 1.0, lambda: 0.9\n')
    jobs = {}
    for case_id, node, text, _ in CASES:
        if text is None:
            text = params_text('injector', {'schedule_file': str(bad_schedule)})
        f = d / f'{case_id}.yaml'
        f.write_text(text)
        jobs[case_id] = (node, f)
    try:
        with ThreadPoolExecutor(max_workers=4) as pool:
            futures = {
                cid: pool.submit(run_exe, node, f, domain, 20.0) for cid, (node, f) in jobs.items()
            }
            return {cid: fut.result() for cid, fut in futures.items()}
    finally:
        domains.release(domain)


@pytest.mark.parametrize(
    'case_id,node,pattern', [(c[0], c[1], c[3]) for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_start_is_one_line_error_and_exit_2(results, case_id, node, pattern, request):
    proc = results[case_id]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1, proc.stderr[-2000:]
    assert lines[0].startswith(f'{EXE[node][1]}: error: '), lines[0]
    assert re.search(pattern, lines[0]), lines[0]


# --- recorder: its own command line (no params file); a bad start is one line and exit 2 ---
RECORDER_CASES = [
    (
        'rec-exists',
        ['--output', '{existing}'],
        r'output .*existing exists already, not overwriting',
    ),
    (
        'rec-flush',
        ['--output', '{new}', '--flush-period', '0'],
        r'--depth >= 1, --flush-period > 0, --wait-timeout >= 0 required',
    ),
    (
        'rec-run-info',
        ['--output', '{new}', '--run-info', '/nonexistent/run_info.json'],
        r'--run-info /nonexistent/run_info\.json: .*No such file or directory',
    ),
    (
        'rec-run-info-json',
        ['--output', '{new}', '--run-info', '{bad_json}'],
        r'--run-info .*bad\.json: Expecting',
    ),
    (
        'rec-unwritable',
        ['--output', '{under_a_file}/bag'],
        r'cannot create the bag .*not_a_dir/bag: .*Not a directory',
    ),
]


@pytest.mark.parametrize(
    'case_id,argv,pattern', RECORDER_CASES, ids=[c[0] for c in RECORDER_CASES]
)
def test_bad_recorder_start_is_one_line_error_and_exit_2(
    case_id, argv, pattern, tmp_path, ros_domain
):
    (tmp_path / 'existing').mkdir()
    (tmp_path / 'bad.json').write_text('{"scenario": ')
    (tmp_path / 'not_a_dir').write_text('')
    where = {
        'existing': tmp_path / 'existing',
        'new': tmp_path / 'new_bag',
        'bad_json': tmp_path / 'bad.json',
        'under_a_file': tmp_path / 'not_a_dir',
    }
    cmd = [str(paths.executable('quad_ftc_experiment', 'recorder'))]
    cmd += [a.format(**where) for a in argv] + ['--ros-args', '-p', 'use_sim_time:=true']
    proc = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=60,
        env=ros_env(ros_domain),
        start_new_session=True,
    )
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1, proc.stderr[-2000:]
    assert lines[0].startswith('recorder: error: '), lines[0]
    assert re.search(pattern, lines[0]), lines[0]
    assert not (tmp_path / 'new_bag').exists()
