"""The flight of a recorded real-time run, reproduced headless, locally or across the link.

A real-time run is not reproducible by running it again (its missed deadlines depend on the host),
but it is reproducible from what it recorded: the plant's status (``missed_steps`` and
``late_latches``: which command acted over each period, by the latch rule of
quad_ftc_sim.protocol.RealtimeLatch) and, across a link, the bag's ``link/events`` (which samples
the link lost, so the controller never stepped them, and the order it released them in, so the
ones overtaken by a newer sample were ignored). :func:`replay_record` reads them;
:func:`replay_run` flies the run's plant and controller (its effective parameters, from the bag's
run_info) through quad_ftc_sim.closed_loop.run_realtime and compares the result with the recorded
ground truth.

What it cannot reproduce, and refuses: a run whose controller is fed from outside the sample
stream (the oracle's ``fault/lambda`` in real time), and link events that are not complete (a
sequence number missing: the recorder was not yet listening).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

IMU_TOPIC = 'imu'


class ReplayError(ValueError):
    """A run that cannot be replayed from its records (one line, says why)."""


@dataclass(frozen=True)
class ReplayRecord:
    """What run_realtime needs of a real-time run (see quad_ftc_sim.closed_loop)."""

    steps: int  # deadlines D_1..D_steps
    missed: list[int]
    late: list[list[int]]  # [k, j]: at missed deadline k the late answer to sample j took over
    unstepped: list[int]  # samples the controller never stepped (lost, or overtaken, on a link)


def _link_imu_events(bag_dir: Path, period_ns: int):
    """``[(k, release time or None if lost), ...]`` of the imu direction's ``link/events``, by
    sequence number; None when the bag has no link events."""
    from quad_ftc_common.conversions import ns_from_stamp
    from quad_ftc_experiment.bags.reader import bag_dir_and_mcap, iter_mcap_tolerant

    _dir, mcap = bag_dir_and_mcap(bag_dir)
    if mcap is None:
        raise ReplayError(f'{bag_dir}: no MCAP file')
    by_seq = {}
    for topic, _type, _log, msg, _raw in iter_mcap_tolerant(mcap):
        if topic.rstrip('/').endswith('link/events') and msg.header.frame_id == IMU_TOPIC:
            delay, _drawn, received, seq = msg.position
            k, remainder = divmod(ns_from_stamp(msg.header.stamp), period_ns)
            if remainder:
                raise ReplayError(f'{bag_dir}: link event stamped off the control grid')
            by_seq[int(seq)] = (int(k), None if np.isnan(delay) else received + delay)
    if not by_seq:
        return None
    if sorted(by_seq) != list(range(len(by_seq))):
        missing = sorted(set(range(max(by_seq) + 1)) - set(by_seq))
        raise ReplayError(
            f'{bag_dir}: link/events of imu incomplete ({len(missing)} missing, first seq '
            f'{missing[0]}): the lost samples are not all known'
        )
    return [by_seq[s] for s in range(len(by_seq))]


def unstepped_samples(events, steps: int) -> list[int]:
    """Samples 0..steps the controller never stepped, from the link's imu events
    ``[(k, release time or None if lost), ...]``: lost ones, ones never sent, and ones released
    after a newer one (the controller ignores a sample older than the newest it stepped)."""
    released = sorted((t, k) for k, t in events if t is not None)
    stepped, newest = set(), -1
    for _t, k in released:
        if k > newest:
            stepped.add(k)
            newest = k
    return [k for k in range(steps + 1) if k not in stepped]


def replay_record(run_dir: Path, run=None) -> ReplayRecord:
    """The replay record of the real-time run in ``run_dir`` (its ``status/plant.json`` and, for
    the link's events, its ``bag``; ``run``: the loaded bag, if at hand)."""
    from quad_ftc_common.status import read_status
    from quad_ftc_experiment.bags.reader import load_run

    run_dir = Path(run_dir)
    realtime = (read_status(run_dir / 'status' / 'plant.json') or {}).get('realtime')
    if not realtime:
        raise ReplayError(f'{run_dir}: no real-time plant status (status/plant.json)')
    if 'late_latches' not in realtime:
        raise ReplayError(f'{run_dir}: its plant status has no late_latches (an older plant)')
    steps = int(realtime['steps'])
    run = run or load_run(run_dir / 'bag')
    events = _link_imu_events(run_dir / 'bag', period_ns_of(run))
    unstepped = [] if events is None else unstepped_samples(events, steps)
    return ReplayRecord(steps, list(realtime['missed_steps']), realtime['late_latches'], unstepped)


def _parameters(run) -> dict:
    info = run.run_info
    if info is None:
        raise ReplayError(f'{run.path}: the bag carries no run configuration (run_info)')
    return info['parameters']


def period_ns_of(run) -> int:
    """The control period [ns] of a run, from its plant parameters (as the plant node rounds
    it)."""
    return round(1e9 / float(_parameters(run)['plant']['control_rate']))


def node_inputs(period_ns: int, settings):
    """``inputs(k, sample) -> (t, q, w)`` as the controller node gives them to its core: sample k
    stamped k * period_ns, through the node's input check and stamp conversion
    (quad_ftc_common.conversions.imu_values_checked: the time from the stamp, the quaternion
    renormalised). The headless plant's own sample time and raw quaternion differ from those in
    the last bits, which a sliding-mode loop amplifies over a flight; ``settings``: the run's
    ControllerNodeSettings."""
    from quad_ftc_common.conversions import imu_values_checked
    from quad_ftc_common.stamps import NS_PER_S
    from quad_ftc_control.controller import QUATERNION_NORM_TOLERANCE

    max_rate = settings.max_angular_rate

    def inputs(k: int, sample):
        sec, nanosec = divmod(k * period_ns, NS_PER_S)
        _ns, t, q, w = imu_values_checked(
            sec,
            nanosec,
            sample.q_wxyz.tolist(),
            sample.omega.tolist(),
            QUATERNION_NORM_TOLERANCE,
            max_rate,
        )
        return t, q, w

    return inputs


def replay_run(run_dir: Path, run=None) -> dict:
    """Fly the real-time run in ``run_dir`` headless from its records and compare it with its
    recorded ground truth: ``{'flight': the headless flight, 'record': ReplayRecord,
    'max_q_error': the largest |q_replay - q_recorded| over the truth's samples,
    'max_omega_error_rad_s': the same for omega}``. ``run``: its bag already loaded
    (bags.reader.load_run), or None to load it."""
    from quad_ftc_control import registry
    from quad_ftc_experiment.analysis.rerun import node_settings_of
    from quad_ftc_experiment.bags.reader import load_run
    from quad_ftc_experiment.config import scenario
    from quad_ftc_sim.closed_loop import run_realtime
    from quad_ftc_sim.plant import Plant

    run_dir = Path(run_dir)
    run = run or load_run(run_dir / 'bag')
    params = _parameters(run)
    name = params['controller'].get('controller')
    if registry.resolve(name).takes_true_lambda:
        raise ReplayError(
            f'{run_dir}: {name} takes fault/lambda as it arrives in real time: not replayable'
        )
    record = replay_record(run_dir, run)
    plant_params, _core_params, schedule = scenario.core_parameters(params)
    control_rate = float(params['plant']['control_rate'])
    flight = run_realtime(
        Plant(plant_params, schedule),
        scenario.controller_core(params),
        record.steps / control_rate,
        control_rate,
        record.missed,
        record.late,
        record.unstepped,
        controller_inputs=node_inputs(period_ns_of(run), node_settings_of(run)),
    )
    truth = run.truth
    k = np.rint(truth.t * control_rate).astype(int)
    if len(truth) == 0 or k.max() > record.steps:
        raise ReplayError(f"{run_dir}: no ground truth within the run's steps")
    return {
        'flight': flight,
        'record': record,
        'max_q_error': float(np.abs(flight['q_wxyz'][k] - truth.fields['q_wxyz']).max()),
        'max_omega_error_rad_s': float(np.abs(flight['omega'][k] - truth.fields['omega']).max()),
    }


__all__ = [
    'ReplayError',
    'ReplayRecord',
    'replay_record',
    'replay_run',
    'unstepped_samples',
    'period_ns_of',
]
