"""A sweep case's metrics, the report's statistics and the table's journal, against numbers known
by construction (quad_ftc_experiment.sweep.case, .report, .table). Pure: no Dask, no ROS."""

import math

import numpy as np
import pytest

from quad_ftc_control.attitude import attitude_error_wxyz
from quad_ftc_experiment.analysis.metrics import error_quaternion_wxyz, quat_from_euler_zyx_deg
from quad_ftc_experiment.sweep.case import flight_metrics
from quad_ftc_experiment.sweep.report import lambda_star, lambda_star_table, wilson_interval
from quad_ftc_experiment.sweep.table import Journal, TableError, read_rows, write_parquet

pytestmark = pytest.mark.unit

SUCCESS = {
    'max_error_deg': 10.0,
    'recovery_band_deg': 1.0,
    'recovery_within_s': 10.0,
    'divergence_deg': 90.0,
}
ALL = [
    'max_error_deg',
    'recovery_time_s',
    'saturated_fraction',
    'pre_fault_error_deg',
    'final_error_deg',
    'table1',
]


def rotate_about_x_deg(angle_deg):
    h = np.radians(np.asarray(angle_deg, dtype=float)) / 2.0
    return np.stack([np.cos(h), np.sin(h), np.zeros_like(h), np.zeros_like(h)], axis=-1)


def hamilton(a, b):
    a0, av, b0, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate(
        [a0 * b0 - np.sum(av * bv, axis=-1, keepdims=True), a0 * bv + b0 * av + np.cross(av, bv)],
        axis=-1,
    )


def test_the_error_quaternion_is_eq_12_of_the_controller():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    qd = rng.normal(size=4)
    qd /= np.linalg.norm(qd)
    got = error_quaternion_wxyz(q, qd)
    want = np.array([attitude_error_wxyz(x, qd) for x in q])
    np.testing.assert_allclose(got, want, atol=1e-15)


def decaying_flight(amplitude=6.0, rate=2.0, t_fault=2.0, q_d=(1.0, 0.0, 0.0, 0.0), duration=14.0):
    """The error angle is 0 before t_fault, then amplitude * exp(-rate (t - t_fault)) about x, seen
    from q_d: its max is the amplitude, it is inside 1 deg from ln(amplitude / 1) / rate on."""
    t = np.arange(0.0, duration + 1e-9, 0.002)
    angle = np.where(
        t >= t_fault, amplitude * np.exp(-rate * np.clip(t - t_fault, 0.0, None)), 0.0
    )
    q_true = hamilton(
        np.broadcast_to(np.asarray(q_d, dtype=float), (len(t), 4)), rotate_about_x_deg(angle)
    )
    return t, q_true, angle


def test_metrics_of_a_decaying_error_are_its_amplitude_and_its_time_into_the_band():
    q_d = quat_from_euler_zyx_deg(10.0, -20.0, 30.0)  # metrics are relative to q_d
    t, q_true, angle = decaying_flight(q_d=q_d)
    thrust = np.full((len(t), 4), 3.0)
    sat = (t >= 3.0) & (t < 4.0)  # 1 s of the 12 s after the fault
    thrust[sat, 2] = 8.0  # rotor 3 at its upper limit
    thrust[(t >= 5.0) & (t < 5.5), 0] = 0.0  # rotor 1 at its lower limit
    row = flight_metrics(t, q_true, q_d, t, thrust, (0.0, 8.0), [2.0], SUCCESS, ALL)
    assert row['max_error_deg'] == pytest.approx(6.0, rel=1e-9)
    assert row['recovery_time_s'] == pytest.approx(math.log(6.0) / 2.0, abs=1e-4)
    assert row['saturated_fraction'] == pytest.approx(1.5 / 12.0, abs=2 / len(t))
    assert row['pre_fault_error_deg'] == pytest.approx(0.0, abs=1e-6)
    assert row['final_error_deg'] == pytest.approx(6.0 * math.exp(-24.0), abs=1e-6)
    # Table 1: a rotation about x is pure roll, so the MAX offset is the error angle's max
    assert row['max_offset_1_deg'] == pytest.approx(6.0, rel=1e-6)
    assert row['regulating_time_1_s'] == pytest.approx(math.log(6.0) / 2.0, abs=1e-4)
    # RMS of 6 exp(-2 s) over s in [5, 12]: sqrt of the mean of 36 exp(-4 s)
    s = t[(t >= 7.0) & (t <= 14.0)] - 2.0
    assert row['rms_1_deg'] == pytest.approx(math.sqrt(np.mean(36.0 * np.exp(-4.0 * s))), rel=1e-6)
    assert row['status'] == 'ok' and row['success'] is True and row['message'] == ''


