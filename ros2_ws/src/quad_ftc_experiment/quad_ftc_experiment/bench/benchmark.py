"""Benchmarks of the rig: ``scripts/bench.py [--quick] [--out bench.json]``.

(a) paper scenario (170 s, eq. (63), 1 kHz plant, 500 Hz control, the ideal profile) in lockstep,
    the three nodes as separate processes started by the launcher: wall time and real-time factor
    (RTF), per controller. (a1) is the plumbing alone (``--no-record``: plant, controller,
    injector); (a2) the same with the recorder writing every topic, as ``run_experiment.py``
    does by default (a shorter run: the cost per step is stationary, so its RTF is that of the
    full run); (a3) as (a1) with plant and controller SCHED_FIFO (``--rt-priority 10``: other
    processes on the machine no longer preempt the round trip; 40 s); (a1)-(a3) with the
    launcher's lockstep default ``--placement pair`` (plant and controller on one CPU), (a4) as
    (a1) with ``--placement free`` (the scheduler places every process; 40 s): the placement's
    gain, same bench; (a5), (a6) as (a1), (a2) (40 s) with the cores removed
    (bench/sitecustomize.py of this package: the control law, the plant's integration and IMU
    model give their first result again): the most that compiling the cores could buy. Beside
    each run, the CPU per step of every process;
(b) real-time mode at 500 Hz control, 60 s per controller (with the recorder, as run_experiment
    runs it; plant and controller SCHED_FIFO when permitted): achieved plant, IMU and control
    rates, control-period jitter (command inter-arrival at the plant minus 2 ms, and the plant's
    wake-up lateness), IMU-to-command latency (IMU stamp -> the command's reception by the
    plant), missed control deadlines, final attitude error; command gaps over 20 ms and each
    node's major page faults while stepping. ``--realtime-repeats N`` runs (b) N times in a row.
    Beside each run, one watcher per CPU (the loop of (f), pinned, :class:`PlatformWatch`) lists
    the platform's late wake-ups with their times. Stall check (:func:`stall_check`): a command
    gap the watchers' lateness inside its own milliseconds does not explain (but 4 ms) is
    flagged, and the bench exits 3. Each missed deadline is split the same way into the
    platform's and the rig's (:func:`quad_ftc_experiment.bench.realtime_checks.miss_check`),
    and beside each run the CPU per control period of every process (procstat, as in (a));
(b1k) as (b) with control 1 kHz and plant 2 kHz; (bload) as (b) beside a 1-CPU background load
    (one busy loop the bench starts before the part and stops after it, whatever happens);
(c) headless run of the same scenario through the same cores (no ROS): RTF; (sweep) headless
    control steps per CPU second of one core for every built-in controller on the ideal and the
    rig profile, the rate sweeps, the sensitivity study and the calibration fly at
    (:mod:`quad_ftc_experiment.bench.headless_rates`);
(d) controller step compute time per call (smc, iifc);
(e) floor: one-way latency of an rclpy ping-pong between two processes (through the executor,
    and through a wait set as the lockstep nodes take their messages); the wait-set floor is
    measured again right before and after every (a)/(b) run (SCHED_FIFO like the part's nodes),
    in both placements for (a): both ends on the CPU the launcher gives plant and controller
    (``pair``) and left to the scheduler (``free``); each run is read against the adjacent floors
    of its own placement, and of the other (on a shared machine the floor moves within minutes,
    and on a VM it differs between placements);
(f) the platform's own scheduling floor: a compiled SCHED_FIFO 1 kHz loop (bench/cyclictest.c of
    this package, built with the machine's cc; skipped, and said so, without one), wake-up
    lateness over 60 s: what it shows late, no node can be on time for (the real-time target's
    floor).
``--parts`` runs only some parts (``--parts b,b1k,bload``: the real-time ones), ``--quick`` each
shorter (a smoke check), ``--telemetry-every N`` decimates the controller's telemetry in every run,
``--against FILE`` reads each run's CPU per step as a ratio to an earlier bench.json or to the
figures from before issue 25's work (docs/bench/). Prints the machine (CPU, cores, load,
hypervisor steal time per part), a markdown table (:mod:`quad_ftc_experiment.bench.tables`), writes
bench.json. Speed is measured here, never in a
test. Ctrl-C stops the part running (its processes too) and ends the bench with 130.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from quad_ftc_common.quaternion import error_angle_deg
from quad_ftc_common.status import read_status
from quad_ftc_experiment.bench.realtime_checks import BusyLoad, miss_check
from quad_ftc_experiment.bench.runs import (
    LAUNCHER_STOP_STEPS,
    LAUNCHER_TIMEOUT_S,
    launcher_command,
    paper_scenario,
)
from quad_ftc_experiment.bench.tables import print_table
from quad_ftc_experiment.config import paths
from quad_ftc_experiment.host import placement, processes
from quad_ftc_experiment.host.machine import cpu_ticks, machine, steal_pct
from quad_ftc_experiment.host.realtime import RT_PRIORITY, child_setup

# the paper's fault schedule, eq. (63): the fault package's own file (the injector's default)
EQ63_PACKAGE, EQ63_FILE = 'quad_ftc_fault', 'config/eq63_schedule.yaml'
# the launcher stops its nodes on SIGINT (the recorder closes its bag, up to about 15 s): its
# group gets that long before SIGTERM


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def eq63_schedule():
    """The eq. (63) FaultSchedule, from the installed share directory of the fault package."""
    from quad_ftc_fault.faults import FaultSchedule

    return FaultSchedule.from_file(str(paths.share(EQ63_PACKAGE) / EQ63_FILE))


def bench_headless(duration: float) -> dict:
    from quad_ftc_control.controller import AttitudeController
    from quad_ftc_control.params import ControllerParams
    from quad_ftc_sim.closed_loop import run_closed_loop
    from quad_ftc_sim.plant import Plant, PlantParams

    out = {}
    for name in ('iifc', 'smc'):
        plant = Plant(PlantParams(), eq63_schedule())
        ctrl = AttitudeController(ControllerParams.from_mapping({'controller': name}))
        t0 = time.perf_counter()
        run_closed_loop(plant, ctrl, duration, 500.0, record_every=10)
        wall = time.perf_counter() - t0
        out[name] = {'sim_s': duration, 'wall_s': wall, 'rtf': duration / wall}
    return out


def bench_controller_step(n: int) -> dict:
    from quad_ftc_control.controller import AttitudeController
    from quad_ftc_control.params import ControllerParams

    rng = np.random.default_rng(0)
    out = {}
    for name in ('smc', 'iifc'):
        ctrl = AttitudeController(ControllerParams.from_mapping({'controller': name}))
        times = []
        for k in range(n):
            q = np.array([1.0, *(0.01 * rng.standard_normal(3))])
            q /= np.linalg.norm(q)
            w = 0.05 * rng.standard_normal(3)
            t0 = time.perf_counter()
            ctrl.update(k * 0.002, q, w)
            times.append((time.perf_counter() - t0) * 1e6)
        times = times[100:]
        out[name] = {'calls': len(times), 'p50_us': pct(times, 50), 'p99_us': pct(times, 99)}
    return out


def bench_pingpong(n: int, mode: str = 'executor', rt_priority: int = 0, cpus=None) -> dict:
    """Part (e): ``n`` pings; ``rt_priority`` > 0: both processes SCHED_FIFO (the floor of (a3));
    ``cpus``: both restricted to them (the floor of a placement, see measure_floor)."""
    from quad_ftc_experiment.host import domains

    domain = domains.allocate(*domains.SWEEP_RANGE)
    script = [sys.executable, '-m', 'quad_ftc_experiment.bench.pingpong']
    child_env = dict(
        os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'
    )
    setup = child_setup(cpus, rt_priority)
    try:
        pong = processes.start(
            [*script, 'pong', mode],
            setup,
            env=child_env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            res = processes.run(
                [*script, 'ping', str(n), mode], timeout=120, preexec=setup, env=child_env
            )
            lat = json.loads(res.stdout.strip().splitlines()[-1])['one_way_us']
        finally:
            processes.stop_group(pong)
    finally:
        domains.release(domain)
    return {
        'mode': mode,
        'samples': len(lat),
        'p50_us': pct(lat, 50),
        'p99_us': pct(lat, 99),
        'max_us': max(lat),
        'mean_us': float(np.mean(lat)),
    }


def build_cyclictest(tmp: Path) -> Path | str:
    """The package's bench/cyclictest.c built with the machine's ``cc``: the executable, or why
    not."""
    src = paths.share('quad_ftc_experiment') / 'bench' / 'cyclictest.c'
    exe = tmp / 'cyclictest'
    if exe.is_file():
        return exe
    cc = os.environ.get('CC', 'cc')
    try:
        res = processes.run([cc, '-O2', '-o', str(exe), str(src)], timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f'no C compiler ({cc}): {exc}'
    if res.returncode != 0:
        return f'no C compiler ({cc}): exit {res.returncode}: {res.stderr.strip()[-300:]}'
    return exe


def bench_cyclictest(seconds: float, tmp: Path) -> dict:
    """Part (f): build and run the package's bench/cyclictest.c (1 ms period); its JSON line."""
    exe = build_cyclictest(tmp)
    if not isinstance(exe, Path):
        return {'skipped': exe}
    res = processes.run([str(exe), f'{seconds:g}', '1000000'], timeout=seconds + 30)
    return json.loads(res.stdout.strip().splitlines()[-1])


