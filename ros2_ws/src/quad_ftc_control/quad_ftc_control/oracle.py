"""The ``oracle`` reference: the paper's sliding-mode law and allocation with the TRUE rotor
effectiveness lambda in place of the observer's lambda-hat (pure).

This is an upper bound, not a controller one could fly: no vehicle knows lambda. It shows what the
paper's law achieves when the estimate is perfect and instantaneous, so the gap between ``iifc``
and ``oracle`` is what estimating lambda costs. It bounds what a lambda estimate can do against a
loss of effectiveness only: it knows nothing else, so an unmodelled torque (the rig's CoG offset),
which iifc's estimate absorbs as lost effectiveness, leaves it the boundary-layer offset of the SMC
(docs/results.md, section 6).

Per sample: the law of eqs. (12), (15), (52), (56), (58)
(:func:`quad_ftc_control.smc.sliding_mode_law`, with the reference q_d(t) of
:mod:`quad_ftc_control.reference` when it moves) gives the desired torque tau, and the allocation
(:class:`quad_ftc_control.allocation.Allocator`) solves L diag(lambda) f = tau with the collective
thrust T, lambda clipped to [lambda_hat_min, lambda_hat_max] as iifc clips lambda-hat (the guard
of the division f_i = u_i / lambda_i). It is what :class:`quad_ftc_control.controller.
AttitudeController` computes for ``iifc`` with lambda-hat replaced by lambda.

lambda comes from :meth:`OracleController.set_true_lambda`, the value in force from the next
sample on (1 for every rotor until the first call): the controller node calls it with each
``fault/lambda`` message (the injector's ground truth, sampled at its ``publish_rate``, so after a
fault onset the node's oracle keeps the old value until the next message arrives), the headless
closed loop with the plant's lambda at each sample time (exact).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_ftc_common.rotor_geometry import thrust_map
from quad_ftc_control.allocation import Allocator
from quad_ftc_control.controller import validate_measurement
from quad_ftc_control.params import ControllerParams
from quad_ftc_control.reference import AttitudeReference
from quad_ftc_control.smc import sliding_mode_law

Vec = NDArray[np.float64]


class OracleOutput(NamedTuple):
    t: float  # sample time answered [s]
    thrust: Vec  # rotor thrust commands (4,) [N]
    torque: Vec  # desired torque of eq. (58) (3,) [N m]
    e_q_wxyz: Vec  # attitude error quaternion eq. (12) (4,)
    omega_tilde: Vec  # eq. (15) (3,) [rad/s]
    s: Vec  # sliding variable eq. (52) (3,) [rad/s]
    lambda_true: Vec  # the true lambda the allocation used, before the clip (4,)
    saturated: bool  # the rotor limits changed the torque


class OracleController:
    """The ``oracle`` of the module docstring. ``params``: ControllerParams, of which it uses the
    law's and the allocation's fields (the observer's are ignored)."""

    TELEMETRY = ('e_q_wxyz', 'omega_tilde', 's', 'torque')

    def __init__(self, params: ControllerParams = ControllerParams()):
        self.params = params
        self.allocator = Allocator(
            thrust_map(params.arm_length, params.yaw_coefficient),
            params.thrust_min,
            params.thrust_max,
        )
        q_d = np.array(params.q_desired_wxyz) / np.linalg.norm(params.q_desired_wxyz)
        self._q_desired = q_d.tolist()
        self._omega_desired = list(map(float, params.omega_desired))
        self._omega_desired_dot = (0.0, 0.0, 0.0)  # omega_d is constant
        # a moving q_d(t) (None: the constant q_d and omega_d above), as AttitudeController
        self.reference = (
            None
            if params.reference_kind == 'constant'
            else AttitudeReference(params, params.q_desired_wxyz)
        )
        self._inertia = list(map(float, params.inertia))
        self._k_s = list(map(float, params.k_s))
        self._gamma_s = list(map(float, params.gamma_s))
        self._lambda = [1.0, 1.0, 1.0, 1.0]
        self._last: OracleOutput | None = None

    def set_true_lambda(self, lam) -> None:
        """The plant's true lambda (4 values) in force from the next sample on; ValueError for
        anything but 4 finite numbers."""
        values = [float(x) for x in lam]
        if len(values) != 4 or not all(math.isfinite(x) for x in values):
            raise ValueError(f'true lambda must be 4 finite numbers, got {lam!r}')
        self._lambda = values

    def update(self, t: float, q_wxyz, omega) -> OracleOutput:
        q, w = validate_measurement(q_wxyz, omega)
        last = self._last
        if last is not None:
            if t == last.t:
                return last
            if t < last.t:
                raise ValueError(f'sample time {t} s is older than the last one {last.t} s')
        p = self.params
        if self.reference is not None:
            ref = self.reference.at(t)
            self._q_desired, self._omega_desired, self._omega_desired_dot = ref
        e, w_tilde, s, tau = sliding_mode_law(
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
        lam = self._lambda
        lo, hi = p.lambda_hat_min, p.lambda_hat_max
        clipped = [min(hi, max(lo, x)) for x in lam]
        f0, f1, f2, f3, saturated, _ = self.allocator.allocate_floats(
            tau[0], tau[1], tau[2], p.collective_thrust, *clipped
        )
        # one array for the vector fields, each field a slice of it
        a = np.array([f0, f1, f2, f3, *tau, *e, *w_tilde, *s, *lam])
        out = OracleOutput(t, a[0:4], a[4:7], a[7:11], a[11:14], a[14:17], a[17:21], saturated)
        self._last = out
        return out
