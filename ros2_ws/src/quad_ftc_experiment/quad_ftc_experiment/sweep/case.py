"""One sweep case: fly it (headless, or through the node processes), measure it, return its row.

:func:`run_case` is what a Dask worker executes; it never raises: a case that fails becomes a row
with status ``error`` and the exception's message. :func:`flight_metrics` is pure (numpy arrays in,
a dict out) and is the one definition of a case's metrics for both paths:

* the attitude error from the **ground truth** (the plant's true attitude, not the noisy IMU):
  e = q_d^-1 (x) q_true (eq. 12), its angle 2 acos|e0| [deg];
* ``max_error_deg``: the largest error angle from the first fault onset to the end;
* ``recovery_time_s``: from the last fault onset until the error angle is inside the success band
  for good (to the end of the flight; ``inf`` if it is outside at the end, 0 if it never leaves);
* ``saturated_fraction``: the share of control steps from the first fault onset on in which at
  least one rotor's command sits at a thrust limit of the plant (``thrust_min`` or ``thrust_max``);
* ``pre_fault_error_deg``: the largest error angle before the first fault (a limit cycle of a
  mismatched actuator model shows here); ``final_error_deg``: the error angle at the last sample;
* the Table 1 rows of :func:`quad_ftc_experiment.analysis.metrics.table1_from_quat` (its windows:
  MAX offset until the next fault, regulating time in 1 deg with a 10 s horizon, RMS over
  fault + 5 .. 35 s cut at the next fault and at the end of the flight) as ``max_offset_<k>_deg``,
  ``regulating_time_<k>_s``, ``rms_<k>_deg`` for fault k = 1, 2;
* status ``diverged`` when the error angle reaches ``divergence_deg`` or the state is not finite,
  else ``ok``; ``success`` = ok, max error below ``max_error_deg`` and recovery within
  ``recovery_within_s``.
"""

from __future__ import annotations

import math
from pathlib import Path
import shutil
import time
import traceback

import numpy as np

from quad_ftc_experiment.analysis import metrics

# [N] a command this close to a limit is at the limit (the allocation clips)
THRUST_LIMIT_TOLERANCE = 1e-9
THROUGH_ROS_LINK_REFUSAL = (
    'a spec with a link block flies headless only: the launcher does not start the link node '
    'for a sweep case yet (drop --through-ros)'
)


def column_names(metric_names: list, n_faults: int) -> list[str]:
    """The metric columns of a row, in order, for the kept ``metric_names`` and the number of
    faults."""
    cols = [
        m
        for m in (
            'max_error_deg',
            'recovery_time_s',
            'saturated_fraction',
            'pre_fault_error_deg',
            'final_error_deg',
        )
        if m in metric_names
    ]
    if 'table1' in metric_names:
        for k in range(1, n_faults + 1):
            cols += [f'max_offset_{k}_deg', f'regulating_time_{k}_s', f'rms_{k}_deg']
    return cols


