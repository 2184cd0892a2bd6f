"""Baseline ``pid``: PX4's multicopter attitude cascade with PX4's default gains (pure, no lambda).

1. Attitude: the tilt-prioritised quaternion P law of mc_att_control (:mod:`.tilt_priority`;
   MC_ROLL_P, MC_PITCH_P, MC_YAW_P, MC_YAW_WEIGHT, the rate limits MC_*RATE_MAX).
2. Rate: mc_rate_control's PID (RateControl::update), per axis, on the gyro low-passed at
   IMU_GYRO_CUTOFF (PX4's vehicle_angular_velocity, a second-order Butterworth):

       u = K_P (omega_sp - omega_f) + I - K_D alpha_f,
       I <- clamp(I + i_factor K_I (omega_sp - omega_f) h, +-INT_LIM)   (after u, as PX4 does)

   with alpha_f the derivative of omega_f low-passed again at IMU_DGYRO_CUTOFF: D acts on the
   measured rate, not on the error, so a setpoint step gives no derivative kick. i_factor =
   max(0, 1 - (e / 400 deg/s)^2) is PX4's reduction of the I gain at large rate errors. No
   feed-forward (MC_*RATE_FF = 0) and MC_*RATE_K = 1, PX4's defaults.
3. The torque goes to the rig's allocation (:class:`quad_ftc_control.allocation.Allocator`, all
   lambda_hat = 1) with the collective thrust held.

Units. PX4's rate controller outputs a normalised torque in [-1, 1] per axis, which its control
allocation (ControlAllocationPseudoInverse, normalize_rpy) turns into normalised rotor commands in
[0, 1]: the pseudo-inverse of the effectiveness matrix with its roll and pitch columns scaled to
norm sqrt(n/2) over the n rotors they use, and its yaw column to a largest entry of 1. A PX4 gain
therefore means "fraction of the mixer's full deflection per unit error", and the one mapping that
gives PX4's gains that same meaning on this vehicle is

    torque [N m] = normalised output x the torque this vehicle's mixer gives at full deflection.

With L of eq. (3) (each rotor at +-l in roll and pitch, +-epsilon in yaw) and the rotors' full
range thrust_max (PX4's CA_ROTOR*_CT, thrust = CT u, u in [0, 1]): a full roll (pitch) command
moves every rotor by +-thrust_max / sqrt(2), i.e. 2 sqrt(2) l thrust_max; a full yaw command moves
every rotor by +-thrust_max, i.e. 4 epsilon thrust_max. For l = 0.225 m, epsilon = 0.25 m, 8 N:
(5.09, 5.09, 8.0) N m (:func:`torque_scale`). Scaling by J instead would need a reference vehicle
whose bandwidth PX4's defaults are meant to give; PX4 names none (the defaults are tuned on
typical 250-500 mm frames), while the mixer mapping follows from PX4's own code. The result here:
rate-loop crossover about K_P scale / J_x = 0.15 x 5.09 / 0.0134 = 57 rad/s in roll, with the
attitude P of 6.5 1/s outside it.

Tracking (a moving reference, :mod:`quad_ftc_control.reference`): the attitude law takes q_d(t),
and its rate setpoint adds the reference's body rate R~ omega_d (eq. 15) before the limits, as
AttitudeControl::update adds its yaw-rate feed-forward; the rate PID is PX4's, with no
acceleration feed-forward.

Not modelled: PX4's attitude reference model (recent versions' MC_REF_*: the reference here is
given whole, q_d(t) with its omega_d(t)), the
yaw-torque low-pass MC_YAW_TQ_CUTOFF (with epsilon = 0.25 m this vehicle's yaw rate loop is as
fast as roll, about 60 rad/s, where a 2 Hz filter would remove most of its phase margin), and the
integrator's direction-wise freeze on mixer saturation (the allocator here gives up the collective
thrust first and reports only whether the torque was cut).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.baselines import tilt_priority
from quad_ftc_control.baselines.core import (
    BaselineCore,
    attitude_error,
    feed_forward,
    moving_reference,
)
from quad_ftc_control.baselines.filters import Butterworth2
from quad_ftc_control.params import check_vehicle_model, requirement
from quad_ftc_control.reference import ReferenceParams

Vec = NDArray[np.float64]


def torque_scale(arm_length: float, yaw_coefficient: float, thrust_max: float) -> tuple:
    """Torque [N m] of PX4's normalised full deflection per axis on this vehicle (see the module
    docstring): (2 sqrt(2) l f_max, 2 sqrt(2) l f_max, 4 epsilon f_max)."""
    roll = 2.0 * math.sqrt(2.0) * arm_length * thrust_max
    return (roll, roll, 4.0 * yaw_coefficient * thrust_max)


@dataclass(frozen=True)
class PIDParams(ReferenceParams):
    """Parameters of the ``pid`` baseline; gains are PX4's defaults in PX4's normalised units
    (config/controller_pid.yaml gives each one's source)."""

    WHAT = 'pid'

    arm_length: float = 0.225  # model l [m] (torque scale, allocation)
    yaw_coefficient: float = 0.25  # model epsilon [m]
    collective_thrust: float = 1.5 * 9.81  # T held by the allocation [N]
    thrust_min: float = 0.0  # lower rotor limit of the allocation [N]
    thrust_max: float = 8.0  # upper rotor limit [N], also of the torque scale
    q_desired_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)  # q_d (Section 4: [1 0 0 0])
    attitude_p: tuple = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s]
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT [-], in (0, 1]
    rate_max_deg: tuple = (220.0, 220.0, 200.0)  # MC_ROLLRATE_MAX, ..PITCH.., ..YAW.. [deg/s]
    rate_p: tuple = (0.15, 0.15, 0.2)  # MC_*RATE_P [1 per rad/s], normalised torque
    rate_i: tuple = (0.2, 0.2, 0.1)  # MC_*RATE_I [1 per rad]
    rate_d: tuple = (0.003, 0.003, 0.0)  # MC_*RATE_D [1 per rad/s^2]
    rate_integrator_limit: tuple = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_.., MC_YR_.. [-]
    i_factor_rate_deg: float = 400.0  # PX4's I-gain reduction scale [deg/s]
    gyro_cutoff_hz: float = 40.0  # IMU_GYRO_CUTOFF [Hz]; 0 = off
    dgyro_cutoff_hz: float = 20.0  # IMU_DGYRO_CUTOFF [Hz]; 0 = off

    def validate(self) -> None:
        need = requirement(self)
        check_vehicle_model(self, need)
        self.validate_reference()
        need(all(p > 0 for p in self.attitude_p), 'attitude_p', 'three gains > 0 [1/s]')
        need(0 < self.yaw_weight <= 1, 'yaw_weight', 'in (0, 1]')
        need(all(r > 0 for r in self.rate_max_deg), 'rate_max_deg', 'three limits > 0 deg/s')
        need(all(p > 0 for p in self.rate_p), 'rate_p', 'three gains > 0')
        need(all(i >= 0 for i in self.rate_i), 'rate_i', 'three gains >= 0')
        need(all(d >= 0 for d in self.rate_d), 'rate_d', 'three gains >= 0')
        need(
            all(lim >= 0 for lim in self.rate_integrator_limit),
            'rate_integrator_limit',
            'three limits >= 0',
        )
        need(self.i_factor_rate_deg > 0, 'i_factor_rate_deg', '> 0 deg/s')
        for name in ('gyro_cutoff_hz', 'dgyro_cutoff_hz'):
            need(
                0 <= getattr(self, name) < 250,
                name,
                '0 (off) or a cut-off below 250 Hz, the Nyquist frequency at 500 Hz control',
            )


