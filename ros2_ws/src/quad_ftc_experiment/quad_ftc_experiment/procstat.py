"""Page faults of a run's processes, from ``/proc/<pid>/stat`` (Linux; empty elsewhere).

A major fault is a page that had to be read from disk: on a machine that pages out idle file-backed
memory (shared libraries, Python extension modules; e.g. a DAMON ``pageout`` scheme, or memory
pressure) a node that touches such a page again stalls for the read. The launcher records each
child's major and minor faults between the start of stepping and the end of the run
(``<run>/logs/stop.json``), so a stall can be told from the transport's or the platform's.
"""
from __future__ import annotations


def faults(pid: int) -> tuple[int, int] | None:
    """(major, minor) page faults of process ``pid`` so far (its threads included), or None."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rfind(')') + 2:].split()     # after "pid (comm) "; state is fields[0]
    return int(fields[9]), int(fields[7])


def snapshot(children) -> dict:
    """``{name: (major, minor)}`` of the launcher's children that are still there."""
    out = {}
    for c in children:
        if c.proc is not None and c.proc.poll() is None:
            got = faults(c.proc.pid)
            if got is not None:
                out[c.name] = got
    return out


def during(before: dict | None, after: dict) -> dict:
    """``{name: {'major': n, 'minor': m}}`` between two snapshots (names in both)."""
    if not before:
        return {}
    return {n: {'major': after[n][0] - before[n][0], 'minor': after[n][1] - before[n][1]}
            for n in after if n in before}
