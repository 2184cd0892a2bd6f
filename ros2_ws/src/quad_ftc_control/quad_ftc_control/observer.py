"""Immersion-and-invariance (I&I) observer of the rotor effectiveness lambda, Section 3.1.

Plant model used by the observer (eq. 17): omega' = a(omega) + Phi lambda, with a(omega) = -J^-1
S(omega) J omega and the regressor Phi = J^-1 L F, F = diag(f) the rotor thrusts (eq. 4). States:
xi (4), omega_hat (3) -- the abstract's "filtered state", the auxiliary estimate of omega of eq.
(24) -- and the dynamic scaling r (eq. 42). Estimate lambda_hat = xi + beta (eq. 20).

Implementer's decisions, each derived in docs/observer.md (sections 1-5):

1. *The integrals (30)-(32), and beta inside its own integrand.* The controller is sampled: the
   thrust f_k computed at t_k is held (zero-order hold) over [t_k, t_k+1). Over that interval F,
   hence B = gamma Phi^T (Assumption 3), does not depend on omega: F depends on beta only through
   the value of lambda_hat at t_k, which is fixed before the interval starts. The integrand of (30)
   is therefore constant in sigma and W_j = omega_j B_j, so beta = gamma Phi^T omega solves
   (29)-(32) exactly.
2. *Delta_j of (38)-(39) and their bounds in (42)-(43).* With beta exact, d beta / d omega_j =
   B_j(omega) for every omega_hat, so delta_ij = 0 and Delta_j = 0 exactly. Eq. (42) then gives r'
   = 0: r stays at r(0) and K = m r^2 I (eq. 43 with D = 0). r and K are still integrated by their
   equations so that a non-zero bound plugged into ``delta_bar`` behaves as the paper says; r is
   capped at ``r_max``.
3. *The d beta / d X  X' term of (23).* X contains the held thrust; it jumps at each sample, so the
   term is an impulse whose exact integral keeps lambda_hat continuous across the jump: xi <- xi +
   gamma (Phi_old - Phi_new)^T omega(t_k). No derivative of a measured signal is needed.
4. *Integration.* gamma Phi^T Phi has eigenvalues of order 10^4 1/s for the paper's J, l and hover
   thrust, so explicit Euler at a 2 ms control period is unstable. Eq. (23) is linear in xi over an
   interval; we integrate it with backward Euler in xi (the a(omega) term by the trapezoidal rule
   on the two samples), which is L-stable and gives z_k+1 = (I + h gamma Phi^T Phi)^-1 z_k: ||z||
   never grows, the discrete form of eq. (45). omega_hat (eq. 24) is integrated the same way.
5. *Signs.* Eq. (24) writes +K (omega_hat - omega); eq. (41) (e_omega' = -K e_omega + r Phi z),
   which the proof of Theorem 1 uses, needs -K (omega_hat - omega). We follow eq. (41).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from quad_ftc_control.attitude import cross3
from quad_ftc_control.linalg3 import solve_sym3
from quad_ftc_control.params import ControllerParams

Vec = NDArray[np.float64]
_F64 = np.dtype(np.float64)
ZERO_THRUST = 1e-6  # [N] a rotor below this changes null(Phi): no leakage along it then


def as_floats(x) -> list:
    """x as a list of Python floats (a float64 vector through tolist(): the same values, faster).
    Shared with controller.py."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.ndim == 1:
        return x.tolist()
    return [float(v) for v in x]


class ObserverGains(NamedTuple):
    gamma: float = 1.0  # gamma, Assumption 3 (Section 4: 1)
    c: float = 2.5  # c >= 3 / (2 gamma), eq. (42) (Section 4: 2.5)
    p: float = 1.0  # p, eq. (43) (Section 4: 1)
    m: float = 50.0  # m, eq. (43) (Section 4: 50)
    r0: float = 1.0  # r(0) >= 1 (eq. 42)
    r_max: float = 1e6  # practical cap on r (never reached with Delta = 0)
    null_leakage: float = 0.0  # leakage of lambda_hat toward 1 along the unobservable
    # direction [1/s]; 0 = the paper's observer (docs/observer.md,
    # section 6)
    lambda_min: float = -math.inf  # projection box for lambda_hat; any box holding every
    lambda_max: float = math.inf  # admissible lambda (0 < lambda <= 1) is non-expansive toward
    # the true lambda

    @classmethod
    def from_params(cls, params: ControllerParams) -> ObserverGains:
        """The gains a ControllerParams names: its ``observer_*`` fields and lambda_hat's box."""
        return cls(
            params.observer_gamma,
            params.observer_c,
            params.observer_p,
            params.observer_m,
            params.observer_r0,
            params.observer_r_max,
            params.observer_null_leakage,
            params.lambda_hat_min,
            params.lambda_hat_max,
        )


