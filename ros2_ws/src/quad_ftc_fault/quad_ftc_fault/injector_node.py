"""ROS 2 fault injector node: ``ros2 run quad_ftc_fault injector_node``.

Loads and validates a fault schedule (:mod:`quad_ftc_fault.faults`) at start-up, publishes it once
on ``fault/schedule`` (JSON, reliable + transient_local, so a late subscriber such as the plant
still gets it), and publishes the ground truth at ``publish_rate`` on the node's clock (sim time in
lockstep): ``fault/lambda`` (true LOE effectiveness per rotor) and ``fault/state`` (per rotor
pattern, parameters, start time). The plant applies the faults itself from the schedule, so the
flight does not depend on this node's timing.

Parameters: ``schedule_yaml`` (inline YAML text; wins when non-empty), ``schedule_file`` (path;
empty = the installed default ``share/quad_ftc_fault/config/eq63_schedule.yaml``, the paper's
eq. (63)), ``publish_rate`` [Hz]. An invalid parameter, params file or schedule is a one-line
error and exit code 2. The node subscribes to nothing, so it has no runtime input to reject; its
``diagnostics`` run on the wall clock (they go on when sim time stops).
"""
from __future__ import annotations

import math
import os
import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from quad_ftc_fault import ros_conv
from quad_ftc_fault.faults import FaultSchedule, FaultScheduleError

LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
TRUTH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
DEFAULT_SCHEDULE = 'eq63_schedule.yaml'
NODE_DEFAULTS = {
    'schedule_file': '',      # path of a schedule YAML; '' = installed eq. (63) default
    'schedule_yaml': '',      # inline schedule YAML text; wins when non-empty
    'publish_rate': 50.0,     # fault/lambda and fault/state rate [Hz] on the node clock
}
_ALWAYS_ACCEPTED = {'use_sim_time', 'start_type_description_service'}


class StartupError(RuntimeError):
    """Invalid parameter or schedule; the message is one line for the user."""


def default_schedule_path() -> str:
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('quad_ftc_fault'), 'config', DEFAULT_SCHEDULE)


class InjectorNode(Node):
    """Fault injector; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'injector', **kwargs):
        super().__init__(node_name, **kwargs)
        dyn = ParameterDescriptor(dynamic_typing=True)   # types checked below, with a one-line error
        for name, default in NODE_DEFAULTS.items():
            self.declare_parameter(name, default, dyn)
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(n for n in overrides if n not in NODE_DEFAULTS and n not in _ALWAYS_ACCEPTED
                         and not n.startswith('qos_overrides.'))
        if unknown:
            raise StartupError(f'injector: unknown parameter(s) {unknown}; accepted: {sorted(NODE_DEFAULTS)}')
        rate = self.get_parameter('publish_rate').value
        if not isinstance(rate, (int, float)) or isinstance(rate, bool) or not math.isfinite(rate) or rate <= 0:
            raise StartupError(f'injector: publish_rate={rate!r} is invalid; accepted: a number > 0 [Hz]')
        for name in ('schedule_file', 'schedule_yaml'):
            value = self.get_parameter(name).value
            if not isinstance(value, str):
                raise StartupError(f'injector: {name}={value!r} is invalid; accepted: a string')
        self.schedule, self.source = self._load_schedule()

        self._pub_schedule = self.create_publisher(String, 'fault/schedule', LATCHED_QOS)
        self._pub_lambda = self.create_publisher(JointState, 'fault/lambda', TRUTH_QOS)
        self._pub_state = self.create_publisher(DiagnosticArray, 'fault/state', TRUTH_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self._pub_schedule.publish(String(data=self.schedule.to_json()))
        self.ticks = 0
        self._timer = self.create_timer(1.0 / float(rate), self._on_timer)
        self._diag_timer = self.create_timer(1.0, self.publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'fault schedule from {self.source}: {len(self.schedule.entries)} entries, '
                               f'transitions at {self.schedule.transition_times()} s')

    def _load_schedule(self) -> tuple[FaultSchedule, str]:
        text = self.get_parameter('schedule_yaml').value
        path = self.get_parameter('schedule_file').value
        try:
            if text.strip():
                return FaultSchedule.from_yaml_text(text), 'parameter schedule_yaml'
            path = path or default_schedule_path()
            return FaultSchedule.from_file(path), path
        except FaultScheduleError as exc:
            raise StartupError(f'injector: {exc}') from None

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        stamp = now.to_msg()
        self._pub_lambda.publish(ros_conv.lambda_msg(stamp, self.schedule.lambda_truth(t)))
        self._pub_state.publish(ros_conv.fault_state_msg(stamp, self.schedule.describe(t)))
        self.ticks += 1

    def publish_diagnostics(self) -> None:
        """About once per wall second (not sim time: it goes on when the plant is gone)."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(name=f'{self.get_name()}: injector', hardware_id='quad_ftc_rig',
                              level=DiagnosticStatus.OK, message='ok')
        st.values = [KeyValue(key='schedule_source', value=self.source),
                     KeyValue(key='entries', value=str(len(self.schedule.entries))),
                     KeyValue(key='ticks', value=str(self.ticks))]
        msg.status.append(st)
        self._pub_diag.publish(msg)


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    try:
        ros_conv.check_command_line(argv, 'injector')   # before rcl, which would print a traceback
        rclpy.init(args=args)
    except (ros_conv.ParamsFileError, RuntimeError) as exc:   # RCLError is a RuntimeError
        print(f'injector_node: error: {str(exc).splitlines()[0]}', file=sys.stderr, flush=True)
        return 2
    node = None
    code = 0
    try:
        node = InjectorNode()
        rclpy.spin(node)
    except (StartupError, ParameterException) as exc:
        print(f'injector_node: error: {str(exc).splitlines()[0]}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
