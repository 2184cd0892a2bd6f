"""Attitude tracking of a moving reference on the ideal plant, headless, against bounds derived
from each law (quad_ftc_control.reference gives q_d(t), omega_d(t), omega_d'(t)).

The reference: chirps on all three Euler angles at once about a base attitude 20 deg off the
identity, so omega_d, expressed in {B_d}, differs from its {I} components and the gyroscopic
terms act (a wrong frame for omega_d, or a wrong sign of a term of eq. 56, would show as an error
of the order of the excitation). The plant starts 5 deg off q_d(0) in roll.

The paper's law (iifc, iifc_control_law, smc, oracle). With the omega_d terms, eq. (56) is exact
on the ideal plant, so the continuous-time loop gives J s' = -Gamma s - rho0 s / phi inside the
boundary layer: s decays at (Gamma_i + rho0 / phi) / J_i, about 740 1/s. What remains is the
sampled law: tau is computed from Pi at t_k and held over [t_k, t_k + h], so each period leaves
h^2/2 Pi' in J s, and the steady sliding variable is |s_i| <= (h / 2) max|Pi_i'| / (Gamma_i +
rho0 / phi), Pi' taken along the reference (omega~ = 0: Pi = -omega_d x J omega_d - J omega_d').
On s = omega~ + K_s e_v (eq. 52), eq. (50) is e_v' = 1/2 (s - K_s e_v) to first order, whose
impulse response is positive with gain 1 / k_s,i: |e_v,i| <= max|s_i| / k_s,i. The initial
error decays as exp(-k_s,min t / 2) (Lemma 1). Angle bound: 2 |e_v| plus that transient.

The baselines (pid, indi): looser, and each explained by what their laws leave out.
"""

from functools import lru_cache
import math

import numpy as np
import pytest

from quad_ftc_common.quaternion import (
    error_angle_deg_array,
    quat_multiply_floats,
    quat_multiply_wxyz_array,
)
from quad_ftc_control import registry
from quad_ftc_control.baselines.core import attitude_error, rotation_vector_small
from quad_ftc_control.baselines.indi import INDIController
from quad_ftc_control.baselines.pid import PIDController, torque_scale
from quad_ftc_control.controller import AttitudeController
from quad_ftc_control.reference import AttitudeReference
from quad_ftc_fault.faults import FaultSchedule
from quad_ftc_sim.closed_loop import run_closed_loop
from quad_ftc_sim.plant import Plant, PlantParams

pytestmark = pytest.mark.integration

H = 1.0 / 500.0  # control period [s]
DURATION = 11.0  # [s]
WINDOW = (9.0, 11.0)  # where the error is judged [s]: the reference still moving
INITIAL_ERROR_RAD = math.radians(5.0)
AXIS = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
Q_BASE = (math.cos(math.radians(10.0)), *(math.sin(math.radians(10.0)) * AXIS))
REFERENCE = {
    'reference_kind': 'chirp',
    'reference_amplitude': [0.15, 0.12, 0.2],
    'reference_start': [1.0, 1.0, 1.0],
    'reference_duration': [12.0, 12.0, 12.0],
    'reference_frequency_start': [0.3, 0.5, 0.2],
    'reference_frequency_end': [1.0, 0.2, 0.6],
    'reference_transition': 1.0,
    'q_desired_wxyz': list(Q_BASE),
}


class SMCWithoutFeedForward(AttitudeController):
    """The negative control: the same law regulating to q_d(t) with omega_d = omega_d' = 0."""

    def _track(self, t):
        super()._track(t)
        self._omega_desired = [0.0, 0.0, 0.0]
        self._omega_desired_dot = [0.0, 0.0, 0.0]


class PIDWithoutFeedForward(PIDController):
    def _setpoint(self, t, q, omega):
        return self.reference.at(t).q_wxyz, None


class INDIWithoutFeedForward(INDIController):
    def _acceleration_reference(self, t, q, omega):
        p = self.params
        e = attitude_error(q, self.reference.at(t).q_wxyz)
        phi = rotation_vector_small(e)
        return e, [
            kr * (-ka * a - w) for kr, ka, a, w in zip(p.rate_gain, p.attitude_gain, phi, omega)
        ]


