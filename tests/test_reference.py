"""The attitude reference of quad_ftc_control.reference against independent answers: q_d(t)
integrated from omega_d(t) by a fine RK4 (eq. 11: q_d' = 1/2 q_d (x) [0, omega_d]) matches the
closed form, omega_d' matches a finite difference of omega_d, hand values of the doublet and the
chirp, and bad parameters are refused with one-line errors."""

import math

import numpy as np
import pytest

from quad_ftc_common.params import ParamError
from quad_ftc_common.quaternion import quat_multiply_floats
from quad_ftc_control.baselines.indi import INDIParams
from quad_ftc_control.baselines.pid import PIDParams
from quad_ftc_control.params import ControllerParams
from quad_ftc_control.reference import AttitudeReference, ReferenceParams

pytestmark = pytest.mark.unit

# a base attitude away from the identity: 20 deg about a slanted axis
AXIS = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
Q_BASE = (math.cos(math.radians(10.0)), *(math.sin(math.radians(10.0)) * AXIS))

DOUBLETS = ReferenceParams(
    reference_kind='doublet',
    reference_amplitude=(0.3, -0.2, 0.4),
    reference_start=(0.2, 0.5, 0.9),  # overlapping on purpose: all three Euler angles move at once
    reference_duration=(1.5, 1.2, 1.0),
    reference_transition=0.25,
)
CHIRPS = ReferenceParams(
    reference_kind='chirp',
    reference_amplitude=(0.25, 0.3, -0.35),
    reference_start=(0.1, 0.3, 0.0),
    reference_duration=(2.0, 1.7, 2.2),
    reference_frequency_start=(0.2, 1.0, 0.5),
    reference_frequency_end=(3.0, 0.3, 2.0),
    reference_transition=0.3,
)


def quat_rate(q, omega):
    """1/2 q (x) [0, omega] (eq. 11)."""
    return np.array(quat_multiply_floats(tuple(q), (0.0, *omega))) * 0.5


def rk4_quaternion(ref: AttitudeReference, t_end: float, h: float) -> tuple:
    """(times, q_d) integrated from q_d(0) with omega_d(t) alone, classical RK4 of step h [s]."""
    q = np.array(ref.at(0.0).q_wxyz)
    times, out = [0.0], [q]
    n = int(round(t_end / h))
    for k in range(n):
        t = k * h
        k1 = quat_rate(q, ref.at(t).omega)
        k2 = quat_rate(q + 0.5 * h * k1, ref.at(t + 0.5 * h).omega)
        k3 = quat_rate(q + 0.5 * h * k2, ref.at(t + 0.5 * h).omega)
        k4 = quat_rate(q + h * k3, ref.at(t + h).omega)
        q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        times.append((k + 1) * h)
        out.append(q)
    return np.array(times), np.array(out)


@pytest.mark.parametrize('params', [DOUBLETS, CHIRPS], ids=['doublet', 'chirp'])
def test_q_d_integrated_from_omega_d_matches_the_closed_form(params):
    ref = AttitudeReference(params, Q_BASE)
    times, q_rk4 = rk4_quaternion(ref, 2.4, 1e-3)
    q_closed = np.array([ref.at(t).q_wxyz for t in times])
    # RK4 at 1 ms on rates of a few rad/s: a global error of order h^4 |omega|^5, far below 1e-9
    np.testing.assert_allclose(q_rk4, q_closed, atol=1e-9)
    # and the excitation did move q_d (else the check says nothing): more than 20 deg away
    assert np.min(np.abs(q_closed @ np.array(Q_BASE))) < math.cos(math.radians(10.0))


@pytest.mark.parametrize('params', [DOUBLETS, CHIRPS], ids=['doublet', 'chirp'])
def test_omega_d_dot_is_the_derivative_of_omega_d(params):
    ref = AttitudeReference(params, Q_BASE)
    h = 1e-5
    # off the ramp ends (there the jerk jumps and a central difference is only O(h) accurate)
    for t in np.linspace(0.0, 2.5, 101) + 1.3e-3:
        fd = (np.array(ref.at(t + h).omega) - np.array(ref.at(t - h).omega)) / (2 * h)
        # central difference: error h^2/6 |omega_d'''|, here below 1e-6 rad/s^2
        np.testing.assert_allclose(ref.at(t).omega_dot, fd, atol=2e-5, rtol=1e-6)