@pytest.mark.parametrize(
    'amplitude, rate, success',
    [
        (12.0, 2.0, False),  # over the 10 deg transient limit
        (6.0, 0.1, False),  # back in 1 deg only after 17.9 s
        (9.0, 1.0, True),
    ],
)
def test_success_is_the_transient_limit_and_the_recovery_deadline(amplitude, rate, success):
    t, q_true, _ = decaying_flight(amplitude, rate, duration=30.0)
    row = flight_metrics(
        t,
        q_true,
        (1, 0, 0, 0),
        t,
        np.full((len(t), 4), 3.0),
        (0.0, 8.0),
        [2.0],
        SUCCESS,
        ['max_error_deg'],
    )
    assert row['success'] is success and row['status'] == 'ok'
    # only what the spec keeps
    assert list(row) == ['max_error_deg', 'status', 'message', 'success']


def test_an_error_that_never_settles_has_an_infinite_recovery_time():
    t = np.arange(0.0, 14.0, 0.002)
    q_true = rotate_about_x_deg(np.where(t >= 2.0, 3.0, 0.0))  # a 3 deg offset after the fault
    row = flight_metrics(
        t, q_true, (1, 0, 0, 0), t, np.full((len(t), 4), 3.0), (0.0, 8.0), [2.0], SUCCESS, ALL
    )
    assert math.isinf(row['recovery_time_s']) and math.isinf(row['regulating_time_1_s'])
    assert row['max_error_deg'] == pytest.approx(3.0)
    assert row['success'] is False and row['status'] == 'ok'


def test_divergence_is_an_error_angle_beyond_the_limit_or_a_non_finite_state():
    t = np.arange(0.0, 4.0, 0.002)
    # reaches 240 deg, that is 180
    q_true = rotate_about_x_deg(np.where(t >= 2.0, 120.0 * (t - 2.0), 0.0))
    thrust = np.full((len(t), 4), 3.0)
    row = flight_metrics(t, q_true, (1, 0, 0, 0), t, thrust, (0.0, 8.0), [2.0], SUCCESS, ALL)
    assert row['status'] == 'diverged' and row['success'] is False
    assert 'error angle reached' in row['message']
    q_nan = rotate_about_x_deg(np.zeros_like(t))
    q_nan[-5:] = np.nan
    row = flight_metrics(t, q_nan, (1, 0, 0, 0), t, thrust, (0.0, 8.0), [2.0], SUCCESS, ALL)
    assert row['status'] == 'diverged' and row['message'] == 'non-finite state'