NEGATIVE = {
    'smc': SMCWithoutFeedForward,
    'pid': PIDWithoutFeedForward,
    'indi': INDIWithoutFeedForward,
}
PLANT_INERTIA = PlantParams().inertia  # the ideal plant's J [kg m^2] (PIDParams has no model J)


def flight(name: str, feed_forward: bool = True):
    """(t, true error angle to q_d(t) [deg], the reference samples, the core's params)."""
    t, angle, samples, params, _ = flown(name, feed_forward, INITIAL_ERROR_RAD)
    return t, angle, samples, params


@lru_cache(maxsize=None)
def flown(name: str, feed_forward: bool, initial_error_rad: float, observer_reference=True):
    """:func:`flight` from ``initial_error_rad`` off q_d(0) in roll, and the record of the run;
    ``observer_reference=False``: the observer is not given the moving reference."""
    registration = registry.resolve(name)
    params = registration.make_params(REFERENCE)
    core = registration.core(params) if feed_forward else NEGATIVE[name](params)
    if not observer_reference:
        core.observer.set_reference = lambda *reference: None
    half = 0.5 * initial_error_rad
    q0 = quat_multiply_floats(Q_BASE, (math.cos(half), math.sin(half), 0.0, 0.0))
    plant = Plant(PlantParams(initial_attitude_wxyz=q0), FaultSchedule([]))
    out = run_closed_loop(plant, core, DURATION, 1.0 / H)
    reference = AttitudeReference(params, params.q_desired_wxyz)
    samples = [reference.at(t) for t in out['t']]
    q_d = np.array([s.q_wxyz for s in samples])
    e = quat_multiply_wxyz_array(q_d * [1.0, -1.0, -1.0, -1.0], out['q_wxyz'])
    return out['t'], error_angle_deg_array(e), samples, params, out


def window_max(t, angle) -> float:
    return float(angle[(t >= WINDOW[0]) & (t <= WINDOW[1])].max())


def along_reference(t, samples, params):
    """omega_d, omega_d', |omega_d''| and |d/dt (omega_d x J omega_d)| on the time grid."""
    inertia = np.array(PLANT_INERTIA)
    w = np.array([s.omega for s in samples])
    w_dot = np.array([s.omega_dot for s in samples])
    w_ddot = np.gradient(w_dot, t, axis=0)
    gyro_dot = np.gradient(np.cross(w, inertia * w), t, axis=0)
    return w, w_dot, w_ddot, gyro_dot


def paper_law_bound_deg(t, samples, params) -> float:
    """The module docstring's bound on the error angle over WINDOW [deg]."""
    inertia = np.array(params.inertia)
    _, w_dot, w_ddot, gyro_dot = along_reference(t, samples, params)
    pi_dot = np.abs(-gyro_dot - inertia * w_ddot).max(axis=0)
    k = np.array(params.gamma_s) + params.rho0 / params.boundary_layer_width
    s_max = 0.5 * H * pi_dot / k
    assert np.all(s_max < params.boundary_layer_width)  # inside the layer, where k holds
    e_v = s_max / np.array(params.k_s)
    transient = (
        2.0
        * math.sin(0.5 * INITIAL_ERROR_RAD)
        * math.exp(-0.5 * min(params.k_s) * WINDOW[0] * math.cos(0.5 * INITIAL_ERROR_RAD))
    )
    return math.degrees(2.0 * float(np.linalg.norm(e_v)) + transient)


@pytest.mark.parametrize('name', ['iifc', 'iifc_control_law', 'smc', 'oracle'])
def test_the_papers_law_tracks_to_its_sampling_bound(name):
    t, angle, samples, params = flight(name)
    bound = paper_law_bound_deg(t, samples, params)
    assert angle[0] == pytest.approx(5.0, abs=1e-6)
    assert bound < 0.003  # the bound itself is tiny against the 7-11 deg excitation
    assert window_max(t, angle) < bound
    # and it converged: the error at the end is below the bound too, far below the start
    assert angle[-1] < bound


