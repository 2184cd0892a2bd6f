"""The attitude reference q_d(t), omega_d(t), omega_d'(t) the controllers track (pure, no ROS).

Frames and conventions (Section 2.3). Quaternions are wxyz, Hamilton, body -> world, as the
measured attitude. omega_d is the angular velocity of the desired frame {B_d} relative to {I},
*expressed in {B_d}*, as the paper defines it above eq. (10) and as eq. (11) uses it:
q_d' = 1/2 q_d (x) [0, omega_d]. That is also the only frame in which eqs. (13)-(15) are
consistent: e = q_d^-1 (x) q (eq. 12) gives e' = 1/2 e (x) [0, omega - R~ omega_d], i.e.
omega~ = omega - R~ omega_d with R~ of eq. (14) mapping {B_d} vectors into {B} (quad_ftc_control.
attitude explains why eq. (15)'s R~^T is read as R~). omega_d' is the time derivative of those
{B_d} components (the one eq. (51) differentiates: d/dt (R~ omega_d) = -omega~ x R~ omega_d +
R~ omega_d').

The reference is a base attitude q_base (the controller's ``q_desired_wxyz``) turned by an
excitation in roll, pitch and yaw, Euler angles in the aerospace z-y-x order relative to it:

    q_d(t) = q_base (x) q_z(psi(t)) (x) q_y(theta(t)) (x) q_x(phi(t)),

and with c, s the cosine and sine, the body rates of that rotation (in {B_d}):

    omega_d = [phi' - psi' s_theta,
               theta' c_phi + psi' s_phi c_theta,
               -theta' s_phi + psi' c_phi c_theta],

omega_d' their time derivative (:func:`euler_body_rates`). One axis excited at a time is a
rotation about a fixed axis of {B_d}: omega_d = angle' e_i.

Kinds (``reference_kind``), per axis (roll, pitch, yaw), amplitude A [rad], start t0 [s],
duration T [s], transition tau [s] (``reference_transition``):

* ``constant``: q_d = q_base, omega_d = 0 (the paper's Section 4 regulation, the default).
* ``doublet``: +A then -A then 0, each level change a minimum-jerk ramp
  S(u) = u^3 (10 - 15 u + 6 u^2) of length tau, the ramps starting at t0, t0 + (T - tau) / 2 and
  t0 + T - tau (the doublet is over at t0 + T, each half lasts T / 2): angle(t) = A (S(u_0) -
  2 S(u_1) + S(u_2)). S is twice continuously differentiable, so omega_d and omega_d' are
  continuous: a real rig's attitude-setpoint step, rate- and acceleration-limited.
* ``chirp``: a linear sweep from f0 to f1 [Hz] over [t0, t0 + T], faded in and out by S over tau:
  angle(t) = A w(t) sin(2 pi (f0 u + (f1 - f0) u^2 / (2 T))), u = t - t0,
  w = S(u / tau) S((T - u) / tau). f0 = f1 is a sinusoid.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

from quad_ftc_common.params import ParamsBase, require
from quad_ftc_common.quaternion import quat_multiply_floats

REFERENCE_KINDS = ('constant', 'doublet', 'chirp')
AXES = ('roll', 'pitch', 'yaw')
MAX_AMPLITUDE_RAD = 0.5 * math.pi  # beyond a quarter turn an excitation is no longer small
MAX_FREQUENCY_HZ = 50.0  # a tenth of the 500 Hz control rate: 10 samples per period at least


@dataclass(frozen=True)
class ReferenceParams(ParamsBase):
    """The reference's parameters; a controller's params dataclass derives from it, so every core
    takes them (as node parameters, from params files and scenarios) under the same names."""

    WHAT = 'reference'

    reference_kind: str = 'constant'  # q_d(t): 'constant' (q_desired_wxyz, the default),
    #   'doublet' or 'chirp' per axis about it (quad_ftc_control.reference)
    reference_amplitude: tuple = (0.0, 0.0, 0.0)  # A per axis (roll, pitch, yaw) [rad]
    reference_start: tuple = (0.0, 0.0, 0.0)  # t0 per axis [s] (plant time)
    reference_duration: tuple = (0.0, 0.0, 0.0)  # T per axis [s]
    reference_frequency_start: tuple = (0.1, 0.1, 0.1)  # chirp f0 per axis [Hz]
    reference_frequency_end: tuple = (2.0, 2.0, 2.0)  # chirp f1 per axis [Hz]
    reference_transition: float = 0.2  # tau: doublet ramp, chirp fade-in/out [s]

    def validate(self) -> None:
        self.validate_reference()

    def validate_reference(self) -> None:
        """ParamError (one line) for a reference that is not one of the module docstring's."""

        def need(ok: bool, name: str, accepted: str) -> None:
            require(ok, self.WHAT, name, getattr(self, name), accepted)

        kind = self.reference_kind
        need(kind in REFERENCE_KINDS, 'reference_kind', ' | '.join(REFERENCE_KINDS))
        amplitude = self.reference_amplitude
        need(
            all(abs(a) <= MAX_AMPLITUDE_RAD for a in amplitude),
            'reference_amplitude',
            f'three angles within +-{MAX_AMPLITUDE_RAD:.4f} rad (roll, pitch, yaw)',
        )
        if kind == 'constant':
            need(
                not any(amplitude),
                'reference_amplitude',
                "[0, 0, 0] with reference_kind 'constant' (set reference_kind doublet or chirp)",
            )
            return
        need(
            any(amplitude),
            'reference_amplitude',
            f'at least one non-zero angle [rad] with reference_kind {kind!r}',
        )
        need(all(t >= 0 for t in self.reference_start), 'reference_start', 'three times >= 0 s')
        need(self.reference_transition > 0, 'reference_transition', '> 0 s')
        ramps = 3 if kind == 'doublet' else 2
        tau = self.reference_transition
        need(
            all(
                d >= ramps * self.reference_transition
                for d in self.excited(self.reference_duration)
            ),
            'reference_duration',
            f'>= {ramps} reference_transition ({ramps * tau:g} s) on '
            f'every axis with a non-zero amplitude ({kind}: {ramps} ramps that must not overlap)',
        )
        if kind == 'chirp':
            for name in ('reference_frequency_start', 'reference_frequency_end'):
                need(
                    all(0 <= f <= MAX_FREQUENCY_HZ for f in self.excited(getattr(self, name))),
                    name,
                    f'frequencies in [0, {MAX_FREQUENCY_HZ:g}] Hz on every excited axis',
                )
            both = zip(
                self.excited(self.reference_frequency_start),
                self.excited(self.reference_frequency_end),
            )
            need(
                all(f0 > 0 or f1 > 0 for f0, f1 in both),
                'reference_frequency_end',
                'a sweep: f0 or f1 > 0 Hz on every excited axis',
            )

    def excited(self, values: tuple) -> list:
        """The entries of a per-axis tuple on the axes with a non-zero amplitude."""
        return [v for v, a in zip(values, self.reference_amplitude) if a != 0.0]


