"""Immersion-and-invariance (I&I) observer of the rotor effectiveness lambda, Section 3.1 (pure numpy).

Plant model used by the observer (eq. 17): omega' = a(omega) + Phi lambda, with a(omega) =
-J^-1 S(omega) J omega and the regressor Phi = J^-1 L F, F = diag(f) the rotor thrusts (eq. 4).
States: xi (4), omega_hat (3) -- the abstract's "filtered state", the auxiliary estimate of omega of
eq. (24) -- and the dynamic scaling r (eq. 42). Estimate lambda_hat = xi + beta (eq. 20).

Implementer's decisions, each derived in docs/observer.md:

1. *The integrals (30)-(32), and beta inside its own integrand.* The controller is sampled: the thrust f_k
   computed at t_k is held (zero-order hold) over [t_k, t_k+1). Over that interval F, hence
   B = gamma Phi^T (Assumption 3), does not depend on omega: F depends on beta only through the value of
   lambda_hat at t_k, which is fixed before the interval starts. The integrand of (30) is therefore
   constant in sigma and W_j = omega_j B_j, so beta = gamma Phi^T omega solves (29)-(32) exactly.
2. *Delta_j of (38)-(39) and their bounds in (42)-(43).* With beta exact, d beta / d omega_j = B_j(omega)
   for every omega_hat, so delta_ij = 0 and Delta_j = 0 exactly. Eq. (42) then gives r' = 0: r stays at
   r(0) and K = m r^2 I (eq. 43 with D = 0). r and K are still integrated by their equations so that a
   non-zero bound plugged into ``delta_bar`` behaves as the paper says; r is capped at ``r_max``.
3. *The d beta / d X  X' term of (23).* X contains the held thrust; it jumps at each sample, so the term
   is an impulse whose exact integral keeps lambda_hat continuous across the jump:
   xi <- xi + gamma (Phi_old - Phi_new)^T omega(t_k). No derivative of a measured signal is needed.
4. *Integration.* gamma Phi^T Phi has eigenvalues of order 10^4 1/s for the paper's J, l and hover
   thrust, so explicit Euler at a 2 ms control period is unstable. Eq. (23) is linear in xi over an
   interval; we integrate it with backward Euler in xi (the a(omega) term by the trapezoidal rule on the
   two samples), which is L-stable and gives z_k+1 = (I + h gamma Phi^T Phi)^-1 z_k: ||z|| never grows,
   the discrete form of eq. (45). omega_hat (eq. 24) is integrated the same way.
5. *Signs.* Eq. (24) writes +K (omega_hat - omega); eq. (41) (e_omega' = -K e_omega + r Phi z), which the
   proof of Theorem 1 uses, needs -K (omega_hat - omega). We follow eq. (41).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_control.attitude import cross3

Vec = NDArray[np.float64]


def _dot4(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


def _solve_sym3(m00, m01, m02, m11, m12, m22, b):
    """Solve the symmetric positive definite 3x3 system M y = b (cofactors; M = I/alpha + Phi Phi^T)."""
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    return ((c00 * b[0] + c01 * b[1] + c02 * b[2]) / det,
            (c01 * b[0] + c11 * b[1] + c12 * b[2]) / det,
            (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det)


class ObserverGains(NamedTuple):
    gamma: float = 1.0    # gamma, Assumption 3 (Section 4: 1)
    c: float = 2.5        # c >= 3 / (2 gamma), eq. (42) (Section 4: 2.5)
    p: float = 1.0        # p, eq. (43) (Section 4: 1)
    m: float = 50.0       # m, eq. (43) (Section 4: 50)
    r0: float = 1.0       # r(0) >= 1 (eq. 42)
    r_max: float = 1e6    # practical cap on r (never reached with Delta = 0)
    null_leakage: float = 0.0   # leakage of lambda_hat toward 1 along the unobservable direction [1/s];
                                # 0 = the paper's observer (see docs/observer.md, section 6)
    lambda_min: float = -math.inf   # projection box for lambda_hat; any box holding every admissible
    lambda_max: float = math.inf    # lambda (0 < lambda <= 1) is non-expansive toward the true lambda


class IIObserver:
    """I&I observer with dynamic scaling; call :meth:`reset` once, then :meth:`update` each sample."""

    def __init__(self, inertia: Vec, L: Vec, gains: ObserverGains = ObserverGains()):
        self.inertia = np.asarray(inertia, dtype=float)
        self.L = np.asarray(L, dtype=float)
        self.gains = gains
        self._JinvL = self.L / self.inertia[:, None]
        self._JinvL_rows = [tuple(float(x) for x in row) for row in self._JinvL]
        self._J_list = [float(x) for x in self.inertia]
        self.delta_bar = np.zeros(3)   # ||Delta_j|| upper bounds of eq. (42); exactly 0, see docstring
        self.r_capped = 0              # how many updates hit r_max
        self.lambda_hat = np.ones(4)
        self.omega_hat = np.zeros(3)
        self.r = gains.r0
        self.reset(np.zeros(3))

    # --- model pieces ---------------------------------------------------------------------------
    def regressor(self, thrust: Vec) -> Vec:
        """Phi = J^-1 L diag(f), shape (3, 4) [1/(kg m)] so that Phi lambda is an angular acceleration."""
        return self._JinvL * np.asarray(thrust, dtype=float)[None, :]

    def drift(self, omega: Vec) -> Vec:
        """a(omega) = -J^-1 S(omega) J omega [rad/s^2]."""
        return -cross3(omega, self.inertia * omega) / self.inertia

    @property
    def beta(self) -> Vec:
        """beta = gamma Phi^T omega for the regressor of the current interval (decision 1)."""
        return self.gains.gamma * self._phi.T @ self._omega

    @property
    def e_omega(self) -> Vec:
        """e_omega = omega_hat - omega [rad/s]."""
        return self.omega_hat - self._omega

    # --- time stepping --------------------------------------------------------------------------
    def reset(self, omega: Vec, lambda_hat: Vec | None = None) -> None:
        self._omega = np.array(omega, dtype=float)
        self.lambda_hat = np.ones(4) if lambda_hat is None else np.array(lambda_hat, dtype=float)
        self.omega_hat = self._omega.copy()
        self.r = self.gains.r0
        self._phi = np.zeros((3, 4))
        self.xi = self.lambda_hat.copy()
        self._omega_list = self._omega.tolist()
        self._omega_hat_list = self.omega_hat.tolist()
        self._lambda_list = self.lambda_hat.tolist()

    def update(self, omega_next: Vec, h: float, thrust: Vec) -> None:
        """Advance over one control interval of length h [s] during which ``thrust`` (4,) [N] was held,
        ending with the measured body rate ``omega_next`` (3,) [rad/s].

        Decisions 3 and 4 in closed form: with xi_k re-anchored to the new regressor,
        xi_k = lambda_hat_k - gamma Phi^T omega_k, backward Euler on eq. (23) is
        (I + h gamma Phi^T Phi) lambda_hat_k+1 = lambda_hat_k + gamma Phi^T (omega_k+1 - omega_k - h a_mean),
        then xi_k+1 = lambda_hat_k+1 - gamma Phi^T omega_k+1 (eq. 20). The 4x4 solve goes through the
        3x3 system of the Woodbury identity. Scalar Python: 3- and 4-vectors are cheaper without numpy.
        (tests/test_observer.py checks this against the xi form solved with numpy.linalg.)
        """
        g = self.gains
        gam = g.gamma
        f0, f1, f2, f3 = (float(x) for x in thrust)
        A = self._JinvL_rows
        P = [(a[0] * f0, a[1] * f1, a[2] * f2, a[3] * f3) for a in A]        # Phi = J^-1 L diag(f)
        wk = self._omega_list
        wn = [float(x) for x in omega_next]
        ak = self._drift_list(wk)
        an = self._drift_list(wn)
        am = [0.5 * (x + y) for x, y in zip(ak, an)]                          # trapezoid for a(omega)
        dw = [wn[j] - wk[j] - h * am[j] for j in range(3)]
        lam = self._lambda_list
        v = [lam[i] + gam * (P[0][i] * dw[0] + P[1][i] * dw[1] + P[2][i] * dw[2]) for i in range(4)]
        # (I + alpha Phi^T Phi)^-1 v = v - Phi^T (I / alpha + Phi Phi^T)^-1 Phi v, alpha = h gamma
        inv_alpha = 1.0 / (h * gam)
        Pv = [p[0] * v[0] + p[1] * v[1] + p[2] * v[2] + p[3] * v[3] for p in P]
        m00 = _dot4(P[0], P[0]) + inv_alpha
        m11 = _dot4(P[1], P[1]) + inv_alpha
        m22 = _dot4(P[2], P[2]) + inv_alpha
        m01 = _dot4(P[0], P[1])
        m02 = _dot4(P[0], P[2])
        m12 = _dot4(P[1], P[2])
        y0, y1, y2 = _solve_sym3(m00, m01, m02, m11, m12, m22, Pv)
        lam = [v[i] - (P[0][i] * y0 + P[1][i] * y1 + P[2][i] * y2) for i in range(4)]
        # projection onto [lambda_min, lambda_max]^4: the box holds the true lambda, so clipping never
        # moves lambda_hat away from it (||z|| of eq. 45 still never grows); it bounds what one bad
        # sample can do and lets the estimate come back
        lo, hi = g.lambda_min, g.lambda_max
        lam = [min(max(x, lo), hi) for x in lam]
        self._phi = np.array(P)
        self._omega_list = wn
        self._omega = np.array(wn)
        self._lambda_list = lam
        self.lambda_hat = np.array(lam)
        self.xi = self.lambda_hat - self.beta                                  # eq. (20)
        if g.null_leakage > 0.0:
            self._leak_along_null_space(self._phi, h)
        # eq. (24) with the sign of eq. (41), K of eq. (43), backward Euler
        r2 = self.r * self.r
        D = [d * d for d in self.delta_bar]
        lam = self._lambda_list
        Plam = [p[0] * lam[0] + p[1] * lam[1] + p[2] * lam[2] + p[3] * lam[3] for p in P]
        wh = self._omega_hat_list
        new_wh = []
        for j in range(3):
            K = g.m * r2 + g.p * g.c * r2 * D[j]                               # diagonal of K
            new_wh.append((wh[j] + h * (am[j] + Plam[j] + K * wn[j])) / (1.0 + h * K))
        self._omega_hat_list = new_wh
        self.omega_hat = np.array(new_wh)
        # eq. (42): r' = c r sum_j e_wj^2 ||Delta_j||^2, exact for a held right-hand side
        rate = g.c * sum((new_wh[j] - wn[j]) ** 2 * D[j] for j in range(3))
        if rate > 0.0:
            r_new = self.r * math.exp(rate * h)
            if r_new > g.r_max:
                r_new = g.r_max
                self.r_capped += 1
            self.r = r_new

    def _drift_list(self, w: list) -> list:
        """a(omega) = -J^-1 (omega x J omega) on plain floats."""
        jx, jy, jz = self._J_list
        hx, hy, hz = jx * w[0], jy * w[1], jz * w[2]
        return [-(w[1] * hz - w[2] * hy) / jx, -(w[2] * hx - w[0] * hz) / jy, -(w[0] * hy - w[1] * hx) / jz]

    def _leak_along_null_space(self, phi: Vec, h: float) -> None:
        """Pull lambda_hat toward 1 along null(Phi) only, so L F lambda_hat (all the attitude sees) is
        untouched. null(L) = span([1 1 1 1]) for eq. (3), so null(Phi) = span(diag(f)^-1 [1 1 1 1])."""
        f = phi[0] / self._JinvL[0]                       # recover the thrusts from the regressor
        if np.any(np.abs(f) < 1e-6):
            return                                        # a rotor at zero thrust: null space differs
        n = 1.0 / f
        n /= np.linalg.norm(n)
        self.lambda_hat = self.lambda_hat - (1.0 - np.exp(-self.gains.null_leakage * h)) * n * (n @ (self.lambda_hat - 1.0))
        self._lambda_list = self.lambda_hat.tolist()
        self.xi = self.lambda_hat - self.beta

    def fault_torque(self, thrust: Vec) -> Vec:
        """Torque-level estimate L diag(f) lambda_hat [N m] (the identifiable part of lambda)."""
        return self.L @ (np.asarray(thrust, dtype=float) * self.lambda_hat)
