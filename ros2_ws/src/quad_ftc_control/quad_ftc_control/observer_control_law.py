"""The I&I observer of Section 3.1 "as printed": beta built through the continuous-time law.

The held-thrust observer (observer.py, IIObserver) uses the fact that the sampled controller holds
the thrust over each interval, so B = gamma Phi^T does not depend on omega and Delta_j = 0, r = 1.
This module builds the paper's other construction, in which the regressor of eqs. (29)-(32) is the
control law itself as a function of the body rate, u(omega, X) of eqs. (58)-(59), so that Delta_j
of (38)-(39), the dynamic scaling r of (42) and the gain K of (43) act. Derivations and every
choice: docs/observer.md, section 8.

Pieces (numbers refer to the paper):

* F(omega, X) = diag(f(omega, X)), f = the allocation (allocation.py) of tau(omega, X) = -u(omega,
  X), the SMC law of smc.sliding_mode_law at body rate omega with the attitude held. X = (q at the
  sample, lambda_alloc = lambda_hat at the sample clipped to the box; q_d, omega_d and omega_d' at
  the sample: the controller's constants, or its moving reference, ``set_reference``).
  B(omega, X) = gamma (J^-1 L F)^T (Assumption 3): column j B_j = gamma f(omega, X) * L[j, :] /
  J_j.
* beta(omega, omega_hat, X) = W_1 + W_2 + W_3 (29), W_j = int_0^omega_j B_j(sigma at j, omega_hat
  elsewhere) d sigma (30)-(31). Along one axis u is affine in sigma between the two boundary-layer
  kinks (the gyroscopic term is bilinear in *different* components) and the allocation is
  continuous piecewise linear in tau, so the integrand is piecewise linear in sigma: the integral
  is computed exactly, the trapezoid on each linear piece, the allocation's own kinks located in
  closed form (``ControlLaw.axis_integral``).
* d beta / d omega_j = B_j(omega_j, omega_hat_-j, X) (34)-(37), exact.
* Delta_bar_j of (38)-(42): a bound of the mean-value matrices over the box spanned by omega and
  omega_hat (``delta_bar_bound``; docs section 8.4 says which bound).
* Time stepping (docs section 8.5): lambda_hat' = beta_omega (omega' - a - Phi lambda_hat) (the d
  beta / d omega_hat and d beta / dX terms of (23) cancel in lambda_hat'); backward Euler with the
  omega-path of beta integrated exactly and beta_omega the mean of its values at both ends of that
  path (the end point alone leaves a second-order term that drifts along null(Phi)); xi =
  lambda_hat - beta re-anchored at the end of the step, which is the exact integral of the
  omega_hat and X terms of (23). omega_hat by backward Euler with K of (43) and the sign of (41); r
  by (42), exact for a held right-hand side.

With ``freeze_omega=True`` the law's dependence on omega is frozen over each interval at the sample
(f = f(omega_k, X_k), the sampled-data view): then beta = gamma Phi_k^T omega, Delta = 0, r = 1,
and the update is the held-thrust IIObserver's (tests/test_observer_control_law.py checks it to
rounding). The derivatives of beta that the observer does not need, only the tests' checks of it,
are in observer_control_law_derivatives.py.

Scalar Python on floats throughout: on 3- and 4-vectors numpy's per-call overhead dominates.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.attitude import desired_to_body_floats
from quad_ftc_control.linalg3 import solve3
from quad_ftc_control.observer import NullSpaceLeakage, ObserverGains, as_floats
from quad_ftc_control.params import ControllerParams

Vec = NDArray[np.float64]

__all__ = ['LawState', 'ControlLaw', 'ControlLawObserver']


class LawState(NamedTuple):
    """X of the control-law observer: what the law f(omega, X) holds fixed besides omega."""

    q: tuple  # unit quaternion at the sample (wxyz)
    lam: tuple  # lambda_alloc: lambda_hat at the sample clipped to the box (what the
    #   allocation uses)
    omega: tuple  # the sample's body rate; used only when the law's omega-dependence is
    #   frozen
    prep: tuple  # the law's constants for this (q, lam), see ControlLaw.prepare


class ControlLaw:
    """f(omega, X): smc.sliding_mode_law (eqs. 12-15, 52, 56, 58) at body rate omega with the
    attitude of X held, then the allocation (allocation.py) with lambda_alloc of X. Built from a
    ControllerParams.

    For speed the law is evaluated in an equivalent compact form (:meth:`u_floats`): for fixed X,
    u(omega) = -tau = g(omega) + C omega + c0 + rho0 sat((omega + s_off) / phi), with the
    gyroscopic g_i = (J_{i+1} - J_{i+2}) omega_{i+1} omega_{i+2} (indices cyclic), C = -J S(b)
    + 1/2 J K_s (S(e_v) + e0 I) + Gamma, b = R~ omega_d, c0 = -J R~ omega_d' - 1/2 J K_s (e_v x b
    + e0 b) + Gamma s_off and s_off = K_s e_v - b (s = omega + s_off, eq. 52). A test ties it to
    sliding_mode_law and the allocation.
    """

    def __init__(self, params: ControllerParams):
        params.validate()
        self.params = params
        self.sign_mode = params.sign_mode
        self.J = tuple(float(j) for j in params.inertia)
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self.thrust_map_rows = tuple(tuple(float(x) for x in row) for row in self.L)
        self._allocator = Allocator(self.L, params.thrust_min, params.thrust_max)
        minv = self._allocator.torque_inverse  # u_tau = M^-1 [tau; 0]
        self.minv_rows = tuple(tuple(float(x) for x in row) for row in minv)
        # Lipschitz constant of tau -> f for lambda_alloc = 1 (divide by min lambda_alloc): every
        # linear piece of the allocation has Jacobian diag(1/lambda) P (M_tau + 1 dc^T), P a 0/1
        # row selection and dc in {0, -row_k, -(row_a + row_b)/2}; ||1|| = 2 (docs section 8.4)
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
        self.q_d = tuple((q_d / np.linalg.norm(q_d)).tolist())  # as AttitudeController
        self.omega_d = tuple(float(x) for x in params.omega_desired)
        self.omega_d_dot = (0.0, 0.0, 0.0)  # AttitudeController's, constant
        jx, jy, jz = self.J
        self.gyro = (jy - jz, jz - jx, jx - jy)

    def set_reference(self, q_d, omega_d, omega_d_dot) -> None:
        """q_d (unit, wxyz), omega_d [rad/s] and omega_d' [rad/s^2] of the reference at the next
        sample: the X of the states formed from now on (:meth:`state`)."""
        self.q_d = tuple(float(x) for x in q_d)
        self.omega_d = tuple(float(x) for x in omega_d)
        self.omega_d_dot = tuple(float(x) for x in omega_d_dot)

    # --- X ------------------------------------------------------------------------------------
    def state(self, q, lambda_hat, omega) -> LawState:
        """X for the sample (q, omega) and the estimate lambda_hat (clipped to the box here, as the
        controller clips it before allocating)."""
        qq = tuple(as_floats(q))
        lo, hi = self.lam_lo, self.lam_hi
        lam = tuple(min(max(float(x), lo), hi) for x in lambda_hat)
        return LawState(qq, lam, tuple(as_floats(omega)), self.prepare(qq))

    def _error_terms(self, q):
        """e (eq. 12), b = R~ omega_d and a = R~ omega_d' (eq. 14) for the attitude q."""
        q0, q1, q2, q3 = q
        d0, d1, d2, d3 = self.q_d
        e0 = q0 * d0 + q1 * d1 + q2 * d2 + q3 * d3
        e1 = d0 * q1 - q0 * d1 + (q2 * d3 - q3 * d2)
        e2 = d0 * q2 - q0 * d2 + (q3 * d1 - q1 * d3)
        e3 = d0 * q3 - q0 * d3 + (q1 * d2 - q2 * d1)
        e = (e0, e1, e2, e3)
        to_body = desired_to_body_floats
        return e, to_body(e, self.omega_d), to_body(e, self.omega_d_dot)

    def prepare(self, q) -> tuple:
        """The constants of u(omega) for the attitude q, flat: C row-major (9), c0 (3), s_off (3),
        e (4), b (3)."""
        (e0, e1, e2, e3), (b0, b1, b2), (a0, a1, a2) = self._error_terms(q)
        jx, jy, jz = self.J
        k0, k1, k2 = self.k_s
        g0, g1, g2 = self.gamma_s
        hx, hy, hz = 0.5 * jx * k0, 0.5 * jy * k1, 0.5 * jz * k2
        c_matrix = (
            hx * e0 + g0,
            jx * b2 - hx * e3,
            -jx * b1 + hx * e2,
            -jy * b2 + hy * e3,
            hy * e0 + g1,
            jy * b0 - hy * e1,
            jz * b1 - hz * e2,
            -jz * b0 + hz * e1,
            hz * e0 + g2,
        )
        so0, so1, so2 = k0 * e1 - b0, k1 * e2 - b1, k2 * e3 - b2
        # e_v x b
        x0, x1, x2 = e2 * b2 - e3 * b1, e3 * b0 - e1 * b2, e1 * b1 - e2 * b0
        c0 = (
            -jx * a0 - hx * (x0 + e0 * b0) + g0 * so0,
            -jy * a1 - hy * (x1 + e0 * b1) + g1 * so1,
            -jz * a2 - hz * (x2 + e0 * b2) + g2 * so2,
        )
        return c_matrix + c0 + (so0, so1, so2) + (e0, e1, e2, e3) + (b0, b1, b2)

    # --- the law ------------------------------------------------------------------------------
    def u_floats(self, prep, w0, w1, w2):
        """u(omega, X) = -tau (eq. 59 with the boundary layer), for the constants ``prep`` of X."""
        c00, c01, c02, c10, c11, c12, c20, c21, c22, k0, k1, k2, so0, so1, so2 = prep[:15]
        g0, g1, g2 = self.gyro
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
        return (
            g0 * w1 * w2 + c00 * w0 + c01 * w1 + c02 * w2 + k0 + rho0 * z0,
            g1 * w0 * w2 + c10 * w0 + c11 * w1 + c12 * w2 + k1 + rho0 * z1,
            g2 * w0 * w1 + c20 * w0 + c21 * w1 + c22 * w2 + k2 + rho0 * z2,
        )

    def allocate_floats(self, t0, t1, t2, lam):
        """The controller's allocation kernel (Allocator.allocate_floats):
        (f0, f1, f2, f3, interior)."""
        f0, f1, f2, f3, _, interior = self._allocator.allocate_floats(t0, t1, t2, self.T, *lam)
        return f0, f1, f2, f3, interior

    def thrust_floats(self, law_state: LawState, w0, w1, w2):
        """f(omega, X) and the interior flag of :meth:`allocate_floats`."""
        u0, u1, u2 = self.u_floats(law_state.prep, w0, w1, w2)
        return self.allocate_floats(-u0, -u1, -u2, law_state.lam)

    def thrust(self, omega, law_state: LawState) -> Vec:
        """f(omega, X) (4,) [N] through the compact form."""
        w = as_floats(omega)
        return np.array(self.thrust_floats(law_state, w[0], w[1], w[2])[:4])

    def torque(self, omega, law_state: LawState) -> Vec:
        """tau(omega, X) = -u (3,) [N m] through the compact form."""
        w = as_floats(omega)
        return -np.array(self.u_floats(law_state.prep, w[0], w[1], w[2]))

    # --- exact integral of f along one axis ---------------------------------------------------
    def allocation_breaks(self, ta, tb, lam) -> list:
        """t in (0, 1) at which the allocation of tau(t) = ta + t (tb - ta) may change its linear
        piece: crossings of the shift bounds lo_k, hi_k and T/4 (all affine in t), then inside
        each piece the rotor clamps. Extra breakpoints are harmless (f is linear on both sides)."""
        ua = [r[0] * ta[0] + r[1] * ta[1] + r[2] * ta[2] for r in self.minv_rows]
        ub = [r[0] * tb[0] + r[1] * tb[1] + r[2] * tb[2] for r in self.minv_rows]
        fmin, fmax, c4 = self.f_min, self.f_max, self.c4
        fa = (
            [fmin * lam[k] - ua[k] for k in range(4)]
            + [fmax * lam[k] - ua[k] for k in range(4)]
            + [c4]
        )
        fb = (
            [fmin * lam[k] - ub[k] for k in range(4)]
            + [fmax * lam[k] - ub[k] for k in range(4)]
            + [c4]
        )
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
        return sorted(ts | self._clamp_breaks(knots, fa, fb, ua, ub, lam))

    def _clamp_breaks(self, knots, fa, fb, ua, ub, lam) -> set:
        """Inside each piece between ``knots`` (where the shift c is affine in t), the t at which a
        rotor's unclamped thrust crosses f_min or f_max."""
        fmin, fmax, c4 = self.f_min, self.f_max, self.c4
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
                va = (ua[k] + ka * (ub[k] - ua[k]) + ca) / lam[k]
                vb = (ua[k] + kb * (ub[k] - ua[k]) + cb) / lam[k]
                for lim in (fmin, fmax):
                    da, db = va - lim, vb - lim
                    if (da > 0.0 > db) or (da < 0.0 < db):
                        t = ka + (kb - ka) * da / (da - db)
                        if ka < t < kb:
                            extra.add(t)
        return extra

    def saturation_knots(self, prep, j, wj) -> list:
        """sigma in (0, wj) (in order from 0) where s_j = sigma + s_off_j crosses +-phi."""
        if self.sign_mode == 'sign':
            return []
        so = prep[12 + j]
        ks = [k for k in (-self.phi - so, self.phi - so) if (0.0 < k < wj) or (wj < k < 0.0)]
        ks.sort(key=abs)
        return ks

    def axis_integral(self, law_state: LawState, base, j, wj):
        """int_0^wj f(omega(sigma), X) d sigma, omega(sigma) = base with component j = sigma,
        exactly; also f at sigma = wj. Between the two boundary-layer kinks u is affine in sigma;
        where the allocation keeps c = T/4 at both ends of such a piece it is linear on all of it
        (lo is convex and hi concave in sigma), so the trapezoid is exact; otherwise the piece is
        cut at the allocation's own kinks (:meth:`allocation_breaks`) and each sub-piece gets the
        trapezoid."""
        prep, lam = law_state.prep, law_state.lam
        w = list(base)
        w[j] = 0.0
        u = self.u_floats(prep, w[0], w[1], w[2])
        fa = self.allocate_floats(-u[0], -u[1], -u[2], lam)
        if wj == 0.0:
            return (0.0, 0.0, 0.0, 0.0), fa[:4]
        tau_a = (-u[0], -u[1], -u[2])
        s_a = 0.0
        i0 = i1 = i2 = i3 = 0.0
        for s_b in self.saturation_knots(prep, j, wj) + [wj]:
            w[j] = s_b
            u = self.u_floats(prep, w[0], w[1], w[2])
            tau_b = (-u[0], -u[1], -u[2])
            fb = self.allocate_floats(tau_b[0], tau_b[1], tau_b[2], lam)
            d = s_b - s_a
            if fa[4] and fb[4]:
                i0 += 0.5 * d * (fa[0] + fb[0])
                i1 += 0.5 * d * (fa[1] + fb[1])
                i2 += 0.5 * d * (fa[2] + fb[2])
                i3 += 0.5 * d * (fa[3] + fb[3])
            else:
                prev_t, prev_f = 0.0, fa
                for t in self.allocation_breaks(tau_a, tau_b, lam) + [1.0]:
                    if t == 1.0:
                        ft = fb
                    else:
                        ft = self.allocate_floats(
                            tau_a[0] + t * (tau_b[0] - tau_a[0]),
                            tau_a[1] + t * (tau_b[1] - tau_a[1]),
                            tau_a[2] + t * (tau_b[2] - tau_a[2]),
                            lam,
                        )
                    dd = 0.5 * d * (t - prev_t)
                    i0 += dd * (prev_f[0] + ft[0])
                    i1 += dd * (prev_f[1] + ft[1])
                    i2 += dd * (prev_f[2] + ft[2])
                    i3 += dd * (prev_f[3] + ft[3])
                    prev_t, prev_f = t, ft
            s_a, fa, tau_a = s_b, fb, tau_b
        return (i0, i1, i2, i3), fa[:4]


