"""The link node (``ros2 run quad_ftc_experiment link_node``): relays ``imu`` from the plant's side
to the controller's and ``rotors/thrust_cmd`` back, each direction through its own impairment
(:class:`quad_ftc_common.link.LinkDirection`: delay, jitter, loss, reordering; seeded).

Where it sits: the plant (and the injector, the recorder) keep their topics under
``plant_prefix`` ('' = the link node's namespace); the controller's ``imu`` and
``rotors/thrust_cmd`` are moved under ``controller_prefix`` (default ``link/controller``), by
remapping those two topics of the controller (``-r imu:=link/controller/imu -r
rotors/thrust_cmd:=link/controller/rotors/thrust_cmd``, which keeps its telemetry where the
recorder records it) or by starting it in that namespace. The relay is then the only path between
them. Across two network hosts in one ROS domain it runs on either side (on the plant's, the hop
between it and the controller is the network one).

Messages are relayed as CDR bytes (raw subscriptions), unchanged, stamps included. Each received
message is given its arrival time by its direction's model on the node's steady wall clock
(CLOCK_MONOTONIC, never ``/clock``) and held in a timed queue until then; the node's loop
(:meth:`LinkNode.spin_once`) waits on the executor until the next arrival is due. A lost message
is dropped. Time modes: in real time the plant's time is the wall clock, so a delay is a delay of
plant time. In lockstep sim time advances only when the plant has the answer to its sample, so a
delay in sim time could never elapse: the delay is wall time there too, it costs wall time only
and the flight is unchanged; a lost sample or command is recovered by the plant's re-send of the
unanswered sample after ``lockstep_resend_s`` (which passes the link again).

Records: every relayed message (when released) and every lost one (when received) is one message
on ``link/events`` (the topic table's entry says its layout; written while a reader listens), and
the counters of both directions go on ``diagnostics`` every ``diagnostics_period_s``.

Bypass: with neither direction impaired the node refuses to start (a one-line error, exit 2):
without impairment the plant and the controller talk directly, no link node is started; set
``relay_unimpaired`` to relay anyway (to measure the relay's own cost).
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node

from quad_ftc_common import conversions as conv
from quad_ftc_common.link import (
    DIRECTIONS,
    LinkDirection,
    LinkParams,
    LinkRelaySettings,
    TimedQueue,
    direction_seeds,
    prefixed,
)
from quad_ftc_common.node_main import StartupError, run_node
from quad_ftc_common.params import (
    ParamError,
    declare_parameters,
    defaults,
    fill_dataclass,
    read_parameters,
)
from quad_ftc_common.qos import ListenerCheck, for_topic, publisher
from quad_ftc_common.topics import message_class, spec

EVENT_NAMES = ('delay', 'drawn_delay', 'received', 'seq')  # the positions of a link/events message
IDLE_WAIT_S = 0.05  # longest wait of the loop with nothing due [s wall]
SERVICE_PERIOD_S = 0.05  # fast path: the executor serviced (parameters, ...) this often [s wall]


def load_parameters(node) -> tuple[LinkRelaySettings, dict[str, LinkParams]]:
    """The node's settings and each direction's LinkParams (prefix ``imu.`` / ``thrust_cmd.``),
    declared on ``node``; a one-line ParamError naming the full parameter otherwise."""
    names = dict(defaults(LinkRelaySettings))
    for prefix, *_ in DIRECTIONS:
        names.update({f'{prefix}.{k}': v for k, v in defaults(LinkParams).items()})
    declare_parameters(node, names)
    values = read_parameters(node, LinkRelaySettings.WHAT, list(names))
    settings = fill_dataclass(
        LinkRelaySettings,
        {k: values[k] for k in defaults(LinkRelaySettings)},
        LinkRelaySettings.WHAT,
    )
    settings.validate()
    directions = {}
    for prefix, *_ in DIRECTIONS:
        mapping = {k: values[f'{prefix}.{k}'] for k in defaults(LinkParams)}
        try:
            params = fill_dataclass(LinkParams, mapping, LinkParams.WHAT)
            params.validate()
        except ParamError as exc:  # name the direction: 'link: imu.delay_s=...'
            what = f'{LinkParams.WHAT}: '
            raise ParamError(str(exc).replace(what, f'{what}{prefix}.', 1)) from None
        directions[prefix] = params
    return settings, directions


class Relay:
    """One direction: a raw subscription on the sending side, a publisher on the receiving one,
    its LinkDirection, and the ``link/events`` records of what it did."""

    def __init__(self, node: 'LinkNode', direction: tuple, params: LinkParams, seed, qos_profile):
        prefix, topic, source, target = direction
        self.node, self.prefix, self.topic = node, prefix, topic
        self.link = LinkDirection(params, seed)
        self.immediate = not params.impaired  # nothing to hold: released in the callback
        settings = node.settings
        side = {'plant': settings.plant_prefix, 'controller': settings.controller_prefix}
        msg_class = message_class(spec(topic).msgtype)
        self.source = node.resolve_topic_name(prefixed(side[source], topic))
        self.target = node.resolve_topic_name(prefixed(side[target], topic))
        if self.source == self.target:
            raise StartupError(
                f'link: plant_prefix and controller_prefix both put {topic} at {self.source} '
                f'(the relay would take its own output)'
            )
        self.pub = node.create_publisher(msg_class, self.target, qos_profile)
        self._subscribe = lambda: node.create_subscription(
            msg_class, self.source, self.on_message, qos_profile, raw=True
        )
        # The plant's side is subscribed only once the controller's side listens: the plant
        # starts stepping when its imu has its subscribers (recorder, controller), and the link
        # node's subscription would stand in for a controller that has not matched yet, so the
        # first samples would be sent into a relay with no reader (lost to the controller and
        # re-sent, and its first telemetry lost to the bag). The other direction at once.
        self.sub = None if source == 'plant' else self._subscribe()
        template = conv.make_joint_state(EVENT_NAMES)
        template.header.frame_id = topic
        self.event = conv.position_cdr(template, len(EVENT_NAMES))
        self.last_stamp_ns = 0
        self.queued = 0  # held in the node's queue, not released yet
        self.delay_sum_s = 0.0  # of the released messages [s wall], for the mean
        self.delay_max_s = 0.0

    def connect(self) -> bool:
        """Subscribe the sending side once the receiving side has a reader; True when it just
        did."""
        if self.sub is not None or self.pub.get_subscription_count() < 1:
            return False
        self.sub = self._subscribe()
        return True

    def on_message(self, data: bytes, _info=None) -> None:
        """A message of the sending side (``_info``: the message info a wait set passes)."""
        node = self.node
        now = node.clock()
        seq = self.link.counters['sent']
        stamp_ns = conv.time_ns_from_cdr(data) or 0
        self.last_stamp_ns = max(self.last_stamp_ns, stamp_ns)
        arrival = self.link.transmit(now)
        if arrival is None:
            if node.events_heard():
                nan = float('nan')
                record = [nan, nan, now - node.t0, float(seq)]
                node.events.publish(self.event.pack(stamp_ns, record))
            return
        if self.immediate:
            self.release(now, (data, now, arrival, stamp_ns, seq))
        else:
            self.queued += 1
            node.queue.push(arrival, (self, data, now, arrival, stamp_ns, seq))

    def release(self, now: float, item: tuple) -> None:
        """Publish a message (data, received, arrival, stamp_ns, seq) and its event."""
        data, received, arrival, stamp_ns, seq = item
        self.pub.publish(data)
        delay = now - received
        self.delay_sum_s += delay
        self.delay_max_s = max(self.delay_max_s, delay)
        if self.node.events_heard():
            record = [delay, arrival - received, received - self.node.t0, float(seq)]
            self.node.events.publish(self.event.pack(stamp_ns, record))

    def status(self):
        counters = self.link.counters
        released = counters['delivered'] - self.queued
        values = [
            *counters.items(),
            ('released', released),
            ('mean_delay_s', self.delay_sum_s / released if released else 0.0),
            ('max_delay_s', self.delay_max_s),
            ('loss_rate_configured', self.link.params.loss_rate()),
        ]
        lost = counters['lost']
        return conv.diagnostic_status(
            f'{self.node.get_name()}: link {self.topic}',
            'ok',
            f'{released} relayed, {lost} lost of {counters["sent"]}',
            values,
        )


class LinkNode(Node):
    """The link node; see the module docstring. ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, node_name: str = 'link', clock=time.monotonic, **kwargs):
        super().__init__(node_name, **kwargs)
        self.settings, self.link_params = load_parameters(self)
        s = self.settings
        if not s.relay_unimpaired and not any(p.impaired for p in self.link_params.values()):
            raise StartupError(
                'link: no impairment in either direction (imu.*, thrust_cmd.*): run the '
                'controller without the link node, or set relay_unimpaired to relay anyway'
            )
        self.clock = clock
        self.t0 = clock()
        self.queue = TimedQueue()
        self.events = publisher(self, 'link/events')
        # a write costs about as much with no reader: records only while someone listens (the
        # recorder matches before the plant's first step)
        self.events_heard = ListenerCheck([self.events])
        self._pub_diag = publisher(self, 'diagnostics')
        seeds = direction_seeds(s.seed)
        self.relays = [
            Relay(
                self,
                direction,
                self.link_params[direction[0]],
                seed,
                for_topic(direction[1], s.control_qos),
            )
            for direction, seed in zip(DIRECTIONS, seeds)
        ]
        self._next_diagnostics = self.t0 + s.diagnostics_period_s
        self._waiting = None  # the fast path's wait set (spin_fast), for a relay subscribed later

    def release_due(self) -> int:
        """Publish every held message whose arrival time has come; how many."""
        now = self.clock()
        due = self.queue.pop_due(now)
        for _arrival, (relay, *item) in due:
            relay.queued -= 1
            relay.release(now, tuple(item))
        return len(due)

    def publish_diagnostics(self) -> None:
        stamp = conv.stamp_from_ns(max(r.last_stamp_ns for r in self.relays))
        self._pub_diag.publish(conv.diagnostic_array(stamp, [r.status() for r in self.relays]))

    def next_wait(self) -> float:
        """How long the loop may wait for messages before a held one is due [s wall]."""
        arrival = self.queue.next_arrival()
        if arrival is None:
            return IDLE_WAIT_S
        return min(IDLE_WAIT_S, max(0.0, arrival - self.clock()))

    def after_wait(self) -> None:
        """Release what is due; the diagnostics when their period has passed; subscribe a
        relay whose receiving side has come (Relay.connect)."""
        self.release_due()
        for relay in self.relays:
            if relay.connect() and self._waiting is not None:
                self._waiting.add(relay.sub)
        if self.clock() >= self._next_diagnostics:
            self.publish_diagnostics()
            self._next_diagnostics += self.settings.diagnostics_period_s

    def spin_once(self, executor) -> None:
        """One turn of the node's loop on ``executor`` (which holds this node, maybe with
        others): wait until the next held message is due or a message comes in, then
        :meth:`after_wait`."""
        executor.spin_once(timeout_sec=self.next_wait())
        self.after_wait()

    def spin_fast(self, executor) -> None:
        """The node's loop alone in ``executor``: its two subscriptions taken through a wait set
        (quad_ftc_common.waitset: an executor turn costs several times a relayed message), the
        executor serviced every SERVICE_PERIOD_S for the rest. Returns when the context shuts
        down."""
        from quad_ftc_common.node_main import freeze_startup_objects, lower_dds_event_threads
        from quad_ftc_common.waitset import SubscriptionSet

        waiting = self._waiting = SubscriptionSet(self.context)
        for relay in self.relays:
            if relay.sub is not None:
                waiting.add(relay.sub)
        freeze_startup_objects()
        lower_dds_event_threads()
        context, next_service = self.context, self.clock()
        try:
            while context.ok():
                waiting.wait_and_take_all(int(self.next_wait() * 1e9))
                self.after_wait()
                if self.clock() >= next_service:
                    executor.spin_once(timeout_sec=0)
                    next_service = self.clock() + SERVICE_PERIOD_S
        except Exception:  # noqa: BLE001 - the wait fails once the context is shut down (SIGINT)
            if context.ok():
                raise


def run(node: LinkNode, executor) -> int:
    """Relay until shut down (Ctrl-C, SIGTERM)."""
    import rclpy

    s = node.settings
    for relay in node.relays:
        p = relay.link.params
        node.get_logger().info(
            f'{relay.source} -> {relay.target}: delay {p.delay_s:g} s, jitter {p.jitter_s:g} s '
            f'({p.jitter_distribution}), loss {p.loss_model} (rate {p.loss_rate():g}), '
            f'{"reorder" if p.reorder else "fifo"}, qos {s.control_qos}'
        )
    if list(executor.get_nodes()) == [node]:
        node.spin_fast(executor)
    while rclpy.ok(context=node.context):  # (in-process with other nodes: the executor's turn)
        node.spin_once(executor)
    return 0


def main(args=None) -> int:
    return run_node('link_node', 'link', LinkNode, run, args)


if __name__ == '__main__':
    sys.exit(main())
