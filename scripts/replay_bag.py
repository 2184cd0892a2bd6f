#!/usr/bin/env python3
"""Replay a recorded run, or re-run a controller core on its IMU stream.

Replay (like ``ros2 bag play``, which is not on PyPI)::

    scripts/replay_bag.py BAG [--rate X] [--topics imu rotors/state ...] [--loop]
                          [--namespace NS] [--wait-subscribers N] [--ros-args ...]

republishes the recorded CDR bytes (``publisher.publish(bytes)``, no deserialisation) on their
topics, paced by the recorded log times (sim time for a lockstep run) divided by ``--rate``.
``/clock`` is republished when it was recorded, so nodes started with ``use_sim_time:=true`` follow
the recorded time (with ``--loop`` the clock jumps back at each pass). Topics keep their recorded
names unless ``--namespace`` moves the relative ones. ``fault/schedule`` is published latched
(transient_local). Topic filters take table names (``imu``) or full names (``/run1/imu``).

Offline re-run (a regression check for a controller change on a recorded flight)::

    scripts/replay_bag.py BAG --rerun-controller iifc|smc [--params controller.yaml ...]

feeds the recorded ``imu`` samples (stamp, q, omega) to ``quad_ftc_control.controller.
AttitudeController`` with the parameters of ``ros2_ws/src/quad_ftc_control/config/controller.yaml``
(or ``--params`` files, ROS params YAML, later files win) and prints the largest difference
between the recomputed and the recorded ``rotors/thrust_cmd`` (matched by stamp). Exit 0 when it
is within ``--tolerance`` N (default 1e-6), 1 otherwise.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))

from hils import env  # noqa: E402

if __name__ == '__main__':
    env.bootstrap(__file__)

from hils.topics import BY_NAME, relative, resolve  # noqa: E402


# -- reading raw messages --------------------------------------------------------------------------
def _bag_namespace(bag: Path) -> str:
    from hils.bag_io import _bag_dir_and_mcap, _infer_namespace, _read_metadata
    bag_dir, mcap_path = _bag_dir_and_mcap(bag)
    meta = _read_metadata(bag_dir)
    ns = (meta.get('custom_data') or {}).get('hils.namespace')
    return ns if ns is not None else _infer_namespace(meta, mcap_path)


def raw_messages(bag: Path):
    """Yield (topic, msgtype, log_ns, raw bytes) in log-time order; tolerant of killed bags."""
    from hils.bag_io import _bag_dir_and_mcap, iter_mcap_tolerant, mcap_is_complete
    bag_dir, mcap_path = _bag_dir_and_mcap(bag)
    if (bag_dir / 'metadata.yaml').exists() and mcap_path is not None and \
            mcap_is_complete(mcap_path):
        from rosbags.highlevel import AnyReader
        with AnyReader([bag_dir]) as reader:
            for conn, log_ns, raw in reader.messages():
                yield conn.topic, conn.msgtype, log_ns, raw
        return
    if mcap_path is None:
        raise FileNotFoundError(f'{bag}: no .mcap file')
    msgs = [(log_ns, i, topic, msgtype, raw) for i, (topic, msgtype, log_ns, _m, raw)
            in enumerate(iter_mcap_tolerant(mcap_path, decode=False))]
    msgs.sort()
    for log_ns, _i, topic, msgtype, raw in msgs:
        yield topic, msgtype, log_ns, raw


def bag_topics(bag: Path) -> dict[str, str]:
    """Full topic name -> type of a bag (from metadata, else by scanning)."""
    from hils.bag_io import _bag_dir_and_mcap, _read_metadata
    bag_dir, _ = _bag_dir_and_mcap(bag)
    meta = _read_metadata(bag_dir)
    out = {t['topic_metadata']['name']: t['topic_metadata']['type']
           for t in meta.get('topics_with_message_count', [])}
    if not out:
        for topic, msgtype, _t, _raw in raw_messages(bag):
            out.setdefault(topic, msgtype)
    return out


# -- replay ----------------------------------------------------------------------------------------
class Replayer:
    """Publishes a bag's raw messages with the recorded timing. ``node`` is any rclpy node."""

    def __init__(self, node, bag, topics=None, namespace: str | None = None, rate: float = 1.0,
                 depth: int = 1000):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from hils.topics import message_class

        if rate <= 0:
            raise ValueError(f'--rate must be > 0, got {rate}')
        self.node = node
        self.bag = Path(bag)
        self.rate = rate
        self.src_ns = _bag_namespace(self.bag)
        self.dst_ns = self.src_ns if namespace is None else namespace
        all_topics = bag_topics(self.bag)
        wanted = None if not topics else set(topics)
        self.publishers = {}
        self.counts: dict[str, int] = {}
        for full, msgtype in all_topics.items():
            name = relative(full, self.src_ns)
            if wanted is not None and name not in wanted and full not in wanted:
                continue
            out = resolve(name, self.dst_ns) if name in BY_NAME else full
            spec = BY_NAME.get(name)
            latched = bool(spec and spec.latched)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else depth,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            self.publishers[full] = node.create_publisher(message_class(msgtype), out, qos)
            self.counts[out] = 0
        if wanted is not None:
            known = {relative(f, self.src_ns) for f in all_topics} | set(all_topics)
            unknown = sorted(wanted - known)
            if unknown:
                raise ValueError(f'topics not in the bag: {unknown}; it has {sorted(all_topics)}')

    def wait_subscribers(self, n: int, timeout: float) -> list[str]:
        """Wait until every publisher has >= n subscribers; return the topics still short."""
        deadline = time.monotonic() + timeout
        while True:
            short = [p.topic_name for p in self.publishers.values()
                     if p.get_subscription_count() < n]
            if not short or time.monotonic() >= deadline:
                return short
            time.sleep(0.02)

    def play_once(self, stop=lambda: False) -> int:
        """One pass over the bag; returns the number of messages published."""
        t0_wall = None
        t0_log = None
        n = 0
        self.last_pass_span = 0.0        # wall time from the first to the last publish [s]
        for topic, _msgtype, log_ns, raw in raw_messages(self.bag):
            pub = self.publishers.get(topic)
            if pub is None:
                continue
            if stop():
                break
            if t0_wall is None:
                t0_wall, t0_log = time.monotonic(), log_ns
            target = t0_wall + (log_ns - t0_log) * 1e-9 / self.rate
            delay = target - time.monotonic()
            while delay > 0 and not stop():
                time.sleep(min(delay, 0.05))
                delay = target - time.monotonic()
            pub.publish(bytes(raw))
            self.counts[pub.topic_name] += 1
            n += 1
            self.last_pass_span = time.monotonic() - t0_wall
        return n


