"""Experiment launcher: ``scripts/run_experiment.py SCENARIO [options]`` (this module does the work).

For each controller of the scenario it starts, as separate processes exactly as ``ros2 run`` would
(the built executables ``ros2_ws/install/<pkg>/lib/<pkg>/<exe> --ros-args --params-file F ...``):

* the recorder ``scripts/hils/recorder.py --output <run>/<controller>/bag`` (if that file exists),
* ``injector_node`` (quad_ftc_fault), ``controller_node`` (quad_ftc_control) with
  ``use_sim_time:=true``, and ``plant_node`` (quad_ftc_sim), which owns ``/clock`` in lockstep;

each in its own process group (``start_new_session``), on a run-specific ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. It shows progress on one line (sim time from the
plant's ``progress`` log lines, real-time factor, ETA), and when the plant logs ``done`` it stops
everything: SIGINT to each process group, SIGTERM then SIGKILL after a grace period, every child
reaped. If a node dies first, the run stops, the node is named with its last output lines and the
exit code is non-zero. A summary of metrics (``hils.metrics`` on the recorded bag) follows each
run; the output directory is printed at the end.

Scenario files (``scenarios/<name>.yaml``)::

    description: text
    duration: 170.0            # sim time [s]
    seed: 0                    # plant noise seed
    controllers: [iifc, smc]   # one run per controller
    record: true               # run the recorder (if scripts/hils/recorder.py exists)
    fault_schedule:            # quad_ftc_fault schedule (faults.py format), or
      faults: [...]
    # fault_schedule_file: path relative to the scenario file
    params_files:              # profiles loaded before the overrides below, per node: a name in
      plant: [plant_rig.yaml]  #   the package's installed config/ or a path relative to the scenario
      controller: [controller_rig.yaml]
    nodes:                     # per-node parameter overrides (ros__parameters), applied last
      plant: {...}
      controller: {...}
      injector: {...}

Log files, parameter files and the bag of a run are under ``<out>/<controller>/``.
"""
from __future__ import annotations

import argparse
import collections
import datetime as _dt
import copy
import json
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from hils import fastdds_profile

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / 'ros2_ws' / 'install'
SCENARIOS = ROOT / 'scenarios'
RECORDER = ROOT / 'scripts' / 'hils' / 'recorder.py'
NODES = (  # (name, package, executable); started in this order (the plant last)
    ('injector', 'quad_ftc_fault', 'injector_node'),
    ('controller', 'quad_ftc_control', 'controller_node'),
    ('plant', 'quad_ftc_sim', 'plant_node'),
)
SCENARIO_KEYS = {'description', 'duration', 'seed', 'controllers', 'record', 'fault_schedule',
                 'fault_schedule_file', 'nodes', 'params_files', 'startup_timeout', 'variants'}
# A variant (e.g. a plant profile) replaces these keys of the scenario for its runs; its
# ``controllers`` narrows the scenario's list (a variant that only makes sense for one controller).
VARIANT_KEYS = {'description', 'seed', 'params_files', 'nodes', 'controllers'}
GRACE_INT = 10.0    # s after SIGINT (the recorder closes its bag) before SIGTERM
GRACE_TERM = 3.0    # s after SIGTERM before SIGKILL
_PROGRESS = re.compile(r'progress t=([0-9.eE+-]+) s')
_DONE = re.compile(r'\bdone t=([0-9.eE+-]+) s .*rtf=([0-9.naninf]+) q_wxyz=\[([^\]]*)\]')
_READY = re.compile(r'peers ready')


try:  # loaded before any fork: the child only makes one foreign call (see _die_with_parent)
    import ctypes
    _LIBC = ctypes.CDLL(None, use_errno=True)
