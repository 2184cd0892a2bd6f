"""Real-time scheduling of a run's node processes: SCHED_FIFO for the loop, locked memory.

In a real-time run plant and controller, and the link node between them when a run has one
(RT_NODES), run SCHED_FIFO at RT_PRIORITY, as a real-time executive would run them: other processes
of the machine no longer preempt the IMU -> command round trip. (The link node is on that path:
each held message is released by its wake-up, so at normal priority a busy host adds its
scheduling delay to the configured one.) The scheduling class and the affinity are set in the
child between fork and exec (:func:`child_setup`), so every thread the node starts, the DDS
threads included, inherits them. Without the permission (root or CAP_SYS_NICE) the child runs
with normal scheduling, and the caller reads the class back (:func:`is_fifo`) to say so.
"""

from __future__ import annotations

from collections.abc import Callable
import os
import resource

from quad_ftc_experiment.host import placement

RT_NODES = ('plant', 'controller', 'link')  # the real-time loop: SCHED_FIFO, --rt-priority
RT_PRIORITY = 10  # default in real-time runs (0 = off)


def is_fifo(pid: int) -> bool:
    """Whether process ``pid`` runs SCHED_FIFO (False if it is gone or the call is missing)."""
    try:
        return os.sched_getscheduler(pid) == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def set_fifo(priority: int) -> bool:
    """The calling process SCHED_FIFO at ``priority``; False when not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def unlimit_locked_memory() -> bool:
    """Lift RLIMIT_MEMLOCK, so that a real-time node's mlockall (node_main.lock_memory) can lock
    all its pages; False when not permitted (the node then says mlockall failed)."""
    try:
        unlimited = (resource.RLIM_INFINITY, resource.RLIM_INFINITY)
        resource.setrlimit(resource.RLIMIT_MEMLOCK, unlimited)
    except (OSError, ValueError):
        return False
    return True


def child_setup(cpus: frozenset | None, rt_priority: int = 0) -> Callable[[], None]:
    """What a child does before exec: keep to ``cpus`` (None: any) and, with ``rt_priority`` > 0,
    run SCHED_FIFO at it with its locked memory unlimited. What is not permitted is left as is."""

    def setup() -> None:
        try:
            placement.apply(cpus)
        except OSError:
            pass  # not permitted here: the caller reads the affinity back and says so
        if rt_priority > 0:
            set_fifo(rt_priority)
            unlimit_locked_memory()

    return setup
