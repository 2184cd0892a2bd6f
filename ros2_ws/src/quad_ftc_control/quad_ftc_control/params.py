"""The controller's parameters and the model constants every part of the package shares (pure).

The controllers, the observers and the control law read their parameters from here, so none of
them has to import another to get at them: :class:`ControllerParams` and :data:`LAWS`, the two
laws of :class:`quad_ftc_control.controller.AttitudeController`. The controller names one selects
(``iifc``, ``smc``, ``pid``, ...) are the registry's (:func:`quad_ftc_control.registry.names`). The
thrust map L of eq. (3) is :func:`quad_ftc_common.rotor_geometry.thrust_map`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.params import ParamError
from quad_ftc_control.reference import ReferenceParams

Vec = NDArray[np.float64]
LAWS = ('iifc', 'smc')  # the proposed I&I fault-tolerant SMC and the standard SMC
REGRESSORS = ('commanded', 'actuator_model')
OBSERVER_BETAS = ('held_thrust', 'control_law')
SIGN_MODES = ('boundary_layer', 'sign')


@dataclass(frozen=True)
class ControllerParams(ReferenceParams):
    """Controller parameters; defaults are the paper's Section 4 values where it gives them. The
    reference q_d(t) the law tracks: ReferenceParams' fields about ``q_desired_wxyz``."""

    WHAT = 'controller'

    controller: str = 'iifc'  # the law: 'iifc' (observer) or 'smc' (lambda_hat = 1); set by
    #   the registration (iifc, iifc_control_law, smc), not a node parameter
    inertia: tuple = (1.34e-2, 1.31e-2, 2.54e-2)  # model J diagonal [kg m^2]
    arm_length: float = 0.225  # model l [m]
    yaw_coefficient: float = 0.25  # model epsilon [m]
    k_s: tuple = (2.2, 2.5, 4.0)  # K_s diagonal [1/s], eq. (52)
    gamma_s: tuple = (1.86, 1.86, 3.05)  # Gamma diagonal [N m s/rad], eq. (58)
    rho0: float = 0.40  # rho_0 [N m], eq. (58)
    sign_mode: str = 'boundary_layer'  # 'sign' (discontinuous) or 'boundary_layer'
    boundary_layer_width: float = 0.05  # phi in sat(s/phi) [rad/s]
    collective_thrust: float = 1.5 * 9.81  # T: hover of a 1.5 kg vehicle [N]
    thrust_min: float = 0.0  # lower rotor limit used by the allocation [N]
    thrust_max: float = 8.0  # upper rotor limit used by the allocation [N]
    q_desired_wxyz: tuple = (1.0, 0.0, 0.0, 0.0)  # q_d (Section 4: [1 0 0 0])
    omega_desired: tuple = (0.0, 0.0, 0.0)  # omega_d in {B_d} [rad/s] with reference_kind
    #   'constant' (then held with q_d; a moving q_d sets its own omega_d)
    observer_gamma: float = 1.0  # gamma (Section 4)
    observer_c: float = 2.5  # c (Section 4)
    observer_p: float = 1.0  # p (Section 4)
    observer_m: float = 50.0  # m (Section 4)
    observer_r0: float = 1.0  # r(0)
    observer_r_max: float = 1e6  # cap on r
    observer_null_leakage: float = 0.0  # leakage toward 1 along null(L F) [1/s];
    #   0 = paper
    observer_beta: str = 'held_thrust'  # beta of eqs. (29)-(32): 'held_thrust' (the
    #   sampled law's held F: Delta = 0, r = 1) or
    #   'control_law' (through u(omega, X) of
    #   (58)-(59), as printed: Delta, r and
    #   omega_hat act); docs/observer.md
    observer_regressor: str = 'commanded'  # thrust in Phi = J^-1 L diag(f): 'commanded'
    #   (the held command, the paper's F) or
    #   'actuator_model'
    actuator_time_constant: float = 0.0  # model rotor lag (spin-up) for
    #   'actuator_model' [s]
    actuator_time_constant_down: float = -1.0  # model spin-down lag [s]; < 0 = same as
    #   spin-up
    actuator_delay_steps: int = 0  # model transport delay, control periods
    lambda_hat_min: float = 0.05  # lower bound of the observer's projection box
    #   for lambda_hat (holding every admissible
    #   lambda in (0, 1]); also guards the
    #   allocation's division
    lambda_hat_max: float = 2.0  # upper bound of that box

    def validate(self) -> None:
        self._validate_law()
        self._validate_observer()
        self.validate_reference()
        # a moving reference has its own omega_d (consistent with q_d, eq. 11)
        self._need(
            self.reference_kind == 'constant' or not any(self.omega_desired),
            'omega_desired',
            "[0, 0, 0] unless reference_kind is 'constant' (the reference gives omega_d(t))",
        )

    def _need(self, ok: bool, name: str, accepted: str) -> None:
        requirement(self)(ok, name, accepted)

    def _validate_law(self) -> None:
        """The sliding-mode law, the model and the allocation."""
        need = self._need
        need(self.controller in LAWS, 'controller', ' | '.join(LAWS))
        need(self.sign_mode in SIGN_MODES, 'sign_mode', ' | '.join(SIGN_MODES))
        check_inertia(self, need)
        need(all(k > 0 for k in self.k_s), 'k_s', 'three gains > 0')
        need(all(g > 0 for g in self.gamma_s), 'gamma_s', 'three gains > 0')
        need(self.rho0 >= 0, 'rho0', '>= 0 N m')
        need(self.boundary_layer_width > 0, 'boundary_layer_width', '> 0 rad/s')
        check_vehicle_model(self, need)

    def _validate_observer(self) -> None:
        """The observer, its regressor's actuator model and the projection box."""
        need = self._need
        need(self.observer_gamma > 0, 'observer_gamma', '> 0')
        need(
            self.observer_c >= 1.5 / self.observer_gamma,
            'observer_c',
            '>= 3 / (2 gamma) (Theorem 1)',
        )
        need(self.observer_p > 0, 'observer_p', '> 0')
        need(self.observer_m > 0, 'observer_m', '> 0')
        need(
            1 <= self.observer_r0 <= self.observer_r_max,
            'observer_r0',
            '1 <= r0 <= observer_r_max',
        )
        need(self.observer_null_leakage >= 0, 'observer_null_leakage', '>= 0 1/s')
        need(self.observer_regressor in REGRESSORS, 'observer_regressor', ' | '.join(REGRESSORS))
        need(self.observer_beta in OBSERVER_BETAS, 'observer_beta', ' | '.join(OBSERVER_BETAS))
        # the control-law observer differentiates the law in omega (below eq. 37: F continuously
        # differentiable); sign() makes B jump and the bound ||Delta_bar|| infinite
        need(
            self.observer_beta != 'control_law' or self.sign_mode == 'boundary_layer',
            'observer_beta',
            "'held_thrust' with sign_mode 'sign' ('control_law' needs sign_mode 'boundary_layer')",
        )
        check_actuator_model(self, need)
        need(
            0 < self.lambda_hat_min <= 1 <= self.lambda_hat_max,
            'lambda_hat_min',
            '0 < lambda_hat_min <= 1 <= lambda_hat_max',
        )