WATCH_EVENT_NS = 1_000_000  # the platform watchers list every wake-up later than 1 ms
WATCH_SECONDS = 1300  # a watcher's own end: past the launcher's time-out


class PlatformWatch:
    """The platform floor of the same minutes as a real-time run: one cyclictest per CPU, pinned,
    SCHED_FIFO 80 (above the nodes' 10; one short wake-up per millisecond takes little CPU from
    them), started before the launcher and stopped after it (at the latest after WATCH_SECONDS),
    listing every wake-up later than WATCH_EVENT_NS with its CLOCK_MONOTONIC deadline. What they
    saw late in a command gap's milliseconds is the platform's, not the software's."""

    def __init__(self, tmp: Path):
        self.procs = []
        exe = build_cyclictest(tmp)
        self.skipped = None if isinstance(exe, Path) else exe
        if self.skipped is None:
            for cpu in sorted(placement.allowed_cpus()):  # the CPUs the nodes may run on
                cmd = [str(exe), str(WATCH_SECONDS), '1000000', str(WATCH_EVENT_NS), str(cpu)]
                self.procs.append(processes.start(cmd, stdout=subprocess.PIPE, text=True))

    def stop(self) -> dict:
        if self.skipped is not None:
            return {'skipped': self.skipped}
        cpus = []
        for proc in self.procs:
            proc.send_signal(signal.SIGINT)
            try:
                out, _ = proc.communicate(timeout=10)
                cpus.append(json.loads(out.strip().splitlines()[-1]))
            except (subprocess.TimeoutExpired, ValueError, IndexError) as exc:
                processes.stop_group(proc)
                cpus.append({'error': f'{type(exc).__name__}: {exc}'})
        return {'cpus': cpus}

    def kill(self) -> None:
        """Stop the watchers without reading them (the bench was interrupted)."""
        processes.stop_groups(self.procs)


