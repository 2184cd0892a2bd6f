"""The I&I observer of Section 3.1 "as printed": beta built through the continuous-time control law.

The held-thrust observer (observer.py, IIObserver) uses the fact that the sampled controller holds the
thrust over each interval, so B = gamma Phi^T does not depend on omega and Delta_j = 0, r = 1. This module
builds the paper's other construction, in which the regressor of eqs. (29)-(32) is the control law itself
as a function of the body rate, u(omega, X) of eqs. (58)-(59), so that Delta_j of (38)-(39), the dynamic
scaling r of (42) and the gain K of (43) act. Derivations and every choice: docs/observer_control_law.md.

Pieces (numbers refer to the paper):

* F(omega, X) = diag(f(omega, X)), f = the allocation (allocation.py) of tau(omega, X) = -u(omega, X),
  the SMC law of smc.sliding_mode_law at body rate omega with the attitude held.
  X = (q at the sample, lambda_alloc = lambda_hat at the sample clipped to the box; q_d, omega_d and
  omega_d' are the controller's constants). B(omega, X) = gamma (J^-1 L F)^T (Assumption 3): column j
  B_j = gamma f(omega, X) * L[j, :] / J_j.
* beta(omega, omega_hat, X) = W_1 + W_2 + W_3 (29), W_j = int_0^omega_j B_j(sigma at j, omega_hat
  elsewhere) d sigma (30)-(31). Along one axis u is affine in sigma between the two boundary-layer kinks
  (the gyroscopic term is bilinear in *different* components) and the allocation is continuous piecewise
  linear in tau, so the integrand is piecewise linear in sigma: the integral is computed exactly, the
  trapezoid on each linear piece, the allocation's own kinks located in closed form (``_axis_integral``).
* d beta / d omega_j = B_j(omega_j, omega_hat_-j, X) (34)-(37), exact.
* Delta_bar_j of (38)-(42): a bound of the mean-value matrices over the box spanned by omega and
  omega_hat (``delta_bar_bound``; docs section 4 says which bound).
* Time stepping (docs section 5): lambda_hat' = beta_omega (omega' - a - Phi lambda_hat) (the d beta /
  d omega_hat and d beta / dX terms of (23) cancel in lambda_hat'); backward Euler with the omega-path of
  beta integrated exactly and beta_omega the mean of its values at both ends of that path (the end
  point alone leaves a second-order term that drifts along null(Phi), docs section 5); xi = lambda_hat
  - beta re-anchored at the end of the step, which is the exact
  integral of the omega_hat and X terms of (23). omega_hat by backward Euler with K of (43) and the sign
  of (41); r by (42), exact for a held right-hand side.

With ``freeze_omega=True`` the law's dependence on omega is frozen over each interval at the sample
(f = f(omega_k, X_k), the sampled-data view): then beta = gamma Phi_k^T omega, Delta = 0, r = 1, and the
update is the held-thrust IIObserver's (tests/test_observer_control_law.py checks it to rounding).

Scalar Python on floats throughout: on 3- and 4-vectors numpy's per-call overhead dominates.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_control.allocation import Allocator
from quad_ftc_control.controller import ControllerParams, thrust_map
from quad_ftc_control.observer import ObserverGains, as_floats
from quad_ftc_control.smc import sliding_mode_law

Vec = NDArray[np.float64]

BETA_OMEGA_RULES = ('trapezoid', 'end')

__all__ = ['LawState', 'ControlLaw', 'ControlLawObserver', 'observer_gains_of']


class LawState(NamedTuple):
    """X of the control-law observer: what the law f(omega, X) holds fixed besides omega."""
    q: tuple            # unit quaternion at the sample (wxyz)
    lam: tuple          # lambda_alloc: lambda_hat at the sample clipped to the box (what the allocation uses)
    omega: tuple        # the sample's body rate; used only when the law's omega-dependence is frozen
    prep: tuple         # the law's constants for this (q, lam), see ControlLaw._prepare


def observer_gains_of(params: ControllerParams) -> ObserverGains:
    """The observer gains a ControllerParams names (as AttitudeController builds them)."""
    return ObserverGains(params.observer_gamma, params.observer_c, params.observer_p, params.observer_m,
                         params.observer_r0, params.observer_r_max, params.observer_null_leakage,
                         params.lambda_hat_min, params.lambda_hat_max)


class ControlLaw:
    """f(omega, X): smc.sliding_mode_law (eqs. 12-15, 52, 56, 58) at body rate omega with the attitude of
    X held, then the allocation (allocation.py) with lambda_alloc of X. Built from a ControllerParams.

    For speed the law is evaluated in an equivalent compact form (``_u``): for fixed X,
    u(omega) = -tau = g(omega) + C omega + c0 + rho0 sat((omega + s_off) / phi), with the gyroscopic
    g_i = (J_{i+1} - J_{i+2}) omega_{i+1} omega_{i+2} (indices cyclic), C = -J S(b) + 1/2 J K_s (S(e_v)
    + e0 I) + Gamma, b = R~ omega_d, c0 = -J R~ omega_d' - 1/2 J K_s (e_v x b + e0 b) + Gamma s_off and
    s_off = K_s e_v - b (s = omega + s_off, eq. 52). A test ties it to sliding_mode_law + _allocate.
    """

    def __init__(self, params: ControllerParams):
        params.validate()
        self.params = params
        self.sign_mode = params.sign_mode
        self.J = tuple(float(j) for j in params.inertia)
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self._L_rows = tuple(tuple(float(x) for x in row) for row in self.L)
        self._allocator = Allocator(self.L, params.thrust_min, params.thrust_max)
        minv = self._allocator._M_inv_torque             # u_tau = M^-1 [tau; 0]
        self._minv = tuple(tuple(float(x) for x in row) for row in minv)
        # Lipschitz constant of tau -> f for lambda_alloc = 1 (divide by min lambda_alloc): every linear
        # piece of the allocation has Jacobian diag(1/lambda) P (M_tau + 1 dc^T), P a 0/1 row selection
        # and dc in {0, -row_k, -(row_a + row_b)/2}; ||1|| = 2 (docs section 4)
        self.lip_tau = float(np.linalg.norm(minv, 2) + 2.0 * np.max(np.linalg.norm(minv, axis=1)))
        self.f_min, self.f_max = float(params.thrust_min), float(params.thrust_max)
        self.c4 = 0.25 * float(params.collective_thrust)
        self.T = float(params.collective_thrust)
        self.lam_lo, self.lam_hi = float(params.lambda_hat_min), float(params.lambda_hat_max)
        self.k_s = tuple(float(k) for k in params.k_s)
        self.gamma_s = tuple(float(g) for g in params.gamma_s)
        self.rho0 = float(params.rho0)
        self.phi = float(params.boundary_layer_width)
        q_d = np.array(params.q_desired_wxyz, dtype=float)
        self.q_d = tuple((q_d / np.linalg.norm(q_d)).tolist())     # as AttitudeController
        self.omega_d = tuple(float(x) for x in params.omega_desired)
        self.omega_d_dot = (0.0, 0.0, 0.0)                           # AttitudeController's, constant
        jx, jy, jz = self.J
        self._gyro = (jy - jz, jz - jx, jx - jy)

    # --- X ----------------------------------------------------------------------------------------
    def state(self, q, lambda_hat, omega) -> LawState:
        """X for the sample (q, omega) and the estimate lambda_hat (clipped to the box here, as the
        controller clips it before allocating)."""
        qq = tuple(as_floats(q))
        lo, hi = self.lam_lo, self.lam_hi
        lam = tuple(min(max(float(x), lo), hi) for x in lambda_hat)
        return LawState(qq, lam, tuple(as_floats(omega)), self._prepare(qq))

    def with_q(self, X: LawState, q, omega=None) -> LawState:
        """X with another attitude (and sample rate), the same lambda_alloc: for derivative checks."""
        qq = tuple(as_floats(q))
        return LawState(qq, X.lam, X.omega if omega is None else tuple(as_floats(omega)), self._prepare(qq))

    def with_lam(self, X: LawState, lam) -> LawState:
        """X with another lambda_alloc (not clipped: for derivative checks inside the box)."""
        return LawState(X.q, tuple(float(x) for x in lam), X.omega, X.prep)

    def _error_terms(self, q):
        """e (eq. 12), b = R~ omega_d and a = R~ omega_d' (eq. 14) for the attitude q."""
        q0, q1, q2, q3 = q
        d0, d1, d2, d3 = self.q_d
        e0 = q0 * d0 + q1 * d1 + q2 * d2 + q3 * d3
        e1 = d0 * q1 - q0 * d1 + (q2 * d3 - q3 * d2)
        e2 = d0 * q2 - q0 * d2 + (q3 * d1 - q1 * d3)
        e3 = d0 * q3 - q0 * d3 + (q1 * d2 - q2 * d1)
        return (e0, e1, e2, e3), _rot(e0, e1, e2, e3, self.omega_d), _rot(e0, e1, e2, e3, self.omega_d_dot)

    def _prepare(self, q) -> tuple:
        """The constants of u(omega) for the attitude q: (C row-major (9), c0 (3), s_off (3), e (4), b (3))."""
        (e0, e1, e2, e3), (b0, b1, b2), (a0, a1, a2) = self._error_terms(q)
        jx, jy, jz = self.J
        k0, k1, k2 = self.k_s
        g0, g1, g2 = self.gamma_s
        hx, hy, hz = 0.5 * jx * k0, 0.5 * jy * k1, 0.5 * jz * k2
        C = (hx * e0 + g0, jx * b2 - hx * e3, -jx * b1 + hx * e2,
             -jy * b2 + hy * e3, hy * e0 + g1, jy * b0 - hy * e1,
             jz * b1 - hz * e2, -jz * b0 + hz * e1, hz * e0 + g2)
        so0, so1, so2 = k0 * e1 - b0, k1 * e2 - b1, k2 * e3 - b2
        # e_v x b
        x0, x1, x2 = e2 * b2 - e3 * b1, e3 * b0 - e1 * b2, e1 * b1 - e2 * b0
        c0 = (-jx * a0 - hx * (x0 + e0 * b0) + g0 * so0,
              -jy * a1 - hy * (x1 + e0 * b1) + g1 * so1,
              -jz * a2 - hz * (x2 + e0 * b2) + g2 * so2)
        return C + c0 + (so0, so1, so2) + (e0, e1, e2, e3) + (b0, b1, b2)

    # --- the law ----------------------------------------------------------------------------------
    def _u(self, P, w0, w1, w2):
        """u(omega, X) = -tau (eq. 59 with the boundary layer), for the prepared constants P."""
        C00, C01, C02, C10, C11, C12, C20, C21, C22, k0, k1, k2, so0, so1, so2 = P[:15]
        g0, g1, g2 = self._gyro
        rho0 = self.rho0
        if self.sign_mode == 'sign':
            s = w0 + so0
            z0 = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            s = w1 + so1
            z1 = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            s = w2 + so2
            z2 = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        else:
            phi = self.phi
            z0, z1, z2 = (w0 + so0) / phi, (w1 + so1) / phi, (w2 + so2) / phi
            z0 = -1.0 if z0 < -1.0 else (1.0 if z0 > 1.0 else z0)
            z1 = -1.0 if z1 < -1.0 else (1.0 if z1 > 1.0 else z1)
            z2 = -1.0 if z2 < -1.0 else (1.0 if z2 > 1.0 else z2)
        return (g0 * w1 * w2 + C00 * w0 + C01 * w1 + C02 * w2 + k0 + rho0 * z0,
                g1 * w0 * w2 + C10 * w0 + C11 * w1 + C12 * w2 + k1 + rho0 * z1,
                g2 * w0 * w1 + C20 * w0 + C21 * w1 + C22 * w2 + k2 + rho0 * z2)

    def _alloc(self, t0, t1, t2, lam):
        """The controller's allocation kernel (Allocator.allocate_floats): (f0, f1, f2, f3, interior)."""
        f0, f1, f2, f3, _, interior = self._allocator.allocate_floats(t0, t1, t2, self.T, *lam)
        return f0, f1, f2, f3, interior

    def _f(self, X: LawState, w0, w1, w2):
        """f(omega, X) and the interior flag of :meth:`_alloc`."""
        u0, u1, u2 = self._u(X.prep, w0, w1, w2)
        return self._alloc(-u0, -u1, -u2, X.lam)

    def thrust(self, omega, X: LawState) -> Vec:
        """f(omega, X) (4,) [N] through the compact form."""
        w = as_floats(omega)
        return np.array(self._f(X, w[0], w[1], w[2])[:4])

    def thrust_reference(self, omega, X: LawState) -> Vec:
        """f(omega, X) (4,) through sliding_mode_law and Allocator._allocate, the controller's own path."""
        from quad_ftc_control.allocation import Allocator
        p = self.params
        _, _, _, tau = sliding_mode_law(X.q, as_floats(omega), self.q_d, self.omega_d, self.omega_d_dot,
                                        self.J, self.k_s, self.gamma_s, p.rho0, p.sign_mode, p.boundary_layer_width)
        alloc = Allocator(self.L, p.thrust_min, p.thrust_max)
        return np.array(alloc._allocate(tau[0], tau[1], tau[2], p.collective_thrust, *X.lam)[0])

    def torque(self, omega, X: LawState) -> Vec:
        """tau(omega, X) = -u (3,) [N m] through the compact form."""
        w = as_floats(omega)
        return -np.array(self._u(X.prep, w[0], w[1], w[2]))

    # --- the law's linear pieces and its Jacobian -------------------------------------------------
    def _alloc_branch(self, t0, t1, t2, lam):
        """Which linear piece of the allocation holds at tau: (mode, a, b, clamped, v, c)
        mode 0: c = T/4; 1: c = lo = f_min lam_a - U_a; 2: c = hi = f_max lam_b - U_b; 3: lo > hi,
        c = (lo + hi)/2; v_i = (U_i + c) / lam_i before the rotor clamps, clamped_i if v_i is outside."""
        U = [r[0] * t0 + r[1] * t1 + r[2] * t2 for r in self._minv]
        lo_k = [self.f_min * lam[k] - U[k] for k in range(4)]
        hi_k = [self.f_max * lam[k] - U[k] for k in range(4)]
        a = max(range(4), key=lambda k: lo_k[k])
        b = min(range(4), key=lambda k: hi_k[k])
        lo, hi = lo_k[a], hi_k[b]
        if lo <= hi:
            if self.c4 < lo:
                mode, c = 1, lo
            elif self.c4 > hi:
                mode, c = 2, hi
            else:
                mode, c = 0, self.c4
        else:
            mode, c = 3, 0.5 * (lo + hi)
        v = [(U[k] + c) / lam[k] for k in range(4)]
        clamped = [v[k] < self.f_min or v[k] > self.f_max for k in range(4)]
        return mode, a, b, clamped, v, c

    def _alloc_dir(self, branch, dtau, dlam, lam):
        """Directional derivative of f on the piece ``branch`` for a change (dtau, dlam)."""
        mode, a, b, clamped, v, _ = branch
        dU = [r[0] * dtau[0] + r[1] * dtau[1] + r[2] * dtau[2] for r in self._minv]
        if mode == 0:
            dc = 0.0
        elif mode == 1:
            dc = self.f_min * dlam[a] - dU[a]
        elif mode == 2:
            dc = self.f_max * dlam[b] - dU[b]
        else:
            dc = 0.5 * (self.f_min * dlam[a] - dU[a] + self.f_max * dlam[b] - dU[b])
        return [0.0 if clamped[k] else (dU[k] + dc - v[k] * dlam[k]) / lam[k] for k in range(4)]

    def du_domega(self, X: LawState, w) -> list:
        """du/domega at omega (3x3, rows of u): S(J w) - S(w) J + C + (rho0/phi) diag(|s_i| < phi)."""
        P = X.prep
        w0, w1, w2 = w
        # S(J w) - S(w) J (column j = ((J - J_j I) w) x e_j), written as the gradient of the rows
        # (J_{i+1} - J_{i+2}) w_{i+1} w_{i+2} of -w x J w
        g0, g1, g2 = self._gyro
        G = [[0.0, g0 * w2, g0 * w1], [g1 * w2, 0.0, g1 * w0], [g2 * w1, g2 * w0, 0.0]]
        C = P[0:9]
        so = P[12:15]
        out = [[G[i][j] + C[3 * i + j] for j in range(3)] for i in range(3)]
        if self.sign_mode != 'sign':
            for i in range(3):
                if abs(w[i] + so[i]) < self.phi:
                    out[i][i] += self.rho0 / self.phi
        return out

    def du_dX(self, X: LawState, w, q_dot) -> list:
        """Directional derivative of u(omega, X) along q' (q_d, omega_d, omega_d' are constants)."""
        P = X.prep
        e0, e1, e2, e3 = P[15:19]
        b = P[19:22]
        jx, jy, jz = self.J
        k = self.k_s
        d0, d1, d2, d3 = self.q_d
        p0, p1, p2, p3 = q_dot
        # de = q_d^-1 (x) q' (eq. 12 is linear in q)
        de0 = p0 * d0 + p1 * d1 + p2 * d2 + p3 * d3
        de1 = d0 * p1 - p0 * d1 + (p2 * d3 - p3 * d2)
        de2 = d0 * p2 - p0 * d2 + (p3 * d1 - p1 * d3)
        de3 = d0 * p3 - p0 * d3 + (p1 * d2 - p2 * d1)
        ev, dev = (e1, e2, e3), (de1, de2, de3)
        db = _drot(e0, ev, de0, dev, self.omega_d)
        da = _drot(e0, ev, de0, dev, self.omega_d_dot)
        wt = [w[i] - b[i] for i in range(3)]                 # omega~
        dwt = [-db[i] for i in range(3)]
        s = [wt[i] + k[i] * ev[i] for i in range(3)]
        ds = [dwt[i] + k[i] * dev[i] for i in range(3)]
        J = (jx, jy, jz)
        t1 = _cross(dwt, b)
        t2 = _cross(wt, db)
        t3 = _cross(dev, wt)
        t4 = _cross(ev, dwt)
        du = []
        for i in range(3):
            dpi = J[i] * (t1[i] + t2[i] - da[i]) + 0.5 * J[i] * k[i] * (t3[i] + t4[i] + de0 * wt[i] + e0 * dwt[i])
            g = self.gamma_s[i] * ds[i]
            if self.sign_mode != 'sign' and abs(s[i]) < self.phi:
                g += self.rho0 / self.phi * ds[i]
            du.append(dpi + g)
        return du

    # --- exact integral of f along one axis -------------------------------------------------------
    def _breaks(self, ta, tb, lam) -> list:
        """t in (0, 1) at which the allocation of tau(t) = ta + t (tb - ta) may change its linear piece:
        crossings of the shift bounds lo_k, hi_k and T/4 (all affine in t), then inside each piece the
        rotor clamps. Extra breakpoints are harmless (f is linear on both sides)."""
        Ua = [r[0] * ta[0] + r[1] * ta[1] + r[2] * ta[2] for r in self._minv]
        Ub = [r[0] * tb[0] + r[1] * tb[1] + r[2] * tb[2] for r in self._minv]
        fmin, fmax, c4 = self.f_min, self.f_max, self.c4
        fa = [fmin * lam[k] - Ua[k] for k in range(4)] + [fmax * lam[k] - Ua[k] for k in range(4)] + [c4]
        fb = [fmin * lam[k] - Ub[k] for k in range(4)] + [fmax * lam[k] - Ub[k] for k in range(4)] + [c4]
        ts = set()
        n = len(fa)
        for i in range(n):
            for j in range(i + 1, n):
                da, db = fa[i] - fa[j], fb[i] - fb[j]
                if (da > 0.0 > db) or (da < 0.0 < db):
                    t = da / (da - db)
                    if 0.0 < t < 1.0:
                        ts.add(t)
        knots = [0.0] + sorted(ts) + [1.0]
        extra = set()
        for ka, kb in zip(knots[:-1], knots[1:]):
            tm = 0.5 * (ka + kb)
            lo_m = [fa[k] + tm * (fb[k] - fa[k]) for k in range(8)]
            a = max(range(4), key=lambda k: lo_m[k])
            b = min(range(4, 8), key=lambda k: lo_m[k])
            if lo_m[a] <= lo_m[b]:
                sel = (a,) if c4 < lo_m[a] else ((b,) if c4 > lo_m[b] else ())
            else:
                sel = (a, b)

            def c_at(t):
                vals = [fa[k] + t * (fb[k] - fa[k]) for k in sel]
                return c4 if not vals else sum(vals) / len(vals)
            ca, cb = c_at(ka), c_at(kb)
            for k in range(4):
                va = (Ua[k] + ka * (Ub[k] - Ua[k]) + ca) / lam[k]
                vb = (Ua[k] + kb * (Ub[k] - Ua[k]) + cb) / lam[k]
                for lim in (fmin, fmax):
                    da, db = va - lim, vb - lim
                    if (da > 0.0 > db) or (da < 0.0 < db):
                        t = ka + (kb - ka) * da / (da - db)
                        if ka < t < kb:
                            extra.add(t)
        return sorted(ts | extra)

    def _sat_knots(self, P, j, wj) -> list:
        """sigma in (0, wj) (in order from 0) where s_j = sigma + s_off_j crosses +-phi."""
        if self.sign_mode == 'sign':
            return []
        so = P[12 + j]
        ks = [k for k in (-self.phi - so, self.phi - so) if (0.0 < k < wj) or (wj < k < 0.0)]
        ks.sort(key=abs)
        return ks

    def _axis_integral(self, X: LawState, base, j, wj):
        """int_0^wj f(omega(sigma), X) d sigma, omega(sigma) = base with component j = sigma, exactly;
        also f at sigma = wj. Between the two boundary-layer kinks u is affine in sigma; where the
        allocation keeps c = T/4 at both ends of such a piece it is linear on all of it (lo is convex and
        hi concave in sigma), so the trapezoid is exact; otherwise the piece is cut at the allocation's
        own kinks (``_breaks``) and each sub-piece gets the trapezoid."""
        P = X.prep
        w = list(base)
        w[j] = 0.0
        u = self._u(P, w[0], w[1], w[2])
        fa = self._alloc(-u[0], -u[1], -u[2], X.lam)
        if wj == 0.0:
            return (0.0, 0.0, 0.0, 0.0), fa[:4]
        tau_a = (-u[0], -u[1], -u[2])
        s_a = 0.0
        i0 = i1 = i2 = i3 = 0.0
        for s_b in self._sat_knots(P, j, wj) + [wj]:
            w[j] = s_b
            u = self._u(P, w[0], w[1], w[2])
            tau_b = (-u[0], -u[1], -u[2])
            fb = self._alloc(tau_b[0], tau_b[1], tau_b[2], X.lam)
            d = s_b - s_a
            if fa[4] and fb[4]:
                i0 += 0.5 * d * (fa[0] + fb[0])
                i1 += 0.5 * d * (fa[1] + fb[1])
                i2 += 0.5 * d * (fa[2] + fb[2])
                i3 += 0.5 * d * (fa[3] + fb[3])
            else:
                prev_t, prev_f = 0.0, fa
                for t in self._breaks(tau_a, tau_b, X.lam) + [1.0]:
                    if t == 1.0:
                        ft = fb
                    else:
                        ft = self._alloc(tau_a[0] + t * (tau_b[0] - tau_a[0]), tau_a[1] + t * (tau_b[1] - tau_a[1]),
                                         tau_a[2] + t * (tau_b[2] - tau_a[2]), X.lam)
                    dd = 0.5 * d * (t - prev_t)
                    i0 += dd * (prev_f[0] + ft[0])
                    i1 += dd * (prev_f[1] + ft[1])
                    i2 += dd * (prev_f[2] + ft[2])
                    i3 += dd * (prev_f[3] + ft[3])
                    prev_t, prev_f = t, ft
            s_a, fa, tau_a = s_b, fb, tau_b
        return (i0, i1, i2, i3), fa[:4]

    def axis_pieces(self, X: LawState, base, j, wj) -> list:
        """The linear pieces (sigma_a, sigma_b) of the integrand of W_j (for the derivative integrals)."""
        if wj == 0.0:
            return []
        P = X.prep
        w = list(base)
        knots = [0.0] + self._sat_knots(P, j, wj) + [wj]
        out = []
        for sa, sb in zip(knots[:-1], knots[1:]):
            w[j] = sa
            ua = self._u(P, *w)
            w[j] = sb
            ub = self._u(P, *w)
            ts = [0.0] + self._breaks((-ua[0], -ua[1], -ua[2]), (-ub[0], -ub[1], -ub[2]), X.lam) + [1.0]
            out.extend((sa + (sb - sa) * ta, sa + (sb - sa) * tb) for ta, tb in zip(ts[:-1], ts[1:]))
        return out


