"""Noise and bias parameters from residual statistics (the ``statistics`` method).

The plant's sensor model (quad_ftc_sim.plant.Plant.measure): gyro = omega + b + n, n white with
per-sample std sigma_g = gyro_noise_density / sqrt(T) (T the sample period); attitude = q (x)
exp(nu), nu white with std attitude_noise_std per body axis.

With the truth (ground_truth/odometry):
  b = mean(gyro - omega); sigma_g = pooled std of (gyro - omega - b); attitude noise = pooled std
  of the rotation vector of q^-1 (x) q_measured.
Without it:
  sigma_g from the one-step prediction error of the fitted model started from the gyro,
  e_k = gyro_k+1 - omega_pred(k+1 | gyro_k) = n_k+1 - n_k + (model error): Var(e) = 2 sigma_g^2.
  The attitude noise from the attitude's rotation over one step against the gyro's,
  d_k = rotvec(q_k^-1 (x) q_k+1) - T (gyro_k + gyro_k+1) / 2: Var(d) = 2 sigma_a^2 + T^2
  sigma_g^2 / 2.
  The bias from the same d_k: mean(-d_k) / T = b (the attitude noise telescopes in the mean:
  its error is about sqrt(2) sigma_a / duration).

Each value comes with its standard error (the spread of the estimator under white noise, stated
per estimate in ``how``).
"""

from __future__ import annotations

import math

import numpy as np

from quad_ftc_common.quaternion import quat_conjugate_wxyz


def quat_product_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a (x) b of rows of quaternions (N, 4) wxyz."""
    a0, av = a[:, 0], a[:, 1:]
    b0, bv = b[:, 0], b[:, 1:]
    w = a0 * b0 - np.einsum('ij,ij->i', av, bv)
    v = a0[:, None] * bv + b0[:, None] * av + np.cross(av, bv)
    return np.column_stack([w, v])


def rotation_vectors(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) [rad] of unit quaternions (N, 4) wxyz (the shorter way round)."""
    q = np.where(q[:, :1] < 0, -q, q)
    s = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    factor = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return q[:, 1:] * factor[:, None]


def _pooled_std(x: np.ndarray) -> tuple[float, int]:
    """The std of all entries (zero mean per column assumed removed) and their count."""
    return float(math.sqrt(np.mean(x * x))), int(x.size)


def with_truth(imu_q, imu_omega, truth_q, truth_omega, sample_period: float) -> dict:
    """The three sensor quantities against the truth: {name: (value, standard error, how)}."""
    r = imu_omega - truth_omega
    n = len(r)
    bias = r.mean(axis=0)
    sigma_g, count = _pooled_std(r - bias)
    density = sigma_g * math.sqrt(sample_period)
    nu = rotation_vectors(quat_product_rows(quat_conjugate_wxyz(truth_q), imu_q))
    sigma_a, count_a = _pooled_std(nu)
    return {
        'gyro_bias': (
            bias,
            r.std(axis=0) / math.sqrt(n),
            'mean of gyro - true rate; SE std/sqrt(N)',
        ),
        'gyro_noise_density': (
            density,
            density / math.sqrt(2 * (count - 1)),
            'pooled std of gyro - true rate - bias, times sqrt(T); SE sigma/sqrt(2(N-1))',
        ),
        'attitude_noise_std': (
            sigma_a,
            sigma_a / math.sqrt(2 * max(count_a - 1, 1)),
            'pooled std of rotvec(q_true^-1 q_measured); SE sigma/sqrt(2(N-1))',
        ),
    }  # fmt: skip


def without_truth(imu_q, imu_omega, one_step_omega, sample_period: float) -> dict:
    """The three sensor quantities from the flight alone (module docstring): ``one_step_omega``
    (K-1, 3) is the fitted model's rate at t_k+1 predicted from the gyro at t_k."""
    period = sample_period
    e = imu_omega[1:] - one_step_omega
    e = e - e.mean(axis=0)
    var_e = float(np.mean(e * e))
    sigma_g = math.sqrt(var_e / 2.0)
    density = sigma_g * math.sqrt(period)
    # Var(s^2) of an MA(1) with lag-1 correlation -1/2: 2 (1 + 2/4) var^2 / N = 3 var^2 / N
    se_density = density * 0.5 * math.sqrt(3.0 / e.size)
    step = rotation_vectors(quat_product_rows(quat_conjugate_wxyz(imu_q[:-1]), imu_q[1:]))
    d = step - period * 0.5 * (imu_omega[:-1] + imu_omega[1:])
    bias = -d.mean(axis=0) / period
    dc = d - d.mean(axis=0)
    var_d = float(np.mean(dc * dc))
    sigma_a = math.sqrt(max(var_d - 0.5 * (period * sigma_g) ** 2, 0.0) / 2.0)
    se_a = sigma_a * 0.5 * math.sqrt(3.0 / dc.size)
    duration = period * len(d)
    se_bias = math.sqrt(2.0 * sigma_a**2 / duration**2 + sigma_g**2 / len(d))
    return {
        'gyro_bias': (
            bias,
            np.full(3, se_bias),
            'mean of the gyro rate - the rate of the measured attitude over each step; SE '
            'sqrt(2 sigma_a^2 / duration^2 + sigma_g^2 / N)',
        ),
        'gyro_noise_density': (
            density,
            se_density,
            'one-step prediction error of the fitted model from the gyro: sigma_g^2 = Var/2, '
            'times sqrt(T); SE 0.5 sigma sqrt(3/N) (an MA(1) residual)',
        ),
        'attitude_noise_std': (
            sigma_a,
            se_a,
            "measured attitude's step against the gyro's: sigma_a^2 = (Var - T^2 sigma_g^2/2)/2;"
            ' SE 0.5 sigma sqrt(3/N)',
        ),
    }