# ----- (a), (b): the launcher --------------------------------------------------------------
def run_launcher(
    scenario: Path, out: Path, duration: float, extra: list, env: dict | None = None
) -> dict:
    """``run_experiment SCENARIO --duration D --out OUT --no-report EXTRA`` (in ``env``, default
    this process's), in a process group of its own (stopped with its nodes when the bench is
    interrupted); per-controller numbers from each plant's status file (the plant's own wall time
    and RTF of the stepping loop)."""
    cmd = launcher_command(scenario, out, duration, extra)
    s0 = cpu_ticks()
    t0 = time.monotonic()
    res = processes.run(cmd, timeout=LAUNCHER_TIMEOUT_S, steps=LAUNCHER_STOP_STEPS, env=env)
    wall_total = time.monotonic() - t0
    s1 = cpu_ticks()
    if res.returncode != 0:
        raise RuntimeError(
            f'{" ".join(cmd)} exited {res.returncode}:\n{res.stdout[-1500:]}\n{res.stderr[-1500:]}'
        )
    runs = {}
    for path in sorted(out.glob('*/status/plant.json')):
        ctl = path.parent.parent.name
        runs[ctl] = launcher_run(out / ctl, read_status(path), path)
    return {
        'runs': runs,
        'launcher_wall_s': wall_total,
        'steal_pct': steal_pct(s0, s1),
        'load_after': list(os.getloadavg()),
        'fifo': 'SCHED_FIFO priority' in res.stdout,
    }


