"""Attitude controllers of the rig: the paper's I&I fault-tolerant SMC (``iifc``) and the standard SMC
(``smc``, the same law with lambda_hat = 1), pure numpy.

Contract: ``AttitudeController(params).update(t, q_wxyz, omega) -> ControlOutput``, one call per IMU
sample (event-driven: the control period is the IMU period). A repeated sample time returns the previous
output without stepping any state (lockstep re-sends); an older time raises ValueError.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.params import ParamError, ParamsBase
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.observer import IIObserver, ObserverGains, as_floats
from quad_ftc_control.smc import sliding_mode_law

Vec = NDArray[np.float64]
CONTROLLERS = ('iifc', 'smc')
REGRESSORS = ('commanded', 'actuator_model')
OBSERVER_BETAS = ('held_thrust', 'control_law')
SIGN_MODES = ('boundary_layer', 'sign')
QUATERNION_NORM_TOLERANCE = 1e-3   # |1 - ||q||| above this is rejected; within it q is normalised


def thrust_map(arm_length: float, yaw_coefficient: float) -> Vec:
    """The controller's model of L, eq. (3) (kept here: the controller must not import the simulator)."""
    l, e = arm_length, yaw_coefficient
    return np.array([[-l, -l, l, l], [-l, l, l, -l], [-e, e, -e, e]])


