"""Recorder node: writes every topic of the rig's topic table to a rosbag2 MCAP bag.

Usage::

    ros2 run quad_ftc_experiment recorder --output BAG_DIR [--namespace NS]
        [--controller NAME] [--mode lockstep|realtime] [--run-info FILE] [--wait-timeout 10]
        [--ros-args -p use_sim_time:=true ...]

What it does, like ``ros2 bag record -s mcap`` (rosbag2_py is not on PyPI):

* subscribes with ``raw=True`` (no deserialisation) to each topic of :mod:`quad_ftc_common.topics`,
  reliable and deep enough that nothing is dropped; the QoS is adapted to the discovered
  publishers the way rosbag2 does it (best effort if any publisher is best effort;
  transient_local if all are, which is how ``fault/schedule`` is latched);
* writes the CDR bytes as they came with :class:`quad_ftc_experiment.bags.writer.BagWriter`
  (zstd chunks; the custom data of :mod:`quad_ftc_experiment.bags.run_info`);
* the log time of a message is its receive time on the node's clock: sim time when started with
  ``use_sim_time:=true`` (as the launcher does), wall time (system clock) otherwise. Under sim
  time that is the latest ``/clock`` value received, which the recorder tracks from its own
  reliable ``/clock`` subscription (rclpy's TimeSource would use a best-effort depth-1 one and
  needs an executor), so under lockstep no tick is skipped;
* it takes its messages without an executor, in batches: one wait on a
  :class:`quad_ftc_common.waitset.SubscriptionSet` of every subscription at most every
  ``--batch-period`` s (wall, default 0.01), then every message waiting on each ready one, taken
  as bytes and handed straight to the MCAP writer (a wait over every subscription costs more than
  a message does, and in lockstep the messages of one step come one by one: waking for each would
  spend most of the recorder's CPU on waits; DDS keeps them meanwhile, ``--depth`` deep). The log
  time of a message is then the newest ``/clock`` received (by DDS, the message info's
  ``received_timestamp``) before the message itself was received, not when it was taken; without
  sim time, that reception time. The message info also gives the publisher sequence numbers that
  count messages lost before the recorder
  (:class:`quad_ftc_experiment.nodes.sequence_gaps.SequenceGaps`).

Readiness contract (the plant waits for 2 ``imu`` subscribers before its first step): every other
subscription is created first; only when each topic we wait for has a matched publisher (or after
``--wait-timeout`` s, with a warning naming the missing ones) is the ``imu`` subscription created,
then ``recorder: ready`` is printed on stdout. Which topics are waited for: all of the table, minus
the controller telemetry topics whose field the core of ``--controller`` does not give (its
registration's ``telemetry``, :mod:`quad_ftc_control.registry`; a name that does not resolve
gives none, its node's telemetry is unknown), minus ``/clock`` with ``--mode realtime``, minus the
optional topics (``link/events``: the link node may not run); ``--wait-for`` overrides the set.
Every topic of the table is recorded whether waited for or not.

Crash safety: the open MCAP chunk is closed and the file flushed every ``--flush-period`` s (wall,
default 0.5) and whenever the chunk reaches 1 MiB, so ``kill -9`` loses at most the messages
received in the last flush period (plus any still queued in DDS, at most a batch period's); the
file then has no summary or footer, which mcap's linear reader and
:func:`quad_ftc_experiment.bags.repair.repair_bag` handle.
On SIGINT/SIGTERM it drains what DDS has already delivered (a second signal cuts that short),
closes the bag (summary, footer, ``metadata.yaml``), prints per-topic counts and
``recorder: wrote N messages ...``, and exits 0.
"""

from __future__ import annotations

