"""What the bench reads a real-time run against besides the floor: which missed deadlines the
platform explains (:func:`miss_check`), and the background load of part (b-load)
(:class:`BusyLoad`).

A missed deadline D_k (the answer to sample k-1 was not at the plant by D_k = t0 + k T) is the
platform's when the platform watchers of the same run (one compiled SCHED_FIFO 80 loop per CPU,
:class:`quad_ftc_experiment.bench.benchmark.PlatformWatch`) woke more than 1 ms late inside
[D_k - 2 T, D_k]: the same rule as the stall check's, which grants the command's pipeline two
control periods (sample k-1 goes out at D_k-1, is answered and travels back before D_k), applied
to one miss: a watcher that cannot run for over a millisecond at priority 80 means the CPU was
taken from everything below it (the hypervisor's steal, the kernel), so the nodes could not have
answered either. Every other miss is the rig's (``unexplained``).
"""

from __future__ import annotations

import bisect
import os
import subprocess
import sys

from quad_ftc_experiment.host import processes, procstat

PIPELINE_PERIODS = 2  # control periods before D_k in which a platform stall explains a miss
# the background load: one Python busy loop, a whole CPU's worth of work for the scheduler
BUSY_LOOP = 'while True:\n    pass\n'


def merged_spans(events) -> tuple[list[float], list[float]]:
    """The union of the watchers' late wake-ups ``[deadline s, lateness us]`` (every CPU's) as
    sorted, disjoint spans [start s, end s]: (starts, ends)."""
    starts: list[float] = []
    ends: list[float] = []
    for start, late_us in sorted((d, late) for d, late in events):
        end = start + late_us * 1e-6
        if ends and start <= ends[-1]:
            ends[-1] = max(ends[-1], end)
        else:
            starts.append(start)
            ends.append(end)
    return starts, ends


def overlaps(starts: list[float], ends: list[float], lo: float, hi: float) -> bool:
    """Whether [lo, hi] meets one of the disjoint sorted spans (``merged_spans``)."""
    i = bisect.bisect_left(ends, lo)  # the first span that ends at or after lo
    return i < len(starts) and starts[i] <= hi


def classify_misses(
    missed_steps, t0_s: float, period_s: float, events
) -> tuple[list[int], list[int]]:
    """The missed deadlines k (D_k = ``t0_s`` + k ``period_s``, CLOCK_MONOTONIC [s]) split into
    (explained by the platform, the rig's): the module's rule over the watchers' ``events``."""
    starts, ends = merged_spans(events)
    explained, unexplained = [], []
    for k in missed_steps:
        deadline = t0_s + k * period_s
        lo = deadline - PIPELINE_PERIODS * period_s
        (explained if overlaps(starts, ends, lo, deadline) else unexplained).append(k)
    return explained, unexplained


def run_misses(key: str, ctl: str, x: dict, period_s: float) -> dict:
    """One real-time run's misses, split by the platform watchers of the same run (when every
    watcher reported its events in full; otherwise not split: ``by`` says so)."""
    rt = x.get('realtime') or {}
    missed = list(rt.get('missed_steps') or [])
    cpus = (x.get('platform_watch') or {}).get('cpus') or []
    t0 = rt.get('t0_monotonic_s')
    out = {
        'part': key,
        'controller': ctl,
        'control_period_s': period_s,
        'steps': rt.get('steps'),
        'missed': len(missed),
    }
    complete = bool(cpus) and all('events' in c and not c.get('events_dropped') for c in cpus)
    if t0 is None or not complete:
        out.update(explained=None, unexplained=len(missed), by='no watchers of the same run')
        return out
    events = [e for c in cpus for e in c['events']]
    explained, unexplained = classify_misses(missed, t0, period_s, events)
    out.update(
        explained=len(explained),
        unexplained=len(unexplained),
        unexplained_first_s=[round(k * period_s, 3) for k in unexplained[:10]],
        by='watchers of the same run',
    )
    return out


def miss_check(results: dict) -> list[dict]:
    """:func:`run_misses` of every real-time run of a bench's ``results`` (each part keeps its
    nominal ``control_rate_hz``; 500 Hz for a bench.json from before it did)."""
    out = []
    for key, part in results.items():
        if not key.startswith('b_realtime') or not isinstance(part, dict):
            continue
        period_s = 1.0 / float(part.get('control_rate_hz', 500.0))
        for ctl, x in part['runs'].items():
            out.append(run_misses(key, ctl, x, period_s))
    return out


class BusyLoad:
    """A 1-CPU background load for the length of a ``with`` block: one Python busy loop in a
    process group of its own (not pinned, ordinary priority: the scheduler puts it where the
    nodes are), stopped on leaving the block whatever happens, its group included. ``cpu_s``:
    the CPU it got meanwhile (user + system [s]), the proof that it loaded the machine."""

    def __init__(self):
        self.proc: subprocess.Popen | None = None
        self.cpu_s: float | None = None
        self.started_cpu_s: float | None = None

    def __enter__(self) -> BusyLoad:
        self.proc = processes.start(
            [sys.executable, '-c', BUSY_LOOP],
            processes.die_with_parent,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=dict(os.environ, PYTHONNOUSERSITE='1'),
        )
        self.started_cpu_s = procstat.cpu_seconds(self.proc.pid) or 0.0
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        used = procstat.cpu_seconds(self.proc.pid)
        if used is not None and self.started_cpu_s is not None:
            self.cpu_s = round(used - self.started_cpu_s, 2)
        processes.stop_group(self.proc)
        self.proc = None
