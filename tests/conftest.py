"""Shared pytest helpers for the node tests.

* :func:`ros_context`: a private ``rclpy.Context`` per test, on a ROS domain of its own
  (``TEST_DOMAIN_ID``, derived from the pid so that parallel test runs do not hear each other)
  with localhost-only discovery; shut down after the test.
* :func:`spin_until`: drive an executor until a predicate holds or a deadline passes.
* :func:`make_executor`: a ``SingleThreadedExecutor`` on a context with nodes added.

rclpy is imported lazily so the pure-core tests do not pay for it.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest


@pytest.fixture(scope='session', autouse=True)
def _no_fastdds_files_left_behind():
    """At the end of the session, delete the Fast DDS shared-memory files that appeared during it
    and that no live process uses: the tests that SIGKILL a node leave that node's segments in
    /dev/shm otherwise (``hils/shm_cleanup.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'scripts'))
    from hils import shm_cleanup
    before = shm_cleanup.fastdds_files()
    yield
    shm_cleanup.remove_stale(shm_cleanup.fastdds_files() - before, min_age_s=2.0)


# Own ROS domain per test run: 10..49 (the launcher picks 50..99 from its pid, test_bags 150..209).
TEST_DOMAIN_ID = 10 + os.getpid() % 40


@pytest.fixture
def ros_context():
    """A private, initialised ``rclpy.Context`` (domain ``TEST_DOMAIN_ID``, localhost discovery)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=TEST_DOMAIN_ID)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def make_executor(context, *nodes):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def spin_until(executor, predicate, timeout: float, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` s pass; returns predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=step)
    return True
