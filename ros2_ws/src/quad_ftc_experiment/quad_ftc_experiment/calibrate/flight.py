"""A recorded flight as the calibration reads it: the samples and the commands on one grid of
control steps, the plant's configuration from the bag's own run configuration.

Timing (the lockstep protocol, docs/interfaces.md): sample k is measured at t_k = k / control_rate;
the command stamped t_k answers it and is held over [t_k, t_k+1) (after the plant's own transport
delay). ``rotors/state`` and ``ground_truth/odometry`` at t_k are the rotors' actual thrust and the
true state then. In a real-time run the command answering sample k acts one period later (the
plant's latch): the fitted delay then includes that period (:attr:`Flight.latch_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_ftc_experiment.calibrate.parameters import CalibrationError

REQUIRED = ('imu', 'rotors/thrust_cmd')
OPTIONAL = ('rotors/state', 'ground_truth/odometry')


@dataclass
class Flight:
    """Arrays on the grid k = 0..K-1 of control steps (all stamps matched exactly)."""

    path: str
    control_rate: float  # [Hz]
    plant: dict  # the bag's plant parameters (PlantParams fields)
    schedule_json: str  # the run's fault schedule (FaultSchedule.to_json)
    t: np.ndarray  # (K,) [s]
    imu_q: np.ndarray  # (K, 4) wxyz, measured
    imu_omega: np.ndarray  # (K, 3) [rad/s], measured
    cmd: np.ndarray  # (K, 4) [N], the controller's answer to sample k
    truth_q: np.ndarray | None = None  # (K, 4) wxyz
    truth_omega: np.ndarray | None = None  # (K, 3) [rad/s]
    rotor_thrust: np.ndarray | None = None  # (K, 4) [N], actual thrust at t_k
    latch_steps: int = 0  # 1 for a real-time run's latch

    @property
    def steps(self) -> int:
        return len(self.t)

    @property
    def sample_period(self) -> float:
        return 1.0 / self.control_rate

    def uses(self) -> list[str]:
        """The topics the fit reads."""
        return [
            *REQUIRED,
            *(['rotors/state'] if self.rotor_thrust is not None else []),
            *(['ground_truth/odometry'] if self.truth_q is not None else []),
        ]


def _on_grid(series, grid_ns: np.ndarray, fields: tuple) -> tuple | None:
    """The fields of ``series`` at the stamps ``grid_ns`` (the first message of each stamp: a
    re-sent sample repeats its values), or None when a stamp is missing."""
    stamps, first = np.unique(np.asarray(series.ns, dtype=np.int64), return_index=True)
    if len(stamps) == 0:
        return None
    pos = np.minimum(np.searchsorted(stamps, grid_ns), len(stamps) - 1)
    if np.any(stamps[pos] != grid_ns):
        return None
    idx = first[pos]
    return tuple(np.asarray(getattr(series, f), dtype=float)[idx] for f in fields)


def _configuration(run, path) -> tuple[float, dict, str, int]:
    from quad_ftc_common.params import as_mapping
    from quad_ftc_experiment.config.scenario import core_parameters

    info = run.run_info
    if info is None or 'parameters' not in info:
        raise CalibrationError(f'{path}: the bag carries no run configuration (run_info)')
    params = info['parameters']
    try:
        plant_params, _, schedule = core_parameters(params)
    except (KeyError, ValueError) as exc:
        raise CalibrationError(f'{path}: its run configuration does not load ({exc})') from None
    rate = float(params['plant']['control_rate'])
    latch = 1 if info.get('mode') == 'realtime' else 0
    return rate, as_mapping(plant_params), schedule.to_json(), latch


def load_flight(path, ignore: tuple = ()) -> Flight:
    """The flight of the bag at ``path``; ``ignore``: optional topics not to use. CalibrationError
    for a bag without the topics the fit needs or without its run configuration."""
    from quad_ftc_experiment.bags.reader import load_run

    if not Path(path).exists():
        raise CalibrationError(f'{path}: no such bag')
    try:
        run = load_run(path)
    except Exception as exc:  # noqa: BLE001 - whatever the reader says, it is not a usable bag
        raise CalibrationError(f'{path}: not a readable bag ({type(exc).__name__}: {exc})')
    missing = [t for t in REQUIRED if len(run[t]) == 0]
    if missing:
        raise CalibrationError(f'{path}: the fit needs {" and ".join(missing)}; the bag has none')
    rate, plant, schedule, latch = _configuration(run, path)
    cmd_ns = np.unique(np.asarray(run.thrust_cmd.ns, dtype=np.int64))
    period_ns = round(1e9 / rate)
    k = np.round(cmd_ns / period_ns).astype(np.int64)
    k = k[np.abs(k * period_ns - cmd_ns) == 0]
    grid = np.arange(0, int(k.max()) + 1 if len(k) else 0, dtype=np.int64) * period_ns
    imu = _on_grid(run.imu, grid, ('q_wxyz', 'omega'))
    cmd = _on_grid(run.thrust_cmd, grid, ('thrust',))
    if imu is None or cmd is None or len(grid) < 10:
        raise CalibrationError(
            f'{path}: imu and rotors/thrust_cmd do not cover the control steps 0..K at '
            f'{rate:g} Hz without a gap (a lockstep run has one of each per step)'
        )
    flight = Flight(str(path), rate, plant, schedule, grid / 1e9, *imu, cmd[0], latch_steps=latch)
    if 'ground_truth/odometry' not in ignore and len(run.truth):
        truth = _on_grid(run.truth, grid, ('q_wxyz', 'omega'))
        if truth is not None:
            flight.truth_q, flight.truth_omega = truth
    if 'rotors/state' not in ignore and len(run.rotors):
        rotors = _on_grid(run.rotors, grid, ('thrust',))
        if rotors is not None:
            flight.rotor_thrust = rotors[0]
    return flight
