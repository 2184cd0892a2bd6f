"""The lockstep fast path: wait on one subscription and take its messages without an executor.

``executor.spin_once`` costs about ten times more Python per call than a message needs, even when
idle: it rebuilds a wait set over every entity of every node and wraps each callback in a Task. The
hot loop of a lockstep node waits for one subscription only, so :class:`SubscriptionWaiter` uses
rclpy's own wait-set binding (the calls the executor makes: ``_rclpy.WaitSet``, ``take_message``).
The callback is the subscription's own, so a message taken here or by the executor is handled the
same way. The plant, the controller and the bench's transport floor all go through this class;
the recorder, which takes every topic with its message info, through :class:`SubscriptionSet`.
"""

from __future__ import annotations

from contextlib import ExitStack
import time


class SubscriptionWaiter:
    """Wait for messages of one subscription (or a few, ``extra``) and run its callback on each.
    ``available`` is False when the binding is not there (the caller then spins its executor
    instead).

    With ``extra`` subscriptions, their messages are taken before the main one's in the same
    wake-up: the controller's own ``/clock`` comes in ahead of the sample it judges against it.
    With ``on_older``, every message waiting on the main subscription is taken at once: the
    earlier ones go, in order, to ``on_older(message, last)`` with the last one taken, which goes
    to the callback (the controller's real-time rule: after a stall the plant has published every
    overdue sample, and answering each in turn delayed the answer to the newest by the whole
    backlog). ``on_older`` decides by the messages themselves whether one is older: a copy of the
    last one (a lockstep re-send taken with its original) is not."""

    def __init__(self, context, subscription, *extra, on_older=None):
        self.sub = subscription
        self.extra = extra
        self.on_older = on_older
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

            with context.handle:
                self._ws = _rclpy.WaitSet(1 + len(extra), 0, 0, 0, 0, 0, context.handle)
            self.available = True
        except Exception:  # noqa: BLE001 - any binding mismatch means: fall back to the executor
            self._ws = None
            self.available = False
        if extra:
            self.wait_and_take = self._wait_and_take_all

    def wait_and_take(self, timeout_ns: int) -> bool:
        """Wait up to ``timeout_ns`` for a message; run the callback on it. True if one came."""
        sub = self.sub
        ws = self._ws
        with sub.handle:
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.wait(timeout_ns)
            if not ws.get_ready_entities('subscription'):
                return False
            taken = self._take(sub)
        if not taken:
            return False
        self._deliver(taken)
        return True

    def _take(self, sub) -> list:
        """The messages taken from ``sub`` (its handle held): one, or with ``on_older`` (main
        subscription) every waiting one, oldest first."""
        got = sub.handle.take_message(sub.msg_type, sub.raw)
        if got is None:
            return []
        taken = [got[0]]
        if sub is self.sub and self.on_older is not None:
            while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                taken.append(got[0])
        return taken

    def _deliver(self, taken: list) -> None:
        """The main subscription's messages: the earlier ones to ``on_older`` (with the last), the
        last to its callback."""
        last = taken[-1]
        for msg in taken[:-1]:
            self.on_older(msg, last)
        self.sub.callback(last)

    def _wait_and_take_all(self, timeout_ns: int) -> bool:
        """As :meth:`wait_and_take` over every subscription (the extra ones first); True if the
        main subscription's message came."""
        ws = self._ws
        subs = (*self.extra, self.sub)
        with ExitStack() as stack:
            for sub in subs:
                stack.enter_context(sub.handle)
            ws.clear_entities()
            for sub in subs:
                ws.add_subscription(sub.handle)
            ws.wait(timeout_ns)
            ready = ws.get_ready_entities('subscription')
            if not ready:
                return False
            taken = [(sub, self._take(sub)) for sub in subs if sub.handle.pointer in ready]
        main = False
        for sub, msgs in taken:  # the extra ones first: the sample is judged against them
            if not msgs:
                continue
            if sub is self.sub:
                self._deliver(msgs)
                main = True
            else:
                sub.callback(msgs[0])
        return main


