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

    scripts/replay_bag.py BAG --rerun-controller [iifc|smc] [--params controller.yaml ...]

feeds the recorded ``imu`` samples to ``quad_ftc_control.controller.AttitudeController`` through the
node's own input check and stamp conversion, with the controller parameters the bag carries (its
run's effective parameters, :mod:`quad_ftc_experiment.scenario`), ``--params`` files (ROS params YAML,
later files win) on top, and prints the largest difference between the recomputed and the recorded
``rotors/thrust_cmd`` (matched by stamp). The controller defaults to the bag's. Exit 0 when it is
within ``--tolerance`` N (default 1e-9), 1 otherwise. A bag without a stored configuration (recorded
by hand) starts from the package's ``controller.yaml`` and says so.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from quad_ftc_common.topics import BY_NAME, relative, resolve


# -- reading raw messages --------------------------------------------------------------------------
def _bag_namespace(bag: Path) -> str:
    from quad_ftc_experiment.bag_io import _bag_dir_and_mcap, _infer_namespace, _read_metadata
    bag_dir, mcap_path = _bag_dir_and_mcap(bag)
    meta = _read_metadata(bag_dir)
    ns = (meta.get('custom_data') or {}).get('quad_ftc.namespace')
    return ns if ns is not None else _infer_namespace(meta, mcap_path)


def raw_messages(bag: Path):
    """Yield (topic, msgtype, log_ns, raw bytes) in log-time order; tolerant of killed bags."""
    from quad_ftc_experiment.bag_io import _bag_dir_and_mcap, iter_mcap_tolerant, mcap_is_complete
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
    from quad_ftc_experiment.bag_io import _bag_dir_and_mcap, _read_metadata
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

        from quad_ftc_common.topics import message_class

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
    from quad_ftc_experiment import fastdds_profile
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
def controller_params_of(run, files=(), controller: str | None = None):
    """(ControllerParams, source) for a re-run: the bag's effective controller parameters (the
    package's installed controller.yaml when the bag has none), then ``files`` on top, then
    ``controller`` if given."""
    import yaml

    from quad_ftc_common.params import defaults, params_for_node
    from quad_ftc_control.controller import ControllerParams
    from quad_ftc_experiment import paths

    names = set(defaults(ControllerParams))
    info = run.run_info
    if info is not None:
        values = dict(info['parameters']['controller'])
        source = 'the bag\'s run configuration'
    else:
        base = paths.share('quad_ftc_control') / 'config' / 'controller.yaml'
        values = params_for_node(yaml.safe_load(base.read_text()), 'controller')
        source = f'{base} (the bag carries no run configuration)'
    for path in files:
        values.update(params_for_node(yaml.safe_load(Path(path).read_text()) or {}, 'controller'))
        source += f' + {path}'
    if controller:
        values['controller'] = controller
    return ControllerParams.from_mapping({k: v for k, v in values.items() if k in names}), source


def rerun_controller(bag, controller: str | None = None, param_files=()) -> dict:
    """Feed the bag's IMU stream to the controller core as the node does; compare with the recorded
    commands.

    Returns a dict with ``n_imu``, ``n_matched``, ``max_abs_diff`` [N], ``at_t`` [s], ``rotor``,
    ``rejected`` (IMU samples the node's checks refuse), ``controller`` and ``params_source``.
    """
    import numpy as np

    from quad_ftc_common.conversions import InputRejected, imu_values_checked
    from quad_ftc_common.stamps import NS_PER_S
    from quad_ftc_control.controller import QUATERNION_NORM_TOLERANCE, AttitudeController
    from quad_ftc_experiment.bag_io import load_run

    run = load_run(bag)
    params, source = controller_params_of(run, param_files, controller)
    info = run.run_info or {}
    max_rate = float(((info.get('parameters') or {}).get('controller') or {}).get('max_angular_rate', 1000.0))
    imu, cmd = run.imu, run.thrust_cmd
    if len(imu) == 0 or len(cmd) == 0:
        raise ValueError(f'{bag}: needs imu and rotors/thrust_cmd messages '
                         f'(has {len(imu)} and {len(cmd)})')
    ctrl = AttitudeController(params)
    recomputed = {}
    rejected = 0
    for ns, q, w in zip(imu.ns.tolist(), imu.q_wxyz.tolist(), imu.omega.tolist()):
        try:
            ns, t, q, w = imu_values_checked(ns // NS_PER_S, ns % NS_PER_S, q, w, QUATERNION_NORM_TOLERANCE,
                                             max_rate)
            out = ctrl.update(t, q, w)
        except (InputRejected, ValueError):
            rejected += 1
            continue
        recomputed[ns] = out.thrust
    diffs, times = [], []
    for ns, t, f in zip(cmd.ns.tolist(), cmd.t, cmd.thrust):
        if ns in recomputed:
            diffs.append(np.abs(np.asarray(recomputed[ns]) - f))
            times.append(float(t))
    if not diffs:
        raise ValueError('no recorded thrust command matches an IMU stamp')
    d = np.asarray(diffs)
    k, rotor = np.unravel_index(int(np.argmax(d)), d.shape)
    return {'n_imu': len(imu), 'n_cmd': len(cmd), 'n_matched': len(diffs),
            'max_abs_diff': float(d.max()), 'at_t': times[k], 'rotor': int(rotor) + 1,
            'rejected': rejected, 'controller': params.controller, 'params_source': source}


def rerun_main(args) -> int:
    try:
        res = rerun_controller(args.bag, args.rerun_controller or None, args.params or ())
    except (ValueError, FileNotFoundError) as exc:
        print(f'rerun: error: {exc}', file=sys.stderr)
        return 2
    print(f"rerun: {res['controller']} with the parameters of {res['params_source']}")
    print(f"rerun: {res['n_imu']} IMU samples ({res['rejected']} rejected), "
          f"{res['n_matched']} of {res['n_cmd']} recorded commands matched by stamp")
    print(f"rerun: largest |recomputed - recorded| thrust = {res['max_abs_diff']:.3e} N "
          f"(rotor {res['rotor']} at t = {res['at_t']:.4f} s)")
    ok = res['max_abs_diff'] <= args.tolerance
    print(f"rerun: {'OK' if ok else 'DIFFERENT'} (tolerance {args.tolerance:g} N)")
    return 0 if ok else 1


def parse_args(argv):
    from rclpy.utilities import remove_ros_args
    ap = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', type=Path, help='rosbag2 directory (or .mcap file)')
    ap.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    ap.add_argument('--topics', nargs='+', default=None, help='only these topics')
    ap.add_argument('--loop', action='store_true', help='replay until interrupted')
    ap.add_argument('--namespace', default=None, help='publish relative topics under this namespace')
    ap.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                    help='before playing, wait until every topic has N subscribers')
    ap.add_argument('--wait-timeout', type=float, default=10.0)
    ap.add_argument('--rerun-controller', nargs='?', const='', choices=('', 'iifc', 'smc'), default=None,
                    help='re-run the controller core on the recorded IMU stream (default: the bag\'s controller)')
    ap.add_argument('--params', action='append', default=None,
                    help='controller params YAML applied on top of the bag\'s for --rerun-controller (repeatable)')
    ap.add_argument('--tolerance', type=float, default=1e-9, help='N, for --rerun-controller')
    args = ap.parse_args(remove_ros_args(argv)[1:])
    args.ros_argv = argv
    return args


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = parse_args(argv)
    if args.rerun_controller is not None:
        return rerun_main(args)
    return replay_main(args)


if __name__ == '__main__':
    sys.exit(main())
