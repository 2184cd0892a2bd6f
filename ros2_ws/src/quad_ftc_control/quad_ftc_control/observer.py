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

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_control.attitude import cross3

Vec = NDArray[np.float64]


class ObserverGains(NamedTuple):
    gamma: float = 1.0    # gamma, Assumption 3 (Section 4: 1)
    c: float = 2.5        # c >= 3 / (2 gamma), eq. (42) (Section 4: 2.5)
    p: float = 1.0        # p, eq. (43) (Section 4: 1)
    m: float = 50.0       # m, eq. (43) (Section 4: 50)
    r0: float = 1.0       # r(0) >= 1 (eq. 42)
    r_max: float = 1e6    # practical cap on r (never reached with Delta = 0)
    null_leakage: float = 0.0   # leakage of lambda_hat toward 1 along the unobservable direction [1/s];
                                # 0 = the paper's observer (see docs/observer.md, section 6)


class IIObserver:
    """I&I observer with dynamic scaling; call :meth:`reset` once, then :meth:`update` each sample."""

    def __init__(self, inertia: Vec, L: Vec, gains: ObserverGains = ObserverGains()):
        self.inertia = np.asarray(inertia, dtype=float)
        self.L = np.asarray(L, dtype=float)
        self.gains = gains
        self._JinvL = self.L / self.inertia[:, None]
        self.delta_bar = np.zeros(3)   # ||Delta_j|| upper bounds of eq. (42); exactly 0, see docstring
        self.r_capped = 0              # how many updates hit r_max
        self.lambda_hat = np.ones(4)
        self.omega_hat = np.zeros(3)
        self.r = gains.r0
        self.xi = np.ones(4)
        self._omega = np.zeros(3)
        self._phi = np.zeros((3, 4))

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

    def update(self, omega_next: Vec, h: float, thrust: Vec) -> None:
        """Advance over one control interval of length h [s] during which ``thrust`` (4,) [N] was held,
        ending with the measured body rate ``omega_next`` (3,) [rad/s]."""
        g = self.gains
        omega_k = self._omega
        phi = self.regressor(thrust)
        # decision 3: the impulse of -d beta/dX X' at the command change keeps lambda_hat continuous
        self.xi = self.lambda_hat - g.gamma * phi.T @ omega_k
        # decision 4: backward Euler on eq. (23), trapezoid for a(omega)
        a_mean = 0.5 * (self.drift(omega_k) + self.drift(omega_next))
        phtph = phi.T @ phi
        rhs = self.xi - h * g.gamma * (phi.T @ a_mean) - h * g.gamma ** 2 * (phtph @ (phi.T @ omega_next))
        self.xi = np.linalg.solve(np.eye(4) + h * g.gamma * phtph, rhs)
        self._phi = phi
        self._omega = np.array(omega_next, dtype=float)
        self.lambda_hat = self.xi + self.beta                                    # eq. (20)
        if g.null_leakage > 0.0:
            self._leak_along_null_space(phi, h)
        # eq. (24) with the sign of eq. (41), K of eq. (43), backward Euler
        D = self.delta_bar ** 2
        K = g.m * self.r ** 2 + g.p * g.c * self.r ** 2 * D                      # diagonal of K
        self.omega_hat = (self.omega_hat + h * (a_mean + phi @ self.lambda_hat + K * self._omega)) / (1.0 + h * K)
        # eq. (42): r' = c r sum_j e_wj^2 ||Delta_j||^2, exact for a held right-hand side
        rate = g.c * float(np.sum(self.e_omega ** 2 * D))
        r_new = self.r * float(np.exp(rate * h))
        if r_new > g.r_max:
            r_new = g.r_max
            self.r_capped += 1
        self.r = r_new

    def _leak_along_null_space(self, phi: Vec, h: float) -> None:
        """Pull lambda_hat toward 1 along null(Phi) only, so L F lambda_hat (all the attitude sees) is
        untouched. null(L) = span([1 1 1 1]) for eq. (3), so null(Phi) = span(diag(f)^-1 [1 1 1 1])."""
        f = phi[0] / self._JinvL[0]                       # recover the thrusts from the regressor
        if np.any(np.abs(f) < 1e-6):
            return                                        # a rotor at zero thrust: null space differs
        n = 1.0 / f
        n /= np.linalg.norm(n)
        self.lambda_hat = self.lambda_hat - (1.0 - np.exp(-self.gains.null_leakage * h)) * n * (n @ (self.lambda_hat - 1.0))
        self.xi = self.lambda_hat - self.beta

    def fault_torque(self, thrust: Vec) -> Vec:
        """Torque-level estimate L diag(f) lambda_hat [N m] (the identifiable part of lambda)."""
        return self.L @ (np.asarray(thrust, dtype=float) * self.lambda_hat)
