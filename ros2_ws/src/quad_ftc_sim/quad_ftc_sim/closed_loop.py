"""Headless closed loop: the same plant and controller cores as the ROS lockstep path, with no ROS.

Step k (t_k = k / control_rate): the plant is sampled (IMU), the controller answers, the plant holds
that command for one control period. This is exactly the lockstep protocol of the nodes, so both
paths compute the same flight. The controller is duck-typed (``update(t, q_wxyz, omega)`` returning an
object with ``thrust``): the simulator never imports the controller package.
"""
from __future__ import annotations

import numpy as np


def run_closed_loop(plant, controller, duration: float, control_rate: float, record_every: int = 1) -> dict:
    """Run for ``duration`` [s]; returns arrays sampled every ``record_every`` control steps:
    t, q_wxyz (true), omega (true), imu_q_wxyz, imu_omega, thrust_cmd, rotor_thrust, and from the controller
    output every field that is an array or float (prefixed ``ctrl_``)."""
    period = 1.0 / control_rate
    n_steps = int(round(duration * control_rate))
    rows: dict[str, list] = {}

    def rec(key, value):
        rows.setdefault(key, []).append(value)

    for k in range(n_steps + 1):
        sample = plant.measure(period)
        out = controller.update(sample.t, sample.q_wxyz, sample.omega)
        if k % record_every == 0:
            rec('t', sample.t)
            rec('q_wxyz', plant.q_wxyz)
            rec('omega', plant.omega)
            rec('imu_q_wxyz', sample.q_wxyz)
            rec('imu_omega', sample.omega)
            rec('thrust_cmd', np.asarray(out.thrust, dtype=float))
            rec('rotor_thrust', plant.rotor_thrust)
            for name, value in out._asdict().items():
                if name not in ('t', 'thrust'):
                    rec('ctrl_' + name, value)
        if k < n_steps:
            plant.step(out.thrust, period)
    return {k: np.asarray(v) for k, v in rows.items()}
