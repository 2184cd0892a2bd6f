"""Helper process for tests/test_bags.py: publishes every table topic at a fixed rate.

    python tests/table_stream_publisher.py NAMESPACE RATE STEPS [--signal-at N --signal-pgid P
                                                                 --signal NAME]

Waits until each of its writers is matched, publishes step i = 0..STEPS-1 (stamps i / RATE),
prints ``pub: matched``, ``pub: signalled at N`` (after it sent the signal to process group P right
after publishing step N-1, i.e. N steps are out) and ``pub: done STEPS acked=...`` (after waiting
for every reliable writer's acknowledgements, so nothing is lost by exiting). Run as a separate
process so the Fast DDS profile in its environment applies (the profile is read once per process).
"""

import argparse
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'scripts'))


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

    from test_bags import TablePublishers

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
        budget = 0.5 if args.signal == "SIGKILL" else 3.0
        deadline = time.monotonic() + budget  # one budget for all writers (a killed reader
        acked = True                        # stays matched until its lease expires)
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