@runtime_checkable
class LambdaObserver(Protocol):
    """What the controller needs of an observer of the rotor effectiveness lambda; both observers
    of this package (:class:`IIObserver`, ``observer_control_law.ControlLawObserver``) have it.

    :meth:`reset` at the first sample, then :meth:`update` over each control interval. The
    controller's per-sample path uses the plain-float forms: :meth:`update_floats` and the
    ``*_floats`` lists, which are the state itself (read them, never assign or mutate them), so a
    step builds no array. Optional: ``set_reference(q_d, omega_d, omega_d_dot)``, for an observer
    whose beta goes through the law (ControlLawObserver); the controller calls it with a moving
    reference at each sample, before :meth:`reset` or :meth:`update`.
    """

    gains: ObserverGains
    r: float  # dynamic scaling of eq. (42)

    @property
    def lambda_floats(self) -> list:
        """lambda_hat (4) as Python floats."""

    @property
    def omega_hat_floats(self) -> list:
        """omega_hat (3) [rad/s] as Python floats."""

    @property
    def omega_floats(self) -> list:
        """The body rate of the last sample (3) [rad/s] as Python floats."""

    @property
    def lambda_hat(self) -> Vec:
        """lambda_hat = xi + beta (eq. 20), (4,)."""

    @property
    def omega_hat(self) -> Vec:
        """omega_hat of eq. (24), (3,) [rad/s]."""

    @property
    def e_omega(self) -> Vec:
        """omega_hat - omega (3,) [rad/s]."""

    def reset(self, omega, q_wxyz, lambda_hat=None) -> None:
        """Start at the sample (q_wxyz, omega) with lambda_hat (default 1)."""

    def update(self, omega_next, q_next, h: float, thrust) -> None:
        """Advance over one control interval of h [s] during which ``thrust`` (4,) [N] acted,
        ending at the sample (q_next wxyz, omega_next [rad/s]); checks the lengths."""

    def update_floats(self, omega_next: list, q_next: list, h: float, thrust: list) -> None:
        """:meth:`update` on lists of Python floats of the right lengths (not checked)."""

    def fault_torque(self, thrust) -> Vec:
        """The torque-level estimate L diag(f) lambda_hat [N m]."""


