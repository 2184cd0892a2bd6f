"""The registrations of this package's controllers; ``setup.py`` lists each under the entry-point
group ``quad_ftc_hils.controllers`` (:mod:`quad_ftc_control.registry`), as any other package
would.

* ``iifc``: the paper's I&I observer-based fault-tolerant SMC, the held-thrust observer
  (docs/observer.md sections 1-7);
* ``iifc_control_law``: the same with the observer as printed (beta through the continuous-time
  law, ``observer_beta: control_law``; docs/observer.md section 8);
* ``smc``: the standard sliding-mode controller, the same law with lambda-hat = 1;
* ``pid``: PX4's attitude P and rate PID cascade (:mod:`quad_ftc_control.baselines.pid`);
* ``indi``: incremental nonlinear dynamic inversion (:mod:`quad_ftc_control.baselines.indi`);
* ``oracle``: the paper's law with the true lambda, an upper bound (:mod:`quad_ftc_control.
  oracle`).
"""

from __future__ import annotations

from quad_ftc_control.baselines.indi import INDIController, INDIParams
from quad_ftc_control.baselines.pid import PIDController, PIDParams
from quad_ftc_control.controller import AttitudeController
from quad_ftc_control.oracle import OracleController
from quad_ftc_control.params import ControllerParams
from quad_ftc_control.plugin import Registration

PACKAGE = 'quad_ftc_control'
# telemetry of the sliding-mode law (control/*) and of the observer (observer/*)
LAW_TELEMETRY = ('e_q_wxyz', 'omega_tilde', 's', 'torque')
OBSERVER_TELEMETRY = ('lambda_hat', 'e_omega', 'r', 'fault_torque')

IIFC = Registration(
    name='iifc',
    core=AttitudeController,
    params=ControllerParams,
    telemetry=LAW_TELEMETRY + OBSERVER_TELEMETRY,
    params_file='controller.yaml',
    package=PACKAGE,
    preset={'controller': 'iifc'},
    description="the paper's I&I observer-based fault-tolerant SMC (held-thrust observer)",
)
IIFC_CONTROL_LAW = Registration(
    name='iifc_control_law',
    core=AttitudeController,
    params=ControllerParams,
    telemetry=LAW_TELEMETRY + OBSERVER_TELEMETRY,
    params_file='controller.yaml',
    package=PACKAGE,
    preset={'controller': 'iifc', 'observer_beta': 'control_law'},
    description='iifc with the observer as printed (beta through the control law)',
)
SMC = Registration(
    name='smc',
    core=AttitudeController,
    params=ControllerParams,
    telemetry=LAW_TELEMETRY,
    params_file='controller.yaml',
    package=PACKAGE,
    preset={'controller': 'smc'},
    description='the standard sliding-mode controller (lambda-hat = 1)',
)
PID = Registration(
    name='pid',
    core=PIDController,
    params=PIDParams,
    telemetry=PIDController.TELEMETRY,
    params_file='controller_pid.yaml',
    package=PACKAGE,
    description="PX4's attitude P and rate PID cascade, PX4's default gains (no lambda)",
)
INDI = Registration(
    name='indi',
    core=INDIController,
    params=INDIParams,
    telemetry=INDIController.TELEMETRY,
    params_file='controller_indi.yaml',
    package=PACKAGE,
    description='incremental nonlinear dynamic inversion (no lambda)',
)
ORACLE = Registration(
    name='oracle',
    core=OracleController,
    params=ControllerParams,
    telemetry=OracleController.TELEMETRY,
    params_file='controller.yaml',
    package=PACKAGE,
    description="the paper's law with the TRUE lambda: an upper bound on estimating lambda, "
    'not a flyable controller',
)