def launcher_run(run_dir: Path, st: dict | None, status_path: Path) -> dict:
    """One controller's numbers of a launcher run: the plant's status ``st``, the launcher's
    ``logs/stop.json`` (page faults, CPU time while stepping) and the recorder's count."""
    if st is None or st.get('phase') != 'done':
        raise RuntimeError(f'{status_path}: the plant did not finish ({st})')
    r = {
        'sim_s': st['t'],
        'steps': st['steps'],
        'wall_s': st['wall_s'],
        'steps_per_s': round(st['steps_per_s']),
        'rtf': st['rtf'],
        'final_attitude_error_deg': error_angle_deg(st['q_wxyz']),
    }
    us = st.get('lockstep_us_per_step')
    if us:
        r['wait_us_per_step'], r['plant_us_per_step'] = round(us['waiting']), round(us['in_plant'])
    if 'realtime' in st:
        r['realtime'] = st['realtime']
    stop = run_dir / 'logs' / 'stop.json'
    if stop.is_file():
        stopped = json.loads(stop.read_text())
        r['page_faults'] = stopped.get('page_faults_during_run')
        if stopped.get('cpu_during_run') and st.get('steps'):  # per step, or control period
            r['cpu'] = cpu_per_step(stopped['cpu_during_run'], st['wall_s'], st['steps'])
    rec = run_dir / 'logs' / 'recorder.log'
    if rec.is_file():
        lines = [ln for ln in rec.read_text().splitlines() if 'recorder: wrote' in ln]
        r['recorder'] = lines[-1].strip() if lines else None
    return r


def cpu_per_step(cpu_run: dict, wall_s: float, steps: int, cpus: int | None = None) -> dict:
    """Each process's CPU per step: its share of one CPU over the launcher's stepping window
    (procstat, 0.1 s poll at either end) times the plant's own wall time per step (in real time
    that is the control period: CPU per control period).
    ``pair_us``: plant + controller, which share one CPU in the pair placement, so no step can be
    shorter than that; ``min_step_us``: all of it spread evenly over the ``cpus`` the run may use
    (default: this process's), the shortest step any placement could give."""
    cpus = cpus or len(placement.allowed_cpus())
    window = cpu_run['window_s']
    step_us = 1e6 * wall_s / steps
    share = {n: s / window for n, s in cpu_run['cpu_s'].items()}
    per_step = {n: round(v * step_us, 1) for n, v in share.items()}
    total = sum(per_step.values())
    return {
        'share_of_one_cpu': {n: round(v, 3) for n, v in share.items()},
        'us_per_step': per_step,
        'step_us': round(step_us, 1),
        'total_us': round(total, 1),
        'cpus': cpus,
        'min_step_us': round(total / cpus, 1),
        'pair_us': round(per_step.get('plant', 0.0) + per_step.get('controller', 0.0), 1),
    }


FLOOR_SAMPLES = 2000  # pings per adjacent floor (about 1 s of pinging, 3 s with process start)
STALL_MARGIN_MS = 4.0  # a command gap is the platform's if the watchers (or (f)) miss at most
#                           this of it


def measure_floor(
    results: dict, label: str, rt_priority: int = 0, n: int = FLOOR_SAMPLES, where: str = 'free'
) -> dict:
    """The two-hop floor now: a raw wait-set ping-pong (part (e)'s ``raw``: serialised bytes both
    ways, as the lockstep nodes send and take their per-step messages; SCHED_FIFO when the part's
    nodes are), kept in ``results['floors']``. The message-converting ``waitset`` ping-pong is no
    floor for them: they read and write CDR bytes in place, and lockstep can run faster than its
    bound. ``where`` ``pair``: both ends on the CPU the launcher gives plant and controller (the
    floor of a ``--placement pair`` run: every hop a context switch on one CPU); ``free``: the
    scheduler's choice (mostly one end per CPU: every hop wakes the other CPU)."""
    cpus = placement.plan(where, placement.allowed_cpus()).pair
    f = bench_pingpong(n, 'raw', rt_priority, cpus)
    f.update(
        label=label,
        at_s=round(time.monotonic() - results['_t0'], 1),
        load=os.getloadavg()[0],
        rt_priority=rt_priority,
        placement=where,
    )
    results['floors'].append(f)
    return f


