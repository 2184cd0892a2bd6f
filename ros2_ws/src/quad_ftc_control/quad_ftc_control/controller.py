"""Attitude controllers of the rig: the paper's I&I fault-tolerant SMC (``iifc``) and the standard
SMC (``smc``, the same law with lambda_hat = 1), pure numpy.

Contract: ``AttitudeController(params).update(t, q_wxyz, omega) -> ControlOutput``, one call per
IMU sample (event-driven: the control period is the IMU period). A repeated sample time returns the
previous output without stepping any state (lockstep re-sends); an older time raises ValueError.
The parameters and the thrust map are in quad_ftc_control.params; the observers meet the controller
through quad_ftc_control.observer.LambdaObserver. The law tracks the reference q_d(t), omega_d(t),
omega_d'(t) of quad_ftc_control.reference at each sample time (eqs. 12-15, 52-58 with the omega_d
terms); the constant one (the default) keeps q_desired_wxyz and omega_desired.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.observer import IIObserver, LambdaObserver, ObserverGains, as_floats
from quad_ftc_control.observer_control_law import ControlLaw, ControlLawObserver
from quad_ftc_control.params import ControllerParams
from quad_ftc_control.reference import AttitudeReference
from quad_ftc_control.smc import sliding_mode_law

Vec = NDArray[np.float64]
QUATERNION_NORM_TOLERANCE = 1e-3  # |1 - ||q||| above this is rejected; within it q is normalised

# the names other modules import from here (the controller's parameters live in params.py)
__all__ = [
    'QUATERNION_NORM_TOLERANCE',
    'ActuatorModel',
    'AttitudeController',
    'ControlOutput',
    'make_observer',
    'validate_measurement',
]


class ControlOutput(NamedTuple):
    t: float  # sample time answered [s]
    thrust: Vec  # rotor thrust commands (4,) [N]
    torque: Vec  # desired torque of eq. (58) (3,) [N m]
    e_q_wxyz: Vec  # attitude error quaternion eq. (12) (4,)
    omega_tilde: Vec  # eq. (15) (3,) [rad/s]
    s: Vec  # sliding variable eq. (52) (3,) [rad/s]
    lambda_hat: Vec  # effectiveness estimate (4,) (ones for smc)
    r: float  # dynamic scaling (1 for smc)
    e_omega: Vec  # omega_hat - omega (3,) [rad/s] (zeros for smc)
    fault_torque: Vec  # L diag(f) lambda_hat over the last interval (3,) [N m]
    saturated: bool  # the rotor limits changed the torque


def validate_measurement(q_wxyz, omega) -> tuple[list, list]:
    """Check an IMU sample; returns (unit q, omega) as lists of floats or raises ValueError saying
    what is wrong."""
    if len(q_wxyz) != 4 or len(omega) != 3:
        raise ValueError(
            f'expected q of 4 and omega of 3 numbers, got {len(q_wxyz)} and {len(omega)}'
        )
    q0, q1, q2, q3 = as_floats(q_wxyz)
    w = as_floats(omega)
    isfinite = math.isfinite
    if not (
        isfinite(q0)
        and isfinite(q1)
        and isfinite(q2)
        and isfinite(q3)
        and isfinite(w[0])
        and isfinite(w[1])
        and isfinite(w[2])
    ):
        raise ValueError('non-finite value in the IMU sample')
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if abs(n - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f'quaternion norm {n:.6f} is outside 1 +/- {QUATERNION_NORM_TOLERANCE}')
    return [q0 / n, q1 / n, q2 / n, q3 / n], w


def make_observer(params: ControllerParams) -> LambdaObserver:
    """The observer ``params`` select: the control-law observer for ``observer_beta:
    control_law`` (with ``controller: iifc``), else the held-thrust one."""
    gains = ObserverGains.from_params(params)
    if params.observer_beta == 'control_law' and params.controller == 'iifc':
        return ControlLawObserver(ControlLaw(params), gains, diagnostics=False)
    return IIObserver(
        np.array(params.inertia), thrust_map(params.arm_length, params.yaw_coefficient), gains
    )


class AttitudeController:
    """One controller of ``params``; :meth:`update` once per IMU sample (the module docstring).
    ``observer``: the LambdaObserver to use instead of the one ``params`` select
    (:func:`make_observer`; it must not be shared, and is reset at the first sample)."""

    def __init__(
        self, params: ControllerParams = ControllerParams(), observer: LambdaObserver | None = None
    ):
        self.params = params
        self.inertia = np.array(params.inertia)
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self._L_dot = self.L.dot  # L @ x: the same BLAS gemv call, without the operator dispatch
        self.allocator = Allocator(self.L, params.thrust_min, params.thrust_max)
        self.k_s = np.array(params.k_s)
        self.gamma_s = np.array(params.gamma_s)
        self.q_desired = np.array(params.q_desired_wxyz) / np.linalg.norm(params.q_desired_wxyz)
        self.omega_desired = np.array(params.omega_desired)
        self.omega_desired_dot = np.zeros(3)
        # plain-float copies for the scalar law
        self._q_desired = self.q_desired.tolist()
        self._omega_desired = self.omega_desired.tolist()
        self._omega_desired_dot = [0.0, 0.0, 0.0]
        # a moving q_d(t) (None: the constant q_d and omega_d above, the paper's Section 4)
        self.reference = (
            None
            if params.reference_kind == 'constant'
            else AttitudeReference(params, params.q_desired_wxyz)
        )
        self._inertia = self.inertia.tolist()
        self._k_s = self.k_s.tolist()
        self._gamma_s = self.gamma_s.tolist()
        self.use_observer = params.controller == 'iifc'
        self.observer = make_observer(params) if observer is None else observer
        self._observe = self.observer.update_floats  # bound once: called every sample
        self._last: ControlOutput | None = None
        self.actuator_model = (
            ActuatorModel(params) if params.observer_regressor == 'actuator_model' else None
        )

    def update(self, t: float, q_wxyz, omega) -> ControlOutput:
        q, w = validate_measurement(q_wxyz, omega)
        last = self._last
        if last is not None:
            if t == last.t:
                return last
            if t < last.t:
                raise ValueError(f'sample time {t} s is older than the last one {last.t} s')
        p = self.params
        if self.reference is not None:
            self._track(t)
        if self.use_observer:
            f_interval = self._observer_step(t, q, w, last)
            lam = self.observer.lambda_floats
        else:
            f_interval, lam = None, (1.0, 1.0, 1.0, 1.0)
        law = sliding_mode_law(
            q,
            w,
            self._q_desired,
            self._omega_desired,
            self._omega_desired_dot,
            self._inertia,
            self._k_s,
            self._gamma_s,
            p.rho0,
            p.sign_mode,
            p.boundary_layer_width,
        )
        tau = law[3]
        l0, l1, l2, l3 = lam
        # np.clip(lambda_hat, lambda_hat_min, lambda_hat_max), written out: guards the division
        lo, hi = p.lambda_hat_min, p.lambda_hat_max
        a0 = lo if lo > l0 else l0
        a1 = lo if lo > l1 else l1
        a2 = lo if lo > l2 else l2
        a3 = lo if lo > l3 else l3
        f0, f1, f2, f3, saturated, _ = self.allocator.allocate_floats(
            tau[0],
            tau[1],
            tau[2],
            p.collective_thrust,
            hi if hi < a0 else a0,
            hi if hi < a1 else a1,
            hi if hi < a2 else a2,
            hi if hi < a3 else a3,
        )
        f = [f0, f1, f2, f3]
        if self.actuator_model is not None:
            self.actuator_model.command_floats(f)
        out = self._output(t, law, lam, f, saturated, f_interval)
        self._last = out
        return out

    def _track(self, t: float) -> None:
        """q_d, omega_d and omega_d' of the reference at the sample time t [s], for the law of
        eqs. (52)-(58) and for an observer whose beta goes through that law (X of Definition 1:
        X_k+1 is formed at this sample)."""
        ref = self.reference.at(t)
        self._q_desired = list(ref.q_wxyz)
        self._omega_desired = list(ref.omega)
        self._omega_desired_dot = list(ref.omega_dot)
        set_reference = getattr(self.observer, 'set_reference', None)
        if set_reference is not None:
            set_reference(ref.q_wxyz, ref.omega, ref.omega_dot)

    def _observer_step(self, t: float, q: list, w: list, last: ControlOutput | None):
        """Reset the observer on the first sample, else update it over the interval just ended;
        returns the thrust the regressor saw over that interval (None on the first sample)."""
        if last is None:
            self.observer.reset(w, q)
            return None
        h = t - last.t
        # thrust the rotors produced over the last interval, as the regressor sees it
        f_interval = (
            as_floats(last.thrust)
            if self.actuator_model is None
            else self.actuator_model.advance_floats(h)
        )
        self._observe(w, q, h, f_interval)
        return f_interval

    def _output(self, t: float, law, lam, f: list, saturated: bool, f_interval) -> ControlOutput:
        """The output of one step: the commands and the telemetry of eqs. (12), (15), (52), (58)
        and of the observer."""
        e, w_tilde, s, tau = law
        l0, l1, l2, l3 = lam
        if f_interval is not None:
            # L diag(f) lambda_hat over the interval just ended, and e_omega = omega_hat - omega
            g, wh, wo = f_interval, self.observer.omega_hat_floats, self.observer.omega_floats
            r = self.observer.r
            head = [g[0] * l0, g[1] * l1, g[2] * l2, g[3] * l3]
            e_omega = [wh[0] - wo[0], wh[1] - wo[1], wh[2] - wo[2]]
        else:
            # L (f * lambda_hat): lambda_hat = 1 for smc, and after the observer's reset for iifc
            r = 1.0
            head = [f[0] * l0, f[1] * l1, f[2] * l2, f[3] * l3]
            e_omega = [0.0, 0.0, 0.0]
        # one array for all the vector fields, each field a slice of it (one numpy call instead of
        # eight; the slices do not overlap, so each field is still a separate (n,) float64 array)
        a = np.array([*head, *f, *tau, *e, *w_tilde, *s, l0, l1, l2, l3, *e_omega])
        return ControlOutput(
            t,
            a[4:8],
            a[8:11],
            a[11:15],
            a[15:18],
            a[18:21],
            a[21:25],
            r,
            a[25:28],
            self._L_dot(a[0:4]),
            saturated,
        )


class ActuatorModel:
    """The controller's model of what the rotors actually produce (``observer_regressor:
    actuator_model``).

    Commands act ``actuator_delay_steps`` control periods late and each rotor follows its command
    through a first-order lag of ``actuator_time_constant``. :meth:`advance` returns the mean
    modelled thrust over the interval just ended (the regressor held over that interval) and moves
    the state on. The state is kept in plain-float lists; ``pending``, ``acting`` and ``thrust``
    read it as arrays.
    """

    def __init__(self, params: ControllerParams):
        initial = [0.25 * params.collective_thrust] * 4
        self.tau_up = params.actuator_time_constant
        self.tau_down = (
            params.actuator_time_constant_down
            if params.actuator_time_constant_down > 0
            else self.tau_up
        )
        self._pending = [list(initial) for _ in range(params.actuator_delay_steps)]
        self._acting = list(initial)  # command acting on the rotors over the current interval
        self._thrust = list(initial)  # modelled rotor thrust at the current sample
        self._lag_of: dict = {}  # (h, tau_up, tau_down) -> lag factors, see _lag_factors

    @property
    def pending(self) -> list:
        return [np.array(f) for f in self._pending]

    @property
    def acting(self) -> Vec:
        return np.array(self._acting)

    @acting.setter
    def acting(self, value) -> None:
        self._acting = np.array(value, dtype=float).tolist()

    @property
    def thrust(self) -> Vec:
        return np.array(self._thrust)

    @thrust.setter
    def thrust(self, value) -> None:
        self._thrust = np.array(value, dtype=float).tolist()

    def command(self, thrust_cmd: Vec) -> None:
        """Register the command just issued (it starts acting after the delay)."""
        self.command_floats(np.array(thrust_cmd, dtype=float).tolist())

    def command_floats(self, f: list) -> None:
        """:meth:`command` for a list of 4 floats [N] (kept: not to be changed afterwards)."""
        self._pending.append(f)
        self._acting = self._pending.pop(0)

    def advance(self, h: float) -> Vec:
        return np.array(self.advance_floats(h))

    def _lag_factors(self, h: float) -> tuple:
        """Per spin direction (up, down): (exp(-h / tau), tau / h, 1 - exp(-h / tau)), with numpy's
        exp as in the array form. Cached per h: t_k+1 - t_k takes only a few distinct values
        (rounding)."""
        key = (h, self.tau_up, self.tau_down)
        factors = self._lag_of.get(key)
        if factors is None:
            tau = np.array([self.tau_up, self.tau_down])
            decay = np.exp(-h / tau)
            ratio = tau / h
            d_up, d_down = decay.tolist()
            r_up, r_down = ratio.tolist()
            factors = (
                (d_up, r_up, (1.0 - decay[0]).item()),
                (d_down, r_down, (1.0 - decay[1]).item()),
            )
            if len(self._lag_of) >= 256:
                self._lag_of.clear()
            self._lag_of[key] = factors
        return factors

    def advance_floats(self, h: float) -> list:
        """:meth:`advance` on plain floats; returns the mean thrust as a list."""
        c, f0 = self._acting, self._thrust
        if self.tau_up == 0.0:
            self._thrust = list(c)
            return c
        # the plant picks spin-up or spin-down per rotor at each of its sub-steps; the model picks
        # it once per control interval (exact unless a rotor crosses its command inside the
        # interval)
        up, down = self._lag_factors(h)
        mean = []
        thrust = []
        for ci, fi in zip(c, f0):
            decay, ratio, one_minus_decay = up if ci >= fi else down
            mean.append(ci + (fi - ci) * ratio * one_minus_decay)
            thrust.append(ci + (fi - ci) * decay)
        self._thrust = thrust
        return mean
