"""Rotation helpers every part shares (pure; quaternions scalar-first ``wxyz``, the paper's q = [q0, qv])."""
from __future__ import annotations

import math

import numpy as np


def skew(a) -> np.ndarray:
    """S(a) of eq. (2): S(a) b = a x b (3x3)."""
    return np.array([[0.0, -a[2], a[1]],
                     [a[2], 0.0, -a[0]],
                     [-a[1], a[0], 0.0]])


def error_angle_rad(q_wxyz) -> float:
    """Rotation angle of a unit quaternion, 2 acos(|q0|) [rad] in [0, pi] (q and -q give the same)."""
    return 2.0 * math.acos(min(1.0, abs(float(q_wxyz[0]))))


def error_angle_deg(q_wxyz) -> float:
    """:func:`error_angle_rad` in degrees."""
    return math.degrees(error_angle_rad(q_wxyz))


def angle_between_deg(q_wxyz, p_wxyz) -> float:
    """Angle of the rotation between two unit quaternions [deg]: 2 acos |<q, p>| (the error angle of
    p^-1 (x) q, whatever the order)."""
    dot = abs(sum(float(a) * float(b) for a, b in zip(q_wxyz, p_wxyz)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def error_angle_deg_array(q_wxyz) -> np.ndarray:
    """:func:`error_angle_deg` of quaternions (..., 4) -> (...), each normalised first."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f'quaternion array must have last dimension 4 (wxyz), got {q.shape}')
    with np.errstate(invalid='ignore', divide='ignore'):
        w = q[..., 0] / np.linalg.norm(q, axis=-1)
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(w), 0.0, 1.0)))