@dataclass(frozen=True)
class ControllerParams(ParamsBase):
    """Controller parameters; defaults are the paper's Section 4 values where it gives them."""

    WHAT = 'controller'

    controller: str = 'iifc'                        # 'iifc' (proposed) or 'smc' (standard SMC)
    inertia: tuple = (1.34e-2, 1.31e-2, 2.54e-2)    # model J diagonal [kg m^2]
    arm_length: float = 0.225                       # model l [m]
    yaw_coefficient: float = 0.25                   # model epsilon [m]
    k_s: tuple = (2.2, 2.5, 4.0)                    # K_s diagonal [1/s], eq. (52)
    gamma_s: tuple = (1.86, 1.86, 3.05)             # Gamma diagonal [N m s/rad], eq. (58)
    rho0: float = 0.40                              # rho_0 [N m], eq. (58)
    sign_mode: str = 'boundary_layer'               # 'sign' (discontinuous) or 'boundary_layer'
    boundary_layer_width: float = 0.05              # phi in sat(s/phi) [rad/s]
    collective_thrust: float = 1.5 * 9.81           # T: hover of a 1.5 kg vehicle [N]
    thrust_min: float = 0.0                         # lower rotor limit used by the allocation [N]
    thrust_max: float = 8.0                         # upper rotor limit used by the allocation [N]
    q_desired_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)    # q_d (Section 4: [1 0 0 0])
    omega_desired: tuple = (0.0, 0.0, 0.0)          # omega_d in {B_d} [rad/s] (constant)
    observer_gamma: float = 1.0                     # gamma (Section 4)
    observer_c: float = 2.5                         # c (Section 4)
    observer_p: float = 1.0                         # p (Section 4)
    observer_m: float = 50.0                        # m (Section 4)
    observer_r0: float = 1.0                        # r(0)
    observer_r_max: float = 1e6                     # cap on r
    observer_null_leakage: float = 0.0              # leakage toward 1 along null(L F) [1/s]; 0 = paper
    observer_beta: str = 'held_thrust'              # beta of eqs. (29)-(32): 'held_thrust' (the sampled
                                                    #   law's held F: Delta = 0, r = 1) or 'control_law'
                                                    #   (through u(omega, X) of (58)-(59), as printed:
                                                    #   Delta, r and omega_hat act); docs/observer.md
    observer_regressor: str = 'commanded'           # thrust in Phi = J^-1 L diag(f): 'commanded' (the
                                                    #   held command, the paper's F) or 'actuator_model'
    actuator_time_constant: float = 0.0             # model rotor lag (spin-up) for 'actuator_model' [s]
    actuator_time_constant_down: float = -1.0       # model spin-down lag [s]; < 0 = same as spin-up
    actuator_delay_steps: int = 0                   # model transport delay, control periods
    lambda_hat_min: float = 0.05                    # lower bound of the observer's projection box for
                                                    #   lambda_hat (holding every admissible lambda in
                                                    #   (0, 1]); also guards the allocation's division
    lambda_hat_max: float = 2.0                     # upper bound of that box

    def validate(self) -> None:
        def need(ok: bool, name: str, accepted: str) -> None:
            if not ok:
                raise ParamError(f'controller: {name}={getattr(self, name)!r} is invalid; '
                                           f'accepted: {accepted}')
        need(self.controller in CONTROLLERS, 'controller', ' | '.join(CONTROLLERS))
        need(self.sign_mode in SIGN_MODES, 'sign_mode', ' | '.join(SIGN_MODES))
        need(all(j > 0 for j in self.inertia), 'inertia', 'three positive moments of inertia [kg m^2]')
        need(self.arm_length > 0, 'arm_length', '> 0 m')
        need(self.yaw_coefficient > 0, 'yaw_coefficient', '> 0 m')
        need(all(k > 0 for k in self.k_s), 'k_s', 'three gains > 0')
        need(all(g > 0 for g in self.gamma_s), 'gamma_s', 'three gains > 0')
        need(self.rho0 >= 0, 'rho0', '>= 0 N m')
        need(self.boundary_layer_width > 0, 'boundary_layer_width', '> 0 rad/s')
        need(self.thrust_min >= 0, 'thrust_min', '>= 0 N')
        need(self.thrust_max > self.thrust_min, 'thrust_max', f'> thrust_min = {self.thrust_min} N')
        need(4 * self.thrust_min <= self.collective_thrust <= 4 * self.thrust_max, 'collective_thrust',
             'within [4 thrust_min, 4 thrust_max] N')
        need(abs(math.sqrt(sum(x * x for x in self.q_desired_wxyz)) - 1) < 1e-6, 'q_desired_wxyz',
             'a unit quaternion [w, x, y, z]')
        need(self.observer_gamma > 0, 'observer_gamma', '> 0')
        need(self.observer_c >= 1.5 / self.observer_gamma, 'observer_c', '>= 3 / (2 gamma) (Theorem 1)')
        need(self.observer_p > 0, 'observer_p', '> 0')
        need(self.observer_m > 0, 'observer_m', '> 0')
        need(1 <= self.observer_r0 <= self.observer_r_max, 'observer_r0', '1 <= r0 <= observer_r_max')
        need(self.observer_null_leakage >= 0, 'observer_null_leakage', '>= 0 1/s')
        need(self.observer_regressor in REGRESSORS, 'observer_regressor', ' | '.join(REGRESSORS))
        need(self.observer_beta in OBSERVER_BETAS, 'observer_beta', ' | '.join(OBSERVER_BETAS))
        # the control-law observer differentiates the law in omega (below eq. 37: F continuously
        # differentiable); sign() makes B jump and the bound ||Delta_bar|| infinite
        need(self.observer_beta != 'control_law' or self.sign_mode == 'boundary_layer', 'observer_beta',
             "'held_thrust' with sign_mode 'sign' ('control_law' needs sign_mode 'boundary_layer')")
        need(self.actuator_time_constant >= 0, 'actuator_time_constant', '>= 0 s')
        need(self.actuator_time_constant_down < 0 or self.actuator_time_constant > 0,
             'actuator_time_constant_down', '< 0 (same as spin-up), or > 0 with actuator_time_constant > 0')
        need(isinstance(self.actuator_delay_steps, int) and 0 <= self.actuator_delay_steps <= 100,
             'actuator_delay_steps', 'an integer in [0, 100]')
        need(0 < self.lambda_hat_min <= 1 <= self.lambda_hat_max, 'lambda_hat_min',
             '0 < lambda_hat_min <= 1 <= lambda_hat_max')


class ControlOutput(NamedTuple):
    t: float                # sample time answered [s]
    thrust: Vec             # rotor thrust commands (4,) [N]
    torque: Vec             # desired torque of eq. (58) (3,) [N m]
    e_q_wxyz: Vec           # attitude error quaternion eq. (12) (4,)
    omega_tilde: Vec        # eq. (15) (3,) [rad/s]
    s: Vec                  # sliding variable eq. (52) (3,) [rad/s]
    lambda_hat: Vec         # effectiveness estimate (4,) (ones for smc)
    r: float                # dynamic scaling (1 for smc)
    e_omega: Vec            # omega_hat - omega (3,) [rad/s] (zeros for smc)
    fault_torque: Vec       # L diag(f) lambda_hat over the last interval (3,) [N m]
    saturated: bool         # the rotor limits changed the torque


