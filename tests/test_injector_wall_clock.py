"""Without sim time (real time) the injector publishes from its own loop, not an rcl timer: at its
rate, and the loop ends when the context shuts down (SIGINT)."""

from __future__ import annotations

import contextlib
import gc
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy._rclpy_pybind11 import InvalidHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from quad_ftc_common import qos
from quad_ftc_fault.injector_node import InjectorNode, spin_wall_clock

pytestmark = pytest.mark.node

RATE_HZ = 20.0


def test_without_sim_time_it_publishes_at_its_rate_and_stops_with_the_context(ros_context):
    injector = InjectorNode(
        context=ros_context, parameter_overrides=[Parameter('publish_rate', value=RATE_HZ)]
    )
    listener = rclpy.create_node('lambda_listener', context=ros_context)
    arrivals = []
    qos.subscription(listener, 'fault/lambda', lambda _msg: arrivals.append(time.monotonic()))
    own = SingleThreadedExecutor(context=ros_context)
    own.add_node(injector)
    listen = SingleThreadedExecutor(context=ros_context)
    listen.add_node(listener)
    loop = threading.Thread(target=spin_wall_clock, args=(injector, own), daemon=True)
    loop.start()
    try:
        until = time.monotonic() + 1.5
        while time.monotonic() < until:
            listen.spin_once(timeout_sec=0.01)
        ros_context.shutdown()  # what SIGINT does to a node's context
        loop.join(timeout=2.0)
        assert not loop.is_alive()
        assert injector._timer.is_canceled()  # no second publisher of the same ticks
    finally:
        # a node not destroyed keeps its DDS participant in this process after the context is
        # shut down, and its latched fault/schedule (the default eq. 63 one) then reaches every
        # later test on this domain
        for done in (own.shutdown, listen.shutdown, injector.destroy_node, listener.destroy_node):
            with contextlib.suppress(InvalidHandle):  # the shutdown context already requested it
                done()
        del own, listen, injector, listener
        gc.collect()  # the handles whose destruction was requested are released here
    periods = np.diff(arrivals[2:])  # after discovery
    assert len(arrivals) >= 20  # 20 Hz over 1.5 s, less the start-up
    assert np.median(periods) == pytest.approx(1.0 / RATE_HZ, abs=0.004)
