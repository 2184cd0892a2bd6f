"""rclpy QoS profiles of the topic table (:mod:`quad_ftc_common.topics`): the only place they are built."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from quad_ftc_common.topics import QosSpec, spec


def profile(qos: QosSpec) -> QoSProfile:
    """The rclpy QoSProfile of a QoS class of the table."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                      else DurabilityPolicy.VOLATILE)


def for_topic(name: str) -> QoSProfile:
    """The QoSProfile publishers and subscribers of table topic ``name`` use."""
    return profile(spec(name).qos)


def publisher(node, name: str):
    """``node.create_publisher`` for table topic ``name`` (its type and QoS from the table)."""
    from quad_ftc_common.topics import message_class
    s = spec(name)
    return node.create_publisher(message_class(s.msgtype), name, profile(s.qos))


def subscription(node, name: str, callback, raw: bool = False):
    """``node.create_subscription`` for table topic ``name`` (its type and QoS from the table)."""
    from quad_ftc_common.topics import message_class
    s = spec(name)
    return node.create_subscription(message_class(s.msgtype), name, callback, profile(s.qos), raw=raw)
