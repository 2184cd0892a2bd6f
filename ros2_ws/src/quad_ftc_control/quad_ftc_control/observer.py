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
_F64 = np.dtype(np.float64)


def as_floats(x) -> list:
    """x as a list of Python floats (a float64 vector through tolist(): the same values, faster).
    Shared with controller.py."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.ndim == 1:
        return x.tolist()
    return [float(v) for v in x]


def _solve_sym3(m00, m01, m02, m11, m12, m22, b0, b1, b2):
    """Solve the symmetric positive definite 3x3 system M y = b (cofactors; M = I/alpha + Phi Phi^T)."""
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    return ((c00 * b0 + c01 * b1 + c02 * b2) / det,
            (c01 * b0 + c11 * b1 + c12 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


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
    """I&I observer with dynamic scaling; call :meth:`reset` once, then :meth:`update` each sample.

    The state is kept in plain floats (``_lambda_list``, ``_omega_hat_list``, ``_omega_list``, the
    regressor rows ``_P``); ``lambda_hat``, ``omega_hat`` and ``xi`` are numpy arrays built from it on
    first access after each update.
    """

    def __init__(self, inertia: Vec, L: Vec, gains: ObserverGains = ObserverGains()):
        self.inertia = np.asarray(inertia, dtype=float)
        self.L = np.asarray(L, dtype=float)
        self.gains = gains
        self._JinvL = self.L / self.inertia[:, None]
        self._JinvL_rows = [tuple(float(x) for x in row) for row in self._JinvL]
        self._JinvL_flat = tuple(x for row in self._JinvL_rows for x in row)
        self._J_list = [float(x) for x in self.inertia]
        self._leak_factor: dict = {}      # (null_leakage, h) -> 1 - exp(-null_leakage h); h = t_k+1 - t_k
                                          # takes only a few distinct values (rounding)
        self.delta_bar = np.zeros(3)   # ||Delta_j|| upper bounds of eq. (42); exactly 0, see docstring
        self.r_capped = 0              # how many updates hit r_max
        self.r = gains.r0
        self.reset(np.zeros(3))

    # --- state as numpy arrays (built on demand from the plain-float state; read-only: the state is
    # set by reset() and update() only, so an array view can never disagree with it) -------------
    @property
    def lambda_hat(self) -> Vec:
        """lambda_hat = xi + beta (eq. 20), (4,)."""
        if self._lambda_arr is None:
            self._lambda_arr = np.array(self._lambda_list)
        return self._lambda_arr

    @property
    def omega_hat(self) -> Vec:
        """omega_hat of eq. (24), (3,) [rad/s]."""
        if self._omega_hat_arr is None:
            self._omega_hat_arr = np.array(self._omega_hat_list)
        return self._omega_hat_arr

    @property
    def xi(self) -> Vec:
        """xi = lambda_hat - beta (eq. 20), (4,)."""
        if self._xi_arr is None:
            self._xi_arr = np.array(self._lambda_list) - self.beta
        return self._xi_arr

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
        return self.gains.gamma * np.array(self._P).T @ np.array(self._omega_list)

    @property
    def e_omega(self) -> Vec:
        """e_omega = omega_hat - omega [rad/s]."""
        wh, w = self._omega_hat_list, self._omega_list
        return np.array([wh[0] - w[0], wh[1] - w[1], wh[2] - w[2]])

    # --- time stepping --------------------------------------------------------------------------
    def reset(self, omega: Vec, q_wxyz=None, lambda_hat: Vec | None = None) -> None:
        """Start at the sample (q, omega) with lambda_hat (default 1). The held-thrust observer does not
        use the attitude; it is taken for the same call as the control-law observer's."""
        omega = np.array(omega, dtype=float)
        lam = np.ones(4) if lambda_hat is None else np.array(lambda_hat, dtype=float)
        self.r = self.gains.r0
        self._P = ((0.0, 0.0, 0.0, 0.0),) * 3          # Phi = 0 before the first interval
        self._omega_list = omega.tolist()
        self._omega_hat_list = omega.tolist()
        self._lambda_list = lam.tolist()
        self._lambda_arr = lam
        self._omega_hat_arr = omega.copy()
        self._xi_arr = lam.copy()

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
        f = as_floats(thrust)
        wn = as_floats(omega_next)
        if len(wn) != 3 or len(f) != 4:
            raise ValueError(f'omega_next must have 3 and thrust 4 components, got {len(wn)} and {len(f)}')
        self._update(wn, h, f[0], f[1], f[2], f[3])

    def _update(self, wn: list, h: float, f0: float, f1: float, f2: float, f3: float) -> None:
        """:meth:`update` on plain floats: ``wn`` the list of the 3 rates, f0..f3 the held thrusts."""
        g = self.gains
        gam = g.gamma
        a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23 = self._JinvL_flat
        # Phi = J^-1 L diag(f), row by row
        p00, p01, p02, p03 = a00 * f0, a01 * f1, a02 * f2, a03 * f3
        p10, p11, p12, p13 = a10 * f0, a11 * f1, a12 * f2, a13 * f3
        p20, p21, p22, p23 = a20 * f0, a21 * f1, a22 * f2, a23 * f3
        # a(omega) = -J^-1 (omega x J omega) at both samples, trapezoid for its mean
        jx, jy, jz = self._J_list
        wk0, wk1, wk2 = self._omega_list
        wn0, wn1, wn2 = wn
        hx, hy, hz = jx * wk0, jy * wk1, jz * wk2
        ak0, ak1, ak2 = -(wk1 * hz - wk2 * hy) / jx, -(wk2 * hx - wk0 * hz) / jy, -(wk0 * hy - wk1 * hx) / jz
        hx, hy, hz = jx * wn0, jy * wn1, jz * wn2
        an0, an1, an2 = -(wn1 * hz - wn2 * hy) / jx, -(wn2 * hx - wn0 * hz) / jy, -(wn0 * hy - wn1 * hx) / jz
        am0, am1, am2 = 0.5 * (ak0 + an0), 0.5 * (ak1 + an1), 0.5 * (ak2 + an2)
        dw0, dw1, dw2 = wn0 - wk0 - h * am0, wn1 - wk1 - h * am1, wn2 - wk2 - h * am2
        # v = lambda_hat_k + gamma Phi^T (omega_k+1 - omega_k - h a_mean)
        l0, l1, l2, l3 = self._lambda_list
        v0 = l0 + gam * (p00 * dw0 + p10 * dw1 + p20 * dw2)
        v1 = l1 + gam * (p01 * dw0 + p11 * dw1 + p21 * dw2)
        v2 = l2 + gam * (p02 * dw0 + p12 * dw1 + p22 * dw2)
        v3 = l3 + gam * (p03 * dw0 + p13 * dw1 + p23 * dw2)
        # (I + alpha Phi^T Phi)^-1 v = v - Phi^T (I / alpha + Phi Phi^T)^-1 Phi v, alpha = h gamma
        inv_alpha = 1.0 / (h * gam)
        y0, y1, y2 = _solve_sym3(
            p00 * p00 + p01 * p01 + p02 * p02 + p03 * p03 + inv_alpha,
            p00 * p10 + p01 * p11 + p02 * p12 + p03 * p13,
            p00 * p20 + p01 * p21 + p02 * p22 + p03 * p23,
            p10 * p10 + p11 * p11 + p12 * p12 + p13 * p13 + inv_alpha,
            p10 * p20 + p11 * p21 + p12 * p22 + p13 * p23,
            p20 * p20 + p21 * p21 + p22 * p22 + p23 * p23 + inv_alpha,
            p00 * v0 + p01 * v1 + p02 * v2 + p03 * v3,
            p10 * v0 + p11 * v1 + p12 * v2 + p13 * v3,
            p20 * v0 + p21 * v1 + p22 * v2 + p23 * v3)
        l0 = v0 - (p00 * y0 + p10 * y1 + p20 * y2)
        l1 = v1 - (p01 * y0 + p11 * y1 + p21 * y2)
        l2 = v2 - (p02 * y0 + p12 * y1 + p22 * y2)
        l3 = v3 - (p03 * y0 + p13 * y1 + p23 * y2)
        # projection onto [lambda_min, lambda_max]^4: the box holds the true lambda, so clipping never
        # moves lambda_hat away from it (||z|| of eq. 45 still never grows); it bounds what one bad
        # sample can do and lets the estimate come back. (min(max(x, lo), hi), written out.)
        lo, hi = g.lambda_min, g.lambda_max
        l0 = lo if lo > l0 else l0
        l1 = lo if lo > l1 else l1
        l2 = lo if lo > l2 else l2
        l3 = lo if lo > l3 else l3
        self._P = ((p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23))
        self._omega_list = wn
        self._lambda_list = [hi if hi < l0 else l0, hi if hi < l1 else l1,
                             hi if hi < l2 else l2, hi if hi < l3 else l3]
        self._lambda_arr = self._xi_arr = None       # eq. (20): xi = lambda_hat - beta, on demand
        if g.null_leakage > 0.0:
            self._leak_along_null_space(h)
        # eq. (24) with the sign of eq. (41), K of eq. (43), backward Euler
        r2 = self.r * self.r
        l0, l1, l2, l3 = self._lambda_list
        Plam0 = p00 * l0 + p01 * l1 + p02 * l2 + p03 * l3
        Plam1 = p10 * l0 + p11 * l1 + p12 * l2 + p13 * l3
        Plam2 = p20 * l0 + p21 * l1 + p22 * l2 + p23 * l3
        wh0, wh1, wh2 = self._omega_hat_list
        db = self.delta_bar
        d0, d1, d2 = (float(d) for d in db)
        if d0 * d0 == 0.0 and d1 * d1 == 0.0 and d2 * d2 == 0.0:
            # Delta = 0 (decision 2): K = m r^2 I, and r' = 0 in eq. (42)
            K = g.m * r2
            den = 1.0 + h * K
            self._omega_hat_list = [(wh0 + h * (am0 + Plam0 + K * wn0)) / den,
                                    (wh1 + h * (am1 + Plam1 + K * wn1)) / den,
                                    (wh2 + h * (am2 + Plam2 + K * wn2)) / den]
            self._omega_hat_arr = None
            return
        # a non-zero bound plugged into delta_bar
        D = [d * d for d in db]
        am, Plam, wh = (am0, am1, am2), (Plam0, Plam1, Plam2), (wh0, wh1, wh2)
        new_wh = []
        for j in range(3):
            K = g.m * r2 + g.p * g.c * r2 * D[j]                               # diagonal of K
            new_wh.append((wh[j] + h * (am[j] + Plam[j] + K * wn[j])) / (1.0 + h * K))
        self._omega_hat_list = new_wh
        self._omega_hat_arr = None
        # eq. (42): r' = c r sum_j e_wj^2 ||Delta_j||^2, exact for a held right-hand side
        rate = g.c * sum((new_wh[j] - wn[j]) ** 2 * D[j] for j in range(3))
        if rate > 0.0:
            r_new = self.r * math.exp(rate * h)
            if r_new > g.r_max:
                r_new = g.r_max
                self.r_capped += 1
            self.r = r_new

    def _leak_along_null_space(self, h: float) -> None:
        """Pull lambda_hat toward 1 along null(Phi) only, so L F lambda_hat (all the attitude sees) is
        untouched. null(L) = span([1 1 1 1]) for eq. (3), so null(Phi) = span(diag(f)^-1 [1 1 1 1]).
        Plain floats except the two dot products, which stay numpy's (BLAS rounds them its own way)."""
        a = self._JinvL_rows[0]
        p = self._P[0]
        f = [p[0] / a[0], p[1] / a[1], p[2] / a[2], p[3] / a[3]]   # recover the thrusts from the regressor
        if abs(f[0]) < 1e-6 or abs(f[1]) < 1e-6 or abs(f[2]) < 1e-6 or abs(f[3]) < 1e-6:
            return                                        # a rotor at zero thrust: null space differs
        n = np.array([1.0 / f[0], 1.0 / f[1], 1.0 / f[2], 1.0 / f[3]])
        n /= math.sqrt(n.dot(n))
        key = (self.gains.null_leakage, h)
        k = self._leak_factor.get(key)
        if k is None:
            k = float(1.0 - np.exp(-self.gains.null_leakage * h))     # numpy's exp, as ever
            if len(self._leak_factor) >= 256:
                self._leak_factor.clear()
            self._leak_factor[key] = k
        l0, l1, l2, l3 = self._lambda_list
        n0, n1, n2, n3 = n.tolist()
        dot = float(n.dot(np.array([l0 - 1.0, l1 - 1.0, l2 - 1.0, l3 - 1.0])))
        self._lambda_list = [l0 - k * n0 * dot, l1 - k * n1 * dot, l2 - k * n2 * dot, l3 - k * n3 * dot]
        self._lambda_arr = self._xi_arr = None

    def fault_torque(self, thrust: Vec) -> Vec:
        """Torque-level estimate L diag(f) lambda_hat [N m] (the identifiable part of lambda)."""
        return self.L @ (np.asarray(thrust, dtype=float) * self.lambda_hat)
