"""The quaternion attitude P law with the tilt prioritised over yaw, as PX4's mc_att_control
(AttitudeControl::update) applies it: Brescianini, Hehn and D'Andrea, "Nonlinear quadrocopter
attitude control", ETH Zurich technical report, 2013 (the reduced attitude that aligns the thrust
axis first, then a fraction ``yaw_weight`` of the remaining rotation about it).

With q the attitude and q_d the setpoint (wxyz, body -> world):

1. q_red: the shortest rotation taking the body z axis R(q) e_z onto R(q_d) e_z (world frame),
   applied to q -- the desired attitude that needs no yaw (q_d itself if the two axes are
   opposite, where the reduced attitude is undefined);
2. q_dyaw = q_red^-1 (x) q_d, the yaw left over, a rotation about z: (cos a/2, 0, 0, sin a/2);
3. the mixed setpoint q_mix = q_red (x) (cos(w acos(.)), 0, 0, sin(w asin(.))), w the yaw weight;
4. q_e = q^-1 (x) q_mix and the rate setpoint 2 sign(q_e,w) q_e,xyz * P, where the yaw gain is
   P_yaw / w (PX4's setProportionalGain: the yaw weight must not change the small-angle yaw gain);
5. each axis clamped to its rate limit.

For small errors about one axis this is rate_sp = -P theta (theta the roll, pitch or yaw angle of
q relative to q_d).
"""

from __future__ import annotations

import math

from quad_ftc_common.quaternion import quat_conjugate_floats, quat_multiply_floats

# PX4: an axis component of q_red this close to 1 means the thrust axes are (nearly) opposite
OPPOSITE_AXES_MARGIN = 1e-5


def z_axis(q: tuple) -> tuple:
    """R(q) e_z: the body z axis in world coordinates (third column of R(q))."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def shortest_rotation(src: tuple, dst: tuple) -> tuple:
    """The unit quaternion rotating unit vector ``src`` onto ``dst`` by the shortest arc: the
    half-way solution (1 + src.dst, src x dst) normalised; for opposite vectors a half turn about
    an axis normal to ``src`` (the one PX4's matrix library picks)."""
    sx, sy, sz = src
    dx, dy, dz = dst
    cx, cy, cz = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    dot = sx * dx + sy * dy + sz * dz
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
        ax, ay, az = abs(sx), abs(sy), abs(sz)
        if ax < ay:
            axis = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            axis = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx = sy * axis[2] - sz * axis[1]
        cy = sz * axis[0] - sx * axis[2]
        cz = sx * axis[1] - sy * axis[0]
        w = 0.0
    else:
        w = dot + 1.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def rate_setpoint(
    q: tuple,
    q_desired: tuple,
    gain: tuple,
    yaw_weight: float,
    rate_limit: tuple,
    feed_forward: tuple | None = None,
) -> tuple:
    """Body rate setpoint [rad/s] of the module docstring: attitude ``q`` and setpoint
    ``q_desired`` (unit, wxyz), ``gain`` = (P_roll, P_pitch, P_yaw) [1/s], ``yaw_weight`` in
    (0, 1], ``rate_limit`` (3,) [rad/s]; ``feed_forward`` (3,) [rad/s], the body rate of a moving
    setpoint, is added before the limits, as AttitudeControl::update adds its yaw-rate
    feed-forward (None: nothing added)."""
    q_red = shortest_rotation(z_axis(q), z_axis(q_desired))
    if abs(q_red[1]) > 1.0 - OPPOSITE_AXES_MARGIN or abs(q_red[2]) > 1.0 - OPPOSITE_AXES_MARGIN:
        q_red = q_desired
    else:
        q_red = quat_multiply_floats(q_red, q)
    dw, _, _, dz = quat_multiply_floats(quat_conjugate_floats(q_red), q_desired)
    if dw < 0.0:  # canonical form: the shorter of q and -q
        dw, dz = -dw, -dz
    dw = min(max(dw, -1.0), 1.0)  # acos/asin domain against rounding
    dz = min(max(dz, -1.0), 1.0)
    q_mix = quat_multiply_floats(
        q_red,
        (math.cos(yaw_weight * math.acos(dw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(dz))),
    )
    ew, ex, ey, ez = quat_multiply_floats(quat_conjugate_floats(q), q_mix)
    s = 2.0 if ew >= 0.0 else -2.0
    p_roll, p_pitch, p_yaw = gain
    r_roll, r_pitch, r_yaw = rate_limit
    rates = (s * ex * p_roll, s * ey * p_pitch, s * ez * p_yaw / yaw_weight)
    if feed_forward is not None:
        rates = (
            rates[0] + feed_forward[0],
            rates[1] + feed_forward[1],
            rates[2] + feed_forward[2],
        )
    return (
        min(max(rates[0], -r_roll), r_roll),
        min(max(rates[1], -r_pitch), r_pitch),
        min(max(rates[2], -r_yaw), r_yaw),
    )