def replay_main(args) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = {'flag': False}

    def on_signal(_s, _f):
        stop['flag'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    from hils import fastdds_profile
    profile = fastdds_profile.user_profile()
    own = None if profile else fastdds_profile.apply()  # 50 ms heartbeat: quick loss repair
    rclpy.init(args=args.ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('replay_bag')
    if own is not None:
        Path(own).unlink(missing_ok=True)  # read when the participant was created
    try:
        rep = Replayer(node, args.bag, topics=args.topics, namespace=args.namespace,
                       rate=args.rate)
        if args.wait_subscribers > 0:
            short = rep.wait_subscribers(args.wait_subscribers, args.wait_timeout)
            if short:
                print(f'replay: warning: fewer than {args.wait_subscribers} subscriber(s) on '
                      f'{", ".join(short)} after {args.wait_timeout:g} s', file=sys.stderr)
        print(f'replay: {len(rep.publishers)} topics from {args.bag} at rate {args.rate:g}',
              flush=True)
        total, passes = 0, 0
        while not stop['flag']:
            total += rep.play_once(stop=lambda: stop['flag'])
            passes += 1
            if not args.loop:
                break
        time.sleep(0.2)  # let reliable writers deliver the tail before the node goes away
        for topic, count in sorted(rep.counts.items()):
            print(f'replay: {topic} {count}')
        print(f'replay: published {total} messages in {passes} pass(es)', flush=True)
        print(f'replay: last pass first-to-last publish {rep.last_pass_span:.3f} s wall', flush=True)
        return 0
    except (ValueError, FileNotFoundError) as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# -- offline controller re-run ---------------------------------------------------------------------
DEFAULT_PARAMS = ROOT / 'ros2_ws' / 'src' / 'quad_ftc_control' / 'config' / 'controller.yaml'


def load_controller_params(files, controller: str):
    """ControllerParams from ROS params YAML files (``<node>: ros__parameters: {...}``)."""
    import dataclasses

    from ruamel.yaml import YAML

    _import_control()
    from quad_ftc_control.controller import ControllerParams

    fields = {f.name for f in dataclasses.fields(ControllerParams)}
    values: dict = {}
    for path in files:
        doc = YAML(typ='safe').load(Path(path).read_text()) or {}
        for node_name, body in doc.items():
            params = (body or {}).get('ros__parameters', {}) if isinstance(body, dict) else {}
            if node_name.lstrip('/').split('/')[-1] in ('controller', '**') or \
                    set(params) & {'k_s', 'gamma_s', 'rho0'}:
                values.update({k: v for k, v in params.items() if k in fields})
    values['controller'] = controller
    return ControllerParams.from_mapping(values)


def _import_control():
    try:
        import quad_ftc_control.controller  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(ROOT / 'ros2_ws' / 'src' / 'quad_ftc_control'))


def rerun_controller(bag, controller: str, param_files=()) -> dict:
    """Feed the bag's IMU stream to the controller core; compare with the recorded commands.

    Returns a dict with ``n_imu``, ``n_matched``, ``max_abs_diff`` [N], ``at_t`` [s], ``rotor``,
    ``rejected`` (IMU samples the core refused, as the node would).
    """
    import numpy as np

    from hils.bag_io import load_run

    _import_control()
    from quad_ftc_control.controller import AttitudeController

    params = load_controller_params(list(param_files) or [DEFAULT_PARAMS], controller)
    run = load_run(bag)
    imu, cmd = run.imu, run.thrust_cmd
    if len(imu) == 0 or len(cmd) == 0:
        raise ValueError(f'{bag}: needs imu and rotors/thrust_cmd messages '
                         f'(has {len(imu)} and {len(cmd)})')
    ctrl = AttitudeController(params)
    recomputed = {}
    rejected = 0
    for t, q, w in zip(imu.t, imu.q_wxyz, imu.omega):
        try:
            out = ctrl.update(float(t), q, w)
        except ValueError:
            rejected += 1
            continue
        recomputed[round(float(t) * 1e9)] = out.thrust
    diffs, times = [], []
    for t, f in zip(cmd.t, cmd.thrust):
        key = round(float(t) * 1e9)
        if key in recomputed:
            diffs.append(np.abs(np.asarray(recomputed[key]) - f))
            times.append(float(t))
    if not diffs:
        raise ValueError('no recorded thrust command matches an IMU stamp')
    d = np.asarray(diffs)
    k, rotor = np.unravel_index(int(np.argmax(d)), d.shape)
    return {'n_imu': len(imu), 'n_cmd': len(cmd), 'n_matched': len(diffs),
            'max_abs_diff': float(d.max()), 'at_t': times[k], 'rotor': int(rotor) + 1,
            'rejected': rejected, 'controller': controller}


def rerun_main(args) -> int:
    try:
        res = rerun_controller(args.bag, args.rerun_controller, args.params or ())
    except (ValueError, FileNotFoundError) as exc:
        print(f'rerun: error: {exc}', file=sys.stderr)
        return 2
    print(f"rerun: {res['controller']} on {res['n_imu']} IMU samples ({res['rejected']} rejected), "
          f"{res['n_matched']} of {res['n_cmd']} recorded commands matched by stamp")
    print(f"rerun: largest |recomputed - recorded| thrust = {res['max_abs_diff']:.3e} N "
          f"(rotor {res['rotor']} at t = {res['at_t']:.4f} s)")
    ok = res['max_abs_diff'] <= args.tolerance
    print(f"rerun: {'OK' if ok else 'DIFFERENT'} (tolerance {args.tolerance:g} N)")
    return 0 if ok else 1


def parse_args(argv):
    from rclpy.utilities import remove_ros_args
    ap = argparse.ArgumentParser(prog='replay_bag.py', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', type=Path, help='rosbag2 directory (or .mcap file)')
    ap.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    ap.add_argument('--topics', nargs='+', default=None, help='only these topics')
    ap.add_argument('--loop', action='store_true', help='replay until interrupted')
    ap.add_argument('--namespace', default=None, help='publish relative topics under this namespace')
    ap.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                    help='before playing, wait until every topic has N subscribers')
    ap.add_argument('--wait-timeout', type=float, default=10.0)
    ap.add_argument('--rerun-controller', choices=('iifc', 'smc'), default=None)
    ap.add_argument('--params', action='append', default=None,
                    help='controller params YAML for --rerun-controller (repeatable)')
    ap.add_argument('--tolerance', type=float, default=1e-6, help='N, for --rerun-controller')
    args = ap.parse_args(remove_ros_args(argv)[1:])
    args.ros_argv = argv
    return args


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = parse_args(argv)
    if args.rerun_controller:
        return rerun_main(args)
    return replay_main(args)


if __name__ == '__main__':
    sys.exit(main())