def test_tracking_leaves_the_observers_estimate_at_the_true_lambda():
    """No fault (lambda = 1) and no initial error: the observers must not read the moving
    reference as a loss of effectiveness. The control-law observer's beta goes through the law,
    so its X holds q_d, omega_d, omega_d' at the sample (observer_control_law, set_reference);
    without them its estimate drifts."""
    for name in ('iifc', 'iifc_control_law'):
        out = flown(name, True, 0.0)[4]
        assert np.abs(out['ctrl_lambda_hat'] - 1.0).max() < 1e-6, name
    stale = flown('iifc_control_law', True, 0.0, observer_reference=False)[4]
    assert np.abs(stale['ctrl_lambda_hat'] - 1.0).max() > 1e-4


def test_without_the_omega_d_terms_the_same_law_lags_the_reference():
    t, angle, samples, params = flight('smc', feed_forward=False)
    # s = 0 makes K_s e_v = -(omega - R~ 0): a lag of about |omega_d| / k_s, degrees
    assert window_max(t, angle) > 100.0 * paper_law_bound_deg(t, samples, params)


def pid_bound_deg(t, samples, params) -> float:
    """PX4's cascade with the rate feed-forward but no acceleration feed-forward: the rate PID
    needs a rate error e_r to produce J omega_d'; with D on the measured rate, J omega' = K_P S
    e_r - K_D S omega' (S the torque scale), so e_r = (J + K_D S) / (K_P S) omega_d' (the rate
    loop, crossing over near 57 rad/s, in quasi-steady state against a reference below 7 rad/s;
    the integrator only lowers it), plus the gyro filter's group delay sqrt(2) / (2 pi f_c) times
    omega_d'. The attitude law phi' = -P phi - e_r gives |phi_i| <= max|e_r,i| / P_i."""
    _, w_dot, _, _ = along_reference(t, samples, params)
    scale = np.array(torque_scale(params.arm_length, params.yaw_coefficient, params.thrust_max))
    inertia = np.array(PLANT_INERTIA)
    k_p, k_d = np.array(params.rate_p), np.array(params.rate_d)
    delay = math.sqrt(2.0) / (2.0 * math.pi * params.gyro_cutoff_hz)
    e_r = ((inertia + k_d * scale) / (k_p * scale) + delay) * np.abs(w_dot).max(axis=0)
    return math.degrees(float(np.linalg.norm(e_r / np.array(params.attitude_p))))


def indi_bound_deg(t, samples, params) -> float:
    """INDI with the acceleration feed-forward: the rotors follow nu about one control period
    late (the held command, h/2, and the backward-difference rate derivative of the increment,
    h/2), and the gyroscopic torque, which the increment cancels only through the filter H,
    about its group delay sqrt(2) / (2 pi f_c) late: |delta a_i| <= h |omega_d,i''| +
    tau_H |d/dt (omega x J omega)_i| / J_i. The error loop phi'' + K_rate phi' + K_rate K_att phi
    = delta a has real poles (positive impulse response) and gain 1 / (K_rate K_att)."""
    _, _, w_ddot, gyro_dot = along_reference(t, samples, params)
    inertia = np.array(params.inertia)
    tau = math.sqrt(2.0) / (2.0 * math.pi * params.filter_cutoff_hz)
    delta_a = H * np.abs(w_ddot).max(axis=0) + tau * np.abs(gyro_dot).max(axis=0) / inertia
    gain = np.array(params.rate_gain) * np.array(params.attitude_gain)
    return math.degrees(float(np.linalg.norm(delta_a / gain)))


@pytest.mark.parametrize('name, bound_of', [('pid', pid_bound_deg), ('indi', indi_bound_deg)])
def test_the_baselines_track_within_their_looser_bounds(name, bound_of):
    t, angle, samples, params = flight(name)
    bound = bound_of(t, samples, params)
    assert window_max(t, angle) < bound
    # without the feed-forward the same baseline lags by about |omega_d| / P: several times more
    t_neg, angle_neg, _, _ = flight(name, feed_forward=False)
    assert window_max(t_neg, angle_neg) > 4.0 * window_max(t, angle)
    assert window_max(t_neg, angle_neg) > bound
