"""Message conversion for the fault injector node (the only place that knows ROS layouts).

Per-rotor vectors travel as ``sensor_msgs/JointState`` with names ``rotor_1``..``rotor_4``; the fault
state as a ``diagnostic_msgs/DiagnosticArray`` with one status per rotor. (No quaternions here; the
``quat_*`` helpers live in the sim and control packages' own ``ros_conv``.)
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

ROTOR_NAMES = ('rotor_1', 'rotor_2', 'rotor_3', 'rotor_4')
_NS = 1_000_000_000


def ns_from_stamp(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


def sec_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def lambda_msg(stamp: Time, lam: Sequence[float]) -> JointState:
    """fault/lambda: position = true LOE effectiveness lambda_i (1 when no LOE is active)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(ROTOR_NAMES)
    msg.position = [float(v) for v in lam]
    return msg


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def fault_state_msg(stamp: Time, describe: Sequence[Mapping[str, Any]],
                    hardware_id: str = 'quad_ftc_rig') -> DiagnosticArray:
    """fault/state from ``FaultSchedule.describe(t)``: one status per rotor.

    Status name ``fault/rotor_<i>``, message = pattern, level OK when healthy and WARN otherwise;
    every key of the entry (pattern, start, lambda, end, period, duty, level, lambda_now) as a
    key/value pair.
    """
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    for d in describe:
        st = DiagnosticStatus()
        st.name = f'fault/rotor_{d["rotor"]}'
        st.hardware_id = hardware_id
        pattern = str(d.get('pattern', 'none'))
        st.level = DiagnosticStatus.OK if pattern == 'none' else DiagnosticStatus.WARN
        st.message = pattern
        st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in d.items()]
        msg.status.append(st)
    return msg