def test_doublet_levels_and_end_by_hand():
    params = ReferenceParams(
        reference_kind='doublet',
        reference_amplitude=(0.0, 0.1, 0.0),
        reference_start=(0.0, 1.0, 0.0),
        reference_duration=(0.0, 2.0, 0.0),
        reference_transition=0.2,
    )
    ref = AttitudeReference(params, (1.0, 0.0, 0.0, 0.0))
    # ramps start at 1.0, 1.9, 2.8 s; +A on [1.2, 1.9], -A on [2.1, 2.8], back to 0 at 3.0 s
    for t, angle in ((0.5, 0.0), (1.5, 0.1), (2.5, -0.1), (3.0, 0.0), (4.0, 0.0)):
        q = ref.at(t).q_wxyz
        np.testing.assert_allclose(q, (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0))
        np.testing.assert_allclose(ref.at(t).omega, (0.0, 0.0, 0.0), atol=1e-15)
    # mid-ramp of the first ramp: S(1/2) = 1/2, S'(1/2) = 15/8 -> rate A 15/8 / tau about y
    sample = ref.at(1.1)
    np.testing.assert_allclose(sample.omega, (0.0, 0.1 * 15 / 8 / 0.2, 0.0), rtol=1e-12)


def test_chirp_with_equal_frequencies_is_a_sinusoid_between_its_fades():
    f, amplitude = 0.5, 0.2
    params = ReferenceParams(
        reference_kind='chirp',
        reference_amplitude=(amplitude, 0.0, 0.0),
        reference_start=(1.0, 0.0, 0.0),
        reference_duration=(6.0, 0.0, 0.0),
        reference_frequency_start=(f, 0.1, 0.1),
        reference_frequency_end=(f, 2.0, 2.0),
        reference_transition=1.0,
    )
    ref = AttitudeReference(params, (1.0, 0.0, 0.0, 0.0))
    w = 2 * math.pi * f
    for t in np.linspace(2.0, 6.0, 9):
        angle = amplitude * math.sin(w * (t - 1.0))
        sample = ref.at(t)
        np.testing.assert_allclose(
            sample.q_wxyz, (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0), atol=1e-15
        )
        rate = amplitude * w * math.cos(w * (t - 1.0))
        np.testing.assert_allclose(sample.omega, (rate, 0.0, 0.0), atol=1e-14)
        accel = -amplitude * w * w * math.sin(w * (t - 1.0))
        np.testing.assert_allclose(sample.omega_dot, (accel, 0.0, 0.0), atol=1e-14)
    assert ref.at(0.9) == ref.at(7.5) == ((1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)


def test_constant_reference_is_the_base_attitude():
    ref = AttitudeReference(ReferenceParams(), Q_BASE)
    assert ref.constant
    sample = ref.at(12.3)
    np.testing.assert_allclose(sample.q_wxyz, Q_BASE, atol=1e-16)
    assert sample.omega == sample.omega_dot == (0.0, 0.0, 0.0)


GOOD = {
    'reference_kind': 'doublet',
    'reference_amplitude': [0.1, 0.0, 0.0],
    'reference_duration': [2.0, 0.0, 0.0],
}
BAD = [
    ({'reference_kind': 'step'}, r'reference_kind=.step. is invalid; accepted: constant \| dou'),
    (
        {'reference_amplitude': [0.1, 0.0, 0.0]},
        r"reference_amplitude=.*accepted: \[0, 0, 0\] with reference_kind 'constant'",
    ),
    ({**GOOD, 'reference_amplitude': [0.0, 0.0, 0.0]}, r'at least one non-zero angle'),
    ({**GOOD, 'reference_amplitude': [2.0, 0.0, 0.0]}, r'three angles within \+-1.5708 rad'),
    ({**GOOD, 'reference_start': [-1.0, 0.0, 0.0]}, r'reference_start=.*three times >= 0 s'),
    ({**GOOD, 'reference_transition': 0.0}, r'reference_transition=0.0 is invalid; accepted: >'),
    ({**GOOD, 'reference_duration': [0.5, 0.0, 0.0]}, r'reference_duration=.*>= 3 reference_'),
    (
        {**GOOD, 'reference_kind': 'chirp', 'reference_frequency_end': [80.0, 2.0, 2.0]},
        r'reference_frequency_end=.*frequencies in \[0, 50\] Hz',
    ),
    (
        {
            **GOOD,
            'reference_kind': 'chirp',
            'reference_frequency_start': [0.0, 0.1, 0.1],
            'reference_frequency_end': [0.0, 2.0, 2.0],
        },
        r'a sweep: f0 or f1 > 0 Hz',
    ),
    ({'reference_amplitude': [0.1, 0.0]}, r'reference_amplitude=.* must be a list of 3 numbers'),
]


@pytest.mark.parametrize('cls', [ControllerParams, PIDParams, INDIParams])
@pytest.mark.parametrize('overrides, message', BAD)
def test_bad_reference_parameters_are_refused_in_one_line(cls, overrides, message):
    with pytest.raises(ParamError, match=message) as err:
        cls.from_mapping(overrides)
    text = str(err.value)
    assert '\n' not in text and text.startswith(f'{cls.WHAT}: reference_')
    cls.from_mapping(GOOD)  # the good one passes


def test_a_moving_reference_takes_no_constant_omega_desired():
    with pytest.raises(ParamError, match=r"omega_desired=.*unless reference_kind is 'constant'"):
        ControllerParams.from_mapping({**GOOD, 'omega_desired': [0.1, 0.0, 0.0]})