import argparse
import bisect
from dataclasses import dataclass, field
import json
from pathlib import Path
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from quad_ftc_common.conversions import time_ns_from_cdr
from quad_ftc_common.lockstep import TIME_MODES
from quad_ftc_common.node_main import EXIT_STARTUP_ERROR, StartupError, StopRequests, run_node
from quad_ftc_common.topics import READINESS_TOPIC, TOPICS, TopicSpec, message_class, resolve
from quad_ftc_common.waitset import SubscriptionSet
from quad_ftc_control import registry
from quad_ftc_experiment.bags import run_info
from quad_ftc_experiment.bags.writer import BagWriter, offered_qos_dict
from quad_ftc_experiment.nodes.sequence_gaps import SequenceGaps

# Subscriber history depth: at 1 kHz this buffers 10 s per topic before DDS would drop.
DEFAULT_DEPTH = 10000
DEFAULT_FLUSH_PERIOD = 0.5  # s, wall time
DEFAULT_BATCH_PERIOD = 0.01  # s, wall time between two waits of the recording loop
DEFAULT_WAIT_TIMEOUT = 10.0  # s
DEFAULT_SETTLE = 0.2  # s between the last matched topic and the imu subscription
EXIT_ERROR = 1


@dataclass
class TopicStats:
    """Per-topic counters kept by the recorder."""

    spec: TopicSpec
    full_name: str
    count: int = 0
    sequence: SequenceGaps = field(default_factory=SequenceGaps)
    qos_note: str = ''
    publishers_at_subscribe: int = 0


MAX_LOG_TIME_NS = 2**63 - 1


def _taken_by_the_recorder(_data, _info=None) -> None:
    """The subscriptions' callback, never run: the recorder takes its messages itself
    (:meth:`Recorder.spin_once`), in batches, with no executor."""
    raise RuntimeError('the recorder takes its messages in Recorder.spin_once, not an executor')


def adapted_qos(spec: TopicSpec, offered: list, depth: int) -> tuple[QoSProfile, str]:
    """Subscription QoS compatible with every offered publisher QoS (rosbag2's rule).

    Reliable unless some publisher is best effort; transient_local only if every publisher is
    (``fault/schedule``); with no publisher known yet: reliable, transient_local for latched
    topics of the table.
    """
    if offered:
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
        note = 'adapted'
    else:
        reliable, latched, note = True, spec.latched, 'default'
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
    note += f' ({"reliable" if reliable else "best_effort"}, '
    note += f'{"transient_local" if latched else "volatile"})'
    return qos, note


def controller_telemetry(controller: str | None) -> tuple | None:
    """The telemetry fields the registered core of ``controller`` gives (None: every one, no
    controller named; () for a name that does not resolve)."""
    if controller is None:
        return None
    try:
        return registry.resolve(controller).telemetry
    except registry.ControllerNotFound:
        return ()


def default_wait_set(controller: str | None, mode: str | None) -> list[str]:
    """Table topics the recorder waits for before it subscribes to ``imu`` (module docstring)."""
    telemetry = controller_telemetry(controller)
    names = []
    for spec in TOPICS:
        if spec.name == READINESS_TOPIC:
            continue
        if spec.field and telemetry is not None and spec.field not in telemetry:
            continue
        if spec.lockstep_only and mode == 'realtime':
            continue
        if spec.optional:  # its node may not run (the link node)
            continue
        names.append(spec.name)
    return names


