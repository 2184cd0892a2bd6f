"""Experiment launcher: ``scripts/run_experiment.py SCENARIO [options]`` (``ros2 run
quad_ftc_experiment run_experiment``); this module does the work.

For each controller (and variant) of the scenario it starts, as separate processes exactly as
``ros2 run`` would (the executables ``lib/<pkg>/<exe>`` found through the ament index):

* the recorder (``quad_ftc_experiment recorder``), which writes ``<run>/bag`` and stores the run's
  configuration (scenario, every node's effective parameters, seed, code version) in the bag;
* ``injector_node``, ``controller_node`` with ``use_sim_time:=true``, and ``plant_node``, which
  owns ``/clock``; each with one params file holding every parameter it declares
  (:func:`quad_ftc_experiment.config.scenario.effective_parameters`, also in ``<run>/params/``);
* with a scenario ``link`` (or ``--link FILE``) that impairs a direction, ``link_node``
  (:mod:`quad_ftc_experiment.nodes.link`) before the controller, whose ``imu`` and
  ``rotors/thrust_cmd`` are remapped onto it; without impairment none (bypass);

each in its own process group (:mod:`quad_ftc_experiment.host.processes`), on a ROS domain of its
own (:mod:`quad_ftc_experiment.host.domains`) with localhost-only discovery; with ``--hosts
split`` the controller in a network namespace of its own and the others in the plant side's, DDS
over the veth pair between them (:mod:`quad_ftc_experiment.host.netns`). It follows the plant's
status file (``<run>/status/plant.json``, :mod:`quad_ftc_common.status`) for progress and the end
of the run, shows progress on one line, and stops everything when the plant is done: the recorder
first (the others' reliable writers still deliver to it), SIGINT to each process group, SIGTERM
then SIGKILL after a grace period, every child reaped. If a node dies first, the run stops, the
node is named with its last output lines and the exit code is 1. Ctrl-C (or SIGTERM) stops the
nodes the same way, and the exit code is 130 (143). A Table 1 summary (from the bag) follows each
run, the report is written at the end. Scenario files: :mod:`quad_ftc_experiment.config.scenario`.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
from dataclasses import dataclass, field
import datetime as _dt
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from quad_ftc_common.link import prefixed
from quad_ftc_common.quaternion import angle_between_deg
from quad_ftc_common.status import read_status
from quad_ftc_common.topics import CONTROL_QOS
from quad_ftc_experiment.config import paths
from quad_ftc_experiment.config.scenario import (
    HOSTS_MODES,
    LINK_NODE,
    NODES,
    ScenarioError,
    controller_names,
    effective_parameters,
    link_runs,
    load_link_file,
    load_scenario,
    nested_link_parameters,
    registered_controller,
    resolvable_controller,
    run_control_qos,
    scenario_variants,
    variant_controllers,
    write_params_file,
)
from quad_ftc_experiment.host import (
    domains,
    fastdds_profile,
    netns,
    placement,
    processes,
    procstat,
)
from quad_ftc_experiment.host.realtime import RT_NODES, RT_PRIORITY, child_setup, is_fifo

GRACE_INT = 10.0  # s after SIGINT (the recorder closes its bag) before SIGTERM
GRACE_TERM = 3.0  # s after SIGTERM before SIGKILL
GRACE_KILL = 2.0  # s after SIGKILL for the group to go
STATUS_POLL_S = 0.1
PLANT_EXIT_S = 10.0  # s the plant may take to exit by itself once its status says done


class LaunchError(RuntimeError):
    """The run failed; the message names what and is printed as is."""


# ----- processes ------------------------------------------------------------------------------
@dataclass
class Child:
    """One node process of a run: its command, its log, the CPUs and priority it runs with."""

    name: str
    cmd: list
    log_path: Path
    proc: subprocess.Popen | None = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=30))
    reader: threading.Thread | None = None
    rt_priority: int = 0  # > 0: SCHED_FIFO at this priority (real-time runs: RT_NODES)
    cpus: frozenset | None = None  # the CPUs it may use (host.placement); None: any
    side: str = netns.LOCAL_SIDE  # --hosts split: the side it runs on (host.netns.SIDE_OF)
    namespace: str | None = None  # --hosts split: the network namespace of its side

    def start(self, env: dict, cwd: Path) -> None:
        """Start it in a process group of its own, told to stop when the launcher dies, in its
        side's network namespace (split hosts)."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        setup = child_setup(self.cpus, self.rt_priority)
        ns_fd = netns.open_namespace(self.namespace) if self.namespace else None

        def preexec():
            processes.die_with_parent()
            if ns_fd is not None:
                netns.enter(ns_fd)
            setup()

        try:
            self.proc = processes.start(
                self.cmd,
                preexec,
                env=env,
                cwd=cwd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                errors='replace',
            )
        finally:
            if ns_fd is not None:
                os.close(ns_fd)
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        """The child's output into its log file; the last lines kept to name a failure."""
        with open(self.log_path, 'w') as log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()
                self.tail.append(line.rstrip('\n'))

    def signal_group(self, sig: int) -> None:
        if self.proc is not None:
            processes.signal_group(self.proc, sig)

    def group_alive(self) -> bool:
        return self.proc is not None and processes.group_alive(self.proc)


