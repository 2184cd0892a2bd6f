"""A synthetic stream of every table topic, for the bag tests (tests/test_bags.py), and the helper
process that publishes it::

    python tests/table_stream.py NAMESPACE RATE STEPS [--signal-at N --signal-pgid P --signal NAME]

The process waits until each of its writers is matched, publishes step i = 0..STEPS-1 (stamps
i / RATE), prints ``pub: matched``, ``pub: signalled at N`` (after it sent the signal to process
group
P right after publishing step N-1, i.e. N steps are out) and ``pub: done STEPS acked=...`` (after
waiting for every reliable writer's acknowledgements, so nothing is lost by exiting). It runs as a
separate process so the Fast DDS profile in its environment applies (read once per process).
"""

import argparse
from collections import Counter
import json
import math
import os
import signal
import sys
import time

from builtin_interfaces.msg import Time as TimeMsg
import numpy as np
import rclpy

from quad_ftc_common import qos, topics

SCHEDULE = {'faults': [{'rotor': 3, 'pattern': 'loe', 'start': 5.0, 'lambda': 0.9}]}
LAMBDA = lambda t: [1.0, 1.0, 0.9 if t >= 5.0 else 1.0, 1.0]  # noqa: E731


def stamp(t: float) -> TimeMsg:
    sec = int(math.floor(t))
    return TimeMsg(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def quat_xyzw(i: int):
    """A known unit quaternion per step (xyzw): rotation of 0.001*i rad about (1, 2, 2)/3."""
    h = 0.0005 * i
    ax = np.array([1.0, 2.0, 2.0]) / 3.0
    v = math.sin(h) * ax
    return [v[0], v[1], v[2], math.cos(h)]


def make_messages(i: int, t: float):
    """One control step of every table topic except fault/schedule (which is latched, once)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    st = stamp(t)
    out = {'/clock': Clock(clock=st)}
    imu = Imu()
    imu.header.stamp, imu.header.frame_id = st, 'base_link'
    x, y, z, w = quat_xyzw(i)
    imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = x, y, z, w
    imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = 0.1 * i, -0.2, 0.3
    imu.linear_acceleration_covariance[0] = -1.0
    out['imu'] = imu
    from nav_msgs.msg import Odometry

    odo = Odometry()
    odo.header.stamp, odo.header.frame_id, odo.child_frame_id = st, 'world', 'base_link'
    o = odo.pose.pose.orientation
    o.x, o.y, o.z, o.w = quat_xyzw(i + 1)
    odo.twist.twist.angular.x, odo.twist.twist.angular.y, odo.twist.twist.angular.z = (
        -0.1 * i,
        0.2,
        -0.3,
    )
    out['ground_truth/odometry'] = odo
    names = [f'rotor_{k}' for k in range(1, 5)]

    def js(**kw):
        m = JointState()
        m.header.stamp = st
        m.name = list(names)
        for key, val in kw.items():
            setattr(m, key, [float(v) for v in val])
        return m

    out['rotors/thrust_cmd'] = js(effort=[3.0 + 0.001 * i, 3.1, 3.2, 3.3])
    out['rotors/state'] = js(velocity=[400.0 + i, 401, 402, 403], effort=[2.9, 3.0, 3.1, 3.2])
    out['fault/lambda'] = js(position=LAMBDA(t))
    out['observer/lambda_hat'] = js(position=[1.0, 1.0, 1.0 - 0.01 * (t >= 5.0), 1.0])
    sc = JointState()
    sc.header.stamp, sc.name, sc.position = st, ['r'], [1.0 + 0.5 * t]
    out['observer/scaling'] = sc
    q = QuaternionStamped()
    q.header.stamp = st
    q.quaternion.x, q.quaternion.y, q.quaternion.z, q.quaternion.w = quat_xyzw(i)
    out['control/attitude_error'] = q
    for k, name in enumerate(
        (
            'control/omega_error',
            'control/sliding_surface',
            'control/torque_cmd',
            'observer/omega_error',
            'observer/fault_torque',
        )
    ):
        v = Vector3Stamped()
        v.header.stamp = st
        v.vector.x, v.vector.y, v.vector.z = float(k), float(i), -float(k)
        out[name] = v
    for name in ('fault/state', 'diagnostics'):
        d = DiagnosticArray()
        d.header.stamp = st
        d.status = [
            DiagnosticStatus(
                name=name,
                hardware_id='rotor_3',
                message=f'step {i}',
                values=[KeyValue(key='i', value=str(i))],
            )
        ]
        out[name] = d
    out['link/events'] = link_event(st, i, t)
    return out


def link_event(st: TimeMsg, i: int, t: float):
    """A link/events message: sample i relayed after 2 ms."""
    from sensor_msgs.msg import JointState

    ev = JointState()
    ev.header.stamp, ev.header.frame_id = st, 'imu'
    ev.name = ['delay', 'drawn_delay', 'received', 'seq']
    ev.position = [0.002, 0.002, t, float(i)]
    return ev


class TablePublishers:
    """One publisher per table topic (the table's type and QoS) on a node of the given context."""

    def __init__(self, context, namespace=''):
        from std_msgs.msg import String

        self.node = rclpy.create_node('table_pub', namespace=namespace or None, context=context)
        self.pubs = {spec.name: qos.publisher(self.node, spec.name) for spec in topics.TOPICS}
        self.pubs['fault/schedule'].publish(String(data=json.dumps(SCHEDULE, sort_keys=True)))
        self.published = Counter({'fault/schedule': 1})

    def wait_matched(self, n=1, timeout=10.0, spin=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() >= n for p in self.pubs.values()):
                return True
            if spin:
                spin()
            else:
                time.sleep(0.01)
        return False

    def step(self, i, t):
        for name, msg in make_messages(i, t).items():
            self.pubs[name].publish(msg)
            self.published[name] += 1

    def destroy(self):
        self.node.destroy_node()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('namespace')
    ap.add_argument('rate', type=float)
    ap.add_argument('steps', type=int)
    ap.add_argument('--signal-at', type=int, default=None)
    ap.add_argument('--signal-pgid', type=int, default=None)
    ap.add_argument('--signal', default='SIGINT')
    args = ap.parse_args()

    import rclpy
    from rclpy.duration import Duration

    rclpy.init()
    pubs = TablePublishers(None, namespace=args.namespace)
    try:
        if not pubs.wait_matched(1, 20.0):
            print('pub: not matched', flush=True)
            return 1
        print('pub: matched', flush=True)
        t0 = time.perf_counter()
        for i in range(args.steps):
            if args.signal_at is not None and i == args.signal_at:
                os.killpg(args.signal_pgid, getattr(signal, args.signal))
                print(f'pub: signalled at {i}', flush=True)
            pubs.step(i, i / args.rate)
            target = t0 + (i + 1) / args.rate
            while time.perf_counter() < target:
                time.sleep(0.0005)
        budget = 0.5 if args.signal == 'SIGKILL' else 3.0
        deadline = time.monotonic() + budget  # one budget for all writers (a killed reader
        acked = True  # stays matched until its lease expires)
        for p in pubs.pubs.values():
            left = max(0.0, deadline - time.monotonic())
            acked = p.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
        print(f'pub: done {args.steps} acked={acked}', flush=True)
        return 0
    finally:
        pubs.destroy()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