def validate_measurement(q_wxyz, omega) -> tuple[list, list]:
    """Check an IMU sample; returns (unit q, omega) as lists of floats or raises ValueError saying what
    is wrong."""
    if len(q_wxyz) != 4 or len(omega) != 3:
        raise ValueError(f'expected q of 4 and omega of 3 numbers, got {len(q_wxyz)} and {len(omega)}')
    q0, q1, q2, q3 = as_floats(q_wxyz)
    w = as_floats(omega)
    isfinite = math.isfinite
    if not (isfinite(q0) and isfinite(q1) and isfinite(q2) and isfinite(q3)
            and isfinite(w[0]) and isfinite(w[1]) and isfinite(w[2])):
        raise ValueError('non-finite value in the IMU sample')
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if abs(n - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f'quaternion norm {n:.6f} is outside 1 +/- {QUATERNION_NORM_TOLERANCE}')
    return [q0 / n, q1 / n, q2 / n, q3 / n], w


class AttitudeController:
    def __init__(self, params: ControllerParams = ControllerParams()):
        self.params = params
        self.inertia = np.array(params.inertia)
        self.L = thrust_map(params.arm_length, params.yaw_coefficient)
        self._L_dot = self.L.dot        # L @ x, the same BLAS gemv call, without the operator's dispatch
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
        self._inertia = self.inertia.tolist()
        self._k_s = self.k_s.tolist()
        self._gamma_s = self.gamma_s.tolist()
        self.use_observer = params.controller == 'iifc'
        gains = ObserverGains(params.observer_gamma, params.observer_c, params.observer_p, params.observer_m,
                              params.observer_r0, params.observer_r_max, params.observer_null_leakage,
                              params.lambda_hat_min, params.lambda_hat_max)
        if params.observer_beta == 'control_law' and self.use_observer:
            from quad_ftc_control.observer_control_law import ControlLaw, ControlLawObserver
            self.observer = ControlLawObserver(ControlLaw(params), gains, diagnostics=False)
            self._observe = self.observer._update                       # (omega, q, h, thrust)
        else:
            self.observer = IIObserver(self.inertia, self.L, gains)
            held = self.observer._update
            self._observe = lambda w, q, h, f: held(w, h, f[0], f[1], f[2], f[3])
        self._last: ControlOutput | None = None
        self.actuator_model = ActuatorModel(params) if params.observer_regressor == 'actuator_model' else None

    def update(self, t: float, q_wxyz, omega) -> ControlOutput:
        q, w = validate_measurement(q_wxyz, omega)
        last = self._last
        if last is not None:
            if t == last.t:
                return last
            if t < last.t:
                raise ValueError(f'sample time {t} s is older than the last one {last.t} s')
        p = self.params
        obs = self.observer
        if self.use_observer:
            if last is None:
                obs.reset(w, q)
            else:
                h = t - last.t
                # thrust the rotors produced over the last interval, as the regressor sees it
                f_interval = (as_floats(last.thrust) if self.actuator_model is None
                              else self.actuator_model._advance(h))
                self._observe(w, q, h, f_interval)
            l0, l1, l2, l3 = obs._lambda_list
        else:
            l0 = l1 = l2 = l3 = 1.0
        e, w_tilde, s, tau = sliding_mode_law(
            q, w, self._q_desired, self._omega_desired, self._omega_desired_dot,
            self._inertia, self._k_s, self._gamma_s, p.rho0, p.sign_mode, p.boundary_layer_width)
        # np.clip(lambda_hat, lambda_hat_min, lambda_hat_max), written out: guards the division
        lo, hi = p.lambda_hat_min, p.lambda_hat_max
        a0 = lo if lo > l0 else l0
        a1 = lo if lo > l1 else l1
        a2 = lo if lo > l2 else l2
        a3 = lo if lo > l3 else l3
        f, saturated = self.allocator._allocate(
            tau[0], tau[1], tau[2], p.collective_thrust,
            hi if hi < a0 else a0, hi if hi < a1 else a1, hi if hi < a2 else a2, hi if hi < a3 else a3)
        if self.actuator_model is not None:
            self.actuator_model._command(f)
        if self.use_observer and last is not None:
            # L diag(f) lambda_hat over the interval just ended, and e_omega = omega_hat - omega
            g, wh, wo = f_interval, obs._omega_hat_list, obs._omega_list
            r = obs.r
            vals = [g[0] * l0, g[1] * l1, g[2] * l2, g[3] * l3, *f, *tau, *e, *w_tilde, *s,
                    l0, l1, l2, l3, wh[0] - wo[0], wh[1] - wo[1], wh[2] - wo[2]]
        else:
            # L (f * lambda_hat): lambda_hat = 1 for smc, and after the observer's reset for iifc
            r = 1.0
            vals = [f[0] * l0, f[1] * l1, f[2] * l2, f[3] * l3, *f, *tau, *e, *w_tilde, *s,
                    l0, l1, l2, l3, 0.0, 0.0, 0.0]
        # one array for all the vector fields, each field a slice of it (one numpy call instead of eight;
        # the slices do not overlap, so each field is still a separate (n,) float64 array)
        a = np.array(vals)
        out = ControlOutput(t, a[4:8], a[8:11], a[11:15], a[15:18], a[18:21], a[21:25], r, a[25:28],
                            self._L_dot(a[0:4]), saturated)
        self._last = out
        return out