class NullSpaceLeakage:
    """The optional leakage of lambda_hat toward 1 along null(Phi) only (docs/observer.md, section
    6), so L F lambda_hat (all the attitude sees) is untouched.

    null(L) = span([1 1 1 1]) for eq. (3), so null(Phi) = null(J^-1 L diag(f)) = span(n), n the
    unit vector along diag(f)^-1 [1 1 1 1]. Over an interval of h the step is lambda_hat <-
    lambda_hat - k n n^T (lambda_hat - 1), k = 1 - exp(-rate h) (exact for a held direction); a
    rotor at zero thrust changes the null space, and there is no leakage then.

    The two observers round this rule differently, and recorded flights depend on each rounding:
    ``numpy_rounding=True`` (the held-thrust observer) takes the norm and the dot product as numpy
    dot products and k through numpy's exp; ``False`` (the control-law observer) takes Python sums
    and math.exp. k is cached per (rate, h): h = t_k+1 - t_k takes only a few distinct values.
    """

    def __init__(self, numpy_rounding: bool):
        self.numpy_rounding = numpy_rounding
        self._factors: dict = {}
        # apply(lam, thrust, rate, h) -> list: lambda_hat (4 floats) after the leakage over h [s]
        # with the rotor thrusts [N] of the interval; ``lam`` itself when a rotor is at zero
        # thrust. Bound once to the chosen rounding: it is called every control step.
        self.apply = self._apply_numpy if numpy_rounding else self._apply_floats

    def factor(self, rate: float, h: float) -> float:
        """k = 1 - exp(-rate h) for a rate [1/s] over h [s]."""
        key = (rate, h)
        k = self._factors.get(key)
        if k is None:
            if self.numpy_rounding:
                k = float(1.0 - np.exp(-rate * h))
            else:
                k = 1.0 - math.exp(-rate * h)
            if len(self._factors) >= 256:
                self._factors.clear()
            self._factors[key] = k
        return k

    def _apply_numpy(self, lam: list, f: list, rate: float, h: float) -> list:
        if (
            abs(f[0]) < ZERO_THRUST
            or abs(f[1]) < ZERO_THRUST
            or abs(f[2]) < ZERO_THRUST
            or abs(f[3]) < ZERO_THRUST
        ):
            return lam
        n = np.array([1.0 / f[0], 1.0 / f[1], 1.0 / f[2], 1.0 / f[3]])
        n /= math.sqrt(n.dot(n))
        k = self._factors.get((rate, h)) or self.factor(rate, h)
        l0, l1, l2, l3 = lam
        n0, n1, n2, n3 = n.tolist()
        dot = float(n.dot(np.array([l0 - 1.0, l1 - 1.0, l2 - 1.0, l3 - 1.0])))
        return [l0 - k * n0 * dot, l1 - k * n1 * dot, l2 - k * n2 * dot, l3 - k * n3 * dot]

    def _apply_floats(self, lam: list, f: list, rate: float, h: float) -> list:
        if min(abs(x) for x in f) < ZERO_THRUST:
            return lam
        n = [1.0 / x for x in f]
        nn = math.sqrt(sum(x * x for x in n))
        n = [x / nn for x in n]
        k = self._factors.get((rate, h)) or self.factor(rate, h)
        dot = sum(n[i] * (lam[i] - 1.0) for i in range(4))
        return [lam[i] - k * n[i] * dot for i in range(4)]