class ControlLawObserver:
    """I&I observer with beta through the continuous-time law; :meth:`reset` once, then
    :meth:`update` per sample. A :class:`~quad_ftc_control.observer.LambdaObserver`.

    ``update(omega_next, q_next, h, thrust)`` advances over [t_k, t_k+1] during which ``thrust``
    acted (the held command, or the actuator model's mean thrust) and ends at the sample (q_next,
    omega_next); it forms X_k+1 itself from q_next and its new lambda_hat (clipped to the box as
    the controller clips it). Read-only state as IIObserver: lambda_hat, omega_hat, xi, e_omega, r,
    beta, r_capped, delta_bar; diagnostics of the last update: ``mismatch`` = ||beta_omega -
    B(omega)||_F and ``mismatch_bound`` = sum_j |e_wj| ||Delta_bar_j|| at the point where
    beta_omega was used, ``increment_omega_hat`` and ``increment_X`` (the two d beta terms of (23)
    integrated over the interval; with ``diagnostics=False`` they, ``xi_minus`` and the mismatch
    are not computed, saving one beta and one law evaluation per step), ``solve_fallbacks``.
    """

    def __init__(
        self,
        law: ControlLaw,
        gains: ObserverGains = ObserverGains(),
        freeze_omega: bool = False,
        diagnostics: bool = True,
    ):
        if law.sign_mode == 'sign' and not freeze_omega:
            raise ValueError(
                'the control-law observer needs a continuously differentiable law '
                "(below eq. 37): sign_mode 'sign' makes B discontinuous in omega and "
                "||Delta_bar|| infinite; use sign_mode 'boundary_layer' (or "
                'freeze_omega=True, the sampled-data view)'
            )
        self.law = law
        self.gains = gains
        self.freeze_omega = bool(freeze_omega)
        self.diagnostics = bool(diagnostics)
        inertia = law.J
        gam = gains.gamma
        rows = law.thrust_map_rows
        self._J = inertia
        # gamma L[j, :] / J_j, the rows that turn f (or its integral) into B_j (or W_j)
        self.gamma_jinv_l = tuple(
            tuple(gam * rows[j][i] / inertia[j] for i in range(4)) for j in range(3)
        )
        self._JinvL = tuple(tuple(rows[j][i] / inertia[j] for i in range(4)) for j in range(3))
        # (gamma / J_i) max_k |L_ik|, the row factor of the Delta bound
        self._row_gain = tuple(gam * max(abs(x) for x in rows[i]) / inertia[i] for i in range(3))
        self._leakage = NullSpaceLeakage(numpy_rounding=False)
        self.r_capped = 0
        self.solve_fallbacks = 0
        self.reset(np.zeros(3), (1.0, 0.0, 0.0, 0.0))

    # --- beta and its pieces ------------------------------------------------------------------
    def beta_floats(self, w, wh, law_state: LawState):
        """beta(omega, omega_hat, X) of (29)-(31) and f at the three integrand end points
        (34)-(36), on floats."""
        gains_rows = self.gamma_jinv_l
        if self.freeze_omega:
            f = self.law.thrust_floats(law_state, *law_state.omega)[:4]
            integrals = [(w[j] * f[0], w[j] * f[1], w[j] * f[2], w[j] * f[3]) for j in range(3)]
            ends = (f, f, f)
        else:
            r0 = self.law.axis_integral(law_state, (w[0], wh[1], wh[2]), 0, w[0])
            r1 = self.law.axis_integral(law_state, (wh[0], w[1], wh[2]), 1, w[1])
            r2 = self.law.axis_integral(law_state, (wh[0], wh[1], w[2]), 2, w[2])
            integrals = [r0[0], r1[0], r2[0]]
            ends = (r0[1], r1[1], r2[1])
        beta = [
            gains_rows[0][i] * integrals[0][i]
            + gains_rows[1][i] * integrals[1][i]
            + gains_rows[2][i] * integrals[2][i]
            for i in range(4)
        ]
        return beta, ends

    def beta_of(self, omega, omega_hat, law_state: LawState) -> Vec:
        """beta(omega, omega_hat, X) (4,)."""
        return np.array(self.beta_floats(as_floats(omega), as_floats(omega_hat), law_state)[0])

    def b_matrix(self, omega, law_state: LawState) -> Vec:
        """B(omega, X) = gamma (J^-1 L F(omega, X))^T (4x3), Assumption 3."""
        w = as_floats(omega)
        f = self.law.thrust_floats(law_state, *(law_state.omega if self.freeze_omega else w))[:4]
        return np.array([[self.gamma_jinv_l[j][i] * f[i] for j in range(3)] for i in range(4)])

    def delta_bar_bound(self, omega, omega_hat, law_state: LawState) -> list:
        """||Delta_bar_j||, j = 1..3, bounding ||Delta_j||_F of (39) (hence its operator norm) for
        every point of the box spanned by omega and omega_hat (docs section 8.4):
        ||delta_ij|| <= (gamma/J_i) max_k |L_ik| * Lip(tau -> f) * max ||du/d omega_j||, the last
        max over omega_i fixed, omega_m (m != i, j) at its two ends and the boundary-layer
        indicator of s_j over [omega_j, omega_hat_j];
        ||Delta_bar_j||^2 = sum_{i != j} bound(delta_ij)^2."""
        return self._delta_bar(as_floats(omega), as_floats(omega_hat), law_state)

    def _delta_bar(self, w, wh, law_state: LawState) -> list:
        if self.freeze_omega:
            return [0.0, 0.0, 0.0]
        law = self.law
        prep = law_state.prep
        c_matrix = prep[0:9]
        so = prep[12:15]
        lip = law.lip_tau / min(law_state.lam)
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
            cj = (c_matrix[j], c_matrix[3 + j], c_matrix[6 + j])
            total = 0.0
            for i in range(3):
                if i == j:
                    continue
                best = self._column_bound(w, wh, i, j, cj, chis)
                bij = self._row_gain[i] * lip * math.sqrt(best)
                total += bij * bij
            out.append(math.sqrt(total))
        return out

    def _column_bound(self, w, wh, i, j, cj, chis) -> float:
        """max ||du/d omega_j||^2 with omega_i fixed, omega_m (m != i, j) at its two ends and the
        boundary-layer indicator at its values ``chis``; ``cj`` column j of C."""
        g = self.law.gyro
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
        return best

    # --- state as numpy arrays (read-only) ----------------------------------------------------
    @property
    def lambda_hat(self) -> Vec:
        return np.array(self.lambda_floats)

    @property
    def omega_hat(self) -> Vec:
        return np.array(self.omega_hat_floats)

    @property
    def xi(self) -> Vec:
        """xi = lambda_hat - beta(omega, omega_hat, X) at the current sample (after the X jump)."""
        return np.array([lam - b for lam, b in zip(self.lambda_floats, self._beta_cur)])

    @property
    def xi_minus(self) -> Vec:
        """xi just before the sample's X jump, lambda_hat - beta(omega_k+1, omega_hat_k+1, X_k)
        (what IIObserver.xi reports); needs diagnostics=True."""
        return np.array(self._xi_minus)

    @property
    def beta(self) -> Vec:
        return np.array(self._beta_cur)

    @property
    def e_omega(self) -> Vec:
        return np.array([a - b for a, b in zip(self.omega_hat_floats, self.omega_floats)])

    @property
    def delta_bar(self) -> Vec:
        """||Delta_bar_j|| used by the last update (eqs. 42-43)."""
        return np.array(self._delta_bar_last)

    @property
    def law_state(self) -> LawState:
        """X at the current sample."""
        return self._x

    # --- time stepping ------------------------------------------------------------------------
    def reset(self, omega, q_wxyz, lambda_hat=None) -> None:
        """Start at the sample (q_wxyz, omega) with lambda_hat (default 1)."""
        w = as_floats(omega)
        lam = [1.0] * 4 if lambda_hat is None else as_floats(lambda_hat)
        if len(w) != 3 or len(lam) != 4:
            raise ValueError(
                f'omega must have 3 and lambda_hat 4 components, got {len(w)} and {len(lam)}'
            )
        self.r = self.gains.r0
        self.r_capped = 0
        self.solve_fallbacks = 0
        self.omega_floats = list(w)
        self.omega_hat_floats = list(w)
        self.lambda_floats = list(lam)
        self._x = self.law.state(as_floats(q_wxyz), lam, w)
        self._beta_cur, self._ends_cur = self.beta_floats(w, w, self._x)
        self._xi_minus = [lam_i - b for lam_i, b in zip(lam, self._beta_cur)]
        self._delta_bar_last = [0.0, 0.0, 0.0]
        self.mismatch = 0.0
        self.mismatch_bound = 0.0
        self.increment_omega_hat = np.zeros(4)
        self.increment_X = np.zeros(4)

    def set_reference(self, q_d, omega_d, omega_d_dot) -> None:
        """The reference at the sample the next :meth:`update` (or :meth:`reset`) ends at: part of
        X_k+1, so a moving q_d(t) enters beta through the re-anchoring of xi (the d beta/dX term
        of (23)), as the attitude does."""
        self.law.set_reference(q_d, omega_d, omega_d_dot)

    def update(self, omega_next, q_next, h: float, thrust) -> None:
        """Advance over one control interval of length h [s] during which ``thrust`` (4,) [N]
        acted, ending at the sample (q_next, omega_next)."""
        wn = as_floats(omega_next)
        qn = as_floats(q_next)
        fa = as_floats(thrust)
        if len(wn) != 3 or len(qn) != 4 or len(fa) != 4:
            raise ValueError(
                f'omega_next, q_next and thrust must have 3, 4 and 4 components, got '
                f'{len(wn)}, {len(qn)} and {len(fa)}'
            )
        self.update_floats(wn, qn, h, fa)

    def update_floats(self, omega_next: list, q_next: list, h: float, thrust: list) -> None:
        """:meth:`update` on lists of floats: beta_omega over the omega path, the lambda_hat step,
        omega_hat and r, then X_k+1 and the re-anchoring of xi."""
        wn = omega_next
        x_k = self._x
        wk, whk = self.omega_floats, self.omega_hat_floats
        jinv_l = self._JinvL
        # regressor of the interval: Phi = J^-1 L diag(f_interval)
        phi = [[jinv_l[r][i] * thrust[i] for i in range(4)] for r in range(3)]
        a_mean = self._mean_drift(wk, wn)
        # beta along the omega path (omega_hat_k, X_k held) and beta_omega at its end points
        # (34)-(37)
        beta1, ends = self.beta_floats(wn, whk, x_k)
        b_end, b_mean = self._beta_omega(ends)
        new = self._lambda_step(phi, b_mean, beta1, a_mean, h, thrust)
        self.lambda_floats = new
        # Delta_bar at the point where beta_omega was used: omega = omega_k+1, omega_hat =
        # omega_hat_k
        db = self._delta_bar(wn, whk, x_k)
        self._delta_bar_last = db
        whn = self._omega_hat_and_r_step(phi, new, db, wn, a_mean, h)
        if self.diagnostics:
            beta_mid = self._mismatch_at(b_end, wn, whk, whn, x_k, db)
        # X_k+1 and the re-anchoring xi_k+1 = lambda_hat_k+1 - beta(omega_k+1, omega_hat_k+1,
        # X_k+1): the exact integral of the d beta/d omega_hat and d beta/dX terms of (23) over
        # the interval
        x_next = self.law.state(q_next, new, wn)
        beta2, ends2 = self.beta_floats(wn, whn, x_next)
        if self.diagnostics:
            self.increment_omega_hat = np.array([beta_mid[i] - beta1[i] for i in range(4)])
            self.increment_X = np.array([beta2[i] - beta_mid[i] for i in range(4)])
            self._xi_minus = [new[i] - beta_mid[i] for i in range(4)]
        self.omega_floats = list(wn)
        self.omega_hat_floats = whn
        self._x = x_next
        self._beta_cur = beta2
        self._ends_cur = ends2

    def _mean_drift(self, wk: list, wn: list) -> list:
        """a(omega) = -J^-1 (omega x J omega), trapezoid of the two samples."""
        jx, jy, jz = self._J
        am = [0.0, 0.0, 0.0]
        for w_ in (wk, wn):
            hx, hy, hz = jx * w_[0], jy * w_[1], jz * w_[2]
            am[0] -= 0.5 * (w_[1] * hz - w_[2] * hy) / jx
            am[1] -= 0.5 * (w_[2] * hx - w_[0] * hz) / jy
            am[2] -= 0.5 * (w_[0] * hy - w_[1] * hx) / jz
        return am

    def _beta_omega(self, ends) -> tuple:
        """beta_omega (4x3) at omega_k+1, and its mean with the value at omega_k (cached from the
        last step), the one the step uses: the second-order term -1/2 (dB/d omega) (omega_k+1 -
        omega_k)^2 of the end-point rule cancels (docs section 8.5)."""
        gains_rows = self.gamma_jinv_l
        b_end = [[gains_rows[j][i] * ends[j][i] for j in range(3)] for i in range(4)]
        e0 = self._ends_cur
        b_mean = [
            [0.5 * (b_end[i][j] + gains_rows[j][i] * e0[j][i]) for j in range(3)] for i in range(4)
        ]
        return b_end, b_mean

    def _lambda_step(self, phi, b_mean, beta1, a_mean, h: float, thrust: list) -> list:
        """lambda_hat_k+1: (I + h Bq Phi) lambda = lambda_hat_k + [beta1 - beta0] - h Bq a_mean,
        then the projection onto the box (as IIObserver) and the optional leakage."""
        g = self.gains
        lam = self.lambda_floats
        beta0 = self._beta_cur  # beta(omega_k, omega_hat_k, X_k)
        rhs = [
            lam[i]
            + (beta1[i] - beta0[i])
            - h * (b_mean[i][0] * a_mean[0] + b_mean[i][1] * a_mean[1] + b_mean[i][2] * a_mean[2])
            for i in range(4)
        ]
        y, b_used = self._woodbury_solve(phi, b_mean, rhs, h)
        new = [
            rhs[i] - h * (b_used[i][0] * y[0] + b_used[i][1] * y[1] + b_used[i][2] * y[2])
            for i in range(4)
        ]
        lo, hi = g.lambda_min, g.lambda_max
        new = [hi if hi < x else (lo if lo > x else x) for x in new]
        if not all(math.isfinite(x) for x in new):
            new = list(lam)  # (cannot happen with a finite box)
        if g.null_leakage > 0.0:
            new = self._leakage.apply(new, thrust, g.null_leakage, h)
        return new

    def _woodbury_solve(self, phi, b_mean, rhs, h: float) -> tuple:
        """(I + h Bq Phi) lambda = rhs by Woodbury, lambda = rhs - h Bq (I3 + h Phi Bq)^-1 Phi rhs:
        returns (y = (I3 + h Phi B)^-1 Phi rhs, the B used)."""
        n_mat = [
            [
                (1.0 if r == c else 0.0)
                + h
                * (
                    phi[r][0] * b_mean[0][c]
                    + phi[r][1] * b_mean[1][c]
                    + phi[r][2] * b_mean[2][c]
                    + phi[r][3] * b_mean[3][c]
                )
                for c in range(3)
            ]
            for r in range(3)
        ]
        phi_rhs = [
            phi[r][0] * rhs[0] + phi[r][1] * rhs[1] + phi[r][2] * rhs[2] + phi[r][3] * rhs[3]
            for r in range(3)
        ]
        y = solve3(n_mat, phi_rhs)
        if y is not None:
            return y, b_mean
        # (I + h beta_omega Phi) near singular (beta_omega far from gamma Phi^T): use the
        # held-thrust implicit matrix, I + h gamma Phi^T Phi, which is always invertible; counted
        self.solve_fallbacks += 1
        gam = self.gains.gamma
        b_held = [[gam * phi[c][i] for c in range(3)] for i in range(4)]
        n_mat = [
            [
                (1.0 if r == c else 0.0) + h * sum(phi[r][i] * b_held[i][c] for i in range(4))
                for c in range(3)
            ]
            for r in range(3)
        ]
        return solve3(n_mat, phi_rhs) or (0.0, 0.0, 0.0), b_held

    def _omega_hat_and_r_step(self, phi, lam, db, wn, a_mean, h: float) -> list:
        """omega_hat_k+1 by eq. (24) with the sign of (41), K of (43) (r_k), backward Euler; then r
        by eq. (42): r' = c r sum_j e_wj^2 ||Delta_bar_j||^2, exact for a held right-hand side,
        capped (counted per update, as IIObserver)."""
        g = self.gains
        whk = self.omega_hat_floats
        d_sq = [d * d for d in db]
        r2 = self.r * self.r
        phi_lam = [
            phi[r][0] * lam[0] + phi[r][1] * lam[1] + phi[r][2] * lam[2] + phi[r][3] * lam[3]
            for r in range(3)
        ]
        whn = []
        for jj in range(3):
            k_gain = g.m * r2 + g.p * g.c * r2 * d_sq[jj]
            whn.append(
                (whk[jj] + h * (a_mean[jj] + phi_lam[jj] + k_gain * wn[jj])) / (1.0 + h * k_gain)
            )
        rate = g.c * sum((whn[jj] - wn[jj]) ** 2 * d_sq[jj] for jj in range(3))
        if rate > 0.0:
            x = rate * h
            if not math.isfinite(x) or self.r * math.exp(min(x, 700.0)) > g.r_max:
                self.r_capped += 1
                self.r = g.r_max
            else:
                self.r = self.r * math.exp(x)
        return whn

    def _mismatch_at(self, b_end, wn, whk, whn, x_k, db) -> list:
        """Diagnostics at the point where beta_omega was used (``mismatch``, ``mismatch_bound``);
        returns beta(omega_k+1, omega_hat_k+1, X_k), between the two increments."""
        b_true = self.b_matrix(wn, x_k)
        self.mismatch = math.sqrt(
            sum((b_end[i][jj] - b_true[i][jj]) ** 2 for i in range(4) for jj in range(3))
        )
        self.mismatch_bound = sum(abs(whk[jj] - wn[jj]) * db[jj] for jj in range(3))
        return self.beta_floats(wn, whn, x_k)[0]

    def fault_torque(self, thrust) -> Vec:
        """L diag(f) lambda_hat [N m]."""
        f = as_floats(thrust)
        return self.law.L @ (np.array(f) * self.lambda_hat)
