"""Floor of this machine's ROS transport: one-way latency of an Imu ping-pong between two processes.

``python pingpong.py pong`` echoes ``bench/ping`` to ``bench/pong``; ``python pingpong.py ping N``
sends N pings, one at a time, and prints a JSON line with the one-way latencies (RTT / 2) in us.
Reliable QoS, depth 10, like the lockstep pair. Run both under the same ROS_DOMAIN_ID.
"""
from __future__ import annotations

import json
import sys
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu


def pong() -> None:
    rclpy.init()
    node = Node('bench_pong')
    pub = node.create_publisher(Imu, 'bench/pong', 10)
    node.create_subscription(Imu, 'bench/ping', pub.publish, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def ping(count: int) -> None:
    rclpy.init()
    node = Node('bench_ping')
    got = threading.Event()
    pub = node.create_publisher(Imu, 'bench/ping', 10)
    node.create_subscription(Imu, 'bench/pong', lambda msg: got.set(), 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 30.0
    while (pub.get_subscription_count() < 1 or node.count_publishers('bench/pong') < 1) \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    msg = Imu()
    # warm-up: discovery can complete on one side before the other
    while time.monotonic() < deadline:
        got.clear()
        pub.publish(msg)
        end = time.monotonic() + 0.2
        while not got.is_set() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        if got.is_set():
            break
    one_way = []
    for _ in range(count):
        got.clear()
        t0 = time.perf_counter()
        pub.publish(msg)
        while not got.is_set():
            executor.spin_once(timeout_sec=0.5)
        one_way.append((time.perf_counter() - t0) * 0.5e6)
    print(json.dumps({'one_way_us': one_way}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    if sys.argv[1] == 'pong':
        pong()
    else:
        ping(int(sys.argv[2]))
