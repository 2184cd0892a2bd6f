"""Quaternion attitude error of Section 2.3 (pure numpy). Quaternions are wxyz (paper's [q0, qv]).

Consistency notes (checked numerically in tests/test_attitude_smc.py by finite differences):

- eq. (12) is e = q_d^{-1} (x) q (Hamilton product): the attitude of {B} relative to {B_d}.
- eq. (14) builds R~ from e with a *minus* S(e_v) term: R~ = R(e)^T maps vectors expressed in {B_d}
  into {B} (the paper's words "brings {B_d} into {B}").
- eq. (15) then writes omega~ = omega - R~^T omega_d. With R~ of eq. (14) that would express
  omega_d with the wrong rotation; the reading for which eq. (50) (e_v' = 1/2 (S(e_v) + e0 I)
  omega~) and eq. (51) hold is omega~ = omega - R~ omega_d. We use that; for the paper's experiment
  (omega_d = 0) both agree.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.quaternion import quat_multiply_wxyz, skew

Vec = NDArray[np.float64]


def cross3(a: Vec, b: Vec) -> Vec:
    """a x b for 3-vectors; numpy.cross's generality (broadcasting, axis handling) costs far more
    than the arithmetic on one pair of 3-vectors."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def attitude_error_wxyz(q_wxyz: Vec, q_desired_wxyz: Vec) -> Vec:
    """e_q = [e0, e_v] = q_d^-1 (x) q of eq. (12), both unit quaternions wxyz (q_d^-1 = q_d*)."""
    d0, d1, d2, d3 = q_desired_wxyz
    return quat_multiply_wxyz((d0, -d1, -d2, -d3), q_wxyz)


def rotation_error(e_wxyz: Vec) -> Vec:
    """R~ of eq. (14): maps vectors expressed in {B_d} into {B}."""
    e0, ev = e_wxyz[0], e_wxyz[1:]
    return (e0 * e0 - ev @ ev) * np.eye(3) + 2.0 * np.outer(ev, ev) - 2.0 * e0 * skew(ev)


def omega_error(omega: Vec, r_tilde: Vec, omega_desired: Vec) -> Vec:
    """omega~ = omega - R~ omega_d (eq. 15 in its consistent reading; see the module docstring)."""
    return omega - r_tilde @ omega_desired


def desired_to_body_floats(e_wxyz, v) -> tuple:
    """R~ v of eq. (14) on plain floats: a vector ``v`` expressed in {B_d} (omega_d, omega_d')
    expressed in {B}, e the error quaternion of eq. (12) (wxyz). The same arithmetic as
    :func:`quad_ftc_control.smc.sliding_mode_law`'s: (e0^2 - ev.ev) v + 2 ev (ev.v) - 2 e0 ev x v.
    """
    e0, e1, e2, e3 = e_wxyz
    v0, v1, v2 = v
    c = e0 * e0 - (e1 * e1 + e2 * e2 + e3 * e3)
    te0, te1, te2, te3 = 2.0 * e0, 2.0 * e1, 2.0 * e2, 2.0 * e3
    dot = e1 * v0 + e2 * v1 + e3 * v2
    return (
        c * v0 + te1 * dot - te0 * (e2 * v2 - e3 * v1),
        c * v1 + te2 * dot - te0 * (e3 * v0 - e1 * v2),
        c * v2 + te3 * dot - te0 * (e1 * v1 - e2 * v0),
    )