except OSError:  # pragma: no cover - not Linux/glibc
    _LIBC = None
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the launcher dies, even by SIGKILL (Linux).

    Every node and the recorder shut down cleanly on SIGTERM, so a killed launcher leaves no
    orphan behind either (the process groups are otherwise detached from it).
    """
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


class LaunchError(RuntimeError):
    """The run failed; the message names what and is printed as is."""


# ----- scenarios ------------------------------------------------------------------------------
def scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.exists():
        if not p.is_file():
            raise LaunchError(f'scenario file {p} does not exist')
        return p.resolve()
    cand = SCENARIOS / f'{name_or_path}.yaml'
    if not cand.is_file():
        known = sorted(x.stem for x in SCENARIOS.glob('*.yaml'))
        raise LaunchError(f'unknown scenario {name_or_path!r}; known: {", ".join(known)} (or give a path)')
    return cand


def _resolve_params_files(path: Path, params_files) -> dict:
    """``{node: [file, ...]}`` with each name resolved to an absolute path (the scenario's folder, then
    the package's installed ``config/``)."""
    pkg_of = {n: pkg for n, pkg, _ in NODES}
    if not isinstance(params_files, dict) or set(params_files) - set(pkg_of):
        raise LaunchError(f'{path}: params_files must map plant/controller/injector to lists of files')
    resolved = {}
    for node, files in params_files.items():
        files = [files] if isinstance(files, str) else list(files or [])
        out = []
        for f in files:
            cands = [Path(f) if Path(f).is_absolute() else path.parent / f,
                     INSTALL / pkg_of[node] / 'share' / pkg_of[node] / 'config' / f]
            hit = next((c for c in cands if c.is_file()), None)
            if hit is None:
                raise LaunchError(f'{path}: params file {f!r} for {node} not found (looked in '
                                  f'{", ".join(str(c.parent) for c in cands)})')
            out.append(str(hit.resolve()))
        resolved[node] = out
    return resolved


def scenario_variants(scenario: dict) -> list[tuple[str | None, dict]]:
    """``[(variant name, scenario for it)]``; ``[(None, scenario)]`` without variants. A variant's
    ``params_files``, ``seed`` and ``controllers`` replace the scenario's, its ``nodes`` overrides are
    merged per node."""
    variants = scenario.get('variants')
    if not variants:
        return [(None, scenario)]
    out = []
    for name, v in variants.items():
        sc = copy.deepcopy({k: val for k, val in scenario.items() if k != 'variants'})
        if 'params_files' in v:
            sc['params_files'] = copy.deepcopy(v['params_files'])
        if 'seed' in v:
            sc['seed'] = v['seed']
        if 'controllers' in v:
            sc['controllers'] = list(v['controllers'])
            sc['variant_controllers'] = True
        for node, over in (v.get('nodes') or {}).items():
            sc['nodes'][node] = {**(sc['nodes'].get(node) or {}), **(over or {})}
        out.append((name, sc))
    return out


def variant_controllers(sc: dict, controllers: list[str], from_command_line: bool) -> list[str]:
    """Controllers to run on one variant: its own ``controllers`` if it has them (narrowed to those
    asked for with ``--controller``), else the run's list (``--controller``'s, or the scenario's)."""
    if not sc.get('variant_controllers'):
        return list(controllers)
    return [c for c in sc['controllers'] if not from_command_line or c in controllers]


def load_scenario(name_or_path: str) -> dict:
    """Read and check a scenario YAML; returns it with defaults filled in."""
    path = scenario_path(name_or_path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise LaunchError(f'{path}: invalid YAML: {str(exc).splitlines()[0]}') from None
    if not isinstance(doc, dict):
        raise LaunchError(f'{path}: expected a mapping at the top level')
    unknown = sorted(set(doc) - SCENARIO_KEYS)
    if unknown:
        raise LaunchError(f'{path}: unknown key(s) {unknown}; accepted: {sorted(SCENARIO_KEYS)}')
    doc.setdefault('duration', 10.0)
    doc.setdefault('seed', 0)
    doc.setdefault('controllers', ['iifc', 'smc'])
    doc.setdefault('record', True)
    doc.setdefault('nodes', {})
    doc.setdefault('startup_timeout', 60.0)
    if not isinstance(doc['nodes'], dict) or set(doc['nodes']) - {n for n, _, _ in NODES}:
        raise LaunchError(f'{path}: nodes must map plant/controller/injector to parameter overrides')
    doc['params_files'] = _resolve_params_files(path, doc.get('params_files', {}))
    variants = doc.get('variants')
    if variants is not None:
        if not isinstance(variants, dict) or not variants:
            raise LaunchError(f'{path}: variants must map names to {{params_files, nodes, seed, description}}')
        for vname, v in variants.items():
            v = {} if v is None else v
            if not isinstance(v, dict) or set(v) - VARIANT_KEYS:
                raise LaunchError(f'{path}: variant {vname!r}: accepted keys {sorted(VARIANT_KEYS)}')
            if 'nodes' in v and (not isinstance(v['nodes'], dict) or set(v['nodes']) - {n for n, _, _ in NODES}):
                raise LaunchError(f'{path}: variant {vname!r}: nodes must map plant/controller/injector')
            if 'controllers' in v and (not isinstance(v['controllers'], list) or not v['controllers']
                                       or set(v['controllers']) - {'iifc', 'smc'}):
                raise LaunchError(f'{path}: variant {vname!r}: controllers must be a non-empty list of '
                                  f'iifc, smc; got {v["controllers"]!r}')
            if 'params_files' in v:
                v['params_files'] = _resolve_params_files(path, v['params_files'])
            variants[vname] = v
    if 'fault_schedule_file' in doc:
        f = Path(doc['fault_schedule_file'])
        doc['fault_schedule_file'] = str(f if f.is_absolute() else (path.parent / f).resolve())
    doc['name'] = path.stem
    doc['path'] = str(path)
    return doc


CLOCK_RATE = 100.0   # /clock rate [Hz] the launcher asks of the plant (see node_parameters)


def profile_value(scenario: dict, node: str, name: str, default):
    """Effective value of parameter ``name`` for ``node``: the scenario's override, else the last
    of its profile files (``params_files``) that sets it, else ``default`` (the node's own)."""
    overrides = scenario['nodes'].get(node) or {}
    if name in overrides:
        return overrides[name]
    value = default
    for f in scenario.get('params_files', {}).get(node, []):
        try:
            doc = yaml.safe_load(Path(f).read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        for entry in doc.values():
            params = (entry or {}).get('ros__parameters', {}) if isinstance(entry, dict) else {}
            if name in params:
                value = params[name]
    return value


def node_parameters(scenario: dict, controller: str, realtime: bool, recording: bool) -> dict:
    """``{node_name: ros__parameters dict}`` for one run.

    Besides the scenario's overrides:

    * plant ``clock_every``: ``/clock`` at about ``CLOCK_RATE`` (100 Hz), not every control step,
      unless the scenario sets it. Nothing needs it faster: control, the bag's analysis and the
      equivalence use the header stamps (t_k), the injector's 50 Hz truth timer and the 1 Hz
      diagnostics timers fire on it, and every sim-time node wakes up for each tick (at 500 Hz the
      injector alone burnt ~0.45 ms of CPU per control step on it). The bag's log times (the
      recorder's sim-time receive time) are then 10 ms steps.
    * real time (``realtime``): the plant applies each command one control period after the sample
      it answers (see plant_node), so the controller gets ``observer_regressor: actuator_model``
      and one more ``actuator_delay_steps`` than its profile has (time constants unchanged), unless
      the scenario sets ``observer_regressor`` itself.
    """
    nodes = scenario['nodes']
    plant = dict(nodes.get('plant') or {})
    plant['duration'] = float(scenario['duration'])
    plant['seed'] = int(scenario['seed'])
    plant['time_mode'] = 'realtime' if realtime else 'lockstep'
    plant['min_imu_subscribers'] = 2 if recording else 1
    plant.setdefault('startup_timeout_s', float(scenario['startup_timeout']))
    if 'clock_every' not in plant:
        rate = float(profile_value(scenario, 'plant', 'control_rate', 500.0))
        plant['clock_every'] = max(1, int(round(rate / CLOCK_RATE)))
    ctl = dict(nodes.get('controller') or {})
    ctl['controller'] = controller
    if realtime and 'observer_regressor' not in ctl:
        ctl['observer_regressor'] = 'actuator_model'
        ctl['actuator_delay_steps'] = int(profile_value(scenario, 'controller', 'actuator_delay_steps', 0)) + 1
    inj = dict(nodes.get('injector') or {})
    if 'fault_schedule' in scenario:
        inj['schedule_yaml'] = yaml.safe_dump(scenario['fault_schedule'], sort_keys=False)
    elif 'fault_schedule_file' in scenario:
        inj['schedule_file'] = scenario['fault_schedule_file']
    return {'injector': inj, 'controller': ctl, 'plant': plant}


def write_params_file(path: Path, node_name: str, params: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({node_name: {'ros__parameters': params}}, sort_keys=False))
    return path


_DOMAIN_LOCK = None   # held for the launcher's lifetime


def pick_domain_id() -> int:
    """``QUAD_FTC_DOMAIN_ID`` if set, else a free one of 50..99, starting from the pid.

    "Free" means no other launcher on this machine holds it: each launcher keeps an exclusive
    ``flock`` on ``<tmp>/quad_ftc_hils-domain-<id>.lock`` while it runs, so two runs at the same
    time never share a domain (tests use 10..49, see tests/conftest.py).
    """
    global _DOMAIN_LOCK
    env = os.environ.get('QUAD_FTC_DOMAIN_ID')
    if env:
        return int(env)
    import fcntl
    import tempfile
    start = os.getpid() % 50
    for i in range(50):
        domain = 50 + (start + i) % 50
        fh = open(Path(tempfile.gettempdir()) / f'quad_ftc_hils-domain-{domain}.lock', 'w')
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _DOMAIN_LOCK = fh
        return domain
    raise LaunchError('no free ROS domain in 50..99 (50 launchers running?); set QUAD_FTC_DOMAIN_ID')


# ----- processes ------------------------------------------------------------------------------
@dataclass
class Child:
    name: str
    cmd: list
    log_path: Path
    proc: subprocess.Popen | None = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=30))
    reader: threading.Thread | None = None
    rt_priority: int = 0     # > 0: SCHED_FIFO at this priority (real-time runs, plant and controller)

    def start(self, env: dict, events: queue.Queue) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        prio = self.rt_priority

        def preexec():
            _die_with_parent()
            if prio > 0:
                try:   # inherited by every thread the node starts (DDS threads included)
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
                except (OSError, AttributeError):
                    pass   # not permitted: normal scheduling; the launcher reports it
        self.proc = subprocess.Popen(self.cmd, env=env, cwd=ROOT, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1, start_new_session=True, errors='replace',
                                     preexec_fn=preexec)
        self.reader = threading.Thread(target=self._read, args=(events,), daemon=True)
        self.reader.start()

    def _read(self, events: queue.Queue) -> None:
        with open(self.log_path, 'w') as log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()
                line = line.rstrip('\n')
                self.tail.append(line)
                events.put((self.name, line))
        events.put((self.name, None))

    def signal_group(self, sig: int) -> None:
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def group_alive(self) -> bool:
        if self.proc is None:
            return False
        try:
            os.killpg(self.proc.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        # the leader may be a zombie until reaped; reap it and look again
        if self.proc.poll() is not None:
            try:
                os.killpg(self.proc.pid, 0)
            except ProcessLookupError:
                return False
        return True


def stop_all(children: list[Child], grace_int: float = GRACE_INT,
             grace_term: float = GRACE_TERM) -> dict[str, str]:
    """SIGINT every process group, then SIGTERM, then SIGKILL; reap every child.

    Returns ``{name: how it ended}``, e.g. ``'exit 0, 0.4 s after SIGINT'`` or ``'SIGKILL'``.
    """
    live = [c for c in children if c.proc is not None]
    t0 = time.monotonic()
    sent = {c.name: None for c in live}
    ended: dict[str, str] = {}
    for c in live:
        if c.proc.poll() is None or c.group_alive():
            c.signal_group(signal.SIGINT)
            sent[c.name] = 'SIGINT'
        else:
            ended[c.name] = f'exit {c.proc.returncode} (before stop)'

    def note_exits():
        for c in live:
            if c.name not in ended and c.proc.poll() is not None and not c.group_alive():
                ended[c.name] = f'exit {c.proc.returncode}, {time.monotonic() - t0:.1f} s after {sent[c.name]}'

    for sig, grace in ((signal.SIGTERM, grace_int), (signal.SIGKILL, grace_term)):
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(c.group_alive() for c in live):
            note_exits()
            time.sleep(0.05)
        note_exits()
        for c in live:
            if c.group_alive():
                c.signal_group(sig)
                sent[c.name] = signal.Signals(sig).name
    deadline = time.monotonic() + 5.0
    for c in live:
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.signal_group(signal.SIGKILL)
            c.proc.wait()
        if c.reader is not None:
            c.reader.join(timeout=2.0)
    note_exits()
    for c in live:
        ended.setdefault(c.name, f'exit {c.proc.returncode} after {sent[c.name]}')
    return ended


# ----- one run --------------------------------------------------------------------------------
@dataclass
class RunResult:
    controller: str
    out: Path
    wall: float
    sim_time: float
    rtf: float
    final_q_wxyz: list | None
    bag: Path | None
    recorder_lines: list


class Progress:
    """One status line: sim time, real-time factor, ETA (a line every few s when not a tty)."""

    def __init__(self, label: str, duration: float, stream=sys.stdout):
        self.label = label
        self.duration = duration
        self.stream = stream
        self.tty = stream.isatty()
        self.t0_wall: float | None = None
        self.last_print = 0.0
        self.t = 0.0

    def started(self) -> None:
        self.t0_wall = time.monotonic()

    def update(self, t: float, force: bool = False) -> None:
        self.t = t
        now = time.monotonic()
        if not force and now - self.last_print < (0.2 if self.tty else 5.0):
            return
        self.last_print = now
        wall = now - self.t0_wall if self.t0_wall else 0.0
        rtf = t / wall if wall > 0 else 0.0
        eta = (self.duration - t) / rtf if rtf > 0 and self.duration > 0 else float('nan')
        text = (f'[{self.label}] sim t = {t:7.2f} / {self.duration:g} s   RTF {rtf:5.2f}   '
                f'ETA {eta:5.0f} s' if not math.isnan(eta) else f'[{self.label}] sim t = {t:7.2f} s')
        if self.tty:
            self.stream.write('\r' + text + '   ')
        else:
            self.stream.write(text + '\n')
        self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


def build_children(run_dir: Path, params: dict, realtime: bool, recording: bool,
                   controller: str, profiles: dict | None = None) -> list[Child]:
    children = []
    python = sys.executable
    if recording:
        rec = [python, str(RECORDER), '--output', str(run_dir / 'bag'), '--controller', controller,
               '--mode', 'realtime' if realtime else 'lockstep', '--ros-args', '-p', 'use_sim_time:=true']
        children.append(Child('recorder', rec, run_dir / 'logs' / 'recorder.log'))
    for name, pkg, exe in NODES:
        pfile = write_params_file(run_dir / 'params' / f'{name}.yaml', name, params[name])
        cmd = [str(INSTALL / pkg / 'lib' / pkg / exe), '--ros-args']
        for prof in (profiles or {}).get(name, []):
            cmd += ['--params-file', prof]        # profiles first: later files override
        cmd += ['--params-file', str(pfile)]
        if name != 'plant':
            cmd += ['-p', 'use_sim_time:=true']   # the plant owns /clock (in both time modes)
        children.append(Child(name, cmd, run_dir / 'logs' / f'{name}.log'))
    return children


def run_one(scenario: dict, controller: str, run_dir: Path, realtime: bool, record: bool,
            domain_id: int, stream=sys.stdout, rt_priority: int = 0) -> RunResult:
    recording = record and RECORDER.is_file()
    params = node_parameters(scenario, controller, realtime, recording)
    children = build_children(run_dir, params, realtime, recording, controller,
                              scenario.get('params_files'))
    if rt_priority > 0:
        for c in children:
            if c.name in RT_NODES:
                c.rt_priority = rt_priority
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    # Every child's reliable writers use the rig's Fast DDS profile (50 ms heartbeat instead of 3 s,
    # see hils/fastdds_profile.py) unless the user configured a profile of their own: a lost sample is
    # repaired within 50 ms, and the plant's end-of-run wait for acknowledgements takes milliseconds
    # (measured without it: /imu acknowledged 1.2-2.9 s after the last sample, every run).
    run_dir.mkdir(parents=True, exist_ok=True)
    fastdds_profile.apply(env, path=run_dir / 'fastdds_profile.xml')
    events: queue.Queue = queue.Queue()
    progress = Progress(controller, float(scenario['duration']), stream)
    wall0 = time.monotonic()
    done = None
    try:
        for c in children:
            c.start(env, events)
        rt = [c.name for c in children if c.rt_priority > 0]
        if rt:
            got = [c.name for c in children if c.rt_priority > 0 and _is_fifo(c.proc.pid)]
            stream.write(f'run_experiment: SCHED_FIFO priority {rt_priority} for {", ".join(got) or "none"}'
                         + ('' if got == rt else ' (not permitted: normal scheduling, expect jitter)') + '\n')
        while done is None:
            try:
                name, line = events.get(timeout=0.1)
            except queue.Empty:
                name, line = None, None
            if line is not None and name == 'plant':
                if _READY.search(line):
                    progress.started()
                m = _PROGRESS.search(line)
                if m:
                    progress.update(float(m.group(1)))
                m = _DONE.search(line)
                if m:
                    done = m
                    break
            for c in children:
                code = c.proc.poll()
                if code is None:
                    continue
                if c.name == 'plant' and code == 0:
                    # the plant exited 0: its 'done' line may still be in the pipe
                    c.reader.join(timeout=2.0)
                    done = _drain_for_done(events)
                    if done:
                        break
                raise LaunchError(_death_message(c, code))
        progress.update(float(done.group(1)), force=True)
        progress.finish()
        plant = next(c for c in children if c.name == 'plant')
        try:                                   # let the plant exit by itself (it logged 'done')
            code = plant.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            code = None
        if code not in (0, None):
            raise LaunchError(_death_message(plant, code, f'exited with code {code} after done'))
    finally:
        progress_failed = done is None
        t_stop = time.monotonic()
        ended = {}
        rec = next((c for c in children if c.name == 'recorder'), None)
        if rec is not None:
            # the recorder first, while the other nodes still run, so their reliable writers
            # deliver (and repair) what a lagging recorder has not received yet; then the rest. On a
            # normal end the plant waited for its readers' acknowledgements before 'done'; when a
            # node died, the survivors' last messages still reach the bag (a SIGKILLed plant's bag
            # lost 2-4 of the live controller's last commands when all were stopped at once)
            ended = stop_all([rec])
        ended.update(stop_all([c for c in children if c.name not in ended]))
        if progress_failed:
            progress.finish()
        forced = {n: how for n, how in ended.items() if 'SIGTERM' in how or 'SIGKILL' in how}
        if forced:
            stream.write(f'run_experiment: warning: had to escalate to stop: {forced}\n')
        (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
        (run_dir / 'logs' / 'stop.json').write_text(json.dumps(
            {'stop_wall_s': round(time.monotonic() - t_stop, 2), 'children': ended}, indent=2))
    rec = next((c for c in children if c.name == 'recorder'), None)
    if rec is not None and rec.proc.returncode not in (0, None):
        raise LaunchError(_death_message(rec, rec.proc.returncode, 'failed while closing the bag'))
    q = [float(x) for x in done.group(3).split(',')]
    return RunResult(controller, run_dir, time.monotonic() - wall0, float(done.group(1)),
                     float(done.group(2)), q, run_dir / 'bag' if recording else None,
                     list(rec.tail) if rec is not None else [])


RT_NODES = ('plant', 'controller')   # the real-time loop: SCHED_FIFO with --rt-priority
RT_PRIORITY = 10                     # default in real-time runs (0 = off)


def _is_fifo(pid: int) -> bool:
    try:
        return os.sched_getscheduler(pid) == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def _drain_for_done(events: queue.Queue):
    while True:
        try:
            name, line = events.get_nowait()
        except queue.Empty:
            return None
        if name == 'plant' and line is not None:
            m = _DONE.search(line)
            if m:
                return m


def _death_message(child: Child, code: int, what: str | None = None) -> str:
    if child.reader is not None:
        child.reader.join(timeout=1.0)
    how = f'was killed by signal {-code}' if code < 0 else f'exited with code {code}'
    lines = '\n'.join('    ' + ln for ln in list(child.tail)[-15:]) or '    (no output)'
    return (f'node {child.name!r} {what or how} (pid {child.proc.pid}); last output lines '
            f'({child.log_path}):\n{lines}')


# ----- summary --------------------------------------------------------------------------------
def quat_error_angle_deg(q_wxyz, q_d_wxyz) -> float:
    """Angle of the rotation between q and q_d [deg] (2 acos |<q_d, q>|)."""
    dot = abs(sum(a * b for a, b in zip(q_wxyz, q_d_wxyz)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def summarize(result: RunResult, scenario: dict, stream=sys.stdout) -> dict:
    q_d = (scenario['nodes'].get('controller') or {}).get('q_desired_wxyz', [1.0, 0.0, 0.0, 0.0])
    out = {'controller': result.controller, 'sim_time_s': result.sim_time, 'wall_s': round(result.wall, 2),
           'rtf': result.rtf, 'final_attitude_error_deg': quat_error_angle_deg(result.final_q_wxyz, q_d)}
    w = stream.write
    w(f'--- {result.controller}: {result.sim_time:g} s of sim time in {result.wall:.1f} s wall '
      f'(stepping RTF {result.rtf:.2f}); final attitude error {out["final_attitude_error_deg"]:.4f} deg\n')
    if result.bag is None:
        w('    (no bag recorded: metrics from the plant only)\n')
        return out
    counts = [ln.strip() for ln in result.recorder_lines if 'recorder:' in ln and 'wrote' in ln]
    if counts:
        w(f'    {counts[-1]}\n')
    try:
        sys.path.insert(0, str(ROOT / 'scripts'))
        from hils import metrics
        from hils.bag_io import load_run
    except ImportError as exc:
        w(f'    (metrics unavailable: {exc})\n')
        return out
    try:
        run = load_run(result.bag)
        err = run.attitude_error
        if len(err) == 0:
            w('    (bag has no control/attitude_error)\n')
            return out
        rows = metrics.table1_from_quat(err.t, err.e_q_wxyz, run.fault_times)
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
    ap.add_argument('scenario', help='scenario name in scenarios/ (e.g. paper, smoke) or a YAML path')
    ap.add_argument('--controller', help='comma-separated controllers (default: the scenario\'s)')
    ap.add_argument('--out', help='output directory (default runs/<scenario>-<YYYYmmdd-HHMMSS>)')
    ap.add_argument('--realtime', action='store_true', help='wall-clock mode instead of lockstep')
    ap.add_argument('--rt-priority', type=int, default=None, metavar='N',
                    help=f'run plant and controller SCHED_FIFO at priority N, as a real-time executive '
                         f'would (default: {RT_PRIORITY} with --realtime, 0 = normal scheduling in '
                         f'lockstep; needs root or CAP_SYS_NICE, else a warning). In lockstep it only '
                         f'makes the run faster on a loaded machine; the flight is the same.')
    ap.add_argument('--seed', type=int, help='plant noise seed (overrides the scenario)')
    ap.add_argument('--duration', type=float, help='sim time [s] (overrides the scenario)')
    ap.add_argument('--no-record', action='store_true', help='do not start the recorder')
    ap.add_argument('--no-report', action='store_true',
                    help='do not run scripts/analyze_bag.py on the bags at the end')
    return ap.parse_args(argv)


class _Terminated(Exception):
    pass


def _on_sigterm(signum, frame):
    raise _Terminated()


def write_report(out: Path) -> int:
    """``scripts/analyze_bag.py OUT``: Table 1 beside the paper, metrics.json and the figures in
    ``OUT/report``. A failed analysis fails the run (the bags stay)."""
    cmd = [sys.executable, str(ROOT / 'scripts' / 'analyze_bag.py'), str(out), '--out', str(out / 'report')]
    print(f'run_experiment: analysing the bags -> {out / "report"}', flush=True)
    res = subprocess.run(cmd)
    if res.returncode != 0:
        print(f'run_experiment: error: analyze_bag exited {res.returncode}', file=sys.stderr, flush=True)
        return 1
    return 0


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        scenario = load_scenario(args.scenario)
    except LaunchError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    if args.seed is not None:
        scenario['seed'] = args.seed
    if args.duration is not None:
        scenario['duration'] = args.duration
    controllers = args.controller.split(',') if args.controller else list(scenario['controllers'])
    bad = [c for c in controllers if c not in ('iifc', 'smc')]
    if bad:
        print(f'run_experiment: error: unknown controller(s) {bad}; accepted: iifc, smc', file=sys.stderr)
        return 2
    stamp = _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = Path(args.out) if args.out else ROOT / 'runs' / f'{scenario["name"]}-{stamp}'
    out.mkdir(parents=True, exist_ok=True)
    record = scenario['record'] and not args.no_record
    if record and not RECORDER.is_file():
        print(f'run_experiment: {RECORDER.relative_to(ROOT)} not found: running without recording')
    try:
        domain = pick_domain_id()
    except LaunchError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    mode = 'realtime' if args.realtime else 'lockstep'
    print(f'run_experiment: scenario {scenario["name"]} ({scenario["duration"]:g} s, {mode}, seed '
          f'{scenario["seed"]}), controllers {", ".join(controllers)}, ROS_DOMAIN_ID={domain}', flush=True)
    signal.signal(signal.SIGTERM, _on_sigterm)
    rt_priority = args.rt_priority if args.rt_priority is not None else (RT_PRIORITY if args.realtime else 0)
    summaries = []
    code = 0
    try:
        for variant, sc in scenario_variants(scenario):
            if args.seed is not None:
                sc['seed'] = args.seed
            for ctl in variant_controllers(sc, controllers, from_command_line=bool(args.controller)):
                if variant is not None:
                    print(f'run_experiment: variant {variant}: {ctl}', flush=True)
                result = run_one(sc, ctl, out / variant / ctl if variant else out / ctl, args.realtime,
                                 record, domain, rt_priority=rt_priority)
                summary = summarize(result, sc)
                if variant is not None:
                    summary['variant'] = variant
                summaries.append(summary)
                sys.stdout.flush()
    except LaunchError as exc:
        print(f'\nrun_experiment: error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except (KeyboardInterrupt, _Terminated):
        print('\nrun_experiment: interrupted; all nodes stopped', file=sys.stderr, flush=True)
        code = 130
    (out / 'summary.json').write_text(json.dumps({'scenario': scenario['name'], 'mode': mode,
                                                  'runs': summaries}, indent=2, default=str))
    if code == 0 and record and RECORDER.is_file() and not args.no_report:
        code = write_report(out)
    print(f'run_experiment: output in {out}', flush=True)
    return code