class SubscriptionSet:
    """Wait on a set of subscriptions and take every message waiting on each ready one, with its
    message info (``publication_sequence_number`` and the timestamps), without an executor.

    Each message goes to its subscription's own callback as ``callback(msg, info)``: create the
    subscriptions with a two-argument callback, the form rclpy's executors also call with the
    message info. The subscriptions are served in the order they were added (``first=True`` puts
    one ahead of the others: the recorder's ``/clock``, which must be taken before the messages
    logged against it). The subscriptions must outlive the set and be destroyed only by the
    thread that waits: their handles are not held during a wait."""

    def __init__(self, context):
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._binding = rclpy_implementation
        self.context = context
        # (handle, its pointer, msg_type, raw, callback): looked up once, not at every wake-up
        self._entries: list[tuple] = []
        self._ws = None

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, subscription, first: bool = False) -> None:
        """Wait on ``subscription`` too (first in a wake-up with ``first``)."""
        handle = subscription.handle
        entry = (
            handle,
            handle.pointer,
            subscription.msg_type,
            subscription.raw,
            subscription.callback,
        )
        self._entries.insert(0 if first else len(self._entries), entry)
        self._ws = None  # a wait set has a fixed size: the next wait rebuilds

    def wait_ready(self, timeout_ns: int) -> list:
        """Wait up to ``timeout_ns`` for a message on any subscription; the ready subscriptions'
        ``(handle, msg_type, raw, callback)``, in serving order (the caller takes their messages
        with ``handle.take_message(msg_type, raw)``; with no subscription yet, it sleeps
        ``timeout_ns``: rcl refuses an empty wait)."""
        if not self._entries:
            time.sleep(timeout_ns * 1e-9)
            return []
        if self._ws is None:
            with self.context.handle:
                self._ws = self._binding.WaitSet(
                    len(self._entries), 0, 0, 0, 0, 0, self.context.handle
                )
        ws = self._ws
        ws.clear_entities()
        for entry in self._entries:
            ws.add_subscription(entry[0])
        ws.wait(timeout_ns)
        ready = ws.get_ready_entities('subscription')
        if not ready:
            return []
        ready = set(ready)
        return [
            (handle, msg_type, raw, callback)
            for handle, pointer, msg_type, raw, callback in self._entries
            if pointer in ready
        ]

    def wait_and_take_all(self, timeout_ns: int, burst: int = 1000) -> int:
        """:meth:`wait_ready`, then take up to ``burst`` messages of each ready subscription and
        run its callback on each. Returns how many were taken."""
        taken = 0
        for handle, msg_type, raw, callback in self.wait_ready(timeout_ns):
            take = handle.take_message
            for _ in range(burst):
                got = take(msg_type, raw)
                if got is None:
                    break
                callback(*got)
                taken += 1
        return taken


def waiter_for(node, subscription, *extra, on_older=None) -> SubscriptionWaiter | None:
    """A waiter on ``subscription`` (and ``extra``) of ``node``, or None when the binding is
    unavailable."""
    waiter = SubscriptionWaiter(node.context, subscription, *extra, on_older=on_older)
    return waiter if waiter.available else None


def spin_fast_path(
    node, executor, subscription, service_period_s: float, extra=(), on_older=None
) -> None:
    """Spin ``node`` (alone in ``executor``) with ``subscription`` (and ``extra``) on the
    wait-set fast path (``on_older``: see SubscriptionWaiter); everything else (timers,
    services, rclpy's own ``/clock``) is serviced by the executor about every
    ``service_period_s`` of wall time. Falls back to ``executor.spin()`` without the binding (or
    with ``subscription`` None). Returns when the context shuts down (SIGINT)."""
    import time

    from quad_ftc_common.node_main import freeze_startup_objects, lower_dds_event_threads

    waiter = (
        waiter_for(node, subscription, *extra, on_older=on_older)
        if subscription is not None
        else None
    )
    if waiter is None:
        executor.spin()
        return
    context = node.context
    freeze_startup_objects()
    lower_dds_event_threads()
    next_service = time.monotonic()
    try:
        while context.ok():
            waiter.wait_and_take(int(service_period_s * 1e9))
            now = time.monotonic()
            if now >= next_service:
                executor.spin_once(timeout_sec=0)
                next_service = now + service_period_s
    except Exception:  # noqa: BLE001 - the wait set fails once the context is shut down (SIGINT)
        if context.ok():
            raise
