"""scenarios/sysid.yaml: the identification excitation parses, every controller of a run gets the
reference parameters through the effective-parameters machinery, and a headless flight of it
puts the excitation on the plant while tracking it; the metrics measure the error from q_d(t)."""

import copy

import numpy as np
import pytest

from quad_ftc_control.reference import AttitudeReference, ReferenceParams
from quad_ftc_experiment.analysis import metrics
from quad_ftc_experiment.config import scenario as sc
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant

pytestmark = pytest.mark.integration

DEG_10 = 0.1745  # the doublets' amplitude [rad]


def variants() -> dict:
    return dict(sc.scenario_variants(sc.load_scenario('sysid')))


@pytest.mark.parametrize('controller', ['iifc', 'smc', 'pid', 'indi', 'oracle'])
def test_every_controller_gets_the_reference_of_each_variant(controller):
    found = variants()
    assert set(found) == {'doublets', 'chirps', 'chirps_rig'}
    for name, variant in found.items():
        ctl = sc.effective_parameters(variant, controller)['controller']
        assert ctl['reference_kind'] == ('doublet' if name == 'doublets' else 'chirp')
        assert ctl['reference_amplitude'] == variant['nodes']['controller']['reference_amplitude']
        _, core_params, _ = sc.core_parameters(sc.effective_parameters(variant, controller))
        assert core_params.reference_kind == ctl['reference_kind']  # validated into the core


def fly(variant: dict, duration: float, controller: str = 'iifc'):
    variant = copy.deepcopy(variant)
    variant['duration'] = duration
    params = sc.effective_parameters(variant, controller)
    plant_params, _, schedule = sc.core_parameters(params)
    out = run_closed_loop(
        Plant(plant_params, schedule), sc.controller_core(params), duration, 500.0
    )
    q_d = metrics.desired_attitudes_wxyz(params['controller'], out['t'])
    error = metrics.quat_error_angle_deg(metrics.error_quaternion_wxyz(out['q_wxyz'], q_d))
    return out, error


def test_the_doublets_reach_the_plant_one_axis_after_the_other_and_are_tracked():
    out, error = fly(variants()['doublets'], 20.0)
    t, euler = out['t'], metrics.euler_zyx_deg(out['q_wxyz'])
    # +10 deg then -10 deg on roll (2-6 s), pitch (8-12 s), yaw (14-18 s); the others stay put
    for axis, start in enumerate((2.0, 8.0, 14.0)):
        inside = (t >= start) & (t <= start + 4.0)
        assert euler[inside, axis].max() == pytest.approx(np.degrees(DEG_10), abs=0.01)
        assert euler[inside, axis].min() == pytest.approx(-np.degrees(DEG_10), abs=0.01)
        others = [a for a in range(3) if a != axis]
        assert np.abs(euler[inside][:, others]).max() < 0.01
    # the paper's law tracks it within hundredths of a degree on the ideal plant (test_tracking
    # derives the bound); measured from q_d(t), not from the base attitude
    assert error.max() < 0.01
    assert metrics.quat_error_angle_deg(out['q_wxyz']).max() > 9.9


def test_the_chirps_on_the_rig_are_tracked_within_the_rigs_noise():
    _, error = fly(variants()['chirps_rig'], 12.0)
    # the rig's IMU noise, motor lag and delay leave tenths of a degree (the 5 deg chirp moves
    # q_d by 5 deg)
    assert error.max() < 0.5


def test_metrics_measure_from_the_moving_reference():
    constant = {'q_desired_wxyz': [1.0, 0.0, 0.0, 0.0], 'reference_kind': 'constant'}
    assert metrics.desired_attitudes_wxyz(constant, [0.0, 1.0]) == [1.0, 0.0, 0.0, 0.0]
    assert metrics.desired_attitudes_wxyz({}, [0.0]) == [1.0, 0.0, 0.0, 0.0]
    moving = {
        **constant,
        'reference_kind': 'doublet',
        'reference_amplitude': [0.0, 0.2, 0.0],
        'reference_duration': [0.0, 2.0, 0.0],
        'gain_of_another_core': 1.0,  # what is not a reference field is not read
    }
    t = np.linspace(0.0, 3.0, 31)
    q_d = metrics.desired_attitudes_wxyz(moving, t)
    reference = AttitudeReference(
        ReferenceParams(
            reference_kind='doublet',
            reference_amplitude=(0.0, 0.2, 0.0),
            reference_duration=(0.0, 2.0, 0.0),
        ),
        (1.0, 0.0, 0.0, 0.0),
    )
    np.testing.assert_array_equal(q_d, [reference.at(x).q_wxyz for x in t])
    # flying q_d(t) exactly is an error of 0
    e = metrics.error_quaternion_wxyz(q_d, q_d)
    np.testing.assert_allclose(metrics.quat_error_angle_deg(e), 0.0, atol=1e-6)