def flight_metrics(
    t,
    q_true_wxyz,
    q_desired_wxyz,
    t_cmd,
    thrust_cmd,
    thrust_limits,
    fault_times,
    success: dict,
    metric_names: list,
) -> dict:
    """Metrics, status and success of one flight (see the module docstring).

    Parameters
    ----------
    t : (N,) s
        Sample times of the true attitude.
    q_true_wxyz : (N, 4)
        True attitude, body -> inertial.
    q_desired_wxyz : (4,) or (N, 4)
        The controller's q_d, or q_d(t) at the times t (a moving reference).
    t_cmd, thrust_cmd : (M,) s, (M, 4) N
        The controller's commands and their stamps.
    thrust_limits : (min, max) N
        The plant's rotor limits.
    fault_times : list of s
        Fault onsets, ascending.
    success : dict
        ``max_error_deg``, ``recovery_band_deg``, ``recovery_within_s``, ``divergence_deg``.
    metric_names : list of str
        The metric names kept (``quad_ftc_experiment.sweep.spec.METRICS``); the success inputs
        are computed regardless.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q_true_wxyz, dtype=float)
    finite = bool(np.all(np.isfinite(q))) and len(t) > 0
    e = metrics.error_quaternion_wxyz(q, q_desired_wxyz)
    angle = metrics.quat_error_angle_deg(e)
    first, last = fault_times[0], fault_times[-1]
    out: dict = {}
    out['max_error_deg'] = metrics.max_offset(t, angle, first)
    out['recovery_time_s'] = metrics.regulating_time(
        t, angle, last, band=success['recovery_band_deg']
    )
    lo, hi = thrust_limits
    cmd = np.asarray(thrust_cmd, dtype=float)
    after = np.asarray(t_cmd, dtype=float) >= first
    at_limit = (cmd <= lo + THRUST_LIMIT_TOLERANCE) | (cmd >= hi - THRUST_LIMIT_TOLERANCE)
    out['saturated_fraction'] = (
        float(np.mean(at_limit[after].any(axis=1))) if after.any() else math.nan
    )
    out['pre_fault_error_deg'] = float(np.max(angle[t < first])) if np.any(t < first) else math.nan
    out['final_error_deg'] = float(angle[-1]) if len(angle) else math.nan
    if 'table1' in metric_names:
        rows = {r.name: r.value for r in metrics.table1_from_quat(t, e, fault_times)}
        for k in range(1, len(fault_times) + 1):
            o = metrics.ordinal(k)
            out[f'max_offset_{k}_deg'] = rows[f'{o} MAX offset']
            out[f'regulating_time_{k}_s'] = rows[f'{o} Regulating time']
            out[f'rms_{k}_deg'] = rows[f'{o} RMS errors']
    peak = float(np.nanmax(angle)) if len(angle) and not np.all(np.isnan(angle)) else math.nan
    diverged = not finite or not math.isfinite(peak) or peak >= success['divergence_deg']
    row = {k: out[k] for k in column_names(metric_names, len(fault_times))}
    row['status'] = 'diverged' if diverged else 'ok'
    row['message'] = (
        'non-finite state'
        if diverged and not finite
        else f'error angle reached {peak:.1f} deg'
        if diverged
        else ''
    )
    row['success'] = bool(
        not diverged
        and out['max_error_deg'] < success['max_error_deg']
        and out['recovery_time_s'] <= success['recovery_within_s']
    )
    return row


def desired_attitude(controller_params: dict, t):
    """q_d (wxyz) the metrics measure the error from at the times ``t`` [s]: the controller's
    ``q_desired_wxyz`` (the paper's [1 0 0 0] for a core without that parameter), or q_d(t) of
    its moving reference (:func:`quad_ftc_experiment.analysis.metrics.desired_attitudes_wxyz`).
    """
    return metrics.desired_attitudes_wxyz(controller_params, t)


def fault_times(case: dict) -> list[float]:
    return sorted(
        {float(f['start']) for f in case['fault_schedule']['faults'] if f['pattern'] != 'none'}
    )


def case_link(case: dict):
    """None for a case without a link, else its (IMU direction, command direction) of
    quad_ftc_common.link, seeded from the case's seed by ``direction_seeds`` (the link node's
    streams: the same seed draws the same delays and losses there)."""
    if case.get('link') is None:
        return None
    from quad_ftc_common.link import DIRECTIONS, LinkDirection, LinkParams, direction_seeds

    seeds = direction_seeds(int(case['parameters']['plant']['seed']))
    return tuple(
        LinkDirection(LinkParams(**case['link'][prefix]), seed)
        for (prefix, *_), seed in zip(DIRECTIONS, seeds)
    )


def headless_flight(case: dict) -> tuple[dict, object]:
    """The case flown through the cores (quad_ftc_sim.closed_loop.run_closed_loop with the case's
    registered controller), the nodes' lockstep flight, over the case's link if it has one:
    ``(flight arrays, PlantParams)``. Raises :class:`Diverged` for a non-finite state (the
    controller refuses the sample), ValueError for anything else."""
    from quad_ftc_experiment.config.scenario import controller_core, core_parameters
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant

    plant_params, _, schedule = core_parameters(case['parameters'])
    plant = Plant(plant_params, schedule)
    rate = float(case['parameters']['plant']['control_rate'])
    core = controller_core(case['parameters'])
    try:
        flight = run_closed_loop(plant, core, case['duration_s'], rate, link=case_link(case))
    except ValueError as exc:
        if np.all(np.isfinite(plant.q_wxyz)) and np.all(np.isfinite(plant.omega)):
            raise
        raise Diverged(f'non-finite state at t = {plant.t:.3f} s ({exc})') from None
    return flight, plant_params


class Diverged(ValueError):
    """A headless flight whose state went non-finite (its message says when)."""


def fly_headless(case: dict) -> dict:
    """The case's metrics row from :func:`headless_flight`. A non-finite state is a divergence,
    not an error."""
    try:
        flight, plant_params = headless_flight(case)
    except Diverged as exc:
        return _diverged_row(case, str(exc))
    return flight_metrics(
        flight['t'],
        flight['q_wxyz'],
        desired_attitude(case['parameters']['controller'], flight['t']),
        flight['t'],
        flight['thrust_cmd'],
        (plant_params.thrust_min, plant_params.thrust_max),
        fault_times(case),
        case['success'],
        case['metrics'],
    )


def metrics_from_bag(case: dict, bag: Path, run=None) -> dict:
    """The case's metrics row from a recorded run: the true attitude of ``ground_truth/odometry``
    and the commands of ``rotors/thrust_cmd`` (``run``: the bag already loaded, or None)."""
    from quad_ftc_experiment.bags.reader import load_run

    run = run or load_run(bag)
    truth, cmd = run.truth, run.thrust_cmd
    if len(truth) == 0:
        raise RuntimeError(f'{bag}: no ground_truth/odometry messages')
    plant = case['parameters']['plant']
    limits = (float(plant['thrust_min']), float(plant['thrust_max']))
    return flight_metrics(
        truth.t,
        truth.q_wxyz,
        desired_attitude(case['parameters']['controller'], truth.t),
        cmd.t,
        cmd.thrust,
        limits,
        fault_times(case),
        case['success'],
        case['metrics'],
    )


def fly_through_ros(case: dict, flights_dir: Path, keep_bags: bool) -> dict:
    """The case through the node processes in lockstep (``launcher.run_one``, recorded), on a ROS
    domain this flight holds (``domains.SWEEP_RANGE``); metrics from the bag. A run that fails
    after the attitude diverged (e.g. the controller refuses a body rate beyond its limit and the
    plant gives up) is a divergence; the bag is deleted unless ``keep_bags``."""
    import io

    from quad_ftc_experiment.host import domains
    from quad_ftc_experiment.runner import launcher
    from quad_ftc_experiment.sweep.spec import ros_scenario

    if case.get('link') is not None:
        raise ValueError(THROUGH_ROS_LINK_REFUSAL)
    run_dir = Path(flights_dir) / case['case_id']
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a flight interrupted earlier: start it again
    domain = domains.allocate(*domains.SWEEP_RANGE)
    try:
        try:
            result = launcher.run_one(
                ros_scenario(case, case['spec']),
                case['law'],
                run_dir,
                realtime=False,
                record=True,
                domain_id=domain,
                stream=io.StringIO(),
            )
        except launcher.LaunchError as exc:
            bag = run_dir / 'bag'
            try:
                row = metrics_from_bag(case, bag)
            except Exception:  # noqa: BLE001 - no usable bag: the launch error is the news
                raise exc from None
            if row['status'] != 'diverged':
                raise
            row['message'] += f'; then the run failed: {str(exc).splitlines()[0]}'
            return row
        return metrics_from_bag(case, result.bag)
    finally:
        domains.release(domain)
        if not keep_bags:
            shutil.rmtree(run_dir, ignore_errors=True)


def _diverged_row(case: dict, message: str) -> dict:
    row = dict.fromkeys(column_names(case['metrics'], len(fault_times(case))), math.nan)
    row.update(status='diverged', message=message, success=False)
    return row


def error_row(case: dict, message: str) -> dict:
    """The row of a case that raised: every metric empty, the message on one line."""
    row = dict.fromkeys(column_names(case['metrics'], len(fault_times(case))), math.nan)
    row.update(status='error', message=' | '.join(str(message).split('\n'))[:2000], success=False)
    return row


def finish_row(case: dict, row: dict, wall_s: float) -> dict:
    """The table row: the case's axes, then its results."""
    return {
        'case_id': case['case_id'],
        **case['axes'],
        'seed_dependent': case['seed_dependent'],
        **row,
        'sim_time_s': case['duration_s'],
        'wall_s': round(wall_s, 3),
    }


def run_case(
    case: dict, through_ros: bool = False, flights_dir: str | None = None, keep_bags: bool = False
) -> dict:
    """Fly one case and return its table row; never raises (a failure is a row with status
    ``error``)."""
    t0 = time.monotonic()
    try:
        row = (
            fly_through_ros(case, Path(flights_dir), keep_bags)
            if through_ros
            else fly_headless(case)
        )
    except Exception as exc:  # noqa: BLE001 - one failing case must not stop the sweep
        tb = traceback.extract_tb(exc.__traceback__)
        where = f' (at {Path(tb[-1].filename).name}:{tb[-1].lineno})' if tb else ''
        row = error_row(case, f'{type(exc).__name__}: {exc}{where}')
    return finish_row(case, row, time.monotonic() - t0)