def test_the_wilson_interval_solves_its_defining_equation_and_matches_known_values():
    z = 1.959963984540054
    for k, n in [(8, 10), (0, 5), (5, 5), (37, 120), (1, 2)]:
        lo, hi = wilson_interval(k, n)
        p_hat = k / n
        for p in (lo, hi):  # the bounds are where |p_hat - p| = z sqrt(p (1 - p) / n)
            if 0.0 < p < 1.0:
                assert abs(p_hat - p) == pytest.approx(z * math.sqrt(p * (1 - p) / n), rel=1e-9)
        assert lo <= p_hat <= hi
    assert wilson_interval(8, 10) == pytest.approx((0.4901625, 0.9433178), abs=1e-6)
    assert wilson_interval(0, 5)[0] == 0.0 and wilson_interval(5, 5)[1] == 1.0
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def test_lambda_star_is_the_last_success_walking_down_from_the_mildest_fault():
    # the late success does not count
    assert lambda_star({1.0: True, 0.9: True, 0.8: False, 0.5: True}) == 0.9
    assert lambda_star({1.0: True, 0.5: True, 0.2: True}) == 0.2
    assert lambda_star({1.0: False, 0.5: True}) is None
    rows = [
        {
            'profile': 'p',
            'controller': 'c',
            'fault_rotor': 1,
            'fault_onset_s': 1.0,
            'seed': s,
            'fault_lambda': lam,
            'success': lam >= limit,
        }
        for s, limit in ((1, 0.7), (2, 0.5), (3, 0.9))
        for lam in (1.0, 0.9, 0.7, 0.5, 0.3)
    ]
    (entry,) = lambda_star_table(
        rows, ['profile', 'controller', 'fault_rotor', 'fault_lambda', 'fault_onset_s', 'seed']
    )
    assert (entry['min'], entry['median'], entry['max'], entry['groups']) == (0.5, 0.7, 0.9, 3)


COLUMNS = [
    'case_id',
    'profile',
    'fault_rotor',
    'fault_lambda',
    'model_shape',
    'seed_dependent',
    'status',
    'success',
    'max_error_deg',
    'recovery_time_s',
    'wall_s',
    'message',
]


def row(i, **kw):
    base = {
        'case_id': f'c{i}',
        'profile': 'rig',
        'fault_rotor': 3,
        'fault_lambda': 0.1 * i + 1e-17,
        'model_shape': None,
        'seed_dependent': True,
        'status': 'ok',
        'success': i % 2 == 0,
        'max_error_deg': 1.0 / 3.0 * i,
        'recovery_time_s': math.inf,
        'wall_s': 0.5,
        'message': '',
    }
    return {**base, **kw}


def test_the_journal_reads_back_every_value_as_written(tmp_path):
    j = Journal(tmp_path / 'cases.csv', COLUMNS, resume=False)
    rows = [
        row(1),
        row(2, status='error', max_error_deg=math.nan, message='ValueError: a, "b"\nsecond line'),
        row(3, model_shape='symmetric'),
    ]
    for r in rows:
        j.append(r)
    j.close()
    cols, back = read_rows(tmp_path / 'cases.csv')
    assert cols == COLUMNS
    assert back[0] == rows[0] and back[2] == rows[2]
    assert math.isnan(back[1]['max_error_deg'])
    assert back[1]['message'] == 'ValueError: a, "b" | second line'
    import pyarrow.parquet as pq

    table = pq.read_table(write_parquet(COLUMNS, back, tmp_path / 'cases.parquet')).to_pylist()
    assert table[0] == rows[0]
    assert table[2]['model_shape'] == 'symmetric' and table[0]['model_shape'] is None


def test_a_row_torn_by_a_kill_is_cut_off_and_its_case_flown_again(tmp_path):
    path = tmp_path / 'cases.csv'
    j = Journal(path, COLUMNS, resume=False)
    j.append(row(1))
    j.append(row(2))
    j.close()
    text = path.read_text()
    path.write_text(text[:-15])  # the second row half written
    j = Journal(path, COLUMNS, resume=True)
    assert j.done == {'c1'}
    j.append(row(2))
    j.close()
    assert [r['case_id'] for r in read_rows(path)[1]] == ['c1', 'c2']


def test_a_journal_is_continued_only_with_resume_and_the_same_columns(tmp_path):
    path = tmp_path / 'cases.csv'
    Journal(path, COLUMNS, resume=False).close()
    with pytest.raises(TableError, match='--resume'):
        Journal(path, COLUMNS, resume=False)
    with pytest.raises(TableError, match='other columns'):
        Journal(path, COLUMNS[:-2] + ['message'], resume=True)


REPORT_COLUMNS = [
    'profile',
    'controller',
    'fault_pattern',
    'fault_rotor',
    'fault_lambda',
    'fault_onset_s',
    'model_time_constant_factor',
    'model_shape',
    'model_delay_offset_steps',
    'seed',
]


