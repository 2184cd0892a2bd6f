"""The rig's plant: attitude dynamics, rotors with lag and limits, faults, IMU (pure Python, no
rclpy).

Contract: ``plant.step(thrust_cmd, duration)`` holds the command (zero-order hold) for ``duration``
seconds, integrating at ``plant_rate``: classical RK4 on [q (wxyz), omega], the rotor lag exactly
(it is linear); the unit quaternion is renormalised after each sub-step.
``plant.measure(sample_period)`` returns an IMU sample.

Signal chain per rotor: command -> clamp to [thrust_min, thrust_max] -> first-order motor lag (time
constant ``motor_time_constant``; 0 = ideal, the rotor follows the command at once) -> thrust
scale (``thrust_scale``: the rotor's thrust coefficient against the nominal one; 1 by default) ->
fault (quad_ftc_fault, applied to the actual thrust) -> torque through L of eq. (3) -> eq. (5).

The hot path uses plain Python floats: for 3- and 4-vectors numpy's per-call overhead dominates the
arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from quad_ftc_common.params import ParamError, ParamsBase, require
from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_fault.faults import FaultApplier, FaultSchedule
from quad_ftc_sim.dynamics import quat_times_rotvec_wxyz

__all__ = ['PlantParams', 'Plant', 'ImuSample', 'ParamError', 'ScaledThrust']

_F64 = np.dtype(np.float64)
_NOISE_BLOCK = 256  # IMU samples of noise drawn per call of the generator

# Hover of the nominal vehicle used to state the rig's collective thrust (attitude-only rig):
# mass 1.5 kg, g = 9.81 m/s^2 -> 14.715 N in all, 3.67875 N per rotor.
HOVER_THRUST_PER_ROTOR = 1.5 * 9.81 / 4.0

# [rad/s] Coulomb friction of the gimbal as c tanh(omega / FRICTION_SMOOTHING_RATE): a smooth sign,
# so RK4 sees a continuous right-hand side. Below ~0.01 rad/s (0.6 deg/s) the friction torque
# fades to zero instead of holding the gimbal (no stiction model): the rig's attitude errors of
# interest move the gimbal faster than that. Its slope c / (J * rate) stays below 4 1/ms for
# c <= 0.5 N m, well inside RK4's stability at the 1 ms plant step.
FRICTION_SMOOTHING_RATE = 0.01


@dataclass(frozen=True)
class PlantParams(ParamsBase):
    """Plant parameters. Defaults: the paper's rig (Section 4) with ideal rotors and sensors."""

    WHAT = 'plant'

    inertia: tuple = (1.34e-2, 1.31e-2, 2.54e-2)  # J = diag(J1, J2, J3) [kg m^2], Section 4
    arm_length: float = 0.225  # l [m], Section 4
    yaw_coefficient: float = 0.25  # epsilon, force-to-moment coefficient [m],
    #                                                Section 4
    thrust_min: float = 0.0  # rotor thrust lower limit [N]
    thrust_max: float = 8.0  # rotor thrust upper limit [N]
    motor_time_constant: float = 0.0  # first-order rotor lag (spin-up) [s]; 0 = ideal
    motor_time_constant_down: float = -1.0  # spin-down lag [s]; < 0 = same as spin-up
    command_delay_steps: int = 0  # commands act this many step() calls late
    #                                                (transport delay)
    thrust_coefficient: float = 5.84e-6  # k_f in f = k_f n^2 [N/(rad/s)^2]
    plant_rate: float = 1000.0  # integration rate [Hz]
    initial_attitude_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)  # q(0), scalar first, body -> inertial
    initial_rate: tuple = (0.0, 0.0, 0.0)  # omega(0) in {B} [rad/s]
    initial_rotor_thrust: float = HOVER_THRUST_PER_ROTOR  # each rotor's thrust at t = 0 [N]
    gyro_noise_density: float = 0.0  # white gyro noise [rad/s/sqrt(Hz)]
    gyro_bias: tuple = (0.0, 0.0, 0.0)  # constant gyro bias [rad/s]
    attitude_noise_std: float = 0.0  # attitude-estimate noise, per axis [rad]
    disturbance_torque: tuple = (0.0, 0.0, 0.0)  # constant body torque, e.g. CoG offset [N m]
    thrust_scale: tuple = (1.0, 1.0, 1.0, 1.0)  # per rotor: actual / nominal thrust coefficient
    gimbal_viscous_friction: tuple = (0.0, 0.0, 0.0)  # b per body axis [N m s/rad]; 0 = none
    gimbal_coulomb_friction: tuple = (0.0, 0.0, 0.0)  # c per body axis [N m]; 0 = none
    seed: int = 0  # numpy.random.default_rng seed for all noise

    def validate(self) -> None:
        w = 'plant'
        require(
            all(j > 0 for j in self.inertia),
            w,
            'inertia',
            self.inertia,
            'three positive moments of inertia [kg m^2] (J diagonal, hence positive definite)',
        )
        require(self.arm_length > 0, w, 'arm_length', self.arm_length, '> 0 m')
        require(self.yaw_coefficient > 0, w, 'yaw_coefficient', self.yaw_coefficient, '> 0 m')
        require(
            0 <= self.thrust_min < self.thrust_max,
            w,
            'thrust_min/thrust_max',
            (self.thrust_min, self.thrust_max),
            '0 <= thrust_min < thrust_max [N]',
        )
        require(
            self.motor_time_constant >= 0,
            w,
            'motor_time_constant',
            self.motor_time_constant,
            '>= 0 s',
        )
        require(
            self.motor_time_constant_down < 0
            or (self.motor_time_constant_down > 0 and self.motor_time_constant > 0),
            w,
            'motor_time_constant_down',
            self.motor_time_constant_down,
            '< 0 (same as motor_time_constant), or > 0 together with motor_time_constant > 0',
        )
        require(
            0 <= self.command_delay_steps <= 100,
            w,
            'command_delay_steps',
            self.command_delay_steps,
            'an integer in [0, 100]',
        )
        require(
            self.thrust_coefficient > 0, w, 'thrust_coefficient', self.thrust_coefficient, '> 0'
        )
        require(self.plant_rate > 0, w, 'plant_rate', self.plant_rate, '> 0 Hz')
        qn = math.sqrt(sum(x * x for x in self.initial_attitude_wxyz))
        require(
            abs(qn - 1.0) < 1e-6,
            w,
            'initial_attitude_wxyz',
            self.initial_attitude_wxyz,
            'a unit quaternion [w, x, y, z] (norm 1 within 1e-6)',
        )
        require(
            self.thrust_min <= self.initial_rotor_thrust <= self.thrust_max,
            w,
            'initial_rotor_thrust',
            self.initial_rotor_thrust,
            'within [thrust_min, thrust_max]',
        )
        require(
            self.gyro_noise_density >= 0, w, 'gyro_noise_density', self.gyro_noise_density, '>= 0'
        )
        require(
            self.attitude_noise_std >= 0, w, 'attitude_noise_std', self.attitude_noise_std, '>= 0'
        )
        require(
            len(self.thrust_scale) == 4 and all(x > 0 for x in self.thrust_scale),
            w,
            'thrust_scale',
            self.thrust_scale,
            'four positive factors (1 = the nominal thrust coefficient)',
        )
        self._validate_friction()
        require(self.seed >= 0, w, 'seed', self.seed, 'an integer >= 0')

    def _validate_friction(self) -> None:
        w = 'plant'
        for name in ('gimbal_viscous_friction', 'gimbal_coulomb_friction'):
            value = getattr(self, name)
            require(
                len(value) == 3 and all(math.isfinite(x) and x >= 0 for x in value),
                w,
                name,
                value,
                'three finite values >= 0, one per body axis (0 = no friction)',
            )


