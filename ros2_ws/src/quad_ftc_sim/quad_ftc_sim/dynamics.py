"""Rigid-body attitude dynamics of the rig (pure numpy).

Quaternions are scalar-first ``wxyz`` (the paper's q = [q0, qv^T]^T), Hamilton convention, rotating
body {B} vectors into the inertial frame {I}; angular velocity omega is the body rate expressed in {B}.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


def skew(a: Vec) -> Vec:
    """S(a) of eq. (2): S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]],
                     [a[2], 0.0, -a[0]],
                     [-a[1], a[0], 0.0]])


def thrust_map(arm_length: float, yaw_coefficient: float) -> Vec:
    """L of eq. (3), shape (3, 4): tau = L f with tau [N m], f [N]; l [m], epsilon [m]."""
    l, e = arm_length, yaw_coefficient
    return np.array([[-l, -l, l, l],
                     [-l, l, l, -l],
                     [-e, e, -e, e]])


def quat_derivative_wxyz(q: Vec, omega: Vec) -> Vec:
    """Eq. (9): q0' = -1/2 qv^T w, qv' = 1/2 (S(qv) + q0 I) w."""
    q0, qv = q[0], q[1:]
    dq = np.empty(4)
    dq[0] = -0.5 * qv @ omega
    dq[1:] = 0.5 * (np.cross(qv, omega) + q0 * omega)
    return dq


def omega_derivative(inertia_diag: Vec, omega: Vec, torque: Vec) -> Vec:
    """Eq. (1)/(5): J w' = -S(w) J w + tau, with J diagonal [kg m^2]."""
    return (torque - np.cross(omega, inertia_diag * omega)) / inertia_diag


def rotation_body_to_inertial_wxyz(q: Vec) -> Vec:
    """R(q) with v_I = R v_B (the transpose of the paper's eq. (8) matrix, which maps {I} into {B})."""
    q0, qv = q[0], q[1:]
    return (q0 * q0 - qv @ qv) * np.eye(3) + 2.0 * np.outer(qv, qv) + 2.0 * q0 * skew(qv)


def quat_multiply_wxyz(a: Vec, b: Vec) -> Vec:
    """Hamilton product a (x) b, both wxyz."""
    a0, av = a[0], a[1:]
    b0, bv = b[0], b[1:]
    out = np.empty(4)
    out[0] = a0 * b0 - av @ bv
    out[1:] = a0 * bv + b0 * av + np.cross(av, bv)
    return out


def quat_from_rotvec_wxyz(rotvec: Vec) -> Vec:
    """Unit quaternion of a rotation vector (axis * angle [rad])."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        q = np.array([1.0, 0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2]])
        return q / np.linalg.norm(q)
    axis = rotvec / angle
    return np.concatenate(([np.cos(0.5 * angle)], np.sin(0.5 * angle) * axis))


def quat_from_euler_zyx_wxyz(roll: float, pitch: float, yaw: float) -> Vec:
    """q = Rz(yaw) Ry(pitch) Rx(roll), angles [rad]."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])