class Recorder(Node):
    """Records the design table's topics into a rosbag2 MCAP bag.

    Drive it with :meth:`spin_once` (it takes its own messages; do not add it to an rclpy
    executor that spins).

    Parameters
    ----------
    output : path
        Bag directory to create (must not exist).
    topics : sequence of TopicSpec
        Topics to record (default: the design table).
    depth : int
        Subscription history depth.
    compress : bool
        zstd-compress the MCAP chunks.
    flush_period : float
        Wall seconds between forced chunk flushes (kill -9 loss bound).
    batch_period : float
        Wall seconds between two waits of :meth:`pace` (the recording loop's batches).
    custom_data : dict
        Strings stored in metadata.yaml ``custom_data``.
    **kwargs
        Passed to ``rclpy.node.Node`` (``namespace=``, ``context=``, ``cli_args=``, ...).
    """

    def __init__(
        self,
        output,
        topics=TOPICS,
        depth: int = DEFAULT_DEPTH,
        compress: bool = True,
        flush_period: float = DEFAULT_FLUSH_PERIOD,
        custom_data: dict | None = None,
        node_name: str = 'recorder',
        batch_period: float = DEFAULT_BATCH_PERIOD,
        **kwargs,
    ):
        super().__init__(node_name, **kwargs)
        self.output = Path(output)
        self.depth = depth
        self.flush_period = flush_period
        self.batch_period = batch_period
        self.topics = list(topics)
        try:
            self.bag = BagWriter(self.output, compress=compress)
        except BaseException:
            self.destroy_node()
            raise
        for key, value in (custom_data or {}).items():
            self.bag.set_custom_data(str(key), str(value))
        self.bag.set_custom_data(
            run_info.NAMESPACE_KEY, run_info.encode_namespace(self.get_namespace())
        )
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.sim_now_ns = 0  # latest /clock received (the node's ROS time under use_sim_time)
        # the /clock values taken in the current batch and when DDS received each [ns, system
        # clock]: a message's log time is the newest of them received before it
        self._clock_rx: list[int] = []
        self._clock_ns: list[int] = []
        self._clock_before = 0  # the newest /clock of the batches before
        self._sim_log = self.use_sim_time and any(s.name == '/clock' for s in self.topics)
        self._takers: dict[int, object] = {}  # subscription handle pointer -> its batch taker
        self._last_wake = 0.0
        self.bag.set_custom_data(
            run_info.LOG_TIME_KEY,
            run_info.LOG_TIME_SIM if self.use_sim_time else run_info.LOG_TIME_WALL,
        )
        self.stats: dict[str, TopicStats] = {}  # by table name, in subscription order
        self._subs: dict[str, object] = {}
        self._waiting = SubscriptionSet(self.context)
        self._last_flush = time.monotonic()
        self._closed = False
        self.t_first_wall: float | None = None
        self.t_last_wall: float | None = None

    @property
    def total(self) -> int:
        """Messages written so far."""
        return sum(s.count for s in self.stats.values())

    # -- subscriptions ---------------------------------------------------------------------------
    def full_name(self, spec: TopicSpec) -> str:
        return resolve(spec.name, self.get_namespace())

    def subscribed(self, name: str) -> bool:
        return name in self._subs

    def subscribe(self, spec: TopicSpec) -> None:
        """Create the raw subscription and the bag connection for one topic."""
        if spec.name in self._subs:
            return
        full = self.full_name(spec)
        infos = self.get_publishers_info_by_topic(full)
        offered = [
            i.qos_profile
            for i in infos
            if i.topic_type.replace('/msg/', '/')
            in (spec.msgtype, spec.msgtype.replace('/msg/', '/'))
        ]
        qos, note = adapted_qos(spec, offered, self.depth)
        channel = self.bag.add_connection(
            full, spec.msgtype, [offered_qos_dict(p) for p in offered]
        )
        stats = TopicStats(
            spec=spec, full_name=full, qos_note=note, publishers_at_subscribe=len(infos)
        )
        self.stats[spec.name] = stats
        sub = self.create_subscription(
            message_class(spec.msgtype), full, _taken_by_the_recorder, qos, raw=True
        )
        self._subs[spec.name] = sub
        self._takers[sub.handle.pointer] = self._taker(channel, stats, is_clock=(full == '/clock'))
        self._waiting.add(sub, first=(full == '/clock'))

    def matched(self, name: str) -> int:
        sub = self._subs.get(name)
        return sub.get_publisher_count() if sub is not None else 0

    def _taker(self, channel: int, stats: TopicStats, is_clock: bool):
        """The batch taker of one subscription: ``take(handle, msg_type, burst)`` takes up to
        ``burst`` waiting messages, writes each (its bytes, its log time) and counts them;
        returns how many."""
        add_message = self.bag.add_message
        note_sequence = stats.sequence.note
        clock_rx, clock_ns = self._clock_rx, self._clock_ns
        clock = self.get_clock()
        wall_ns = time.time_ns
        sim_log, sim_clock = self._sim_log, self.use_sim_time
        before = bisect.bisect_right

        def take(handle, msg_type, burst: int) -> int:
            take_message = handle.take_message
            n, lo, hi = 0, MAX_LOG_TIME_NS, 0
            while n < burst:
                got = take_message(msg_type, True)
                if got is None:
                    break
                data, info = got
                received = info.get('received_timestamp') or wall_ns()
                if is_clock and sim_log:  # what rclpy's TimeSource does, from our reliable sub
                    ns = time_ns_from_cdr(data)
                    if ns is not None:
                        self.sim_now_ns = ns
                        clock_rx.append(received)
                        clock_ns.append(ns)
                    stamp = self.sim_now_ns
                elif sim_log:  # the newest /clock received before this message
                    i = before(clock_rx, received)
                    stamp = clock_ns[i - 1] if i else self._clock_before
                elif sim_clock:
                    stamp = clock.now().nanoseconds
                else:
                    stamp = received
                add_message(channel, stamp, data, stamp)
                note_sequence(info.get('publication_sequence_number'))
                n += 1
                if stamp < lo:
                    lo = stamp
                if stamp > hi:
                    hi = stamp
            if n:
                stats.count += n
                self.bag.count_added(channel, n, lo, hi)
            return n

        return take

    def spin_once(self, timeout_sec: float = 0.05, burst: int = 1000) -> int:
        """Wait up to ``timeout_sec`` for messages; take and write everything ready.

        Returns the number of messages written. Each ready subscription is emptied up to
        ``burst`` messages per call; ``/clock`` is served first so log times follow it.
        """
        self._last_wake = time.monotonic()
        self._clock_before = self.sim_now_ns
        n = 0
        for handle, msg_type, _raw, _callback in self._waiting.wait_ready(int(timeout_sec * 1e9)):
            n += self._takers[handle.pointer](handle, msg_type, burst)
        self._clock_rx.clear()
        self._clock_ns.clear()
        if n:
            now = time.monotonic()
            if self.t_first_wall is None:
                self.t_first_wall = now
            self.t_last_wall = now
        self.maybe_flush()
        return n

    def pace(self, stop_now=lambda: False) -> None:
        """Sleep out the rest of the batch period since the last :meth:`spin_once` (the
        recording loop's rhythm: one wait per batch; the module docstring says why)."""
        rest = self._last_wake + self.batch_period - time.monotonic()
        if rest > 0 and not stop_now():
            time.sleep(rest)

    # -- readiness -------------------------------------------------------------------------------
    def setup(
        self,
        wait_for: list[str],
        timeout: float = DEFAULT_WAIT_TIMEOUT,
        poll: float = 0.02,
        settle: float = DEFAULT_SETTLE,
        stop_now=lambda: False,
    ) -> list[str]:
        """Subscribe to every topic, ``imu`` last; return the waited-for topics never matched.

        Each topic is subscribed as soon as a publisher of it is discovered (so its QoS can be
        adapted); at the deadline the rest get the default QoS. Messages arriving meanwhile are
        recorded. ``settle`` s pass between the last match and the ``imu`` subscription, a
        precaution: our readers being matched does not mean the remote writers have matched
        them yet (each side matches on its own discovery traffic), and a volatile writer does
        not send what it published before that.
        """
        others = [s for s in self.topics if s.name != READINESS_TOPIC]
        readiness = [s for s in self.topics if s.name == READINESS_TOPIC]
        wait_set = [n for n in wait_for if any(s.name == n for s in others)]
        deadline = time.monotonic() + timeout
        while True:
            for spec in others:
                if not self.subscribed(spec.name) and self.count_publishers(self.full_name(spec)):
                    self.subscribe(spec)
            missing = [n for n in wait_set if self.matched(n) < 1]
            if not missing or time.monotonic() >= deadline or stop_now():
                break
            self.spin_once(timeout_sec=poll)
        for spec in others:
            self.subscribe(spec)
        settle_until = time.monotonic() + settle
        while time.monotonic() < settle_until and not stop_now():
            self.spin_once(timeout_sec=min(poll, max(0.0, settle_until - time.monotonic())))
        if missing:
            self.get_logger().warning(
                f'no publisher matched within {timeout:g} s on: {", ".join(missing)}; '
                'recording them anyway if they appear'
            )
        for spec in readiness:
            self.subscribe(spec)
        return missing

    def drain(self, quiet: float = 0.3, limit: float = 3.0, stop_now=lambda: False) -> None:
        """Take messages until none arrived for ``quiet`` s (at most ``limit`` s)."""
        start = time.monotonic()
        last_change = start
        while not stop_now():
            now = time.monotonic()
            if now - last_change >= quiet or now - start >= limit:
                break
            if self.spin_once(timeout_sec=0.02):
                last_change = time.monotonic()

    # -- writing ---------------------------------------------------------------------------------
    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the pending MCAP chunk and push it to the OS (survives kill -9 of this
        process)."""
        self._last_flush = time.monotonic()
        if not self._closed:
            self.bag.flush()

    def close(self) -> None:
        """Finish the bag (summary, footer, metadata.yaml). Idempotent."""
        if self._closed:
            return
        self._closed = True
        encode = run_info.encode_by_topic
        self.bag.set_custom_data(
            run_info.SEQUENCE_GAPS_KEY,
            encode({n: s.sequence.gaps for n, s in self.stats.items() if s.sequence.countable}),
        )
        self.bag.set_custom_data(
            run_info.SUBSCRIPTION_QOS_KEY, encode({n: s.qos_note for n, s in self.stats.items()})
        )
        self.bag.set_custom_data(
            run_info.FIRST_SEQUENCE_NUMBERS_KEY,
            encode(
                {
                    n: s.sequence.first
                    for n, s in self.stats.items()
                    if s.sequence.first is not None
                }
            ),
        )
        self.bag.close()

    def abort(self) -> None:
        """Close the file without summary/metadata (error path, also after a failed close)."""
        self._closed = True
        self.bag.abort()

    def summary_lines(self) -> list[str]:
        lines = []
        for spec in self.topics:
            st = self.stats.get(spec.name)
            if st is None:
                continue
            seq = st.sequence
            drops = str(seq.gaps) if seq.countable else 'n/a (several publishers)'
            first = f', first sequence number {seq.first}' if (seq.first or 1) > 1 else ''
            qos = '' if st.qos_note.startswith('adapted (reliable') else f', QoS {st.qos_note}'
            lines.append(
                f'recorder: {st.full_name} {st.count} messages, sequence gaps {drops}{first}{qos}'
            )
        dt = (self.t_last_wall - self.t_first_wall) if self.t_first_wall is not None else 0.0
        total = self.total
        rate = f', {total / dt:.0f} msg/s over {dt:.2f} s wall' if dt > 0 else ''
        lines.append(f'recorder: wrote {total} messages to {self.output}{rate}')
        return lines


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog='recorder.py', description='Record the HILS topic table to a rosbag2 MCAP bag.'
    )
    ap.add_argument('--output', '-o', required=True, help='bag directory to create')
    ap.add_argument('--namespace', default='', help='namespace the run uses (relative topics)')
    ap.add_argument(
        '--controller',
        default=None,
        help='controller of the run (stored in metadata; wait only for its telemetry topics)',
    )
    ap.add_argument(
        '--mode', choices=TIME_MODES, default=None, help='realtime: do not wait for /clock'
    )
    ap.add_argument(
        '--wait-for',
        default=None,
        help='comma-separated topics to wait for before imu (default: see --help)',
    )
    ap.add_argument('--wait-timeout', type=float, default=DEFAULT_WAIT_TIMEOUT)
    ap.add_argument(
        '--settle',
        type=float,
        default=DEFAULT_SETTLE,
        help='s to wait after the last match before subscribing to imu',
    )
    ap.add_argument('--depth', type=int, default=DEFAULT_DEPTH)
    ap.add_argument('--flush-period', type=float, default=DEFAULT_FLUSH_PERIOD)
    ap.add_argument(
        '--batch-period',
        type=float,
        default=DEFAULT_BATCH_PERIOD,
        help='s (wall) between two takes of every waiting message (0: take as they come)',
    )
    ap.add_argument('--no-compression', action='store_true', help='uncompressed MCAP chunks')
    ap.add_argument(
        '--run-info',
        default=None,
        metavar='FILE',
        help='JSON of the run (scenario, parameters, seed, code version) stored in '
        f"the bag's metadata custom_data as {run_info.RUN_INFO_KEY}",
    )
    return ap.parse_args(argv)


def startup_problem(args) -> str | None:
    """What is wrong with the arguments, before anything starts (None: nothing)."""
    if args.depth < 1 or args.flush_period <= 0 or args.wait_timeout < 0:
        return '--depth >= 1, --flush-period > 0, --wait-timeout >= 0 required'
    if not 0 <= args.batch_period < args.flush_period:
        return '0 <= --batch-period < --flush-period required'
    if Path(args.output).exists():
        return f'output {args.output} exists already, not overwriting'
    return None


def custom_data_of(args) -> dict[str, str]:
    """The bag's custom data given on the command line (ValueError: unreadable ``--run-info``)."""
    custom = {run_info.CONTROLLER_KEY: args.controller or '', run_info.MODE_KEY: args.mode or ''}
    if args.run_info:
        try:
            info = json.loads(Path(args.run_info).read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f'--run-info {args.run_info}: {exc}') from exc
        custom.update(run_info.run_info_entries(info))
    return custom


