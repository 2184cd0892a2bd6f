"""What the baseline cores share: the controller contract and the attitude error of eq. (12).

Contract (the one :class:`quad_ftc_control.controller.AttitudeController` keeps):
``update(t, q_wxyz, omega)`` once per IMU sample, ``q_wxyz`` the measured attitude (unit
quaternion, scalar first, body -> world), ``omega`` the body rate [rad/s], ``t`` the sample time
[s]. The sample is checked first (``validate_measurement``: wrong length, non-finite value or
non-unit quaternion raise ValueError naming it). A repeated ``t`` returns the previous output
without stepping any state (lockstep re-sends), an older ``t`` raises ValueError.

Quaternions here are plain-float tuples (w, x, y, z): on 3- and 4-vectors numpy's per-call overhead
would be most of a step's time.
"""

from __future__ import annotations

import math

from quad_ftc_common.quaternion import quat_conjugate_floats, quat_multiply_floats
from quad_ftc_control.attitude import desired_to_body_floats
from quad_ftc_control.controller import validate_measurement
from quad_ftc_control.reference import AttitudeReference


def attitude_error(q: tuple, q_desired: tuple) -> tuple:
    """e = q_d^-1 (x) q of eq. (12): the attitude of the body relative to the desired frame."""
    return quat_multiply_floats(quat_conjugate_floats(q_desired), q)


def rotation_vector_small(e: tuple) -> tuple:
    """2 sign(e0) e_v of an error quaternion e (wxyz): the rotation vector of e to first order
    (the roll, pitch and yaw errors for small angles; the sign picks the shorter rotation)
    [rad]."""
    s = 2.0 if e[0] >= 0.0 else -2.0
    return (s * e[1], s * e[2], s * e[3])


def moving_reference(params) -> AttitudeReference | None:
    """The reference q_d(t) of a baseline's params (ReferenceParams' fields about its
    ``q_desired_wxyz``), or None for the constant one (the regulation path, kept as it was)."""
    if params.reference_kind == 'constant':
        return None
    return AttitudeReference(params, params.q_desired_wxyz)


def feed_forward(e: tuple, omega_d: tuple, omega_d_dot: tuple, omega: tuple) -> tuple:
    """(b, b') with b = R~ omega_d, the desired rate in the body frame (eq. 15: omega~ = omega -
    b), and b' its time derivative in body components, d/dt (R~ omega_d) = -omega~ x b +
    R~ omega_d' = b x omega + R~ omega_d' (eq. 51's J (S(omega~) R~ omega_d - R~ omega_d')
    term: the angular acceleration that keeps omega~ = 0). ``e`` the error of eq. (12) (wxyz),
    ``omega`` the body rate [rad/s]."""
    b = desired_to_body_floats(e, omega_d)
    a = desired_to_body_floats(e, omega_d_dot)
    w0, w1, w2 = omega
    return b, (
        a[0] + (b[1] * w2 - b[2] * w1),
        a[1] + (b[2] * w0 - b[0] * w2),
        a[2] + (b[0] * w1 - b[1] * w0),
    )


class BaselineCore:
    """The contract of the module docstring; a subclass implements :meth:`step`."""

    def __init__(self):
        self._last = None

    def update(self, t: float, q_wxyz, omega):
        q, w = validate_measurement(q_wxyz, omega)
        if not math.isfinite(t):
            raise ValueError(f'sample time {t!r} is not finite')
        last = self._last
        if last is None:
            out = self.step(t, None, tuple(q), tuple(w))
        elif t == last.t:
            return last
        elif t < last.t:
            raise ValueError(f'sample time {t} s is older than the last one {last.t} s')
        else:
            out = self.step(t, t - last.t, tuple(q), tuple(w))
        self._last = out
        return out

    def step(self, t: float, h: float | None, q: tuple, omega: tuple):
        """One control step at sample time ``t`` [s], ``h`` [s] after the previous sample (None for
        the first), unit ``q`` (wxyz) and ``omega`` [rad/s] as float tuples; returns the output."""
        raise NotImplementedError
