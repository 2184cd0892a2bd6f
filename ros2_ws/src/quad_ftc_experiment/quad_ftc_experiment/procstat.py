"""Page faults and CPU time of a run's processes, from ``/proc/<pid>/stat`` (Linux; empty elsewhere).

A major fault is a page that had to be read from disk: on a machine that pages out idle file-backed
memory (shared libraries, Python extension modules; e.g. a DAMON ``pageout`` scheme, or memory
pressure) a node that touches such a page again stalls for the read. The launcher records each
child's major and minor faults between the start of stepping and the end of the run
(``<run>/logs/stop.json``), so a stall can be told from the transport's or the platform's.

CPU time (user + system, every thread of the process) over the same window tells where a lockstep
step's wall time goes: with plant and controller on one CPU (``--placement pair``) a step can be no
shorter than the CPU those two spend on it, whatever the transport's floor (docs/performance.md).
"""
from __future__ import annotations

import os

CLOCK_TICKS_PER_S = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100


def counts(pid: int) -> tuple[int, int, float] | None:
    """(major faults, minor faults, user + system CPU [s]) of process ``pid`` so far, its threads
    included (CPU at clock-tick resolution, 10 ms at the usual 100 Hz), or None."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rfind(')') + 2:].split()     # after "pid (comm) " (comm may hold ')'); state is [0]
    return int(fields[9]), int(fields[7]), (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far [s] (its threads included), or None."""
    got = counts(pid)
    return None if got is None else got[2]


def snapshot(children) -> dict:
    """``{name: (major, minor, cpu_s)}`` of the launcher's children that are still there."""
    out = {}
    for c in children:
        if c.proc is not None and c.proc.poll() is None:
            got = counts(c.proc.pid)
            if got is not None:
                out[c.name] = got
    return out


def during(before: dict | None, after: dict) -> dict:
    """``{name: {'major': n, 'minor': m}}`` between two snapshots (names in both)."""
    if not before:
        return {}
    return {n: {'major': after[n][0] - before[n][0], 'minor': after[n][1] - before[n][1]}
            for n in after if n in before}


def cpu_during(before: dict | None, after: dict, window_s: float) -> dict:
    """CPU time of each child between two snapshots ``window_s`` [s wall] apart:
    ``{'window_s': w, 'cpu_s': {name: s}}`` (names in both; empty without a first snapshot)."""
    if not before or window_s <= 0:
        return {}
    return {'window_s': round(window_s, 3),
            'cpu_s': {n: round(after[n][2] - before[n][2], 3) for n in after if n in before}}