def report_row(controller, lam, seed, max_error, model=(None, None, None), success=True):
    return {
        'profile': 'rig',
        'controller': controller,
        'fault_pattern': 'loe',
        'fault_rotor': 3,
        'fault_lambda': lam,
        'fault_onset_s': 1.0,
        'model_time_constant_factor': model[0],
        'model_shape': model[1],
        'model_delay_offset_steps': model[2],
        'seed': seed,
        'status': 'ok',
        'success': success,
        'max_error_deg': max_error,
    }


def test_the_difference_map_pairs_the_same_experiment_and_takes_the_median():
    from quad_ftc_experiment.sweep.report import difference_map

    rows = [report_row('smc', 0.5, s, 10.0 + s) for s in (1, 2, 3)]
    rows += [
        report_row('iifc', 0.5, s, e, model=(1.0, 'up_down', 0))
        for s, e in ((1, 1.0), (2, 5.0), (3, 2.0))
    ]
    # no smc partner: not paired
    rows.append(report_row('iifc', 0.5, 4, 0.0, model=(1.0, 'up_down', 0)))
    # differences 1-11, 5-12, 2-13 = -10, -7, -11: median -10
    assert difference_map(rows, 'rig', ['iifc', 'smc'], REPORT_COLUMNS) == {(3, 0.5): -10.0}


def test_the_mismatch_table_counts_the_pairs_each_model_wins_and_says_where_it_wins_all():
    from quad_ftc_experiment.sweep.report import beats_ranges, mismatch_table

    rows = [report_row('smc', 0.5, s, 5.0) for s in (1, 2)]
    for factor, errors in ((0.5, (9.0, 4.0)), (1.0, (1.0, 2.0)), (2.0, (1.5, 1.6))):
        rows += [
            report_row('iifc', 0.5, s, e, model=(factor, 'up_down', 0))
            for s, e in zip((1, 2), errors)
        ]
    table = mismatch_table(rows, REPORT_COLUMNS)
    assert [(e['factor'], e['wins']['smc'], e['median_max_error_deg']) for e in table] == [
        (0.5, (1, 2), 6.5),
        (1.0, (2, 2), 1.5),
        (2.0, (2, 2), 1.55),
    ]
    (line,) = beats_ranges(table, 'smc')
    assert 'beats smc in every pair at factors 1, 2 (of 0.5, 1, 2)' in line


def test_the_recovery_curve_is_the_median_over_cases_with_the_never_recovered_counted():
    from quad_ftc_experiment.sweep.report import recovery_curve

    times = {0.5: [0.2, 3.0, math.inf], 0.9: [0.1, 0.4, 0.3, 0.2], 0.3: [math.inf, math.inf, 1.0]}
    rows = [
        {'profile': 'rig', 'controller': 'pid', 'fault_lambda': lam, 'recovery_time_s': x}
        for lam, xs in times.items()
        for x in xs
    ]
    rows.append(
        {'profile': 'ideal', 'controller': 'pid', 'fault_lambda': 0.5, 'recovery_time_s': 9}
    )
    rows.append({'profile': 'rig', 'controller': 'smc', 'fault_lambda': 0.5, 'recovery_time_s': 9})
    curve = recovery_curve(rows, 'rig', 'pid')
    # sorted by lambda; middle values by hand: (0.2, 3, inf) -> 3; (0.1, 0.2, 0.3, 0.4) -> 0.25;
    # (1, inf, inf) -> inf (more than half never back)
    assert list(curve) == [0.3, 0.5, 0.9]
    assert curve[0.5] == (3.0, 1, 3)
    assert curve[0.9][0] == pytest.approx(0.25) and curve[0.9][1:] == (0, 4)
    assert curve[0.3] == (math.inf, 2, 3)


def test_the_delay_margin_is_the_last_success_walking_up_from_the_smallest_delay():
    from quad_ftc_experiment.sweep.report import delay_margin

    # a late success after the first failure does not count; the grid's order does not matter
    assert delay_margin({0.004: False, 0.0: True, 0.002: True, 0.006: True}) == 0.002
    assert delay_margin({0.0: True, 0.01: True, 0.02: True}) == 0.02
    assert delay_margin({0.0: False, 0.002: True}) is None
    assert delay_margin({0.001: True, 0.002: False}) == 0.001  # from the group's smallest delay