def bench_bracketed(
    results: dict,
    key: str,
    scenario: Path,
    tmp: Path,
    duration: float,
    extra: list,
    rt_priority: int = 0,
    controllers=('iifc', 'smc'),
    watch: bool = False,
    where: str = 'free',
    other: str | None = None,
    env: dict | None = None,
) -> dict:
    """One launcher run per controller (``--placement where``, in ``env``), each between two
    floor measurements (the floor after one run is the floor before the next): every (a)/(b)
    number is read against the floor of its own minutes and placement; ``other``: the floors of
    that placement too, beside."""
    out = {'runs': {}, 'launcher_wall_s': 0.0, 'placement': where}
    s0 = cpu_ticks()
    places = (where,) if other is None else (where, other)

    def floors(label):
        return [measure_floor(results, label, rt_priority, where=p) for p in places]

    before = floors(f'{key} before {controllers[0]}')
    for ctl in controllers:
        part, watched = watched_launcher_run(
            scenario,
            tmp / key / ctl,
            duration,
            ['--controller', ctl, '--placement', where, *extra],
            env,
            tmp if watch else None,
        )
        after = floors(f'{key} after {ctl}')
        x = part['runs'][ctl]
        if watched is not None:
            x['platform_watch'] = watched
        x['floors_us'] = [before[0]['p50_us'], after[0]['p50_us']]
        x['floor_means_us'] = [before[0]['mean_us'], after[0]['mean_us']]
        if other is not None:
            x['other_floors'] = {
                'placement': other,
                'floors_us': [before[1]['p50_us'], after[1]['p50_us']],
                'floor_means_us': [before[1]['mean_us'], after[1]['mean_us']],
            }
        out['runs'][ctl] = x
        out['launcher_wall_s'] += part['launcher_wall_s']
        out['fifo'] = part['fifo']
        before = after
    out['steal_pct'] = steal_pct(s0, cpu_ticks())
    return out


def watched_launcher_run(
    scenario: Path,
    out: Path,
    duration: float,
    extra: list,
    env: dict | None,
    watch_tmp: Path | None,
) -> tuple[dict, dict | None]:
    """:func:`run_launcher`, with the platform watchers around it when ``watch_tmp`` is given
    (their cyclictest built there): the run's numbers and what the watchers saw (or None)."""
    watcher = PlatformWatch(watch_tmp) if watch_tmp is not None else None
    try:
        part = run_launcher(scenario, out, duration, extra, env)
    except BaseException:
        if watcher is not None:
            watcher.kill()
        raise
    return part, watcher.stop() if watcher is not None else None


def bench_lockstep(
    results: dict,
    key: str,
    scenario: Path,
    tmp: Path,
    duration: float,
    record: bool,
    rt_priority: int = 0,
    where: str = 'pair',
    cores_removed: bool = False,
) -> dict:
    extra = ['--rt-priority', str(rt_priority)] + ([] if record else ['--no-record'])
    out = bench_bracketed(
        results,
        key,
        scenario,
        tmp,
        duration,
        extra,
        rt_priority,
        where=where,
        other='free' if where == 'pair' else 'pair',
        env=cores_removed_env() if cores_removed else None,
    )
    out['recording'] = record
    out['rt_priority'] = rt_priority
    out['cores_removed'] = cores_removed
    return out


CORES_REMOVED_ENV = 'QUAD_FTC_BENCH_CORES_REMOVED'


def cores_removed_env(environ=None) -> dict:
    """The environment of a "cores removed" run (parts (a5), (a6)): the package's
    bench/sitecustomize.py first on ``PYTHONPATH`` and switched on, so plant and controller run
    with their cores replaced by their first result (that module says how); everything else as
    shipped."""
    env = dict(os.environ if environ is None else environ)
    hook = str(paths.share('quad_ftc_experiment') / 'bench')
    env['PYTHONPATH'] = hook + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env[CORES_REMOVED_ENV] = '1'
    return env


def bench_realtime(
    results: dict,
    key: str,
    scenario: Path,
    tmp: Path,
    duration: float,
    record: bool,
    control_rate_hz: float = 500.0,
    load: bool = False,
) -> dict:
    """Part (b) and its variants: one real-time run per controller (``control_rate_hz``: the
    scenario's control rate, which the misses are read against; ``load``: with a 1-CPU busy loop
    in the background for the whole part, floors included, started and stopped here)."""
    extra = ['--realtime'] + ([] if record else ['--no-record'])
    busy = BusyLoad() if load else contextlib.nullcontext()
    t0 = time.monotonic()
    with busy:
        out = bench_bracketed(
            results, key, scenario, tmp, duration, extra, RT_PRIORITY, watch=True
        )
    if load:
        out['load'] = {
            'kind': 'one Python busy loop, not pinned',
            'cpu_s': busy.cpu_s,
            'share_of_one_cpu': round((busy.cpu_s or 0.0) / (time.monotonic() - t0), 3),
        }
    out['recording'] = record
    out['control_rate_hz'] = control_rate_hz
    out['under_load'] = load
    return out