def stop_all(
    children: list[Child], grace_int: float = GRACE_INT, grace_term: float = GRACE_TERM
) -> dict[str, str]:
    """SIGINT every process group, then SIGTERM, then SIGKILL; reap every child.

    Returns ``{name: how it ended}``, e.g. ``'exit 0, 0.4 s after SIGINT'`` or
    ``'exit -9, 13.1 s after SIGKILL'`` (``host.processes.Ending.describe``).
    """
    live = [c for c in children if c.proc is not None]
    steps = (
        (signal.SIGINT, grace_int),
        (signal.SIGTERM, grace_term),
        (signal.SIGKILL, GRACE_KILL),
    )
    endings = processes.stop_groups([c.proc for c in live], steps)
    for c in live:
        if c.reader is not None:
            c.reader.join(timeout=2.0)
    return {c.name: ending.describe() for c, ending in zip(live, endings)}


# ----- one run --------------------------------------------------------------------------------
@dataclass
class RunResult:
    controller: str
    variant: str | None
    out: Path
    wall: float
    status: dict  # the plant's final status (phase 'done')
    bag: Path | None
    recorder_lines: list

    @property
    def sim_time(self) -> float:
        return float(self.status['t'])

    @property
    def rtf(self) -> float:
        return float(self.status.get('rtf') or math.nan)

    @property
    def final_q_wxyz(self) -> list:
        return list(self.status['q_wxyz'])