class ReferenceSample(NamedTuple):
    q_wxyz: tuple  # q_d, unit, wxyz (body -> world)
    omega: tuple  # omega_d in {B_d} [rad/s]
    omega_dot: tuple  # omega_d', the time derivative of those components [rad/s^2]


# ----- the per-axis signals ---------------------------------------------------------------------
def smoothstep(u: float) -> tuple:
    """S(u) = u^3 (10 - 15 u + 6 u^2) clamped to [0, 1] outside [0, 1], and S', S'' in u."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    v = 1.0 - u
    return (
        u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * v * v,
        60.0 * u * v * (v - u),
    )


def doublet(t: float, amplitude: float, start: float, duration: float, tau: float) -> tuple:
    """(angle [rad], its rate [rad/s], its acceleration [rad/s^2]) of the doublet (module
    docstring) at t [s]."""
    angle = rate = accel = 0.0
    half = 0.5 * (duration - tau)
    for weight, ramp_start in ((1.0, start), (-2.0, start + half), (1.0, start + 2.0 * half)):
        s, ds, dds = smoothstep((t - ramp_start) / tau)
        angle += weight * s
        rate += weight * ds
        accel += weight * dds
    return amplitude * angle, amplitude * rate / tau, amplitude * accel / (tau * tau)


def chirp(
    t: float, amplitude: float, start: float, duration: float, tau: float, f0: float, f1: float
) -> tuple:
    """(angle [rad], rate [rad/s], acceleration [rad/s^2]) of the faded linear chirp (module
    docstring) at t [s]."""
    u = t - start
    if u <= 0.0 or u >= duration:
        return 0.0, 0.0, 0.0
    a, da, dda = smoothstep(u / tau)
    b, db, ddb = smoothstep((duration - u) / tau)
    # w = S(u/tau) S((T-u)/tau) and its derivatives in t
    w = a * b
    dw = (da * b - a * db) / tau
    ddw = (dda * b - 2.0 * da * db + a * ddb) / (tau * tau)
    sweep = (f1 - f0) / duration
    phase = 2.0 * math.pi * (f0 * u + 0.5 * sweep * u * u)
    dphase = 2.0 * math.pi * (f0 + sweep * u)
    ddphase = 2.0 * math.pi * sweep
    sn, cs = math.sin(phase), math.cos(phase)
    angle = w * sn
    rate = dw * sn + w * dphase * cs
    accel = ddw * sn + 2.0 * dw * dphase * cs + w * (ddphase * cs - dphase * dphase * sn)
    return amplitude * angle, amplitude * rate, amplitude * accel


# ----- Euler z-y-x angles to q_d and the body rates of {B_d} ------------------------------------
def euler_zyx_quaternion(roll: float, pitch: float, yaw: float) -> tuple:
    """q_z(yaw) (x) q_y(pitch) (x) q_x(roll), wxyz."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