class PIDOutput(NamedTuple):
    t: float  # sample time answered [s]
    thrust: Vec  # rotor thrust commands (4,) [N]
    torque: Vec  # torque asked of the allocation (3,) [N m]
    e_q_wxyz: Vec  # attitude error eq. (12), q_d^-1 (x) q (4,)
    rate_setpoint: Vec  # output of the attitude P law (3,) [rad/s]
    rate_filtered: Vec  # gyro after IMU_GYRO_CUTOFF (3,) [rad/s]
    angular_acceleration: Vec  # its derivative after IMU_DGYRO_CUTOFF (3,) [rad/s^2]
    rate_integral: Vec  # integrator I after this step, times the torque scale (3,) [N m]
    saturated: bool  # the rotor limits changed the torque


class PIDController(BaselineCore):
    """The ``pid`` baseline of the module docstring."""

    TELEMETRY = ('e_q_wxyz', 'torque')  # the output fields with a topic (quad_ftc_control.plugin)

    def __init__(self, params: PIDParams = PIDParams()):
        super().__init__()
        self.params = params
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self.allocator = Allocator(self.L, params.thrust_min, params.thrust_max)
        self.torque_scale = torque_scale(
            params.arm_length, params.yaw_coefficient, params.thrust_max
        )
        self._q_desired = tuple(params.q_desired_wxyz)
        self.reference = moving_reference(params)  # None: q_d constant
        self._rate_limit = tuple(math.radians(r) for r in params.rate_max_deg)
        self._i_factor_rate = math.radians(params.i_factor_rate_deg)
        self._gyro = Butterworth2(params.gyro_cutoff_hz, [0.0] * 3)
        self._dgyro = Butterworth2(params.dgyro_cutoff_hz, [0.0] * 3)
        self._integral = [0.0, 0.0, 0.0]  # I, normalised torque

    def _setpoint(self, t: float, q: tuple, omega: tuple) -> tuple:
        """(q_d, rate feed-forward) at t [s]: the constant q_d and None, or the reference's q_d(t)
        and its rate in the body frame R~ omega_d (eq. 15), added to the attitude law's rate
        setpoint as PX4 adds its feed-forward (no acceleration term: PX4's rate PID has none)."""
        if self.reference is None:
            return self._q_desired, None
        ref = self.reference.at(t)
        e = attitude_error(q, ref.q_wxyz)
        rate_ff, _ = feed_forward(e, ref.omega, ref.omega_dot, omega)
        return ref.q_wxyz, rate_ff

    def step(self, t: float, h: float | None, q: tuple, omega: tuple) -> PIDOutput:
        p = self.params
        if h is None:  # first sample: filters at rest at it
            self._gyro.reset(omega)
            self._dgyro.reset([0.0, 0.0, 0.0])
            rate = list(omega)
            accel = [0.0, 0.0, 0.0]
        else:
            previous = self._gyro.output
            rate = self._gyro.step(omega, h)
            accel = self._dgyro.step([(r - r0) / h for r, r0 in zip(rate, previous)], h)
        q_desired, rate_ff = self._setpoint(t, q, omega)
        rate_sp = tilt_priority.rate_setpoint(
            q, q_desired, p.attitude_p, p.yaw_weight, self._rate_limit, rate_ff
        )
        integral = self._integral
        torque = []
        for i in range(3):
            error = rate_sp[i] - rate[i]
            u = p.rate_p[i] * error + integral[i] - p.rate_d[i] * accel[i]
            torque.append(u * self.torque_scale[i])
            if h is not None:
                # PX4 RateControl::updateIntegral: I grows after the output, slower at large errors
                x = error / self._i_factor_rate
                i_factor = max(0.0, 1.0 - x * x)
                lim = p.rate_integrator_limit[i]
                integral[i] = min(max(integral[i] + i_factor * p.rate_i[i] * error * h, -lim), lim)
        f0, f1, f2, f3, saturated, _ = self.allocator.allocate_floats(
            torque[0], torque[1], torque[2], p.collective_thrust, 1.0, 1.0, 1.0, 1.0
        )
        e = attitude_error(q, q_desired)
        integral_torque = [i * k for i, k in zip(integral, self.torque_scale)]
        # one array for all vector fields, each field a slice (one numpy call instead of seven)
        a = np.array([f0, f1, f2, f3, *torque, *e, *rate_sp, *rate, *accel, *integral_torque])
        return PIDOutput(
            t, a[0:4], a[4:7], a[7:11], a[11:14], a[14:17], a[17:20], a[20:23], saturated
        )
