"""``scripts/calibrate.py --bag`` end to end: a short identification flight of a plant with known
non-default parameters (tests/calibration_flight.py) is fitted back.

The tolerances of issue 23 (motor lags within 10 %, delay exact, thrust scale within 3 %, gyro
noise within 20 %) hold, and each is explained by the fit's own uncertainty: every fitted value is
within 4 of its reported standard deviations of the truth (the uncertainty is honest), and 4
standard deviations are well inside the tolerance (the flight is informative enough for it).
docs/calibration.md has the numbers and a longer study."""

import io
import json
from pathlib import Path
import subprocess
import sys

from calibration_flight import TRUE_PLANT, write_flight_bag
from helpers import write_scenario
import numpy as np
import pytest
import yaml

from quad_ftc_experiment.config import scenario as sc

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
CALIBRATE = ROOT / 'scripts' / 'calibrate.py'
TOLERANCE = {  # relative, of the true value
    'motor_time_constant': 0.10,
    'motor_time_constant_down': 0.10,
    'thrust_scale': 0.03,
    'gyro_noise_density': 0.20,
}


def calibrate(*args, timeout: float = 300.0):
    return subprocess.run(
        [sys.executable, str(CALIBRATE), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@pytest.fixture(scope='module')
def flight_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('calibrate') / 'bag'
    write_flight_bag(bag, duration=4.5)
    return bag


def _truth(label: str) -> float:
    name, _, index = label.partition('[')
    value = TRUE_PLANT[name]
    return float(value[int(index[:-1]) - 1]) if index else float(value)


def test_the_plant_is_recovered_from_imu_and_commands_alone(flight_bag, tmp_path):
    out = tmp_path / 'fit'
    done = calibrate(
        '--bag', flight_bag, '--out', out, '--generations', 6, '--workers', 2,
        '--fit', 'motor_time_constant,motor_time_constant_down,command_delay_steps,thrust_scale,'
        'gyro_noise_density',
        '--bounds', 'command_delay_steps=0:3',
        '--ignore-topic', 'rotors/state', '--ignore-topic', 'ground_truth/odometry',
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert 'calibrate: generation' in done.stderr  # the progress line
    doc = json.loads((out / 'fit.json').read_text())
    assert doc['topics_used'] == ['imu', 'rotors/thrust_cmd']
    params = doc['parameters']
    assert params['command_delay_steps']['value'] == TRUE_PLANT['command_delay_steps']
    profile = doc['delay_profile']
    assert min(profile, key=profile.get) == '2' and sorted(profile) == ['0', '1', '2', '3']
    for label, p in params.items():
        if label == 'command_delay_steps':
            continue
        truth, sd = _truth(label), p['uncertainty']
        tolerance = TOLERANCE[label.partition('[')[0]] * abs(truth)
        assert abs(p['value'] - truth) <= tolerance, (label, p['value'], truth)
        assert abs(p['value'] - truth) <= 4 * sd, (label, p['value'], truth, sd)
        assert 4 * sd < 0.5 * tolerance, (label, sd, tolerance)
    overlay = yaml.safe_load((out / 'plant_fit.yaml').read_text())['plant']['ros__parameters']
    assert overlay['command_delay_steps'] == 2
    assert overlay['thrust_scale'] == pytest.approx(TRUE_PLANT['thrust_scale'], rel=0.03)
    # the overlay in a scenario: its plant flies with the fitted values
    scenario = write_scenario(tmp_path, 'fitted', {
        'description': 'the fitted plant', 'duration': 1.0, 'controllers': ['iifc'],
        'params_files': {'plant': ['plant_rig.yaml', str(out / 'plant_fit.yaml')]},
    })  # fmt: skip
    plant, _, _ = sc.core_parameters(
        sc.effective_parameters(sc.load_scenario(str(scenario)), 'iifc')
    )
    assert plant.command_delay_steps == 2 and plant.thrust_scale == tuple(overlay['thrust_scale'])
    report = (out / 'report.md').read_text()
    for figure in ('convergence.png', 'residuals.png', 'signals.png'):
        assert f']({figure})' in report and (out / figure).stat().st_size > 1000


def test_with_the_truth_and_rotor_state_and_resumed_from_its_checkpoint(flight_bag, tmp_path):
    out = tmp_path / 'fit'
    args = (
        '--bag', flight_bag, '--out', out, '--generations', 3, '--workers', 1, '--seed', 4,
        '--fit', 'motor_time_constant,command_delay_steps,gyro_noise_density,gyro_bias,'
        'attitude_noise_std',
        '--bounds', 'command_delay_steps=1:2', '--start', 'command_delay_steps=1',
    )  # fmt: skip
    first = calibrate(*args)
    assert first.returncode == 0, first.stderr
    doc = json.loads((out / 'fit.json').read_text())
    assert doc['topics_used'] == ['imu', 'rotors/thrust_cmd', 'rotors/state',
                                  'ground_truth/odometry']  # fmt: skip
    params = doc['parameters']
    assert params['command_delay_steps']['value'] == 2
    # the rotors' recorded thrust pins the lag: the other lag is the bag's own (not fitted)
    assert params['motor_time_constant']['value'] == pytest.approx(0.015, rel=1e-4)
    for label in ('gyro_noise_density', 'attitude_noise_std', 'gyro_bias[1]', 'gyro_bias[2]'):
        p = params[label]
        assert abs(p['value'] - _truth(label)) <= 4 * p['uncertainty'], (label, p)
        assert p['uncertainty_method'].startswith('standard error of the residual statistic')
    again = calibrate(*args)
    assert again.returncode == 0, again.stderr
    assert 'resuming at generation 3' in again.stderr
    assert json.loads((out / 'fit.json').read_text())['parameters'] == params


@pytest.mark.parametrize(
    'args,message',
    [
        (['--fit', 'motor_lag'], "unknown parameter 'motor_lag'"),
        (['--fit', 'thrust_scale', '--start', 'thrust_scale=2'], 'outside its bounds'),
        (['--fit', 'motor_time_constant', '--bounds', 'motor_time_constant=0.05:0.1'],
         'start value 0.02 is outside its bounds [0.05, 0.1]'),
    ],
)  # fmt: skip
def test_bad_input_is_a_one_line_error(flight_bag, tmp_path, capsys, args, message):
    # (in this process: the errors come before any worker starts)
    from quad_ftc_experiment.calibrate.command import main

    assert main(['--bag', str(flight_bag), '--out', str(tmp_path / 'x'), *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('calibrate: error: '), lines
    assert message in lines[0]


def test_a_bag_without_the_commands_is_a_one_line_error(tmp_path, capsys):
    from quad_ftc_experiment.bags.writer import BagWriter
    from quad_ftc_experiment.calibrate.command import main

    bag = tmp_path / 'empty'
    BagWriter(bag).close()
    assert main(['--bag', str(bag), '--fit', 'motor_time_constant']) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f'calibrate: error: {bag}: the fit needs imu and rotors/thrust_cmd; the bag has none'
    ]


class LinearObjective:
    """r(x) = A x - b (integer: an offset of b), the engine's objective shape with a known
    minimum (numpy's least squares)."""

    integer_name = 'offset'

    def __init__(self, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.a = rng.normal(size=(60, 3))
        self.b = rng.normal(size=60)
        self.lower, self.upper, self.start = [-5.0] * 3, [5.0] * 3, [0.0] * 3
        self.integers = [0, 1]

    def residuals(self, x, integer):
        return self.a @ x - (self.b + integer), np.arange(60)

    def cost(self, x, integer):
        r, _ = self.residuals(x, integer)
        return float(r @ r)


def test_the_engine_is_deterministic_and_finds_the_least_squares_minimum(tmp_path):
    from distributed import Client

    from quad_ftc_experiment.calibrate import engine

    objective = LinearObjective()
    found = []
    with Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=':0') as c:
        remote = engine.share(c, objective)
        for _ in range(2):
            search = engine.new_search(objective, 7, 'key', None, 6)
            search = engine.run_generations(c, objective, remote, search, tmp_path, io.StringIO())
            starts = {k: x for k, (x, _) in engine.best_points(objective, search).items()}
            polished = engine.levenberg_marquardt(c, objective, remote, starts)
            found.append((search.history, polished))
    assert found[0][0] == found[1][0]  # the same search, generation by generation
    for integer in objective.integers:
        exact = np.linalg.lstsq(objective.a, objective.b + integer, rcond=None)[0]
        # (Levenberg-Marquardt stops once a step lowers the cost by less than 1e-6 of it)
        np.testing.assert_allclose(found[0][1][integer][0], exact, atol=1e-6)
    assert engine.load_checkpoint(tmp_path, 'key').generation == 6
    assert engine.load_checkpoint(tmp_path, 'other inputs') is None