def euler_body_rates(angles: tuple, rates: tuple, accels: tuple) -> tuple:
    """(omega, omega') in the rotated frame of the z-y-x Euler angles (roll, pitch, yaw) [rad]
    with their rates [rad/s] and accelerations [rad/s^2] (the module docstring's omega_d)."""
    phi, theta, _ = angles
    dphi, dtheta, dpsi = rates
    ddphi, ddtheta, ddpsi = accels
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    omega = (
        dphi - dpsi * st,
        dtheta * cf + dpsi * sf * ct,
        -dtheta * sf + dpsi * cf * ct,
    )
    omega_dot = (
        ddphi - ddpsi * st - dpsi * dtheta * ct,
        ddtheta * cf
        - dtheta * dphi * sf
        + ddpsi * sf * ct
        + dpsi * (dphi * cf * ct - dtheta * sf * st),
        -ddtheta * sf
        - dtheta * dphi * cf
        + ddpsi * cf * ct
        - dpsi * (dphi * sf * ct + dtheta * cf * st),
    )
    return omega, omega_dot


class AttitudeReference:
    """q_d(t), omega_d(t), omega_d'(t) of ``params`` (a ReferenceParams, or a controller's params
    deriving from it) about the base attitude ``q_base_wxyz`` (normalised here)."""

    def __init__(self, params: ReferenceParams, q_base_wxyz):
        params.validate_reference()
        self.params = params
        n = math.sqrt(sum(float(x) * float(x) for x in q_base_wxyz))
        self.q_base = tuple(float(x) / n for x in q_base_wxyz)
        self.kind = params.reference_kind
        self._axes = [
            (a, t0, d, f0, f1)
            for a, t0, d, f0, f1 in zip(
                params.reference_amplitude,
                params.reference_start,
                params.reference_duration,
                params.reference_frequency_start,
                params.reference_frequency_end,
            )
        ]

    @property
    def constant(self) -> bool:
        """q_d does not move (``reference_kind: constant``)."""
        return self.kind == 'constant'

    def euler(self, t: float) -> tuple:
        """(angles, rates, accelerations) of the excitation at t [s], each (roll, pitch, yaw)."""
        if self.constant:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        tau = self.params.reference_transition
        signals = []
        for a, t0, d, f0, f1 in self._axes:
            if a == 0.0:
                signals.append((0.0, 0.0, 0.0))
            elif self.kind == 'doublet':
                signals.append(doublet(t, a, t0, d, tau))
            else:
                signals.append(chirp(t, a, t0, d, tau, f0, f1))
        angles, rates, accels = zip(*signals)
        return angles, rates, accels

    def at(self, t: float) -> ReferenceSample:
        """The reference at time t [s] (plant time, the IMU stamp the controller answers)."""
        angles, rates, accels = self.euler(t)
        q_d = quat_multiply_floats(self.q_base, euler_zyx_quaternion(*angles))
        omega, omega_dot = euler_body_rates(angles, rates, accels)
        return ReferenceSample(q_d, omega, omega_dot)
