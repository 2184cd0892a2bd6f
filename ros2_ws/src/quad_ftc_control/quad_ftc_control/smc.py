"""Quaternion sliding-mode law of Section 3.2 (pure numpy).

s = omega~ + K_s e_v (eq. 52); J s' = Pi + L F lambda (eq. 56) with
Pi = -S(omega) J omega + J (S(omega~) R~ omega_d - R~ omega_d') + 1/2 J K_s (S(e_v) + e0 I) omega~
(eq. 56, written with omega = omega~ + R~ omega_d and R~ omega_d in place of the paper's R~^T omega_d,
see attitude.py). The law of eq. (58) asks the actuators for the torque

    tau_des = -(Pi + Gamma s + rho0 sign(s))

(eq. 58 names the first term H; the proof of Theorem 2, eq. 62, shows H = Pi). Eq. (58) writes the
control input as a 4x4 outer product F = -||lambda^||^-2 L^R (...) lambda^T; the only reading compatible
with F = diag(f) of eq. (4) is the requirement L diag(lambda^) f = tau_des, which the allocation solves
(allocation.py). The standard SMC baseline is the same law with lambda^ = 1.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from quad_ftc_control.attitude import cross3

Vec = NDArray[np.float64]


def switching(s: Vec, mode: str, width: float) -> Vec:
    """sign(s) (``mode='sign'``) or its boundary-layer approximation sat(s / width) [-]."""
    if mode == 'sign':
        return np.sign(s)
    return np.clip(s / width, -1.0, 1.0)


def sliding_surface(omega_tilde: Vec, e_v: Vec, k_s: Vec) -> Vec:
    """s of eq. (52) [rad/s]; K_s = diag(k_s)."""
    return omega_tilde + k_s * e_v


def pi_term(inertia: Vec, omega: Vec, omega_tilde: Vec, e_wxyz: Vec, r_tilde: Vec, omega_desired: Vec,
            omega_desired_dot: Vec, k_s: Vec) -> Vec:
    """Pi of eq. (56) [N m]; J = diag(inertia)."""
    e0, ev = e_wxyz[0], e_wxyz[1:]
    wd_b = r_tilde @ omega_desired
    return (-cross3(omega, inertia * omega)
            + inertia * (cross3(omega_tilde, wd_b) - r_tilde @ omega_desired_dot)
            + 0.5 * inertia * k_s * (cross3(ev, omega_tilde) + e0 * omega_tilde))


def desired_torque(pi: Vec, s: Vec, gamma: Vec, rho0: float, mode: str, width: float) -> Vec:
    """tau_des = -(Pi + Gamma s + rho0 sign(s)) (eq. 58), Gamma = diag(gamma) [N m]."""
    return -(pi + gamma * s + rho0 * switching(s, mode, width))
