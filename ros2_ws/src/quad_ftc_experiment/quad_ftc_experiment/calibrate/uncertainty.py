"""The uncertainty of a least-squares fit at its minimum: the Gauss-Newton covariance, and the
cluster-robust (sandwich) one the calibration reports.

For cost = sum r(x)^2 with Jacobian J = dr/dx at the minimum:

* Gauss-Newton: C = s^2 (J^T J)^-1, s^2 = r.r / (N - p): right when the residuals are independent
  with one variance.
* Sandwich, with clusters: C = (J^T J)^-1 (sum_c g_c g_c^T) (J^T J)^-1 G / (G - 1), g_c = J_c^T r_c
  summed over the residuals of cluster c, G clusters. The residuals of one shooting horizon share
  its initial state's noise and are correlated; distinct horizons are not: the horizons are the
  clusters. It holds for any weighting of the residuals.
"""

from __future__ import annotations

import numpy as np


def covariances(r: np.ndarray, jac: np.ndarray, clusters: np.ndarray) -> dict:
    """{'sandwich': C, 'gauss_newton': C} (p, p) at the minimum (module docstring)."""
    n, p = jac.shape
    bread = np.linalg.pinv(jac.T @ jac)
    s2 = float(r @ r) / max(n - p, 1)
    scores = jac * r[:, None]  # per residual: its term of J^T r
    labels, index = np.unique(clusters, return_inverse=True)
    per_cluster = np.zeros((len(labels), p))
    np.add.at(per_cluster, index, scores)
    g = len(labels)
    meat = per_cluster.T @ per_cluster * (g / max(g - 1, 1))
    return {'sandwich': bread @ meat @ bread, 'gauss_newton': s2 * bread}


def correlation(cov: np.ndarray) -> np.ndarray:
    """The correlation matrix of a covariance (0 where a variance is 0)."""
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    outer = np.outer(sd, sd)
    return np.divide(cov, outer, out=np.zeros_like(cov), where=outer > 0)
