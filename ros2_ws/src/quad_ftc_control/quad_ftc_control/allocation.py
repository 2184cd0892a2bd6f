"""Rotor thrust allocation with estimated effectiveness (pure numpy).

The law asks for a torque tau (eq. 58) and the rig for a collective thrust T. With effective thrusts
u = diag(lambda^) f, the requirement of eq. (4)/(58) is L u = tau, and we ask 1^T u = T, i.e.

    [L; 1 1 1 1] u = [tau; T]   ->   u = M^-1 [tau; T],   f_i = u_i / lambda^_i.

L 1 = 0 for the paper's L (eq. 3), so T only shifts u along [1, 1, 1, 1]. On saturation the collective
thrust is given up first: the shift c in f_i = (u_tau,i + c) / lambda^_i is moved, within the interval
where every rotor is inside [f_min, f_max], as close to T/4 as possible, which keeps the torque exact. If
no such shift exists the torque itself is infeasible: c is the middle of the (empty) interval and each
rotor is clamped (the applied torque then differs from tau; ``saturated`` reports it).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


class Allocator:
    def __init__(self, L: Vec, thrust_min: float, thrust_max: float):
        self.L = np.asarray(L, dtype=float)
        self.thrust_min = float(thrust_min)
        self.thrust_max = float(thrust_max)
        M = np.vstack([self.L, np.ones(4)])
        self._M_inv_torque = np.linalg.inv(M)[:, :3]     # u_tau = M^-1 [tau; 0]
        self._rows = self._M_inv_torque.tolist()
        if not np.allclose(self.L @ np.ones(4), 0.0):
            raise ValueError('allocation assumes L [1 1 1 1]^T = 0 (true for eq. 3)')

    def allocate(self, torque, collective_thrust: float, lambda_hat) -> tuple[Vec, bool]:
        """Rotor thrusts f (4,) [N] and whether the limits changed the torque. Plain floats inside."""
        t0, t1, t2 = (float(x) for x in torque)
        u_tau = [r[0] * t0 + r[1] * t1 + r[2] * t2 for r in self._rows]
        lam = [float(x) for x in lambda_hat]
        f_min, f_max = self.thrust_min, self.thrust_max
        lo = max(f_min * l - u for l, u in zip(lam, u_tau))
        hi = min(f_max * l - u for l, u in zip(lam, u_tau))
        saturated = lo > hi
        if not saturated:
            c = min(max(0.25 * collective_thrust, lo), hi)
        else:
            c = 0.5 * (lo + hi)
        f = [min(max((u + c) / l, f_min), f_max) for u, l in zip(u_tau, lam)]
        return np.array(f), saturated