class ScaledThrust:
    """A rotor whose thrust coefficient is ``scale`` times the nominal one makes ``scale`` times
    the motor's thrust at the same speed; the fault then acts on that thrust: f' = fault(s m),
    as the affine map (gain s, offset) of the motor thrust m for the plant's sub-step."""

    def __init__(self, applier: FaultApplier, scale: tuple):
        self.applier, self.scale = applier, scale
        self.schedule = applier.schedule

    def affine(self, t: float, motor_thrust) -> tuple[list[float], list[float]]:
        s0, s1, s2, s3 = self.scale
        m0, m1, m2, m3 = motor_thrust
        gain, offset = self.applier.affine(t, [s0 * m0, s1 * m1, s2 * m2, s3 * m3])
        return [gain[0] * s0, gain[1] * s1, gain[2] * s2, gain[3] * s3], offset


class ImuSample(NamedTuple):
    t: float  # sample time [s]
    q_wxyz: np.ndarray  # measured attitude, unit quaternion wxyz, body -> inertial
    omega: np.ndarray  # measured body rate [rad/s]


class Plant:
    """Attitude rig. Time is kept as an integer count of plant sub-steps, so t never drifts."""

    def __init__(self, params: PlantParams, fault_schedule: FaultSchedule | None = None):
        self.params = params
        self._dt = 1.0 / params.plant_rate
        self._jx, self._jy, self._jz = params.inertia
        self._L = thrust_map(params.arm_length, params.yaw_coefficient).tolist()  # Python floats
        self._tau_d = tuple(params.disturbance_torque)
        self._faults = self._fault_applier(fault_schedule)
        self._rng = np.random.default_rng(params.seed)
        self._noise: list = []  # normals drawn ahead from _rng, 6 per measure(); see measure
        self._noise_at = 0
        self._steps = 0
        self._y = [
            *params.initial_attitude_wxyz,
            *params.initial_rate,
            *([params.initial_rotor_thrust] * 4),
        ]
        self._thrust_out = [params.initial_rotor_thrust] * 4
        self.thrust_cmd_clamped = np.full(4, params.initial_rotor_thrust)
        self._tau_up = params.motor_time_constant
        self._tau_down = (
            params.motor_time_constant_down
            if params.motor_time_constant_down > 0
            else self._tau_up
        )
        # transport delay: a FIFO of commands, pre-filled with the initial thrust
        self._cmd_queue = [
            [params.initial_rotor_thrust] * 4 for _ in range(params.command_delay_steps)
        ]
        # hot-path constants: L of eq. (3) flattened, and the exact rotor-lag factors of one
        # sub-step, (exp(-h/2 / tau), exp(-h / tau)) for spin-up and spin-down (h, tau fixed)
        self._L_flat = tuple(x for row in self._L for x in row)
        if self._tau_up != 0.0:
            h = self._dt
            self._lag_up = (math.exp(-0.5 * h / self._tau_up), math.exp(-h / self._tau_up))
            self._lag_down = (math.exp(-0.5 * h / self._tau_down), math.exp(-h / self._tau_down))
        self._substeps_of = (None, 0)  # (duration, substeps_for(duration)) of the last step()
        self._friction = (
            tuple(float(x) for x in params.gimbal_viscous_friction),
            tuple(float(x) for x in params.gimbal_coulomb_friction),
        )

    # ----- state access --------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._steps / self.params.plant_rate

    @property
    def true_state(self) -> list:
        """[q0, q1, q2, q3 (wxyz), wx, wy, wz [rad/s]] as plain floats (a copy): the ground
        truth."""
        return self._y[0:7]

    @property
    def q_wxyz(self) -> np.ndarray:
        return np.array(self._y[0:4])

    @property
    def omega(self) -> np.ndarray:
        return np.array(self._y[4:7])

    @property
    def motor_thrust(self) -> np.ndarray:
        """Thrust state of the motors before the fault acts [N]."""
        return np.array(self._y[7:11])

    @property
    def rotor_thrust(self) -> np.ndarray:
        """Actual thrust each rotor produces, after lag, limits and fault [N]."""
        return np.array(self._thrust_out)

    @property
    def rotor_speed(self) -> np.ndarray:
        """Rotor speed n = sqrt(f / k_f) of the motor thrust state [rad/s].

        The speed follows the motor, not the fault: an LOE fault (e.g. a damaged propeller) makes
        less thrust at the same speed; a float fault is modelled as a lost propeller at the same
        speed too.
        """
        return np.sqrt(np.maximum(self.motor_thrust, 0.0) / self.params.thrust_coefficient)

    def true_lambda(self, t: float) -> np.ndarray:
        """The true LOE effectiveness lambda_i of the schedule at time ``t`` [s] (4,): 1 where no
        LOE-type fault is in force (``FaultSchedule.lambda_truth``), what the injector publishes
        on ``fault/lambda``."""
        return self._faults.schedule.lambda_truth(t)

    def set_fault_schedule(self, schedule: FaultSchedule) -> None:
        self._faults = self._fault_applier(schedule)

    def _fault_applier(self, schedule: FaultSchedule | None):
        """The faults of ``schedule``, with the rotors' thrust scale in front when it is not 1
        (the default path is the FaultApplier itself, unchanged)."""
        applier = FaultApplier(schedule, self.params.thrust_min, self.params.thrust_max)
        scale = tuple(float(x) for x in self.params.thrust_scale)
        return applier if scale == (1.0, 1.0, 1.0, 1.0) else ScaledThrust(applier, scale)

    def substeps_for(self, duration: float) -> int:
        """Number of plant sub-steps in ``duration`` [s]; it must be a whole multiple of the plant
        period."""
        n = round(duration * self.params.plant_rate)
        if n < 1 or abs(n - duration * self.params.plant_rate) > 1e-6:
            raise ValueError(
                f'step duration {duration} s is not a whole multiple of the plant '
                f'period {self._dt} s'
            )
        return n

    # ----- integration ---------------------------------------------------------------------------
    def step(self, thrust_cmd, duration: float) -> None:
        """Hold ``thrust_cmd`` (4 rotor thrusts [N]) for ``duration`` [s] and integrate.

        Non-finite commands raise ValueError (the node rejects them before this point); commands
        outside the rotor limits are clamped, as the rotor driver would.
        """
        if type(thrust_cmd) is np.ndarray and thrust_cmd.dtype is _F64 and thrust_cmd.ndim == 1:
            cmd = thrust_cmd.tolist()  # the same floats as float(c) for each c, much faster
        else:
            cmd = [float(c) for c in thrust_cmd]
        isfinite = math.isfinite
        if len(cmd) != 4 or not (
            isfinite(cmd[0]) and isfinite(cmd[1]) and isfinite(cmd[2]) and isfinite(cmd[3])
        ):
            raise ValueError(f'thrust command must be 4 finite numbers, got {thrust_cmd!r}')
        lo, hi = self.params.thrust_min, self.params.thrust_max
        # min(max(c, lo), hi) per rotor, written out
        c0, c1, c2, c3 = cmd
        c0 = lo if lo > c0 else c0
        c1 = lo if lo > c1 else c1
        c2 = lo if lo > c2 else c2
        c3 = lo if lo > c3 else c3
        cmd = [
            hi if hi < c0 else c0,
            hi if hi < c1 else c1,
            hi if hi < c2 else c2,
            hi if hi < c3 else c3,
        ]
        if self._cmd_queue:
            self._cmd_queue.append(cmd)
            cmd = self._cmd_queue.pop(0)
        self.thrust_cmd_clamped = np.array(cmd)
        last_duration, n = self._substeps_of
        if duration != last_duration:
            n = self.substeps_for(duration)
            self._substeps_of = (duration, n)
        self._integrate(cmd, n)

    def _integrate(self, cmd: list, n: int) -> None:
        """``n`` plant sub-steps of length h with the command ``cmd`` held.

        The rotor lag is linear and decoupled, so each rotor's thrust is integrated exactly,
        f(t0 + s) = c + (f0 - c) exp(-s / tau); the rigid body (eqs. 1 and 9) is integrated with
        classical RK4 using the exact torque at the stage times t0, t0 + h/2, t0 + h. The fault
        acts as the affine map f' = gain * f + offset of each sub-step start (FaultApplier.affine).

        Long on purpose: the plant's hot path, written out on local floats, with no torque or
        derivative function called and no attribute read per sub-step (what that saves:
        docs/performance.md). Do not split it into named steps.
        """
        h = self._dt
        hh = 0.5 * h
        h6 = h / 6.0
        rate = self.params.plant_rate
        affine = self._faults.affine
        jx, jy, jz = self._jx, self._jy, self._jz
        l00, l01, l02, l03, l10, l11, l12, l13, l20, l21, l22, l23 = self._L_flat
        d0, d1, d2 = self._tau_d
        ideal = self._tau_up == 0.0
        (bx, by, bz), (cx, cy, cz) = self._friction
        friction = bool(bx or by or bz or cx or cy or cz)
        tanh, sr = math.tanh, FRICTION_SMOOTHING_RATE
        if not ideal:
            up, down = self._lag_up, self._lag_down
        u0, u1, u2, u3 = cmd
        steps = self._steps
        q0, q1, q2, q3, wx, wy, wz, m0, m1, m2, m3 = self._y
        for _ in range(n):
            (g0, g1, g2, g3), (k0, k1, k2, k3) = affine(steps / rate, [m0, m1, m2, m3])
            # motor thrust m at t0, t0 + h/2 and t0 + h -> fault -> torque tau = L f' + tau_d
            # (eq. 3)
            if ideal:
                m0, m1, m2, m3 = u0, u1, u2, u3  # ideal rotor: thrust follows the command at once
                f0, f1, f2, f3 = g0 * m0 + k0, g1 * m1 + k1, g2 * m2 + k2, g3 * m3 + k3
                tx0 = tx1 = tx2 = l00 * f0 + l01 * f1 + l02 * f2 + l03 * f3 + d0
                ty0 = ty1 = ty2 = l10 * f0 + l11 * f1 + l12 * f2 + l13 * f3 + d1
                tz0 = tz1 = tz2 = l20 * f0 + l21 * f1 + l22 * f2 + l23 * f3 + d2
            else:
                f0, f1, f2, f3 = g0 * m0 + k0, g1 * m1 + k1, g2 * m2 + k2, g3 * m3 + k3
                tx0 = l00 * f0 + l01 * f1 + l02 * f2 + l03 * f3 + d0
                ty0 = l10 * f0 + l11 * f1 + l12 * f2 + l13 * f3 + d1
                tz0 = l20 * f0 + l21 * f1 + l22 * f2 + l23 * f3 + d2
                # per rotor, spin-up or spin-down time constant, chosen at the sub-step start
                e_half0, e_full0 = up if u0 >= m0 else down
                e_half1, e_full1 = up if u1 >= m1 else down
                e_half2, e_full2 = up if u2 >= m2 else down
                e_half3, e_full3 = up if u3 >= m3 else down
                f0 = g0 * (u0 + (m0 - u0) * e_half0) + k0
                f1 = g1 * (u1 + (m1 - u1) * e_half1) + k1
                f2 = g2 * (u2 + (m2 - u2) * e_half2) + k2
                f3 = g3 * (u3 + (m3 - u3) * e_half3) + k3
                tx1 = l00 * f0 + l01 * f1 + l02 * f2 + l03 * f3 + d0
                ty1 = l10 * f0 + l11 * f1 + l12 * f2 + l13 * f3 + d1
                tz1 = l20 * f0 + l21 * f1 + l22 * f2 + l23 * f3 + d2
                m0, m1, m2, m3 = (
                    u0 + (m0 - u0) * e_full0,
                    u1 + (m1 - u1) * e_full1,
                    u2 + (m2 - u2) * e_full2,
                    u3 + (m3 - u3) * e_full3,
                )
                f0, f1, f2, f3 = g0 * m0 + k0, g1 * m1 + k1, g2 * m2 + k2, g3 * m3 + k3
                tx2 = l00 * f0 + l01 * f1 + l02 * f2 + l03 * f3 + d0
                ty2 = l10 * f0 + l11 * f1 + l12 * f2 + l13 * f3 + d1
                tz2 = l20 * f0 + l21 * f1 + l22 * f2 + l23 * f3 + d2
            # RK4 stages a, b, c, e; each is [q, omega]' at a stage state (p0..p3, vx, vy, vz):
            #   eq. (9): q0' = -1/2 qv.w ; qv' = 1/2 (qv x w + q0 w)
            #   eq. (1): J w' = -w x (J w) + tau
            hx, hy, hz = jx * wx, jy * wy, jz * wz
            a0 = -0.5 * (q1 * wx + q2 * wy + q3 * wz)
            a1 = 0.5 * ((q2 * wz - q3 * wy) + q0 * wx)
            a2 = 0.5 * ((q3 * wx - q1 * wz) + q0 * wy)
            a3 = 0.5 * ((q1 * wy - q2 * wx) + q0 * wz)
            if friction:  # (the order of _derivative's terms: the same bits)
                a4 = (tx0 - (wy * hz - wz * hy) - bx * wx - cx * tanh(wx / sr)) / jx
                a5 = (ty0 - (wz * hx - wx * hz) - by * wy - cy * tanh(wy / sr)) / jy
                a6 = (tz0 - (wx * hy - wy * hx) - bz * wz - cz * tanh(wz / sr)) / jz
            else:
                a4 = (tx0 - (wy * hz - wz * hy)) / jx
                a5 = (ty0 - (wz * hx - wx * hz)) / jy
                a6 = (tz0 - (wx * hy - wy * hx)) / jz
            p0, p1, p2, p3 = q0 + hh * a0, q1 + hh * a1, q2 + hh * a2, q3 + hh * a3
            vx, vy, vz = wx + hh * a4, wy + hh * a5, wz + hh * a6
            hx, hy, hz = jx * vx, jy * vy, jz * vz
            b0 = -0.5 * (p1 * vx + p2 * vy + p3 * vz)
            b1 = 0.5 * ((p2 * vz - p3 * vy) + p0 * vx)
            b2 = 0.5 * ((p3 * vx - p1 * vz) + p0 * vy)
            b3 = 0.5 * ((p1 * vy - p2 * vx) + p0 * vz)
            if friction:  # (the order of _derivative's terms: the same bits)
                b4 = (tx1 - (vy * hz - vz * hy) - bx * vx - cx * tanh(vx / sr)) / jx
                b5 = (ty1 - (vz * hx - vx * hz) - by * vy - cy * tanh(vy / sr)) / jy
                b6 = (tz1 - (vx * hy - vy * hx) - bz * vz - cz * tanh(vz / sr)) / jz
            else:
                b4 = (tx1 - (vy * hz - vz * hy)) / jx
                b5 = (ty1 - (vz * hx - vx * hz)) / jy
                b6 = (tz1 - (vx * hy - vy * hx)) / jz
            p0, p1, p2, p3 = q0 + hh * b0, q1 + hh * b1, q2 + hh * b2, q3 + hh * b3
            vx, vy, vz = wx + hh * b4, wy + hh * b5, wz + hh * b6
            hx, hy, hz = jx * vx, jy * vy, jz * vz
            c0 = -0.5 * (p1 * vx + p2 * vy + p3 * vz)
            c1 = 0.5 * ((p2 * vz - p3 * vy) + p0 * vx)
            c2 = 0.5 * ((p3 * vx - p1 * vz) + p0 * vy)
            c3 = 0.5 * ((p1 * vy - p2 * vx) + p0 * vz)
            if friction:  # (the order of _derivative's terms: the same bits)
                c4 = (tx1 - (vy * hz - vz * hy) - bx * vx - cx * tanh(vx / sr)) / jx
                c5 = (ty1 - (vz * hx - vx * hz) - by * vy - cy * tanh(vy / sr)) / jy
                c6 = (tz1 - (vx * hy - vy * hx) - bz * vz - cz * tanh(vz / sr)) / jz
            else:
                c4 = (tx1 - (vy * hz - vz * hy)) / jx
                c5 = (ty1 - (vz * hx - vx * hz)) / jy
                c6 = (tz1 - (vx * hy - vy * hx)) / jz
            p0, p1, p2, p3 = q0 + h * c0, q1 + h * c1, q2 + h * c2, q3 + h * c3
            vx, vy, vz = wx + h * c4, wy + h * c5, wz + h * c6
            hx, hy, hz = jx * vx, jy * vy, jz * vz
            e0 = -0.5 * (p1 * vx + p2 * vy + p3 * vz)
            e1 = 0.5 * ((p2 * vz - p3 * vy) + p0 * vx)
            e2 = 0.5 * ((p3 * vx - p1 * vz) + p0 * vy)
            e3 = 0.5 * ((p1 * vy - p2 * vx) + p0 * vz)
            if friction:  # (the order of _derivative's terms: the same bits)
                e4 = (tx2 - (vy * hz - vz * hy) - bx * vx - cx * tanh(vx / sr)) / jx
                e5 = (ty2 - (vz * hx - vx * hz) - by * vy - cy * tanh(vy / sr)) / jy
                e6 = (tz2 - (vx * hy - vy * hx) - bz * vz - cz * tanh(vz / sr)) / jz
            else:
                e4 = (tx2 - (vy * hz - vz * hy)) / jx
                e5 = (ty2 - (vz * hx - vx * hz)) / jy
                e6 = (tz2 - (vx * hy - vy * hx)) / jz
            # y + h/6 (a + 2 b + 2 c + e), the quaternion renormalised
            p0 = q0 + h6 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
            p1 = q1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
            p2 = q2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
            p3 = q3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
            nq = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2 + p3 * p3)
            q0, q1, q2, q3 = p0 / nq, p1 / nq, p2 / nq, p3 / nq
            wx = wx + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + e4)
            wy = wy + h6 * (a5 + 2.0 * b5 + 2.0 * c5 + e5)
            wz = wz + h6 * (a6 + 2.0 * b6 + 2.0 * c6 + e6)
            steps += 1
        self._y = [q0, q1, q2, q3, wx, wy, wz, m0, m1, m2, m3]
        self._steps = steps
        if n:  # (step() never integrates n = 0 sub-steps)
            self._thrust_out = [g0 * m0 + k0, g1 * m1 + k1, g2 * m2 + k2, g3 * m3 + k3]

    def _rotor_torques(self, steps: int, m: list, u: list) -> tuple:
        """One sub-step of the rotor chain from the motor thrusts ``m`` under the command ``u``:
        the body torques L f' + tau_d (eq. 3) at the sub-step's start, middle and end, the motor
        thrusts at its end and the actual thrusts there (the fast path's rotor chain, the same
        formulas)."""
        gain, offset = self._faults.affine(steps / self.params.plant_rate, m)
        if self._tau_up == 0.0:
            stages = [list(u)] * 3
        else:
            mid, end = [], []
            for mi, ui in zip(m, u):
                e_half, e_full = self._lag_up if ui >= mi else self._lag_down
                mid.append(ui + (mi - ui) * e_half)
                end.append(ui + (mi - ui) * e_full)
            stages = [m, mid, end]
        torques = []
        for stage in stages:
            f = [g * x + k for g, x, k in zip(gain, stage, offset)]
            torques.append(
                [
                    sum(lij * fi for lij, fi in zip(row, f)) + d
                    for row, d in zip(self._L, self._tau_d)
                ]
            )
        f_end = [g * x + k for g, x, k in zip(gain, stages[2], offset)]
        return torques, stages[2], f_end

    def _derivative(self, q: list, w: list, tau: list) -> list:
        """[q', omega'] of eqs. (9) and (1) with the gimbal's friction torque
        -(b omega + c tanh(omega / FRICTION_SMOOTHING_RATE)) per body axis."""
        q0, q1, q2, q3 = q
        wx, wy, wz = w
        j = (self._jx, self._jy, self._jz)
        h = (j[0] * wx, j[1] * wy, j[2] * wz)
        gyro = (wy * h[2] - wz * h[1], wz * h[0] - wx * h[2], wx * h[1] - wy * h[0])
        viscous, coulomb = self._friction
        dw = [
            (tau[i] - gyro[i] - viscous[i] * w[i]
             - coulomb[i] * math.tanh(w[i] / FRICTION_SMOOTHING_RATE)) / j[i]
            for i in range(3)
        ]  # fmt: skip
        return [
            -0.5 * (q1 * wx + q2 * wy + q3 * wz),
            0.5 * ((q2 * wz - q3 * wy) + q0 * wx),
            0.5 * ((q3 * wx - q1 * wz) + q0 * wy),
            0.5 * ((q1 * wy - q2 * wx) + q0 * wz),
            *dw,
        ]

    def _integrate_general(self, cmd: list, n: int) -> None:
        """:meth:`_integrate` written with helper functions: the same rotor chain, RK4 scheme and
        gimbal friction (at each stage's rate), in the same floating-point operations, readable
        and four times slower. The reference the hot path is tied to, bit for bit
        (tests/test_plant_friction.py)."""
        h = self._dt
        y = self._y
        q, w, m = y[0:4], y[4:7], y[7:11]
        f_end = self._thrust_out
        for _ in range(n):
            (t0, t1, t2), m_next, f_end = self._rotor_torques(self._steps, m, cmd)
            a = self._derivative(q, w, t0)
            s = [x + 0.5 * h * d for x, d in zip(q + w, a)]
            b = self._derivative(s[0:4], s[4:7], t1)
            s = [x + 0.5 * h * d for x, d in zip(q + w, b)]
            c = self._derivative(s[0:4], s[4:7], t1)
            s = [x + h * d for x, d in zip(q + w, c)]
            e = self._derivative(s[0:4], s[4:7], t2)
            new = [
                x + h / 6.0 * (da + 2.0 * db + 2.0 * dc + de)
                for x, da, db, dc, de in zip(q + w, a, b, c, e)
            ]
            nq = math.sqrt(sum(x * x for x in new[0:4]))
            q, w, m = [x / nq for x in new[0:4]], new[4:7], m_next
            self._steps += 1
        self._y = [*q, *w, *m]
        self._thrust_out = f_end

    # ----- sensing -------------------------------------------------------------------------------
    def measure(self, sample_period: float) -> ImuSample:
        """IMU sample at the current time: attitude and body rate with seeded noise and bias.

        Gyro white noise per sample has std = gyro_noise_density / sqrt(sample_period) (the
        discrete equivalent of a continuous density, as in common IMU noise models); attitude noise
        is a small body-frame rotation with std ``attitude_noise_std`` per axis. Six normals are
        used every call, whatever the settings, so the random stream does not depend on which
        noises are enabled.
        """
        p = self.params
        # the six normals of this sample: the stream standard_normal(6) per call would give, drawn
        # _NOISE_BLOCK samples at a time (the generator fills any size one normal after another)
        i = self._noise_at
        if i == len(self._noise):
            self._noise = self._rng.standard_normal(6 * _NOISE_BLOCK).tolist()
            i = 0
        self._noise_at = i + 6
        n0, n1, n2, n3, n4, n5 = self._noise[i : i + 6]
        k = p.gyro_noise_density / math.sqrt(sample_period)
        b0, b1, b2 = p.gyro_bias
        y = self._y
        omega = np.array([(y[4] + b0) + n0 * k, (y[5] + b1) + n1 * k, (y[6] + b2) + n2 * k])
        std = p.attitude_noise_std
        if std > 0.0:
            q = quat_times_rotvec_wxyz(y[0:4], n3 * std, n4 * std, n5 * std)
        else:
            q = np.array(y[0:4])
        return ImuSample(self._steps / p.plant_rate, q, omega)