class ActuatorModel:
    """The controller's model of what the rotors actually produce (issue: observer on a lagging rig).

    Commands act ``actuator_delay_steps`` control periods late and each rotor follows its command
    through a first-order lag of ``actuator_time_constant``. :meth:`advance` returns the mean modelled
    thrust over the interval just ended (the regressor held over that interval) and moves the state on.
    The state is kept in plain-float lists; ``pending``, ``acting`` and ``thrust`` read it as arrays.
    """

    def __init__(self, params: ControllerParams):
        initial = [0.25 * params.collective_thrust] * 4
        self.tau_up = params.actuator_time_constant
        self.tau_down = (params.actuator_time_constant_down if params.actuator_time_constant_down > 0
                         else self.tau_up)
        self._pending = [list(initial) for _ in range(params.actuator_delay_steps)]
        self._acting = list(initial)    # command acting on the rotors over the current interval
        self._thrust = list(initial)    # modelled rotor thrust at the current sample
        self._lag_of: dict = {}         # (h, tau_up, tau_down) -> lag factors, see _lag_factors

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
        self._command(np.array(thrust_cmd, dtype=float).tolist())

    def _command(self, f: list) -> None:
        self._pending.append(f)
        self._acting = self._pending.pop(0)

    def advance(self, h: float) -> Vec:
        return np.array(self._advance(h))

    def _lag_factors(self, h: float) -> tuple:
        """Per spin direction (up, down): (exp(-h / tau), tau / h, 1 - exp(-h / tau)), with numpy's exp
        as in the array form. Cached per h: t_k+1 - t_k takes only a few distinct values (rounding)."""
        key = (h, self.tau_up, self.tau_down)
        factors = self._lag_of.get(key)
        if factors is None:
            tau = np.array([self.tau_up, self.tau_down])
            decay = np.exp(-h / tau)
            ratio = tau / h
            d_up, d_down = decay.tolist()
            r_up, r_down = ratio.tolist()
            factors = ((d_up, r_up, (1.0 - decay[0]).item()), (d_down, r_down, (1.0 - decay[1]).item()))
            if len(self._lag_of) >= 256:
                self._lag_of.clear()
            self._lag_of[key] = factors
        return factors

    def _advance(self, h: float) -> list:
        """:meth:`advance` on plain floats; returns the mean thrust as a list."""
        c, f0 = self._acting, self._thrust
        if self.tau_up == 0.0:
            self._thrust = list(c)
            return c
        # the plant picks spin-up or spin-down per rotor at each of its sub-steps; the model picks it
        # once per control interval (exact unless a rotor crosses its command inside the interval)
        up, down = self._lag_factors(h)
        mean = []
        thrust = []
        for ci, fi in zip(c, f0):
            decay, ratio, one_minus_decay = up if ci >= fi else down
            mean.append(ci + (fi - ci) * ratio * one_minus_decay)
            thrust.append(ci + (fi - ci) * decay)
        self._thrust = thrust
        return mean
