"""Baseline ``indi``: incremental nonlinear dynamic inversion of the attitude (pure, no lambda).

INDI (Smeur, Chu and de Croon, "Adaptive incremental nonlinear dynamic inversion for attitude
control of micro air vehicles", J. Guidance, Control, and Dynamics 39(3), 2016; fault-tolerant on
quadrotors: Sun, Wang, Chu and de Visser, "Incremental nonlinear fault-tolerant control of a
quadrotor with complete loss of two opposing rotors", IEEE Trans. Robotics 37(1), 2021) replaces
the model of everything but the actuators by the measured angular acceleration. From
J omega' = -omega x J omega + L f + d, the torque needed for a desired angular acceleration nu,
taken as an increment on what the rotors produce now, is

    L f = L f_0 + J (nu - omega'_0),

where omega'_0 and f_0 must be the acceleration and the rotor thrust of the same instant. Both are
only available filtered, so both go through the same filter H (Smeur et al.'s synchronisation):

* omega'_f: the derivative of H(omega), the gyro low-passed by a second-order Butterworth at
  ``filter_cutoff_hz`` (8 Hz: STABILIZATION_INDI_FILT_CUTOFF, Paparazzi's default and the
  Crazyflie's) and differenced over the sample interval;
* f_f = H(f_bar): f_bar the modelled mean rotor thrust over the interval just ended, from a
  first-order actuator model with an integer delay (:class:`quad_ftc_control.controller.
  ActuatorModel`, the model the iifc regressor uses; time constants and delay in the parameters,
  matched to the plant's rotors).

With the same H on both, J omega'_f - L f_f = H(J omega' - L f) = H(d - omega x J omega): the
increment cancels the filtered unmodelled torque, and nu acts through the rotors alone; a constant
disturbance is rejected as fast as the filter and the rotors settle, with no integrator.

The outer loop is the Crazyflie's cascade (controller_indi.c): rate_sp = -K_att phi and
nu = K_rate (rate_sp - omega), phi = 2 sign(e0) e_v the attitude error of eq. (12) as a rotation
vector, omega the unfiltered gyro; gains STABILIZATION_INDI_REF_ERR (5 1/s) and REF_RATE
(24 1/s): nu = -K_rate K_att phi - K_rate omega, a closed attitude loop s^2 + 24 s + 120 (poles
-7.1 and -16.9 rad/s) once the inner loop follows nu. Gains of 0 leave the inner loop alone
(nu = 0: what the disturbance-rejection analysis looks at). A moving reference
(:mod:`quad_ftc_control.reference`) adds its feed-forward: rate_sp = -K_att phi + R~ omega_d,
nu = K_rate (rate_sp - omega) + d/dt (R~ omega_d) (``INDIController._acceleration_reference``).

The torque L f_f + J (nu - omega'_f) goes to the rig's allocation (all lambda_hat = 1) with the
collective thrust held: the increment Delta f solves J (nu - omega'_f) = L Delta f in the torque
directions, within the rotor limits. The command the allocation clamps is what the actuator model
follows, so saturation winds nothing up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.baselines.core import (
    BaselineCore,
    attitude_error,
    feed_forward,
    moving_reference,
    rotation_vector_small,
)
from quad_ftc_control.baselines.filters import Butterworth2
from quad_ftc_control.controller import ActuatorModel
from quad_ftc_control.params import (
    check_actuator_model,
    check_inertia,
    check_vehicle_model,
    requirement,
)
from quad_ftc_control.reference import ReferenceParams

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class INDIParams(ReferenceParams):
    """Parameters of the ``indi`` baseline (config/controller_indi.yaml gives each one's source).
    The actuator model fields have the names and meaning of the controller's ``actuator_model``
    regressor (ControllerParams)."""

    WHAT = 'indi'

    inertia: tuple = (1.34e-2, 1.31e-2, 2.54e-2)  # model J diagonal [kg m^2]
    arm_length: float = 0.225  # model l [m]
    yaw_coefficient: float = 0.25  # model epsilon [m]
    collective_thrust: float = 1.5 * 9.81  # T held by the allocation [N]
    thrust_min: float = 0.0  # lower rotor limit of the allocation [N]
    thrust_max: float = 8.0  # upper rotor limit of the allocation [N]
    q_desired_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)  # q_d (Section 4: [1 0 0 0])
    filter_cutoff_hz: float = 8.0  # H: second-order Butterworth cut-off [Hz]
    attitude_gain: tuple = (5.0, 5.0, 5.0)  # K_att: rate_sp = -K_att phi [1/s]
    rate_gain: tuple = (24.0, 24.0, 24.0)  # K_rate: nu = K_rate (rate_sp - omega) [1/s]
    actuator_time_constant: float = 0.0  # model rotor lag, spin-up [s]; 0 = ideal
    actuator_time_constant_down: float = -1.0  # spin-down [s]; < 0 = same as spin-up
    actuator_delay_steps: int = 0  # model transport delay [control periods]

    def validate(self) -> None:
        need = requirement(self)
        check_inertia(self, need)
        check_vehicle_model(self, need)
        self.validate_reference()
        need(
            0 < self.filter_cutoff_hz < 250,
            'filter_cutoff_hz',
            'a cut-off in (0, 250) Hz (below the Nyquist frequency at 500 Hz control)',
        )
        need(all(k >= 0 for k in self.attitude_gain), 'attitude_gain', 'three gains >= 0 [1/s]')
        need(all(k >= 0 for k in self.rate_gain), 'rate_gain', 'three gains >= 0 [1/s]')
        check_actuator_model(self, need)


class INDIOutput(NamedTuple):
    t: float  # sample time answered [s]
    thrust: Vec  # rotor thrust commands (4,) [N]
    torque: Vec  # L f_f + J (nu - omega'_f), asked of the allocation (3,) [N m]
    e_q_wxyz: Vec  # attitude error eq. (12), q_d^-1 (x) q (4,)
    omega_dot_filtered: Vec  # omega'_f, the derivative of the filtered gyro (3,) [rad/s^2]
    nu: Vec  # angular acceleration reference of the outer loop (3,) [rad/s^2]
    thrust_filtered: Vec  # f_f, the modelled rotor thrust through H (4,) [N]
    saturated: bool  # the rotor limits changed the torque


class INDIController(BaselineCore):
    """The ``indi`` baseline of the module docstring."""

    TELEMETRY = ('e_q_wxyz', 'torque')  # the output fields with a topic (quad_ftc_control.plugin)

    def __init__(self, params: INDIParams = INDIParams()):
        super().__init__()
        self.params = params
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self._L_rows = tuple(tuple(row) for row in self.L.tolist())
        self.allocator = Allocator(self.L, params.thrust_min, params.thrust_max)
        self._q_desired = tuple(params.q_desired_wxyz)
        self.reference = moving_reference(params)  # None: q_d constant
        self._hover = [0.25 * params.collective_thrust] * 4
        self._gyro = Butterworth2(params.filter_cutoff_hz, [0.0] * 3)
        self._thrust = Butterworth2(params.filter_cutoff_hz, self._hover)
        self.actuator_model = ActuatorModel(params)

    def _acceleration_reference(self, t: float, q: tuple, omega: tuple) -> tuple:
        """(e of eq. 12, nu [rad/s^2]) at t [s]. With a moving reference the cascade follows it as
        INDI does (Smeur et al.: nu = omega_ref' + K (omega_ref - omega)): rate_sp = -K_att phi +
        b with b = R~ omega_d the desired rate in the body frame (eq. 15), and nu adds b', the
        angular acceleration that keeps omega~ = 0 (eq. 51; baselines.core.feed_forward)."""
        p = self.params
        if self.reference is None:
            e = attitude_error(q, self._q_desired)
            phi = rotation_vector_small(e)
            nu = [
                k_rate * (-k_att * angle - w)
                for k_rate, k_att, angle, w in zip(p.rate_gain, p.attitude_gain, phi, omega)
            ]
            return e, nu
        ref = self.reference.at(t)
        e = attitude_error(q, ref.q_wxyz)
        phi = rotation_vector_small(e)
        b, b_dot = feed_forward(e, ref.omega, ref.omega_dot, omega)
        nu = [
            k_rate * (-k_att * angle + bi - w) + ai
            for k_rate, k_att, angle, bi, w, ai in zip(
                p.rate_gain, p.attitude_gain, phi, b, omega, b_dot
            )
        ]
        return e, nu

    def step(self, t: float, h: float | None, q: tuple, omega: tuple) -> INDIOutput:
        p = self.params
        if h is None:  # first sample: at rest, rotors at hover
            self._gyro.reset(omega)
            self._thrust.reset(self._hover)
            self.actuator_model = ActuatorModel(p)
            omega_dot = [0.0, 0.0, 0.0]
            thrust_f = list(self._hover)
        else:
            previous = self._gyro.output
            rate_f = self._gyro.step(omega, h)
            omega_dot = [(r - r0) / h for r, r0 in zip(rate_f, previous)]
            thrust_f = self._thrust.step(self.actuator_model.advance(h).tolist(), h)
        e, nu = self._acceleration_reference(t, q, omega)
        torque = [
            sum(l_ij * f_j for l_ij, f_j in zip(row, thrust_f)) + j * (a - a_f)
            for row, j, a, a_f in zip(self._L_rows, p.inertia, nu, omega_dot)
        ]
        f0, f1, f2, f3, saturated, _ = self.allocator.allocate_floats(
            torque[0], torque[1], torque[2], p.collective_thrust, 1.0, 1.0, 1.0, 1.0
        )
        self.actuator_model.command([f0, f1, f2, f3])
        # one array for all vector fields, each field a slice (one numpy call instead of six)
        a = np.array([f0, f1, f2, f3, *torque, *e, *omega_dot, *nu, *thrust_f])
        return INDIOutput(t, a[0:4], a[4:7], a[7:11], a[11:14], a[14:17], a[17:21], saturated)
