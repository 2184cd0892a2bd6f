"""Which cases of a link sweep the real-time re-fly picks, and the link it gives the launcher
(quad_ftc_experiment.sweep.refly). Pure: no ROS."""

import pytest
import yaml

from quad_ftc_experiment.config import paths
from quad_ftc_experiment.config.scenario import check_link
from quad_ftc_experiment.sweep.refly import flat_link, pick_cases
from quad_ftc_experiment.sweep.spec import load_spec

pytestmark = pytest.mark.unit


def small_link_spec(tmp_path):
    """scenarios/sweeps/link.yaml on fewer axes (iifc and pid, the rig, two delays)."""
    doc = yaml.safe_load((paths.scenarios_dir() / 'sweeps' / 'link.yaml').read_text())
    doc['controllers'] = {k: doc['controllers'][k] for k in ('iifc', 'pid')}
    doc['plant_profiles'] = {'rig': doc['plant_profiles']['rig']}
    doc['link']['delay_s'] = [0.0, 0.002]
    doc['report'] = {'compare': ['iifc', 'pid']}
    path = tmp_path / 'link_small.yaml'
    path.write_text(yaml.safe_dump(doc))
    return load_spec(str(path))


def test_the_picked_cases_are_the_asked_points_and_their_link_is_the_sweeps(tmp_path):
    cases = pick_cases(small_link_spec(tmp_path), 'rig', ['iifc'], 1, [0.0, 0.002], [0.0, 0.1])
    points = [(c['axes']['link_delay_s'], c['axes']['link_loss']) for c in cases]
    assert points == [(0.0, 0.0), (0.0, 0.1), (0.002, 0.0), (0.002, 0.1)]
    for case in cases:
        assert case['axes']['link_jitter_s'] == 0.0 and case['axes']['seed'] == 1
        assert case['axes']['controller'] == 'iifc'
        flat = check_link('test', flat_link(case))
        assert flat['seed'] == case['parameters']['plant']['seed']
        for prefix in ('imu', 'thrust_cmd'):  # both directions, as the sweep's model has them
            assert flat[f'{prefix}.delay_s'] == case['link'][prefix]['delay_s']
            assert flat[f'{prefix}.loss_prob'] == case['link'][prefix]['loss_prob']