# ----- the command ----------------------------------------------------------------------------
# (key in bench.json, label, duration (full, quick) [s] or None: the part's own, the bench_lockstep
# options after the duration: record, rt_priority, placement, cores removed)
LOCKSTEP_PARTS = {
    'a1': ('a1_lockstep', '(a1) lockstep, no recorder', None, (False,)),
    'a2': ('a2_lockstep_recorded', '(a2) lockstep with recorder', (40.0, 10.0), (True,)),
    'a3': (
        'a3_lockstep_fifo',
        '(a3) lockstep, no recorder, SCHED_FIFO',
        (40.0, 10.0),
        (False, 10),
    ),
    'a4': (
        'a4_lockstep_free',
        '(a4) lockstep, no recorder, placement free',
        (40.0, 10.0),
        (False, 0, 'free'),
    ),
    # the bound of compiling the cores: the same runs with update(), step() and measure() removed
    'a5': (
        'a5_cores_removed',
        '(a5) lockstep, no recorder, cores removed',
        (40.0, 10.0),
        (False, 0, 'pair', True),
    ),
    'a6': (
        'a6_cores_removed_recorded',
        '(a6) lockstep with recorder, cores removed',
        (40.0, 10.0),
        (True, 0, 'pair', True),
    ),
}
# the real-time parts: (key in bench.json, label, (control rate, plant rate) [Hz], with the 1-CPU
# background load)
REALTIME_PARTS = {
    'b': ('b_realtime', '(b) real time', (500.0, 1000.0), False),
    'b1k': ('b_realtime_1k', '(b1k) real time, control 1 kHz', (1000.0, 2000.0), False),
    'bload': ('b_realtime_load', '(bload) real time, 1-CPU busy loop', (500.0, 1000.0), True),
}
# link: real time across the link node (bench.link_latency: local, split, split + impairments)
PART_NAMES = (
    'e',
    'd',
    'c',
    'sweep',
    *LOCKSTEP_PARTS,
    *REALTIME_PARTS,
    'link',
    'f',
)  # in running order


def part_list(text: str | None) -> tuple[str, ...]:
    """``--parts``: comma-separated names of PART_NAMES (None: every part), in the bench's
    order; argparse's error for an unknown one."""
    if text is None:
        return PART_NAMES
    chosen = {p.strip() for p in text.split(',') if p.strip()}
    unknown = sorted(chosen - set(PART_NAMES))
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(
            f'unknown part(s) {", ".join(unknown) or "(none given)"}; the parts: '
            f'{",".join(PART_NAMES)}'
        )
    return tuple(p for p in PART_NAMES if p in chosen)