class IIObserver:
    """I&I observer with dynamic scaling; call :meth:`reset` once, then :meth:`update` each sample.

    The state is kept in plain floats (``lambda_floats``, ``omega_hat_floats``, ``omega_floats``,
    the regressor rows ``_P``); ``lambda_hat``, ``omega_hat`` and ``xi`` are numpy arrays built
    from it on first access after each update. A :class:`LambdaObserver`.
    """

    def __init__(self, inertia: Vec, torque_map: Vec, gains: ObserverGains = ObserverGains()):
        """``inertia``: J diagonal (3,) [kg m^2]; ``torque_map``: L of eq. (3), (3, 4) [m]."""
        self.inertia = np.asarray(inertia, dtype=float)
        self.L = np.asarray(torque_map, dtype=float)
        self.gains = gains
        self._JinvL = self.L / self.inertia[:, None]
        self._JinvL_rows = [tuple(float(x) for x in row) for row in self._JinvL]
        self._JinvL_flat = tuple(x for row in self._JinvL_rows for x in row)
        self._J_list = [float(x) for x in self.inertia]
        self._leakage = NullSpaceLeakage(numpy_rounding=True)
        self.delta_bar = np.zeros(3)  # ||Delta_j|| upper bounds of eq. (42): 0, decision 2
        self.r_capped = 0  # how many updates hit r_max
        self.r = gains.r0
        self.reset(np.zeros(3))

    # --- state as numpy arrays (built on demand from the plain-float state; read-only: the state
    # is set by reset() and update() only, so an array view can never disagree with it) ---------
    @property
    def lambda_hat(self) -> Vec:
        """lambda_hat = xi + beta (eq. 20), (4,)."""
        if self._lambda_arr is None:
            self._lambda_arr = np.array(self.lambda_floats)
        return self._lambda_arr

    @property
    def omega_hat(self) -> Vec:
        """omega_hat of eq. (24), (3,) [rad/s]."""
        if self._omega_hat_arr is None:
            self._omega_hat_arr = np.array(self.omega_hat_floats)
        return self._omega_hat_arr

    @property
    def xi(self) -> Vec:
        """xi = lambda_hat - beta (eq. 20), (4,)."""
        if self._xi_arr is None:
            self._xi_arr = np.array(self.lambda_floats) - self.beta
        return self._xi_arr

    # --- model pieces ---------------------------------------------------------------------------
    def regressor(self, thrust: Vec) -> Vec:
        """Phi = J^-1 L diag(f), shape (3, 4) [1/(kg m)], so that Phi lambda is an angular
        acceleration."""
        return self._JinvL * np.asarray(thrust, dtype=float)[None, :]

    def drift(self, omega: Vec) -> Vec:
        """a(omega) = -J^-1 S(omega) J omega [rad/s^2]."""
        return -cross3(omega, self.inertia * omega) / self.inertia

    @property
    def beta(self) -> Vec:
        """beta = gamma Phi^T omega for the regressor of the current interval (decision 1)."""
        return self.gains.gamma * np.array(self._P).T @ np.array(self.omega_floats)

    @property
    def e_omega(self) -> Vec:
        """e_omega = omega_hat - omega [rad/s]."""
        wh, w = self.omega_hat_floats, self.omega_floats
        return np.array([wh[0] - w[0], wh[1] - w[1], wh[2] - w[2]])

    # --- time stepping --------------------------------------------------------------------------
    def reset(self, omega: Vec, q_wxyz=None, lambda_hat: Vec | None = None) -> None:
        """Start at the sample (q, omega) with lambda_hat (default 1). The held-thrust observer
        does not use the attitude (beta = gamma Phi^T omega does not depend on it)."""
        omega = np.array(omega, dtype=float)
        lam = np.ones(4) if lambda_hat is None else np.array(lambda_hat, dtype=float)
        self.r = self.gains.r0
        self._P = ((0.0, 0.0, 0.0, 0.0),) * 3  # Phi = 0 before the first interval
        self.omega_floats = omega.tolist()
        self.omega_hat_floats = omega.tolist()
        self.lambda_floats = lam.tolist()
        self._lambda_arr = lam
        self._omega_hat_arr = omega.copy()
        self._xi_arr = lam.copy()

    def update(self, omega_next: Vec, q_next, h: float, thrust: Vec) -> None:
        """Advance over one control interval of length h [s] during which ``thrust`` (4,) [N] was
        held, ending with the measured body rate ``omega_next`` (3,) [rad/s]; ``q_next`` is not
        used (see :meth:`reset`).

        Decisions 3 and 4 in closed form: with xi_k re-anchored to the new regressor,
        xi_k = lambda_hat_k - gamma Phi^T omega_k, backward Euler on eq. (23) is
        (I + h gamma Phi^T Phi) lambda_hat_k+1 = lambda_hat_k
        + gamma Phi^T (omega_k+1 - omega_k - h a_mean), then xi_k+1 = lambda_hat_k+1
        - gamma Phi^T omega_k+1 (eq. 20). The 4x4 solve goes through the 3x3 system of the
        Woodbury identity. Scalar Python: 3- and 4-vectors are cheaper without numpy.
        (tests/test_observer.py checks this against the xi form solved with numpy.linalg.)
        """
        f = as_floats(thrust)
        wn = as_floats(omega_next)
        if len(wn) != 3 or len(f) != 4:
            raise ValueError(
                f'omega_next must have 3 and thrust 4 components, got {len(wn)} and {len(f)}'
            )
        self.update_floats(wn, q_next, h, f)

    def update_floats(self, omega_next: list, q_next, h: float, thrust: list) -> None:
        """:meth:`update` on plain floats: ``omega_next`` the list of the 3 rates (kept as the
        state), ``thrust`` the 4 held thrusts. The interval's model here, then the two steps."""
        f0, f1, f2, f3 = thrust
        a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23 = self._JinvL_flat
        # Phi = J^-1 L diag(f), row by row
        phi = (
            (a00 * f0, a01 * f1, a02 * f2, a03 * f3),
            (a10 * f0, a11 * f1, a12 * f2, a13 * f3),
            (a20 * f0, a21 * f1, a22 * f2, a23 * f3),
        )
        # a(omega) = -J^-1 (omega x J omega) at both samples, trapezoid for its mean
        jx, jy, jz = self._J_list
        wk0, wk1, wk2 = self.omega_floats
        wn0, wn1, wn2 = omega_next
        hx, hy, hz = jx * wk0, jy * wk1, jz * wk2
        ak0, ak1, ak2 = (
            -(wk1 * hz - wk2 * hy) / jx,
            -(wk2 * hx - wk0 * hz) / jy,
            -(wk0 * hy - wk1 * hx) / jz,
        )
        hx, hy, hz = jx * wn0, jy * wn1, jz * wn2
        an0, an1, an2 = (
            -(wn1 * hz - wn2 * hy) / jx,
            -(wn2 * hx - wn0 * hz) / jy,
            -(wn0 * hy - wn1 * hx) / jz,
        )
        a_mean = 0.5 * (ak0 + an0), 0.5 * (ak1 + an1), 0.5 * (ak2 + an2)
        self.lambda_floats = self._lambda_step(phi, omega_next, h, a_mean)
        self._P = phi
        self.omega_floats = omega_next
        self._lambda_arr = self._xi_arr = None  # eq. (20): xi = lambda_hat - beta, on demand
        if self.gains.null_leakage > 0.0:
            self._leak_along_null_space(h)
        self._omega_hat_step(phi, omega_next, h, a_mean)

    def _lambda_step(self, phi: tuple, wn: list, h: float, a_mean: tuple) -> list:
        """lambda_hat_k+1 by the backward-Euler step of :meth:`update`, projected onto the box."""
        gam = self.gains.gamma
        (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23) = phi
        wk0, wk1, wk2 = self.omega_floats
        wn0, wn1, wn2 = wn
        am0, am1, am2 = a_mean
        dw0, dw1, dw2 = wn0 - wk0 - h * am0, wn1 - wk1 - h * am1, wn2 - wk2 - h * am2
        # v = lambda_hat_k + gamma Phi^T (omega_k+1 - omega_k - h a_mean)
        l0, l1, l2, l3 = self.lambda_floats
        v0 = l0 + gam * (p00 * dw0 + p10 * dw1 + p20 * dw2)
        v1 = l1 + gam * (p01 * dw0 + p11 * dw1 + p21 * dw2)
        v2 = l2 + gam * (p02 * dw0 + p12 * dw1 + p22 * dw2)
        v3 = l3 + gam * (p03 * dw0 + p13 * dw1 + p23 * dw2)
        # (I + alpha Phi^T Phi)^-1 v = v - Phi^T (I / alpha + Phi Phi^T)^-1 Phi v, alpha = h gamma
        inv_alpha = 1.0 / (h * gam)
        y0, y1, y2 = solve_sym3(
            p00 * p00 + p01 * p01 + p02 * p02 + p03 * p03 + inv_alpha,
            p00 * p10 + p01 * p11 + p02 * p12 + p03 * p13,
            p00 * p20 + p01 * p21 + p02 * p22 + p03 * p23,
            p10 * p10 + p11 * p11 + p12 * p12 + p13 * p13 + inv_alpha,
            p10 * p20 + p11 * p21 + p12 * p22 + p13 * p23,
            p20 * p20 + p21 * p21 + p22 * p22 + p23 * p23 + inv_alpha,
            p00 * v0 + p01 * v1 + p02 * v2 + p03 * v3,
            p10 * v0 + p11 * v1 + p12 * v2 + p13 * v3,
            p20 * v0 + p21 * v1 + p22 * v2 + p23 * v3,
        )
        l0 = v0 - (p00 * y0 + p10 * y1 + p20 * y2)
        l1 = v1 - (p01 * y0 + p11 * y1 + p21 * y2)
        l2 = v2 - (p02 * y0 + p12 * y1 + p22 * y2)
        l3 = v3 - (p03 * y0 + p13 * y1 + p23 * y2)
        # projection onto [lambda_min, lambda_max]^4: the box holds the true lambda, so clipping
        # never moves lambda_hat away from it (||z|| of eq. 45 still never grows); it bounds what
        # one bad sample can do and lets the estimate come back. (min(max(x, lo), hi), written
        # out.)
        lo, hi = self.gains.lambda_min, self.gains.lambda_max
        l0 = lo if lo > l0 else l0
        l1 = lo if lo > l1 else l1
        l2 = lo if lo > l2 else l2
        l3 = lo if lo > l3 else l3
        return [
            hi if hi < l0 else l0,
            hi if hi < l1 else l1,
            hi if hi < l2 else l2,
            hi if hi < l3 else l3,
        ]

    def _omega_hat_step(self, phi: tuple, wn: list, h: float, a_mean: tuple) -> None:
        """omega_hat by eq. (24) with the sign of eq. (41), K of eq. (43), backward Euler."""
        g = self.gains
        (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23) = phi
        am0, am1, am2 = a_mean
        wn0, wn1, wn2 = wn
        r2 = self.r * self.r
        l0, l1, l2, l3 = self.lambda_floats
        plam0 = p00 * l0 + p01 * l1 + p02 * l2 + p03 * l3
        plam1 = p10 * l0 + p11 * l1 + p12 * l2 + p13 * l3
        plam2 = p20 * l0 + p21 * l1 + p22 * l2 + p23 * l3
        wh0, wh1, wh2 = self.omega_hat_floats
        d0, d1, d2 = (float(d) for d in self.delta_bar)
        self._omega_hat_arr = None
        if d0 * d0 == 0.0 and d1 * d1 == 0.0 and d2 * d2 == 0.0:
            # Delta = 0 (decision 2): K = m r^2 I, and r' = 0 in eq. (42)
            k_gain = g.m * r2
            den = 1.0 + h * k_gain
            self.omega_hat_floats = [
                (wh0 + h * (am0 + plam0 + k_gain * wn0)) / den,
                (wh1 + h * (am1 + plam1 + k_gain * wn1)) / den,
                (wh2 + h * (am2 + plam2 + k_gain * wn2)) / den,
            ]
            return
        self._omega_hat_step_with_bound(wn, h, a_mean, (plam0, plam1, plam2), r2)

    def _omega_hat_step_with_bound(
        self, wn: list, h: float, a_mean: tuple, plam: tuple, r2: float
    ) -> None:
        """:meth:`_omega_hat_step` for a non-zero bound plugged into ``delta_bar``: K_j of eq. (43)
        per axis, then r by eq. (42)."""
        g = self.gains
        d_sq = [d * d for d in self.delta_bar]
        wh = self.omega_hat_floats
        new_wh = []
        for j in range(3):
            k_gain = g.m * r2 + g.p * g.c * r2 * d_sq[j]  # diagonal of K
            new_wh.append(
                (wh[j] + h * (a_mean[j] + plam[j] + k_gain * wn[j])) / (1.0 + h * k_gain)
            )
        self.omega_hat_floats = new_wh
        # eq. (42): r' = c r sum_j e_wj^2 ||Delta_j||^2, exact for a held right-hand side
        rate = g.c * sum((new_wh[j] - wn[j]) ** 2 * d_sq[j] for j in range(3))
        if rate > 0.0:
            r_new = self.r * math.exp(rate * h)
            if r_new > g.r_max:
                r_new = g.r_max
                self.r_capped += 1
            self.r = r_new

    def _leak_along_null_space(self, h: float) -> None:
        """:class:`NullSpaceLeakage` (numpy's rounding) with the thrusts recovered from the
        regressor."""
        a = self._JinvL_rows[0]
        p = self._P[0]
        f = [p[0] / a[0], p[1] / a[1], p[2] / a[2], p[3] / a[3]]
        self.lambda_floats = self._leakage.apply(self.lambda_floats, f, self.gains.null_leakage, h)
        self._lambda_arr = self._xi_arr = None

    def fault_torque(self, thrust: Vec) -> Vec:
        """Torque-level estimate L diag(f) lambda_hat [N m] (the identifiable part of lambda)."""
        return self.L @ (np.asarray(thrust, dtype=float) * self.lambda_hat)