LINK_REPORT_COLUMNS = [
    'profile',
    'controller',
    'fault_pattern',
    'fault_rotor',
    'fault_lambda',
    'fault_onset_s',
    'link_direction',
    'link_delay_s',
    'link_jitter_s',
    'link_loss',
    'link_loss_model',
    'seed',
]


def link_row(delay, seed, success, max_error=1.0, loss=0.0, status='ok', controller='pid'):
    return {
        'profile': 'rig',
        'controller': controller,
        'fault_pattern': 'loe',
        'fault_rotor': 3,
        'fault_lambda': 0.9,
        'fault_onset_s': 1.0,
        'link_direction': 'both',
        'link_delay_s': delay,
        'link_jitter_s': 0.0,
        'link_loss': loss,
        'link_loss_model': 'bernoulli' if loss else 'none',
        'seed': seed,
        'status': status,
        'success': success,
        'max_error_deg': max_error,
    }


def test_the_delay_margin_table_walks_each_seed_and_gives_the_spread_and_the_transient_margin():
    from quad_ftc_experiment.sweep.report import delay_margin_table

    delays = (0.0, 0.002, 0.004, 0.006, 0.008)
    # seed 1 fails from 6 ms on, seed 2 from 4 ms (and succeeds again at 8 ms: not counted), seed 3
    # at 0 already; the transient (max error < 10 deg, not diverged) holds longer: it fails where
    # the max error reaches 10 deg (seed 1 at 8 ms, seed 2 at 6 ms; seed 3 never on the grid)
    fails = {1: {0.006, 0.008}, 2: {0.004, 0.006}, 3: set(delays)}
    big = {1: {0.008}, 2: {0.006}, 3: set()}
    rows = [
        link_row(d, s, d not in fails[s], max_error=12.0 if d in big[s] else 3.0)
        for s in (1, 2, 3)
        for d in delays
    ]
    rows.append(link_row(0.002, 1, True, loss=0.2))  # another loss: another entry
    rows.append(link_row(0.0, 1, False, max_error=2.0, loss=0.2, status='diverged'))
    no_loss, lossy = delay_margin_table(rows, LINK_REPORT_COLUMNS, max_error_deg=10.0)
    assert (no_loss['link_loss'], no_loss['groups'], no_loss['smallest_delay_s']) == (0.0, 3, 0.0)
    margin, transient = no_loss['margin'], no_loss['transient']
    assert (margin['min'], margin['max'], margin['fails_at_smallest']) == (0.002, 0.004, 1)
    assert margin['median'] == pytest.approx(0.003)
    assert (transient['min'], transient['max'], transient['fails_at_smallest']) == (
        0.004,
        0.008,
        0,
    )
    assert transient['median'] == pytest.approx(0.006)
    # the diverged case fails the transient too, whatever its max error
    assert lossy['link_loss'] == 0.2 and lossy['groups'] == 1
    assert lossy['margin']['fails_at_smallest'] == 1 and lossy['transient']['min'] is None


def test_the_loss_map_counts_successes_and_takes_the_median_per_loss_and_delay():
    from quad_ftc_experiment.sweep.report import loss_map

    rows = [
        link_row(0.002, 1, True, 1.0, loss=0.1),
        link_row(0.002, 2, False, 5.0, loss=0.1),
        link_row(0.002, 3, True, 2.0, loss=0.1),
        link_row(0.004, 1, False, 40.0, loss=0.1),
        link_row(0.002, 1, True, 0.5),
        link_row(0.002, 1, True, 9.0, controller='smc'),  # another controller: not in pid's map
    ]
    assert loss_map(rows, 'rig', 'pid', 'both', 0.0) == {
        (0.0, 0.002): (1, 1, 0.5),
        (0.1, 0.002): (2, 3, 2.0),
        (0.1, 0.004): (0, 1, 40.0),
    }
    assert loss_map(rows, 'rig', 'pid', 'both', 0.001) == {}