def parse_args(argv):
    ap = argparse.ArgumentParser(prog='bench', description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs (for a smoke check)')
    ap.add_argument(
        '--realtime-repeats',
        type=int,
        default=1,
        metavar='N',
        help='run part (b) N times in a row, in its place in the sequence (the stall check)',
    )
    ap.add_argument(
        '--parts',
        type=part_list,
        default=PART_NAMES,
        metavar='P,Q,...',
        help='run only these parts, in the usual order: '
        + ','.join(PART_NAMES)
        + ' (b1k: control 1 kHz, plant 2 kHz; bload: (b) beside a 1-CPU busy loop; link: real '
        'time across the link node, local, split and split with impairments)',
    )
    ap.add_argument(
        '--telemetry-every',
        type=int,
        default=1,
        metavar='N',
        help="the controller's telemetry_every in every launcher run (default 1: every sample, "
        'as shipped; N: control/* and observer/* every N-th sample)',
    )
    ap.add_argument(
        '--against',
        metavar='FILE',
        default=None,
        help='a bench.json, or docs/bench/issue25_*.json (the figures before the headroom work): '
        "each run's CPU per step also as a ratio to that file's same part and controller",
    )
    ap.add_argument('--out', default=str(paths.project_root() / 'bench.json'))
    args = ap.parse_args(argv)
    if args.telemetry_every < 1:
        ap.error('--telemetry-every must be >= 1')
    return args


class Parts:
    """The bench's results as its parts finish, saved to ``out`` after each (an interrupted bench
    keeps what it measured)."""

    def __init__(self, args):
        self.out = Path(args.out)
        self.t_start = time.monotonic()
        repeats = args.realtime_repeats
        chosen = tuple(args.parts)
        self.results = {
            'machine': machine(),
            'quick': args.quick,
            'parts': list(chosen),
            'floors': [],
            '_t0': self.t_start,
            'command': 'scripts/bench.py'
            + (' --quick' if args.quick else '')
            + (f' --realtime-repeats {repeats}' if repeats != 1 else '')
            + (f' --parts {",".join(chosen)}' if chosen != PART_NAMES else '')
            + (f' --telemetry-every {args.telemetry_every}' if args.telemetry_every != 1 else '')
            + (f' --against {args.against}' if args.against else ''),
            'telemetry_every': args.telemetry_every,
        }

    def save(self) -> None:
        self.out.write_text(
            json.dumps({k: v for k, v in self.results.items() if not k.startswith('_')}, indent=2)
        )

    def run(self, key: str, label: str, fn, *args) -> None:
        t0 = time.monotonic()
        self.results[key] = fn(*args)
        now = time.monotonic()
        print(f'{label} done ({now - t0:.0f} s, {now - self.t_start:.0f} s in all)', flush=True)
        self.save()


def run_parts(parts: Parts, args) -> None:
    """The chosen parts: the floor (e) and the parts without ROS first, then the launcher runs."""
    run, chosen = parts.run, set(args.parts)
    duration = 20.0 if args.quick else 170.0
    pings = 500 if args.quick else 3000
    for mode, key, what in (
        ('executor', '', 'executor'),
        ('waitset', '_waitset', 'wait-set'),
        ('raw', '_raw', 'raw wait-set'),
    ):
        if 'e' in chosen:
            run(f'e_pingpong{key}', f'(e) {what} ping-pong', bench_pingpong, pings, mode)
    if 'd' in chosen:
        run('d_controller_step', '(d)', bench_controller_step, 2000 if args.quick else 20000)
    if 'c' in chosen:
        run('c_headless', '(c)', bench_headless, duration)
    if 'sweep' in chosen:
        from quad_ftc_experiment.bench.headless_rates import bench_headless_rates

        run(
            'sweep_headless',
            '(sweep) headless steps/s',
            bench_headless_rates,
            1 if args.quick else 3,
        )
    with tempfile.TemporaryDirectory(prefix='quad_ftc_bench-') as tmp:
        tmp = Path(tmp)
        scenario = paper_scenario(tmp, telemetry_every=args.telemetry_every)
        for name, (key, label, seconds, options) in LOCKSTEP_PARTS.items():
            if name in chosen:
                length = duration if seconds is None else seconds[bool(args.quick)]
                args_of_part = (parts.results, name, scenario, tmp, length, *options)
                run(key, label, bench_lockstep, *args_of_part)
        run_realtime_parts(parts, args, tmp)
        if 'link' in chosen:
            from quad_ftc_experiment.bench.link_latency import bench_link

            run(
                'link_latency',
                '(link) real time across the link',
                bench_link,
                10.0 if args.quick else 60.0,
            )
        if 'f' in chosen:
            run(
                'f_cyclictest',
                '(f) platform floor, compiled FIFO loop',
                bench_cyclictest,
                5.0 if args.quick else 60.0,
                tmp,
            )


def run_realtime_parts(parts: Parts, args, tmp: Path) -> None:
    """The chosen real-time parts: (b) ``--realtime-repeats`` times, (b1k), (bload)."""
    seconds = 5.0 if args.quick else 60.0
    for name, (base_key, label, rates, load) in REALTIME_PARTS.items():
        if name not in args.parts:
            continue
        own_rates = None if rates == (500.0, 1000.0) else rates
        scenario = paper_scenario(tmp, own_rates, args.telemetry_every)
        repeats = max(1, args.realtime_repeats) if name == 'b' else 1
        for i in range(repeats):
            key = base_key + (f'_{i + 1}' if i else '')
            number = f' #{i + 1}' if repeats > 1 else ''
            parts.run(
                key,
                label + number,
                bench_realtime,
                parts.results,
                key,
                scenario,
                tmp,
                seconds,
                True,
                rates[0],
                load,
            )


def reference_cpu(path) -> dict:
    """What ``--against`` compares with: the file, its machine and the CPU per step of each of its
    runs (``{part key: {controller: cpu}}``, the shape of bench.json's ``runs[ctl]['cpu']``)."""
    doc = json.loads(Path(path).read_text())
    parts = {}
    for key, part in doc.items():
        if isinstance(part, dict) and isinstance(part.get('runs'), dict):
            cpu = {ctl: x['cpu'] for ctl, x in part['runs'].items() if x.get('cpu')}
            if cpu:
                parts[key] = cpu
    return {'file': str(path), 'machine': doc.get('machine', {}).get('cpu'), 'parts': parts}


def bench(args) -> int:
    """The command after parsing: the parts, the table, the stall check's verdict (exit 3 when a
    stall is not the platform's)."""
    parts = Parts(args)
    results = parts.results
    if args.against:
        reference_cpu(args.against)  # unreadable: fail now, not after the parts
    m = results['machine']
    print(
        f'machine: {m["cpu"]}, {m["cores"]} cores, Python {m["python"]}, kernel {m["kernel"]}, '
        f'load average at start {m["load_at_start"][0]:.2f}',
        flush=True,
    )
    run_parts(parts, args)
    results['stall_check'] = stall_check(results)
    results['miss_check'] = miss_check(results)
    if args.against:
        results['against'] = reference_cpu(args.against)
    results['bench_wall_s'] = time.monotonic() - parts.t_start
    parts.save()
    print_table(results)
    if 'link_latency' in results:
        from quad_ftc_experiment.bench.link_latency import table_lines

        print('\n'.join(['', *table_lines(results['link_latency'])]), flush=True)
    flagged = [g for g in results['stall_check'] if not g['explained']]
    for g in flagged:
        if 'platform_covered_ms' in g:
            seen = f'the platform watchers were late for {g["platform_covered_ms"]:.1f} ms of it'
        else:
            seen = f'the platform floor (f) woke at most {g["platform_max_ms"] or 0:.1f} ms late'
        print(
            f'bench: FLAG: unexplained stall in {g["part"]} `{g["controller"]}`: commands '
            f'stopped for {g["gap_ms"]:.0f} ms at t = {g["at_s"]:.3f} s; {seen}',
            flush=True,
        )
    return 3 if flagged else 0


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return processes.run_command('bench', bench, args)


# ----- the stall check ------------------------------------------------------------------------
def covered_ms(start_s: float, end_s: float, events) -> float:
    """How much of [start_s, end_s] (CLOCK_MONOTONIC [s]) the platform watchers' late wake-ups
    cover: the union of [deadline, deadline + lateness] over every CPU's events ([deadline s,
    lateness us])."""
    spans = sorted(
        (d, d + late * 1e-6) for d, late in events if d + late * 1e-6 > start_s and d < end_s
    )
    total, reach = 0.0, start_s
    for a, b in spans:
        a, b = max(a, reach), min(b, end_s)
        if b > a:
            total += b - a
            reach = b
    return total * 1e3


def stall_check(r: dict) -> list[dict]:
    """Every real-time command gap over the plant's threshold (20 ms), with whether the platform
    explains it. With the watchers of the same run (PlatformWatch): their late wake-ups cover all
    of the gap but STALL_MARGIN_MS (the command's pipeline adds up to two control periods to a
    stall). Without (no C compiler, or an older bench.json): part (f)'s worst wake-up,
    STALL_MARGIN_MS less, is at least the gap (a run of another minute: weaker)."""
    f = r.get('f_cyclictest') or {}
    platform_ms = f.get('max_us', 0.0) / 1e3 if 'max_us' in f else None
    out = []
    for key, b in r.items():
        if not key.startswith('b_realtime') or not isinstance(b, dict):
            continue
        for ctl, x in b['runs'].items():
            out += _run_stalls(key, ctl, x, platform_ms)
    return out


def _run_stalls(key: str, ctl: str, x: dict, platform_ms: float | None) -> list[dict]:
    """:func:`stall_check` of one real-time run ``x``."""
    rt = x.get('realtime') or {}
    gaps = rt.get('command_gaps') or {}
    t0 = rt.get('t0_monotonic_s')
    cpus = (x.get('platform_watch') or {}).get('cpus') or []
    events = [e for c in cpus for e in c.get('events', [])]
    same_run = (
        t0 is not None
        and bool(cpus)
        and all('events' in c and not c.get('events_dropped') for c in cpus)
    )
    out = []
    for at, gap in gaps.get('first', []):
        g = {
            'part': key,
            'controller': ctl,
            'at_s': at,
            'gap_ms': gap,
            'platform_max_ms': platform_ms,
        }
        if same_run:
            start = t0 + at
            g['platform_covered_ms'] = round(covered_ms(start, start + gap * 1e-3, events), 1)
            g['explained'] = gap - g['platform_covered_ms'] <= STALL_MARGIN_MS
            g['by'] = 'watchers of the same run'
        else:
            g['explained'] = platform_ms is not None and gap <= platform_ms + STALL_MARGIN_MS
            g['by'] = 'part (f)'
        out.append(g)
    return out


if __name__ == '__main__':
    sys.exit(main())