def record(recorder: Recorder, args, stop: StopRequests) -> int:
    """The recorder's life after start-up: subscribe, ``recorder: ready``, record until a stop
    request, drain, close, print the counts. Returns the exit code."""
    try:
        if args.wait_for is not None:
            wait_for = [w.strip() for w in args.wait_for.split(',') if w.strip()]
        else:
            wait_for = default_wait_set(args.controller, args.mode)
        recorder.setup(
            wait_for,
            timeout=args.wait_timeout,
            settle=args.settle,
            stop_now=lambda: stop.count > 0,
        )
        if not stop:
            print('recorder: ready', flush=True)
        while not stop:
            recorder.spin_once(timeout_sec=0.05)
            recorder.pace(stop_now=lambda: stop.count > 0)
        recorder.drain(stop_now=lambda: stop.count > 1)
        recorder.close()
        for line in recorder.summary_lines():
            print(line, flush=True)
        return 0
    except Exception as exc:  # noqa: BLE001 - keep what was written readable, report, fail
        print(f'recorder: error: {type(exc).__name__}: {exc}', file=sys.stderr, flush=True)
        try:
            recorder.close()
        except Exception:  # noqa: BLE001 - the summary could not be written: the file as it is
            recorder.abort()
        return EXIT_ERROR


def main(argv=None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        problem = startup_problem(args)
        custom = custom_data_of(args) if problem is None else {}
    except ValueError as exc:
        problem = str(exc)
    if problem is not None:
        print(f'recorder: error: {problem}', file=sys.stderr)
        return EXIT_STARTUP_ERROR

    def make_recorder() -> Recorder:
        try:
            return Recorder(
                args.output,
                depth=args.depth,
                compress=not args.no_compression,
                flush_period=args.flush_period,
                custom_data=custom,
                batch_period=args.batch_period,
                namespace=args.namespace or None,
            )
        except OSError as exc:
            raise StartupError(f'cannot create the bag {args.output}: {exc}') from exc

    stop = StopRequests()
    return run_node(
        'recorder',
        'recorder',
        make_recorder,
        lambda recorder, _executor: record(recorder, args, stop),
        args=argv,
        stop=stop,
    )


if __name__ == '__main__':
    sys.exit(main())
