"""The link bench's row and table from a plant status of known numbers
(quad_ftc_experiment.bench.link_latency). Pure: no ROS."""

import pytest

from quad_ftc_experiment.bench.link_latency import CONFIGURATIONS, realtime_row, table_lines

pytestmark = pytest.mark.unit


def test_a_row_is_the_status_numbers_with_misses_per_minute_of_wall_time():
    status = {
        'realtime': {
            'steps': 15000,
            'wall_s': 30.0,
            'missed_deadlines': 45,
            'late_answers_applied': 12,
            'imu_to_command_latency_us': {'p50': 400.0, 'p99': 900.0, 'max': 2500.0, 'n': 14990},
            'command_gaps': {'count': 1},
        }
    }
    row = realtime_row(status)
    assert row['missed_per_min'] == pytest.approx(90.0)  # 45 in half a minute
    assert (row['latency_p50_us'], row['latency_p99_us'], row['latency_max_us']) == (
        400.0,
        900.0,
        2500.0,
    )
    lines = table_lines(
        {
            'duration_s': 30.0,
            'runs': [{'configuration': 'local', **row}, {'configuration': 's', 'skipped': 'no'}],
            'floor': {
                'local': {
                    'round_trip_p50_us': 180.0,
                    'round_trip_p99_us': 340.0,
                    'round_trip_max_us': 1600.0,
                }
            },
        }
    )
    assert '| local | 400 / 900 / 2500 | 90.0 | 12 | 1 |' in lines
    assert '| s | skipped: no | | | |' in lines
    assert '| floor: raw ping-pong round trip, local | 180 / 340 / 1600 | | | |' in lines


def test_every_linked_configuration_runs_on_split_hosts():
    names = [name for name, _extra, _link in CONFIGURATIONS]
    assert len(set(names)) == len(names)
    for name, extra, link in CONFIGURATIONS:
        assert link is None or '--hosts' in extra, name