class Progress:
    """One status line: sim time, real-time factor, ETA (a line every few s when not a tty)."""

    def __init__(self, label: str, duration: float, stream=sys.stdout):
        self.label = label
        self.duration = duration
        self.stream = stream
        self.tty = stream.isatty()
        self.last_print = 0.0

    def update(self, status: dict, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last_print < (0.2 if self.tty else 5.0):
            return
        self.last_print = now
        t, wall = float(status.get('t', 0.0)), float(status.get('wall_s', 0.0))
        rtf = t / wall if wall > 0 else 0.0
        eta = (self.duration - t) / rtf if rtf > 0 and self.duration > 0 else math.nan
        if math.isnan(eta):
            text = f'[{self.label}] sim t = {t:7.2f} s'
        else:
            text = (
                f'[{self.label}] sim t = {t:7.2f} / {self.duration:g} s   RTF {rtf:5.2f}   '
                f'ETA {eta:5.0f} s'
            )
        self.stream.write(('\r' + text + '   ') if self.tty else text + '\n')
        self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


def run_info(scenario: dict, controller: str, params: dict, realtime: bool) -> dict:
    """What a bag carries about its run: enough to reproduce it (docs/interfaces.md, "Bags")."""
    return {
        'scenario': scenario['name'],
        'scenario_file': scenario['path'],
        'scenario_yaml': scenario['text'],
        'variant': scenario.get('variant'),
        'controller': controller,
        'control_law': registered_controller(scenario, controller),
        'mode': 'realtime' if realtime else 'lockstep',
        'seed': int(scenario['seed']),
        'duration_s': float(scenario['duration']),
        'parameters': params,
        'code_version': paths.code_version(),
    }


def build_children(
    run_dir: Path, params: dict, realtime: bool, recording: bool, controller: str
) -> list[Child]:
    """The run's processes: the recorder (if ``recording``) first, then NODES' order, with the
    link node (when ``params`` has ``link``) before the controller, whose own ``imu`` and
    ``rotors/thrust_cmd`` are then remapped under the link's ``controller_prefix``."""
    children = []
    if recording:  # --controller: the registered one (the recorder waits for its telemetry)
        rec = [
            str(paths.executable('quad_ftc_experiment', 'recorder')),
            '--output',
            str(run_dir / 'bag'),
            '--controller',
            params['controller']['controller'],
            '--mode',
            'realtime' if realtime else 'lockstep',
            '--run-info',
            str(run_dir / 'run_info.json'),
            '--ros-args',
            '-p',
            'use_sim_time:=true',
        ]
        children.append(Child('recorder', rec, run_dir / 'logs' / 'recorder.log'))
    link = params.get('link')
    nodes = list(NODES)
    if link is not None:
        nodes.insert(nodes.index(next(n for n in NODES if n[0] == 'controller')), LINK_NODE)
    for name, pkg, exe in nodes:
        values = nested_link_parameters(params[name]) if name == 'link' else params[name]
        pfile = write_params_file(run_dir / 'params' / f'{name}.yaml', name, values)
        cmd = [str(paths.executable(pkg, exe)), '--ros-args', '--params-file', str(pfile)]
        if name == 'controller' and link is not None:
            cmd += link_remaps(link['controller_prefix'])
        if name not in ('plant', 'link'):
            # the plant owns /clock (in both time modes); the link's delays are wall time
            cmd += ['-p', 'use_sim_time:=true']
        children.append(Child(name, cmd, run_dir / 'logs' / f'{name}.log'))
    return children


def link_remaps(controller_prefix: str) -> list[str]:
    """The controller's remapping onto the link: its two control topics only (its telemetry
    stays where the recorder records it)."""
    out = []
    for topic in ('imu', 'rotors/thrust_cmd'):
        out += ['-r', f'{topic}:={prefixed(controller_prefix, topic)}']
    return out


def child_env(domain_id: int, run_dir: Path, side: str | None = None, address: str | None = None):
    """The children's environment: the run's domain, localhost discovery, unbuffered output, and
    the rig's Fast DDS writer profile (quick repair of a lost sample) unless the user configured a
    profile of their own (see fastdds_profile).

    Split hosts (``side`` and its veth ``address``): the side's profile
    (``fastdds_profile_<side>.xml``) binds its one UDPv4 transport to ``address`` with the builtin
    transports (shared memory) off, and replaces the user's; discovery range SUBNET (with
    LOCALHOST rmw_fastrtps would replace the profile's transports by its own localhost ones)
    reaches no further than the veth, the side's namespace having no other interface but its
    loopback."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST' if side is None else 'SUBNET'
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    if side is None:
        fastdds_profile.apply(env, path=run_dir / 'fastdds_profile.xml')
        return env
    for var in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY', 'ROS_DISCOVERY_SERVER'):
        env.pop(var, None)  # peers or servers outside the namespaces cannot be reached
    path = run_dir / f'fastdds_profile_{side}.xml'
    fastdds_profile.apply(env, path=path, interface_address=address)
    return env


def side_envs(domain_id: int, run_dir: Path, topo: netns.SplitTopology | None) -> dict:
    """``{side: environment}`` of the run's children (:func:`child_env`): one, local, or one per
    side of the split topology ``topo``."""
    if topo is None:
        return {netns.LOCAL_SIDE: child_env(domain_id, run_dir)}
    return {
        side: child_env(domain_id, run_dir, side, address)
        for side, address in topo.addresses.items()
    }


@contextlib.contextmanager
def hosts_topology(scenario: dict, domain_id: int):
    """The run's split-hosts topology (host.netns), removed however the run ends; None with
    ``hosts: local``. A LaunchError when it cannot be made."""
    if scenario.get('hosts', 'local') != 'split':
        yield None
        return
    try:
        with netns.split_topology(domain_id) as topo:
            yield topo
    except netns.TopologyError as exc:
        raise LaunchError(f'--hosts split: {exc}') from None


@dataclass
class RunWatch:
    """What the launcher learns while a run goes: the plant's final status (None until done) and
    the children's counts when stepping began and ended (procstat)."""

    done: dict | None = None
    stat0: procstat.Snapshot | None = None
    stat1: procstat.Snapshot | None = None


def prepare_run(
    scenario: dict,
    controller: str,
    run_dir: Path,
    realtime_mode: bool,
    recording: bool,
    rt_priority: int,
    where: placement.Placement,
    topo: netns.SplitTopology | None = None,
) -> list[Child]:
    """The run directory (``run_info.json``, params files, no stale status) and its children,
    each with its CPUs, for RT_NODES its real-time priority, and (split hosts) its side."""
    status_path = run_dir / 'status' / 'plant.json'
    params = effective_parameters(
        scenario,
        controller,
        realtime_mode,
        recording,
        extra={'plant': {'status_file': str(status_path)}},
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    status_path.unlink(missing_ok=True)
    info = run_info(scenario, controller, params, realtime_mode)
    info['placement'] = where.to_dict()
    children = build_children(run_dir, params, realtime_mode, recording, controller)
    for c in children:
        c.cpus = where.cpus_for(c.name)
        if rt_priority > 0 and c.name in RT_NODES:
            c.rt_priority = rt_priority
        if topo is not None:
            c.side = netns.SIDE_OF[c.name]
            c.namespace = topo.namespaces[c.side]
    info['hosts'] = netns.hosts_record(topo, [c.name for c in children])
    (run_dir / 'run_info.json').write_text(json.dumps(info, indent=1))
    return children


def start_children(
    children: list[Child], envs: dict, rt_priority: int, where: placement.Placement, stream
) -> None:
    """Start every child (``envs``: the environment of each side, :func:`side_envs`); say which
    got SCHED_FIFO and the placement, and what was not permitted."""
    for c in children:
        try:
            c.start(envs[c.side], paths.project_root())
        except (OSError, subprocess.SubprocessError) as exc:  # e.g. its side's namespace is gone
            raise LaunchError(f'node {c.name!r} could not be started: {exc}') from None
    wanted = [c.name for c in children if c.rt_priority > 0]
    if wanted:
        got = [c.name for c in children if c.rt_priority > 0 and is_fifo(c.proc.pid)]
        refused = '' if got == wanted else ' (not permitted: normal scheduling, expect jitter)'
        stream.write(
            f'run_experiment: SCHED_FIFO priority {rt_priority} for '
            f'{", ".join(got) or "none"}{refused}\n'
        )
    if where.mode != 'free':
        wrong = [
            c.name
            for c in children
            if c.cpus is not None and placement.affinity_of(c.proc.pid) != c.cpus
        ]
        unplaced = (
            f' (not applied to {", ".join(wrong)}: the scheduler places them)' if wrong else ''
        )
        stream.write(f'run_experiment: placement {where.describe()}{unplaced}\n')


def follow_run(
    children: list[Child],
    status_path: Path,
    progress: Progress,
    watch: RunWatch,
    stop,
    controller: str,
) -> None:
    """Poll the plant's status until it says done (``watch.done``); a LaunchError when a child
    dies first or ``stop`` is set."""
    plant = next(c for c in children if c.name == 'plant')
    while watch.done is None:
        time.sleep(STATUS_POLL_S)
        status = read_status(status_path)
        phase = status['phase'] if status is not None else None
        if watch.stat0 is None and phase in ('running', 'done'):
            watch.stat0 = procstat.snapshot(children)
        if phase == 'running' and status.get('t', 0.0) > 0.0:
            progress.update(status)  # (t = 0: peers ready, not stepping yet)
        elif phase == 'done':
            watch.done = status
            break
        if stop is not None and stop.is_set():
            raise LaunchError(
                f'{controller}: stopped (another run of the experiment failed or was interrupted)'
            )
        for c in children:
            code = c.proc.poll()
            if code is None:
                continue
            status = read_status(status_path)
            if c is plant and code == 0 and status is not None and status['phase'] == 'done':
                watch.done = status  # exited right after writing it
                break
            raise LaunchError(death_message(c, code))


def wait_plant_exit(plant: Child) -> None:
    """Let the plant exit by itself (it is done); a LaunchError if it fails doing so."""
    try:
        code = plant.proc.wait(timeout=PLANT_EXIT_S)
    except subprocess.TimeoutExpired:
        code = None
    if code not in (0, None):
        raise LaunchError(death_message(plant, code, f'exited with code {code} after done'))


def stop_run(children: list[Child], run_dir: Path, watch: RunWatch, stream) -> dict[str, str]:
    """Stop every child, the recorder first, while the other nodes still run, so their reliable
    writers deliver (and repair) what a lagging recorder has not received yet; then the rest. On
    a normal end the plant waited for its readers' acknowledgements before it was done; when a
    node died, the survivors' last messages still reach the bag. ``logs/stop.json`` says how each
    ended, with the page faults and CPU time while the plant stepped."""
    t_stop = time.monotonic()
    ended = {}
    rec = next((c for c in children if c.name == 'recorder'), None)
    if rec is not None:
        ended = stop_all([rec])
    ended.update(stop_all([c for c in children if c.name not in ended]))
    forced = {n: how for n, how in ended.items() if 'SIGTERM' in how or 'SIGKILL' in how}
    if forced:
        stream.write(f'run_experiment: warning: had to escalate to stop: {forced}\n')
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    (run_dir / 'logs' / 'stop.json').write_text(
        json.dumps(
            {
                'stop_wall_s': round(time.monotonic() - t_stop, 2),
                'children': ended,
                'page_faults_during_run': procstat.during(watch.stat0, watch.stat1),
                'cpu_during_run': procstat.cpu_during(watch.stat0, watch.stat1),
            },
            indent=2,
        )
    )
    return ended


def run_one(
    scenario: dict,
    controller: str,
    run_dir: Path,
    realtime: bool,
    record: bool,
    domain_id: int,
    stream=sys.stdout,
    rt_priority: int = 0,
    stop=None,
    where: placement.Placement | None = None,
) -> RunResult:
    """One run; ``stop`` (a threading.Event, --jobs): when set, the run is stopped with a
    LaunchError; ``where``: the CPUs of its processes (default: free, the scheduler's choice)."""
    where = where or placement.Placement('free')
    recording = bool(record)
    variant = scenario.get('variant')
    label = controller if variant is None else f'{variant}/{controller}'
    progress = Progress(label, float(scenario['duration']), stream)
    wall0 = time.monotonic()
    watch = RunWatch()
    # split hosts: the namespaces go only after every child is stopped (stop_run)
    with hosts_topology(scenario, domain_id) as topo:
        children = prepare_run(
            scenario, controller, run_dir, realtime, recording, rt_priority, where, topo
        )
        try:
            envs = side_envs(domain_id, run_dir, topo)
            start_children(children, envs, rt_priority, where, stream)
            status_path = run_dir / 'status' / 'plant.json'
            follow_run(children, status_path, progress, watch, stop, controller)
            watch.stat1 = procstat.snapshot(children)
            progress.update(watch.done, force=True)
            progress.finish()
            wait_plant_exit(next(c for c in children if c.name == 'plant'))
        finally:
            failed = watch.done is None
            stop_run(children, run_dir, watch, stream)
            if failed:
                progress.finish()
    rec = next((c for c in children if c.name == 'recorder'), None)
    if rec is not None and rec.proc.returncode not in (0, None):
        raise LaunchError(death_message(rec, rec.proc.returncode, 'failed while closing the bag'))
    return RunResult(
        controller,
        scenario.get('variant'),
        run_dir,
        time.monotonic() - wall0,
        watch.done,
        run_dir / 'bag' if recording else None,
        list(rec.tail) if rec is not None else [],
    )


def death_message(child: Child, code: int, what: str | None = None) -> str:
    """The failure of ``child``: how it ended and its last output lines."""
    if child.reader is not None:
        child.reader.join(timeout=1.0)
    how = f'was killed by signal {-code}' if code < 0 else f'exited with code {code}'
    lines = '\n'.join('    ' + ln for ln in list(child.tail)[-15:]) or '    (no output)'
    return (
        f'node {child.name!r} {what or how} (pid {child.proc.pid}); last output lines '
        f'({child.log_path}):\n{lines}'
    )


# ----- summary --------------------------------------------------------------------------------
def summarize(
    result: RunResult, scenario: dict, stream=sys.stdout, loaded: dict | None = None
) -> dict:
    """The run's line and its Table 1 on ``stream``; the JSON-able summary. ``loaded``: where the
    loaded bag is kept, by resolved path, for the report (which would load it again otherwise)."""
    q_d = (scenario['nodes'].get('controller') or {}).get('q_desired_wxyz', [1.0, 0.0, 0.0, 0.0])
    out = {
        'controller': result.controller,
        'variant': result.variant,
        'sim_time_s': result.sim_time,
        'wall_s': round(result.wall, 2),
        'rtf': result.rtf,
        'final_attitude_error_deg': angle_between_deg(result.final_q_wxyz, q_d),
    }
    w = stream.write
    w(
        f'--- {result.controller}: {result.sim_time:g} s of sim time in {result.wall:.1f} s wall '
        f'(stepping RTF {result.rtf:.2f}); final attitude error '
        f'{out["final_attitude_error_deg"]:.4f} deg\n'
    )
    if result.bag is None:
        w('    (no bag recorded: metrics from the plant only)\n')
        return out
    counts = [ln.strip() for ln in result.recorder_lines if 'recorder:' in ln and 'wrote' in ln]
    if counts:
        w(f'    {counts[-1]}\n')
    try:
        from quad_ftc_experiment.analysis import metrics
        from quad_ftc_experiment.analysis.report import attitude_errors
        from quad_ftc_experiment.bags.reader import load_run

        run = load_run(result.bag)
        if loaded is not None:
            loaded[Path(result.bag).resolve()] = run
        errors = attitude_errors(run)
        source = 'truth' if 'truth' in errors else 'measured'
        if source not in errors:
            w('    (bag has neither ground_truth/odometry nor control/attitude_error)\n')
            return out
        t, eq = errors[source]
        rows = metrics.table1_from_quat(t, eq, run.fault_times)
        what = 'ground truth' if source == 'truth' else 'measured attitude'
        w(f'    Table 1 from the {what}:\n')
    except Exception as exc:  # noqa: BLE001 - the summary must not hide a finished run
        w(f'    (metrics failed: {type(exc).__name__}: {exc})\n')
        return out
    out['table1'] = [r.to_dict() for r in rows]
    for r in rows:
        w(f'    {r.name:<22s} {r.text}\n')
    return out


# ----- entry point ----------------------------------------------------------------------------
def parse_args(argv):
    ap = argparse.ArgumentParser(prog='run_experiment.py', description=__doc__.split('\n\n')[0])
    ap.add_argument(
        'scenario', help='scenario name in scenarios/ (e.g. paper, smoke) or a YAML path'
    )
    ap.add_argument('--controller', help="comma-separated controllers (default: the scenario's)")
    ap.add_argument('--out', help='output directory (default runs/<scenario>-<YYYYmmdd-HHMMSS>)')
    ap.add_argument('--realtime', action='store_true', help='wall-clock mode instead of lockstep')
    ap.add_argument(
        '--rt-priority',
        type=int,
        default=None,
        metavar='N',
        help=f'run plant and controller (and the link node) SCHED_FIFO at priority N, as a '
        f'real-time executive would (default: {RT_PRIORITY} with --realtime, 0 = normal '
        f'scheduling in lockstep; needs root or CAP_SYS_NICE, else a warning). '
        f'In lockstep it only makes the run faster on a loaded machine; the '
        f'flight is the same.',
    )
    ap.add_argument('--seed', type=int, help='plant noise seed (overrides the scenario)')
    ap.add_argument('--duration', type=float, help='sim time [s] (overrides the scenario)')
    ap.add_argument('--no-record', action='store_true', help='do not start the recorder')
    ap.add_argument(
        '--hosts',
        choices=HOSTS_MODES,
        default=None,
        help="split: the controller in a network namespace of its own, joined to the plant's "
        '(plant, injector, recorder) by a veth pair, DDS over UDPv4 on it only (needs root or '
        'CAP_NET_ADMIN and CAP_SYS_ADMIN); local: every node on this host. Default: the '
        "scenario's hosts key (local). The flight is the same either way.",
    )
    ap.add_argument(
        '--link',
        metavar='FILE',
        help="a YAML file of the link node's parameters, as the scenario's link key holds them "
        '(seed, control_qos, imu: {delay_s, jitter_s, loss_model, loss_prob, ...}, thrust_cmd: '
        "{...}); replaces the scenario's link. With a direction impaired the launcher starts "
        "link_node between plant and controller (on the plant's side with --hosts split), "
        'otherwise none. In lockstep the flight is the same; each loss costs one re-send '
        'period of wall time.',
    )
    ap.add_argument(
        '--control-qos',
        choices=CONTROL_QOS,
        default=None,
        help='reliability of imu and rotors/thrust_cmd for every endpoint of the run (plant, '
        "controller, link node); default: the scenario's control_qos, else its link's, else "
        'reliable. Best effort drops a lost message instead of retransmitting it.',
    )
    ap.add_argument('--no-report', action='store_true', help='do not write the report at the end')
    ap.add_argument(
        '--placement',
        choices=placement.MODES,
        default=None,
        help='pair: plant and controller share one CPU (a lockstep step is a '
        'chain: on a VM each hop between two vCPUs wakes a halted one), the '
        'other processes use the other CPUs; free: the scheduler places every '
        'process. Default: pair in lockstep, free with --realtime (its timing '
        'is measured so). The flight is the same either way.',
    )
    ap.add_argument(
        '--jobs',
        type=int,
        default=1,
        metavar='N',
        help='run up to N of the runs at the same time, each on a ROS domain of its '
        'own (lockstep flights are the same; every bag is checked for sequence '
        'gaps); default 1',
    )
    return ap.parse_args(argv)


def write_report(out: Path, loaded: dict | None = None, workers: int = 1) -> int:
    """Table 1 beside the paper, metrics.json and the figures in ``OUT/report``
    (:mod:`quad_ftc_experiment.analysis.report`; ``loaded``: the runs the summaries loaded;
    ``workers``: processes for the figures). A failed analysis fails the run (the bags stay)."""
    from quad_ftc_experiment.analysis import report

    print(f'run_experiment: analysing the bags -> {out / "report"}', flush=True)
    code = report.main(
        [str(out), '--out', str(out / 'report'), '--workers', str(workers)], loaded=loaded
    )
    if code != 0:
        print(f'run_experiment: error: the analysis exited {code}', file=sys.stderr, flush=True)
        return 1
    return 0


def run_plan_concurrently(
    plan: list,
    args,
    record: bool,
    first_domain: int,
    rt_priority: int,
    loaded: dict | None = None,
    pair_cpus: placement.PairCpus | None = None,
) -> list:
    """``--jobs N``: the plan's runs, up to N at once (quad_ftc_experiment.runner.parallel), each
    on its own domain (the first on the launcher's) and its own placement slot (with ``pair_cpus``
    holding CPUs: its own CPU for plant and controller); summaries in plan order. A bag with
    sequence gaps fails."""
    import io

    from quad_ftc_experiment.bags.reader import bag_sequence_gaps
    from quad_ftc_experiment.runner import parallel

    lock = threading.Lock()
    stream = parallel.LineStream(sys.stdout, lock)
    free = [first_domain]
    slots = min(args.jobs, len(plan))
    free_slots = list(range(slots - 1, -1, -1))  # popped from the end: slot 0 first
    pair_cpus = pair_cpus or placement.PairCpus('free', 0)
    summaries = []

    def run(job, stop):
        variant, sc, ctl, run_dir = job
        with lock:
            domain = free.pop() if free else domains.allocate(*domains.LAUNCHER_RANGE)
            slot = free_slots.pop()
        stream.write(
            f'run_experiment: {variant + ": " if variant else ""}{ctl} on ROS_DOMAIN_ID={domain}\n'
        )
        try:
            return run_one(
                sc,
                ctl,
                run_dir,
                args.realtime,
                record,
                domain,
                stream=stream,
                rt_priority=rt_priority,
                stop=stop,
                where=pair_cpus.plan(slot, slots),
            )
        finally:
            with lock:
                free.append(domain)
                free_slots.append(slot)

    def done(i, result):
        # the recorder's count (metadata.yaml)
        gaps = bag_sequence_gaps(result.bag) if result.bag is not None else {}
        text = io.StringIO()
        summaries.append(summarize(result, plan[i][1], stream=text, loaded=loaded))
        stream.write(text.getvalue())
        if gaps:
            raise LaunchError(f'{result.out}: the bag lost messages (sequence gaps {gaps})')

    parallel.run_concurrently(plan, args.jobs, run, done)
    return summaries


def check_args(args, scenario: dict) -> list | None:
    """The controllers to run, or None after a one-line error (exit code 2)."""
    if args.jobs < 1 or (args.jobs > 1 and args.realtime):
        # real-time runs measure timing: two at once on the same cores would measure each other
        _error(f'--jobs {args.jobs}: accepted: 1 or more, and 1 with --realtime')
        return None
    controllers = args.controller.split(',') if args.controller else list(scenario['controllers'])
    known = controller_names(scenario)
    bad = [c for c in controllers if not resolvable_controller(c, known)]
    if bad:
        _error(f'unknown controller(s) {bad}; accepted: {", ".join(known)} (or module:Class)')
        return None
    return controllers


def split_hosts_possible() -> bool:
    """Whether this process may make network namespaces; else a one-line error (exit code 2)."""
    why_not = netns.why_not_possible()
    if why_not is None:
        return True
    fix = 'run as root, or with --hosts local' if 'root' in why_not else 'run with --hosts local'
    _error(f'--hosts split {why_not}; {fix}')
    return False


def _error(text: str) -> None:
    print(f'run_experiment: error: {text}', file=sys.stderr, flush=True)


def make_plan(scenario: dict, args, controllers: list, out: Path) -> list:
    """``(variant, scenario, controller, run_dir)`` of every run, in order."""
    plan = []
    for variant, sc in scenario_variants(scenario):
        if args.seed is not None:
            sc['seed'] = args.seed
        for ctl in variant_controllers(sc, controllers, from_command_line=bool(args.controller)):
            plan.append((variant, sc, ctl, out / variant / ctl if variant else out / ctl))
    return plan


def run_plan(
    plan: list, args, record: bool, domain: int, loaded: dict | None, pair_cpus: placement.PairCpus
) -> list:
    """Every run of the plan (``--jobs``: several at once); their summaries in plan order."""
    rt_priority = (
        args.rt_priority if args.rt_priority is not None else (RT_PRIORITY if args.realtime else 0)
    )
    if min(args.jobs, len(plan)) > 1:
        return run_plan_concurrently(plan, args, record, domain, rt_priority, loaded, pair_cpus)
    summaries = []
    where = pair_cpus.plan()
    for variant, sc, ctl, run_dir in plan:
        if variant is not None:
            print(f'run_experiment: variant {variant}: {ctl}', flush=True)
        result = run_one(
            sc, ctl, run_dir, args.realtime, record, domain, rt_priority=rt_priority, where=where
        )
        summaries.append(summarize(result, sc, loaded=loaded))
        sys.stdout.flush()
    return summaries


def scenario_of_args(args) -> dict | None:
    """The scenario with the command line's changes (link file, seed, duration, hosts, control
    QoS); None after a one-line error."""
    try:
        scenario = load_scenario(args.scenario)
        if args.link is not None:
            scenario['link'] = load_link_file(args.link)
        if args.control_qos is not None:
            scenario['control_qos'] = args.control_qos
            if scenario.get('link'):  # the command line wins over the link's own
                scenario['link'] = {**scenario['link'], 'control_qos': args.control_qos}
        run_control_qos(scenario)
    except ScenarioError as exc:
        _error(str(exc))
        return None
    if args.seed is not None:
        scenario['seed'] = args.seed
    if args.duration is not None:
        scenario['duration'] = args.duration
    if args.hosts is not None:
        scenario['hosts'] = args.hosts
    return scenario


def experiment(args) -> int:
    """The command after parsing: every run, the summaries, the report. Ctrl-C or SIGTERM while
    the runs go stops their nodes (run_one's ``finally``) and ends it with 128 + the signal."""
    scenario = scenario_of_args(args)
    if scenario is None:
        return 2
    controllers = check_args(args, scenario)
    if controllers is None:
        return 2
    if scenario['hosts'] == 'split' and not split_hosts_possible():
        return 2
    stamp = _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = Path(args.out) if args.out else paths.runs_dir() / f'{scenario["name"]}-{stamp}'
    out.mkdir(parents=True, exist_ok=True)
    record = scenario['record'] and not args.no_record
    try:
        domain = domains.launcher_domain()
    except domains.DomainError as exc:
        _error(str(exc))
        return 2
    mode = 'realtime' if args.realtime else 'lockstep'
    split = scenario['hosts'] == 'split'
    print(
        f'run_experiment: scenario {scenario["name"]} ({scenario["duration"]:g} s, {mode}, '
        f'seed {scenario["seed"]}), controllers {", ".join(controllers)}, '
        f'ROS_DOMAIN_ID={domain}'
        + (', hosts split (controller in a network namespace of its own)' if split else '')
        + (', through the link node' if link_runs(scenario) else ''),
        flush=True,
    )
    summaries = []
    loaded = {} if record and not args.no_report else None  # the summaries' bags, for the report
    code = 0
    placement_mode = args.placement or ('free' if args.realtime else 'pair')
    try:
        plan = make_plan(scenario, args, controllers, out)
        # the pair CPUs, held while the runs go so that another launcher picks other ones (the
        # report needs none)
        with placement.PairCpus(placement_mode, min(args.jobs, len(plan))) as pair_cpus:
            if pair_cpus.starved:
                print(
                    'run_experiment: placement free: every CPU is the pair CPU of another '
                    'running launcher',
                    flush=True,
                )
            summaries = run_plan(plan, args, record, domain, loaded, pair_cpus)
    except (LaunchError, ScenarioError) as exc:
        print(f'\nrun_experiment: error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except KeyboardInterrupt as exc:
        print(
            f'\nrun_experiment: {processes.interrupt_word(exc)}; all nodes stopped',
            file=sys.stderr,
            flush=True,
        )
        code = processes.exit_code(exc)
    (out / 'summary.json').write_text(
        json.dumps(
            {'scenario': scenario['name'], 'mode': mode, 'runs': summaries}, indent=2, default=str
        )
    )
    if code == 0 and record and not args.no_report:
        code = write_report(out, loaded, workers=args.jobs)  # --jobs N: N figure processes too
    print(f'run_experiment: output in {out}', flush=True)
    return code


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return processes.run_command('run_experiment', experiment, args)
