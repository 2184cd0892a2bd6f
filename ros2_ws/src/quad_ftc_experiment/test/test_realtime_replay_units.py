"""Which samples a controller stepped across a link, from the link's imu events
(quad_ftc_experiment.analysis.realtime_replay.unstepped_samples), and the one-line refusals of a
run directory that cannot be replayed. Pure: no ROS."""

import json

import pytest

from quad_ftc_experiment.analysis.realtime_replay import (
    ReplayError,
    replay_record,
    unstepped_samples,
)

pytestmark = pytest.mark.unit


def test_lost_never_sent_and_overtaken_samples_are_the_unstepped_ones():
    # (sample k, release time [s] or None if lost), in the order the link received them
    events = [(0, 0.0011), (1, None), (2, 0.0052), (3, 0.0049), (4, 0.0091)]
    # 1 lost; 3 released before 2, so 2 arrived after a newer sample and was ignored; 5 never
    # reached the link (the run ended)
    assert unstepped_samples(events, steps=5) == [1, 2, 5]
    assert unstepped_samples([(k, k * 0.002) for k in range(4)], steps=3) == []


def test_a_run_without_a_real_time_status_or_late_latches_is_refused(tmp_path):
    with pytest.raises(ReplayError, match='no real-time plant status'):
        replay_record(tmp_path)
    status = tmp_path / 'status' / 'plant.json'
    status.parent.mkdir()
    status.write_text(json.dumps({'realtime': {'steps': 10, 'missed_steps': []}}))
    with pytest.raises(ReplayError, match='has no late_latches'):
        replay_record(tmp_path)