def _rot(e0, e1, e2, e3, v):
    """R~ v of eq. (14) as sliding_mode_law writes it: (e0^2 - ev.ev) v + 2 ev (ev.v) - 2 e0 ev x v."""
    v0, v1, v2 = v
    c = e0 * e0 - (e1 * e1 + e2 * e2 + e3 * e3)
    te0, te1, te2, te3 = 2.0 * e0, 2.0 * e1, 2.0 * e2, 2.0 * e3
    dot = e1 * v0 + e2 * v1 + e3 * v2
    return (c * v0 + te1 * dot - te0 * (e2 * v2 - e3 * v1),
            c * v1 + te2 * dot - te0 * (e3 * v0 - e1 * v2),
            c * v2 + te3 * dot - te0 * (e1 * v1 - e2 * v0))


def _drot(e0, ev, de0, dev, v):
    """Derivative of R~ v along (de0, dev)."""
    dc = 2.0 * e0 * de0 - 2.0 * (ev[0] * dev[0] + ev[1] * dev[1] + ev[2] * dev[2])
    dot = ev[0] * v[0] + ev[1] * v[1] + ev[2] * v[2]
    ddot = dev[0] * v[0] + dev[1] * v[1] + dev[2] * v[2]
    x = _cross(ev, v)
    dx = _cross(dev, v)
    return [dc * v[i] + 2.0 * dev[i] * dot + 2.0 * ev[i] * ddot - 2.0 * de0 * x[i] - 2.0 * e0 * dx[i]
            for i in range(3)]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _solve3(m, b):
    """Solve the 3x3 system m y = b (m row-major nested lists) by cofactors; None if singular."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = m
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = abs(a00) + abs(a11) + abs(a22)
    if not math.isfinite(det) or abs(det) <= 1e-12 * scale * scale * scale:
        return None
    c10 = a02 * a21 - a01 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a01 * a20 - a00 * a21
    c20 = a01 * a12 - a02 * a11
    c21 = a02 * a10 - a00 * a12
    c22 = a00 * a11 - a01 * a10
    b0, b1, b2 = b
    return ((c00 * b0 + c10 * b1 + c20 * b2) / det,
            (c01 * b0 + c11 * b1 + c21 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


class ControlLawObserver:
    """I&I observer with beta through the continuous-time law; :meth:`reset` once, :meth:`update` per sample.

    API: ``reset(omega0, q0, lambda_hat=None)``; ``update(omega_next, q_next, h, thrust_interval)``
    advances over [t_k, t_k+1] during which ``thrust_interval`` acted (the held command, or the actuator
    model's mean thrust) and ends at the sample (q_next, omega_next); it forms X_k+1 itself from q_next
    and its new lambda_hat (clipped to the box as the controller clips it).
    Read-only state as IIObserver: lambda_hat, omega_hat, xi, e_omega, r, beta, r_capped, delta_bar;
    diagnostics of the last update: ``mismatch`` = ||beta_omega - B(omega)||_F and ``mismatch_bound``
    = sum_j |e_wj| ||Delta_bar_j|| at the point where beta_omega was used, ``increment_omega_hat`` and
    ``increment_X`` (the two d beta terms of (23) integrated over the interval; with
    ``diagnostics=False`` they, ``xi_minus`` and the mismatch are not computed, saving one beta and
    one law evaluation per step), ``solve_fallbacks``. ``beta_omega_rule``: 'trapezoid' (default) or
    'end' (beta_omega at omega_k+1 only, the first derivation; docs section 5 compares them).
    """

    def __init__(self, law: ControlLaw, gains: ObserverGains = ObserverGains(), freeze_omega: bool = False,
                 diagnostics: bool = True, beta_omega_rule: str = 'trapezoid'):
        if beta_omega_rule not in BETA_OMEGA_RULES:
            raise ValueError(f'beta_omega_rule={beta_omega_rule!r}; accepted: {" | ".join(BETA_OMEGA_RULES)}')
        self.beta_omega_rule = beta_omega_rule
        if law.sign_mode == 'sign' and not freeze_omega:
            raise ValueError("the control-law observer needs a continuously differentiable law (below eq. 37): "
                             "sign_mode 'sign' makes B discontinuous in omega and ||Delta_bar|| infinite; use "
                             "sign_mode 'boundary_layer' (or freeze_omega=True, the sampled-data view)")
        self.law = law
        self.gains = gains
        self.freeze_omega = bool(freeze_omega)
        self.diagnostics = bool(diagnostics)
        J = law.J
        gam = gains.gamma
        self._J = J
        self._LJ = tuple(tuple(gam * law._L_rows[j][i] / J[j] for i in range(4)) for j in range(3))
        self._JinvL = tuple(tuple(law._L_rows[j][i] / J[j] for i in range(4)) for j in range(3))
        # (gamma / J_i) max_k |L_ik|, the row factor of the Delta bound
        self._row_gain = tuple(gam * max(abs(x) for x in law._L_rows[i]) / J[i] for i in range(3))
        self._leak_cache: dict = {}
        self.r_capped = 0
        self.solve_fallbacks = 0
        self.reset(np.zeros(3), (1.0, 0.0, 0.0, 0.0))

    # --- beta and its pieces ----------------------------------------------------------------------
    def _beta(self, w, wh, X: LawState):
        """beta(omega, omega_hat, X) of (29)-(31) and f at the three integrand end points (34)-(36)."""
        LJ = self._LJ
        if self.freeze_omega:
            f = self.law._f(X, *X.omega)[:4]
            I = [(w[j] * f[0], w[j] * f[1], w[j] * f[2], w[j] * f[3]) for j in range(3)]
            ends = (f, f, f)
        else:
            r0 = self.law._axis_integral(X, (w[0], wh[1], wh[2]), 0, w[0])
            r1 = self.law._axis_integral(X, (wh[0], w[1], wh[2]), 1, w[1])
            r2 = self.law._axis_integral(X, (wh[0], wh[1], w[2]), 2, w[2])
            I = [r0[0], r1[0], r2[0]]
            ends = (r0[1], r1[1], r2[1])
        beta = [LJ[0][i] * I[0][i] + LJ[1][i] * I[1][i] + LJ[2][i] * I[2][i] for i in range(4)]
        return beta, ends

    def beta_of(self, omega, omega_hat, X: LawState) -> Vec:
        """beta(omega, omega_hat, X) (4,)."""
        return np.array(self._beta(as_floats(omega), as_floats(omega_hat), X)[0])

    def dbeta_domega(self, omega, omega_hat, X: LawState) -> Vec:
        """d beta / d omega (4x3), eqs. (34)-(37): column j = B_j(omega_j, omega_hat_-j, X)."""
        _, ends = self._beta(as_floats(omega), as_floats(omega_hat), X)
        return np.array([[self._LJ[j][i] * ends[j][i] for j in range(3)] for i in range(4)])

    def B_of(self, omega, X: LawState) -> Vec:
        """B(omega, X) = gamma (J^-1 L F(omega, X))^T (4x3), Assumption 3."""
        w = as_floats(omega)
        f = self.law._f(X, *(X.omega if self.freeze_omega else w))[:4]
        return np.array([[self._LJ[j][i] * f[i] for j in range(3)] for i in range(4)])

    def _deriv_integral(self, w, wh, X: LawState, integrand) -> list:
        """sum_j gamma L[j,:]/J_j * int_0^w_j integrand(j, point, branch) d sigma, midpoint per linear
        piece (the integrands are linear on each piece)."""
        law = self.law
        out = [0.0, 0.0, 0.0, 0.0]
        for j in range(3):
            base = [wh[0], wh[1], wh[2]]
            base[j] = w[j]
            for sa, sb in law.axis_pieces(X, base, j, w[j]):
                pt = list(base)
                pt[j] = 0.5 * (sa + sb)
                u = law._u(X.prep, *pt)
                branch = law._alloc_branch(-u[0], -u[1], -u[2], X.lam)
                g = integrand(j, pt, branch)
                for i in range(4):
                    out[i] += self._LJ[j][i] * (sb - sa) * g[i]
        return out

    def dbeta_domega_hat(self, omega, omega_hat, X: LawState) -> Vec:
        """d beta / d omega_hat (4x3), the second term of (23): column k = sum_{j != k}
        gamma L[j,:]/J_j * int_0^omega_j (df/dtau)(-du/d omega_k) d sigma."""
        if self.freeze_omega:
            return np.zeros((4, 3))
        w, wh = as_floats(omega), as_floats(omega_hat)
        law = self.law
        cols = []
        for k in range(3):
            def integrand(j, pt, branch, k=k):
                if j == k:
                    return (0.0, 0.0, 0.0, 0.0)
                du = law.du_domega(X, pt)
                return law._alloc_dir(branch, [-du[0][k], -du[1][k], -du[2][k]], [0.0] * 4, X.lam)
            cols.append(self._deriv_integral(w, wh, X, integrand))
        return np.array(cols).T

    def dbeta_dX(self, omega, omega_hat, X: LawState, q_dot, lam_dot) -> Vec:
        """(d beta / dX) X' (4,), the third term of (23), for X' = (q', lambda_alloc') (q_d, omega_d,
        omega_d' are constants of the controller)."""
        w, wh = as_floats(omega), as_floats(omega_hat)
        qd, ld = as_floats(q_dot), as_floats(lam_dot)
        law = self.law
        if self.freeze_omega:
            u = law._u(X.prep, *X.omega)
            branch = law._alloc_branch(-u[0], -u[1], -u[2], X.lam)
            du = law.du_dX(X, X.omega, qd)
            df = law._alloc_dir(branch, [-du[0], -du[1], -du[2]], ld, X.lam)
            return np.array([sum(self._LJ[j][i] * w[j] for j in range(3)) * df[i] for i in range(4)])

        def integrand(j, pt, branch):
            du = law.du_dX(X, pt, qd)
            return law._alloc_dir(branch, [-du[0], -du[1], -du[2]], ld, X.lam)
        return np.array(self._deriv_integral(w, wh, X, integrand))

    def delta_bar_bound(self, omega, omega_hat, X: LawState) -> list:
        """||Delta_bar_j||, j = 1..3, bounding ||Delta_j||_F of (39) (hence its operator norm) for every
        point of the box spanned by omega and omega_hat (docs section 4):
        ||delta_ij|| <= (gamma/J_i) max_k |L_ik| * Lip(tau -> f) * max ||du/d omega_j||, the last max over
        omega_i fixed, omega_m (m != i, j) at its two ends and the boundary-layer indicator of s_j over
        [omega_j, omega_hat_j]; ||Delta_bar_j||^2 = sum_{i != j} bound(delta_ij)^2."""
        return self._delta_bar(as_floats(omega), as_floats(omega_hat), X)

    def _delta_bar(self, w, wh, X: LawState) -> list:
        if self.freeze_omega:
            return [0.0, 0.0, 0.0]
        law = self.law
        P = X.prep
        C = P[0:9]
        so = P[12:15]
        lip = law.lip_tau / min(X.lam)
        g = law._gyro
        phi, kbl = law.phi, law.rho0 / law.phi
        out = []
        for j in range(3):
            # boundary-layer indicator of s_j over [w_j, wh_j]: which values it can take
            sa, sb = w[j] + so[j], wh[j] + so[j]
            smin, smax = (sa, sb) if sa <= sb else (sb, sa)
            chis = []
            if smin < phi and smax > -phi:
                chis.append(kbl)
            if smin <= -phi or smax >= phi:
                chis.append(0.0)
            cj = (C[j], C[3 + j], C[6 + j])
            D = 0.0
            for i in range(3):
                if i == j:
                    continue
                m = 3 - i - j
                best = 0.0
                for wm in (w[m], wh[m]):
                    pt = [0.0, 0.0, 0.0]
                    pt[i] = w[i]
                    pt[m] = wm
                    # column j of the gyroscopic Jacobian (rows of -w x J w)
                    col = [0.0, 0.0, 0.0]
                    if j == 0:
                        col[1], col[2] = g[1] * pt[2], g[2] * pt[1]
                    elif j == 1:
                        col[0], col[2] = g[0] * pt[2], g[2] * pt[0]
                    else:
                        col[0], col[1] = g[0] * pt[1], g[1] * pt[0]
                    for chi in chis:
                        v0, v1, v2 = cj[0] + col[0], cj[1] + col[1], cj[2] + col[2]
                        if j == 0:
                            v0 += chi
                        elif j == 1:
                            v1 += chi
                        else:
                            v2 += chi
                        n = v0 * v0 + v1 * v1 + v2 * v2
                        if n > best:
                            best = n
                bij = self._row_gain[i] * lip * math.sqrt(best)
                D += bij * bij
            out.append(math.sqrt(D))
        return out

    # --- state as numpy arrays (read-only) --------------------------------------------------------
    @property
    def lambda_hat(self) -> Vec:
        return np.array(self._lambda_list)

    @property
    def omega_hat(self) -> Vec:
        return np.array(self._omega_hat_list)

    @property
    def xi(self) -> Vec:
        """xi = lambda_hat - beta(omega, omega_hat, X) at the current sample (after the X jump)."""
        return np.array([l - b for l, b in zip(self._lambda_list, self._beta_cur)])

    @property
    def xi_minus(self) -> Vec:
        """xi just before the sample's X jump, lambda_hat - beta(omega_k+1, omega_hat_k+1, X_k) (what
        IIObserver.xi reports); needs diagnostics=True."""
        return np.array(self._xi_minus)

    @property
    def beta(self) -> Vec:
        return np.array(self._beta_cur)

    @property
    def e_omega(self) -> Vec:
        return np.array([a - b for a, b in zip(self._omega_hat_list, self._omega_list)])

    @property
    def delta_bar(self) -> Vec:
        """||Delta_bar_j|| used by the last update (eqs. 42-43)."""
        return np.array(self._delta_bar_last)

    @property
    def state_X(self) -> LawState:
        return self._X

    # --- time stepping ----------------------------------------------------------------------------
    def reset(self, omega0, q0, lambda_hat=None) -> None:
        w = as_floats(omega0)
        lam = [1.0] * 4 if lambda_hat is None else as_floats(lambda_hat)
        if len(w) != 3 or len(lam) != 4:
            raise ValueError(f'omega0 must have 3 and lambda_hat 4 components, got {len(w)} and {len(lam)}')
        self.r = self.gains.r0
        self.r_capped = 0
        self.solve_fallbacks = 0
        self._omega_list = list(w)
        self._omega_hat_list = list(w)
        self._lambda_list = list(lam)
        self._X = self.law.state(as_floats(q0), lam, w)
        self._beta_cur, self._ends_cur = self._beta(w, w, self._X)
        self._xi_minus = [l - b for l, b in zip(lam, self._beta_cur)]
        self._delta_bar_last = [0.0, 0.0, 0.0]
        self.mismatch = 0.0
        self.mismatch_bound = 0.0
        self.increment_omega_hat = np.zeros(4)
        self.increment_X = np.zeros(4)

    def update(self, omega_next, q_next, h: float, thrust_interval) -> None:
        """Advance over one control interval of length h [s] during which ``thrust_interval`` (4,) [N]
        acted, ending at the sample (q_next, omega_next)."""
        wn = as_floats(omega_next)
        qn = as_floats(q_next)
        fa = as_floats(thrust_interval)
        if len(wn) != 3 or len(qn) != 4 or len(fa) != 4:
            raise ValueError(f'omega_next, q_next and thrust_interval must have 3, 4 and 4 components, got '
                             f'{len(wn)}, {len(qn)} and {len(fa)}')
        self._update(wn, qn, h, fa)

    def _update(self, wn: list, qn: list, h: float, fa: list) -> None:
        g = self.gains
        gam = g.gamma
        law = self.law
        Xk = self._X
        wk, whk = self._omega_list, self._omega_hat_list
        JL = self._JinvL
        # regressor of the interval: Phi = J^-1 L diag(f_interval)
        Phi = [[JL[r][i] * fa[i] for i in range(4)] for r in range(3)]
        # a(omega) = -J^-1 (omega x J omega), trapezoid
        jx, jy, jz = self._J
        am = [0.0, 0.0, 0.0]
        for w_ in (wk, wn):
            hx, hy, hz = jx * w_[0], jy * w_[1], jz * w_[2]
            am[0] -= 0.5 * (w_[1] * hz - w_[2] * hy) / jx
            am[1] -= 0.5 * (w_[2] * hx - w_[0] * hz) / jy
            am[2] -= 0.5 * (w_[0] * hy - w_[1] * hx) / jz
        # beta along the omega path (omega_hat_k, X_k held) and beta_omega at its end points (34)-(37)
        beta1, ends = self._beta(wn, whk, Xk)
        beta0 = self._beta_cur                              # beta(omega_k, omega_hat_k, X_k), cached
        LJ = self._LJ
        Bw = [[LJ[j][i] * ends[j][i] for j in range(3)] for i in range(4)]   # 4x3, at omega_k+1
        if self.beta_omega_rule == 'trapezoid':
            # the mean of beta_omega at both ends of the omega path (omega_hat_k, X_k held): the
            # second-order term -1/2 (dB/d omega) (omega_k+1 - omega_k)^2 of the end-point rule cancels
            e0 = self._ends_cur
            Bq = [[0.5 * (Bw[i][j] + LJ[j][i] * e0[j][i]) for j in range(3)] for i in range(4)]
        else:
            Bq = Bw
        # rhs = lambda_hat_k + [beta1 - beta0] - h beta_omega a_mean
        lam = self._lambda_list
        rhs = [lam[i] + (beta1[i] - beta0[i]) - h * (Bq[i][0] * am[0] + Bq[i][1] * am[1] + Bq[i][2] * am[2])
               for i in range(4)]
        # (I + h Bq Phi) lambda = rhs, Woodbury: lambda = rhs - h Bq (I3 + h Phi Bq)^-1 Phi rhs
        N = [[(1.0 if r == c else 0.0) + h * (Phi[r][0] * Bq[0][c] + Phi[r][1] * Bq[1][c]
                                              + Phi[r][2] * Bq[2][c] + Phi[r][3] * Bq[3][c])
              for c in range(3)] for r in range(3)]
        Pr = [Phi[r][0] * rhs[0] + Phi[r][1] * rhs[1] + Phi[r][2] * rhs[2] + Phi[r][3] * rhs[3] for r in range(3)]
        y = _solve3(N, Pr)
        if y is None:
            # (I + h beta_omega Phi) near singular (beta_omega far from gamma Phi^T): use the held-thrust
            # implicit matrix, I + h gamma Phi^T Phi, which is always invertible; counted
            self.solve_fallbacks += 1
            Bs = [[gam * Phi[c][i] for c in range(3)] for i in range(4)]
            N = [[(1.0 if r == c else 0.0) + h * sum(Phi[r][i] * Bs[i][c] for i in range(4)) for c in range(3)]
                 for r in range(3)]
            y = _solve3(N, Pr) or (0.0, 0.0, 0.0)
            Bu = Bs
        else:
            Bu = Bq
        new = [rhs[i] - h * (Bu[i][0] * y[0] + Bu[i][1] * y[1] + Bu[i][2] * y[2]) for i in range(4)]
        # projection onto the box (as IIObserver)
        lo, hi = g.lambda_min, g.lambda_max
        new = [hi if hi < x else (lo if lo > x else x) for x in new]
        if not all(math.isfinite(x) for x in new):
            new = list(lam)                                 # (cannot happen with a finite box)
        if g.null_leakage > 0.0:
            new = self._leak(new, fa, h)
        self._lambda_list = new
        # Delta_bar at the point where beta_omega was used: omega = omega_k+1, omega_hat = omega_hat_k
        db = self._delta_bar(wn, whk, Xk)
        self._delta_bar_last = db
        D = [d * d for d in db]
        # omega_hat: eq. (24) with the sign of (41), K of (43) (r_k), backward Euler
        r2 = self.r * self.r
        Plam = [Phi[r][0] * new[0] + Phi[r][1] * new[1] + Phi[r][2] * new[2] + Phi[r][3] * new[3]
                for r in range(3)]
        whn = []
        for jj in range(3):
            K = g.m * r2 + g.p * g.c * r2 * D[jj]
            whn.append((whk[jj] + h * (am[jj] + Plam[jj] + K * wn[jj])) / (1.0 + h * K))
        # eq. (42): r' = c r sum_j e_wj^2 ||Delta_bar_j||^2, exact for a held right-hand side, capped
        rate = g.c * sum((whn[jj] - wn[jj]) ** 2 * D[jj] for jj in range(3))
        if rate > 0.0:
            x = rate * h
            if not math.isfinite(x) or self.r * math.exp(min(x, 700.0)) > g.r_max:
                self.r_capped += 1                          # (counted per update, as IIObserver)
                self.r = g.r_max
            else:
                self.r = self.r * math.exp(x)
        # diagnostics at the point where beta_omega was used
        if self.diagnostics:
            Bo = self.B_of(wn, Xk)
            self.mismatch = math.sqrt(sum((Bw[i][jj] - Bo[i][jj]) ** 2 for i in range(4) for jj in range(3)))
            self.mismatch_bound = sum(abs(whk[jj] - wn[jj]) * db[jj] for jj in range(3))
            beta_mid = self._beta(wn, whn, Xk)[0]
        # X_k+1 and the re-anchoring xi_k+1 = lambda_hat_k+1 - beta(omega_k+1, omega_hat_k+1, X_k+1):
        # the exact integral of the d beta/d omega_hat and d beta/dX terms of (23) over the interval
        Xn = law.state(qn, new, wn)
        beta2, ends2 = self._beta(wn, whn, Xn)
        if self.diagnostics:
            self.increment_omega_hat = np.array([beta_mid[i] - beta1[i] for i in range(4)])
            self.increment_X = np.array([beta2[i] - beta_mid[i] for i in range(4)])
            self._xi_minus = [new[i] - beta_mid[i] for i in range(4)]
        self._omega_list = list(wn)
        self._omega_hat_list = whn
        self._X = Xn
        self._beta_cur = beta2
        self._ends_cur = ends2
        self._beta_omega_used = Bq

    def _leak(self, lam: list, f: list, h: float) -> list:
        """IIObserver's optional leakage toward 1 along null(Phi) = span(diag(f)^-1 [1 1 1 1])."""
        if min(abs(x) for x in f) < 1e-6:
            return lam
        n = [1.0 / x for x in f]
        nn = math.sqrt(sum(x * x for x in n))
        n = [x / nn for x in n]
        key = (self.gains.null_leakage, h)
        k = self._leak_cache.get(key)
        if k is None:
            k = 1.0 - math.exp(-self.gains.null_leakage * h)
            if len(self._leak_cache) > 256:
                self._leak_cache.clear()
            self._leak_cache[key] = k
        dot = sum(n[i] * (lam[i] - 1.0) for i in range(4))
        return [lam[i] - k * n[i] * dot for i in range(4)]

    def fault_torque(self, thrust) -> Vec:
        """L diag(f) lambda_hat [N m]."""
        f = as_floats(thrust)
        return self.law.L @ (np.array(f) * self.lambda_hat)