def requirement(params):
    """``need(ok, name, accepted)`` for a params dataclass: a one-line ParamError naming the
    field, its value and what is accepted, unless ``ok``."""

    def need(ok: bool, name: str, accepted: str) -> None:
        if not ok:
            raise ParamError(
                f'{params.WHAT}: {name}={getattr(params, name)!r} is invalid; accepted: {accepted}'
            )

    return need


def check_inertia(params, need) -> None:
    """The model's J: three positive principal moments (the diagonal of eq. 1's J)."""
    need(
        all(j > 0 for j in params.inertia),
        'inertia',
        'three positive moments of inertia [kg m^2]',
    )


def check_actuator_model(params, need) -> None:
    """The first-order rotor model with delay that the iifc regressor and INDI share
    (:class:`quad_ftc_control.controller.ActuatorModel`): its lags and its delay."""
    need(params.actuator_time_constant >= 0, 'actuator_time_constant', '>= 0 s')
    need(
        params.actuator_time_constant_down < 0 or params.actuator_time_constant > 0,
        'actuator_time_constant_down',
        '< 0 (same as spin-up), or > 0 with actuator_time_constant > 0',
    )
    need(
        isinstance(params.actuator_delay_steps, int) and 0 <= params.actuator_delay_steps <= 100,
        'actuator_delay_steps',
        'an integer in [0, 100]',
    )


def check_vehicle_model(params, need) -> None:
    """The checks every controller's model of the vehicle shares: the arm length and yaw
    coefficient of L (eq. 3), the rotor limits of the allocation, the collective thrust within
    them, and a unit q_d."""
    need(params.arm_length > 0, 'arm_length', '> 0 m')
    need(params.yaw_coefficient > 0, 'yaw_coefficient', '> 0 m')
    need(params.thrust_min >= 0, 'thrust_min', '>= 0 N')
    need(
        params.thrust_max > params.thrust_min,
        'thrust_max',
        f'> thrust_min = {params.thrust_min} N',
    )
    need(
        4 * params.thrust_min <= params.collective_thrust <= 4 * params.thrust_max,
        'collective_thrust',
        'within [4 thrust_min, 4 thrust_max] N',
    )
    need(
        abs(math.sqrt(sum(x * x for x in params.q_desired_wxyz)) - 1) < 1e-6,
        'q_desired_wxyz',
        'a unit quaternion [w, x, y, z]',
    )
