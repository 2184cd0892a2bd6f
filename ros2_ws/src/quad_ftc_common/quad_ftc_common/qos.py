"""rclpy QoS profiles of the topic table (:mod:`quad_ftc_common.topics`): the only place they are
built."""

from __future__ import annotations

import dataclasses

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from quad_ftc_common.topics import CONTROL_TOPICS, QosSpec, spec


def profile(qos: QosSpec) -> QoSProfile:
    """The rclpy QoSProfile of a QoS class of the table."""
    reliability = ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT
    durability = (
        DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local else DurabilityPolicy.VOLATILE
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=reliability,
        durability=durability,
    )


def for_topic(name: str, control_qos: str = 'reliable') -> QoSProfile:
    """The QoSProfile publishers and subscribers of table topic ``name`` use; ``control_qos``
    ('reliable' | 'best_effort', topics.CONTROL_QOS) sets the reliability of the control topics
    (topics.CONTROL_TOPICS) and of no other."""
    qos = spec(name).qos
    if control_qos != 'reliable' and name in CONTROL_TOPICS:
        qos = dataclasses.replace(qos, reliable=False)
    return profile(qos)


def publisher(node, name: str, control_qos: str = 'reliable'):
    """``node.create_publisher`` for table topic ``name`` (its type and QoS from the table; see
    :func:`for_topic` for ``control_qos``)."""
    from quad_ftc_common.topics import message_class

    s = spec(name)
    return node.create_publisher(message_class(s.msgtype), name, for_topic(name, control_qos))


def subscription(node, name: str, callback, raw: bool = False, control_qos: str = 'reliable'):
    """``node.create_subscription`` for table topic ``name`` (its type and QoS from the table; see
    :func:`for_topic` for ``control_qos``)."""
    from quad_ftc_common.topics import message_class

    s = spec(name)
    return node.create_subscription(
        message_class(s.msgtype), name, callback, for_topic(name, control_qos), raw=raw
    )


class ListenerCheck:
    """Whether any of ``publishers`` has a matched subscriber, asked again at most every
    ``period_s`` of wall time (a call costs one clock read otherwise).

    For messages that nobody may be listening to (telemetry, the plant's rotor state and ground
    truth without a recorder): a DDS write costs about as much with no reader, and a lockstep node
    makes several per step. A subscriber that matches mid-run gets them at most ``period_s`` later
    than it would otherwise; the recorder has matched before the plant's first step (its readiness
    contract).
    """

    def __init__(self, publishers, period_s: float = 0.1):
        import time

        self.publishers, self.period_s, self._clock = list(publishers), period_s, time.monotonic
        self._next = 0.0
        self._on = True

    def __call__(self) -> bool:
        now = self._clock()
        if now >= self._next:
            self._next = now + self.period_s
            self._on = any(p.get_subscription_count() > 0 for p in self.publishers)
        return self._on
