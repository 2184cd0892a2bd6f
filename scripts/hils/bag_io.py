"""One loader for recorded runs: ``load_run(bag_path) -> Run`` with numpy arrays by topic.

Reads rosbag2 directories (``metadata.yaml`` + ``.mcap``) with rosbags' ``AnyReader``. A bag whose
recorder was killed (no ``metadata.yaml``, MCAP without summary/footer) is read with mcap's linear
reader instead, up to the last complete record; :func:`repair_bag` rewrites such a bag into a
complete one that every tool opens.

Conventions: times ``t`` in s from the header stamps (sim time in lockstep), else from the log
time (``log_t``, always present); quaternions converted from ROS ``xyzw`` to scalar-first ``wxyz``
(docs/design.md). No rclpy needed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hils.topics import BY_NAME, TOPIC_TYPES, relative

NS = 1e-9


# -- per-topic field extraction (duck-typed: works on rosbags and mcap_ros2 message objects) --------
def _stamp(msg) -> float:
    st = msg.header.stamp
    return st.sec + st.nanosec * NS


def _vec3(v) -> list[float]:
    return [v.x, v.y, v.z]


def _quat_wxyz(q) -> list[float]:
    return [q.w, q.x, q.y, q.z]  # ROS xyzw -> wxyz


def _four(seq) -> list[float]:
    vals = [float(x) for x in seq]
    if len(vals) == 4:
        return vals
    return (vals + [math.nan] * 4)[:4]


def _imu(m):
    return {'q_wxyz': _quat_wxyz(m.orientation), 'omega': _vec3(m.angular_velocity)}


def _vec_field(name):
    def f(m):
        return {name: _vec3(m.vector)}
    return f


def _joint(**wanted):
    def f(m):
        out = {}
        for key, attr in wanted.items():
            out[key] = _four(getattr(m, attr))
        return out
    return f


def _scaling(m):
    pos = list(m.position)
    return {'r': float(pos[0]) if pos else math.nan}


DECODERS = {
    'imu': _imu,
    'rotors/thrust_cmd': _joint(thrust=('effort')),
    'rotors/state': _joint(thrust='effort', speed='velocity'),
    'fault/lambda': _joint(lam='position'),
    'control/attitude_error': lambda m: {'e_q_wxyz': _quat_wxyz(m.quaternion)},
    'control/omega_error': _vec_field('omega_tilde'),
    'control/sliding_surface': _vec_field('s'),
    'control/torque_cmd': _vec_field('tau'),
    'observer/lambda_hat': _joint(lambda_hat='position'),
    'observer/omega_error': _vec_field('e_omega'),
    'observer/scaling': _scaling,
    'observer/fault_torque': _vec_field('fault_torque'),
}
HEADERLESS = {'/clock', 'fault/schedule'}


@dataclass
class Series:
    """Arrays of one topic. ``t`` [s] header stamp (log time if the type has no header),
    ``log_t`` [s] bag log time; the decoded fields are attributes (and ``fields``)."""

    topic: str
    t: np.ndarray
    log_t: np.ndarray
    fields: dict = field(default_factory=dict)

    def __getattr__(self, name):
        fields = self.__dict__.get('fields', {})
        if name in fields:
            return fields[name]
        raise AttributeError(f'{self.topic!r} has no field {name!r} (has {sorted(fields)})')

    def __len__(self):
        return len(self.t)

    def window(self, t0: float, t1: float) -> 'Series':
        m = (self.t >= t0) & (self.t <= t1)
        return Series(self.topic, self.t[m], self.log_t[m], {k: v[m] for k, v in self.fields.items()})


def _empty(topic: str) -> Series:
    return Series(topic, np.zeros(0), np.zeros(0), {})


@dataclass
class Run:
    """One recorded run.

    Attributes
    ----------
    path : Path
        Bag directory (or .mcap file).
    controller : str or None
        ``iifc`` / ``smc``: from metadata custom_data, else the bag dir layout
        ``<run>/<controller>/bag``.
    series : dict[str, Series]
        By table topic name (relative, ``/clock`` absolute). Decoded topics have fields:
        ``imu``: q_wxyz (N,4), omega (N,3) rad/s; ``rotors/thrust_cmd``: thrust (N,4) N;
        ``rotors/state``: thrust (N,4) N, speed (N,4) rad/s; ``fault/lambda``: lam (N,4);
        ``control/attitude_error``: e_q_wxyz (N,4); ``control/omega_error``: omega_tilde (N,3);
        ``control/sliding_surface``: s (N,3); ``control/torque_cmd``: tau (N,3) N m;
        ``observer/lambda_hat``: lambda_hat (N,4); ``observer/omega_error``: e_omega (N,3);
        ``observer/scaling``: r (N,); ``observer/fault_torque``: fault_torque (N,3) N m.
    counts, types : dict
        Message count and ROS type per recorded topic (table name when it is one).
    fault_schedule : str or None
        JSON of the last ``fault/schedule`` message (``FaultSchedule.to_json()``).
    diagnostics : list
        Last ``diagnostics`` / ``fault/state`` messages as plain dicts (per hardware id).
    complete : bool
        False when read from a bag without summary (recorder killed).
    """

    path: Path
    controller: str | None
    series: dict
    counts: dict
    types: dict
    fault_schedule: str | None = None
    diagnostics: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    complete: bool = True

    def __getitem__(self, topic: str) -> Series:
        return self.series.get(topic) or _empty(topic)

    # convenient names
    imu = property(lambda self: self['imu'])
    thrust_cmd = property(lambda self: self['rotors/thrust_cmd'])
    rotors = property(lambda self: self['rotors/state'])
    fault_lambda = property(lambda self: self['fault/lambda'])
    attitude_error = property(lambda self: self['control/attitude_error'])
    omega_tilde = property(lambda self: self['control/omega_error'])
    sliding_surface = property(lambda self: self['control/sliding_surface'])
    torque_cmd = property(lambda self: self['control/torque_cmd'])
    lambda_hat = property(lambda self: self['observer/lambda_hat'])
    e_omega = property(lambda self: self['observer/omega_error'])
    scaling = property(lambda self: self['observer/scaling'])
    fault_torque = property(lambda self: self['observer/fault_torque'])

    @property
    def fault_entries(self) -> list[dict]:
        if not self.fault_schedule:
            return []
        doc = json.loads(self.fault_schedule)
        return list(doc.get('faults', []) if isinstance(doc, dict) else doc)

    @property
    def fault_times(self) -> list[float]:
        """Sorted distinct onset times [s] of the scheduled faults (pattern != 'none')."""
        return sorted({float(e['start']) for e in self.fault_entries
                       if e.get('pattern', 'none') != 'none'})

    @property
    def transition_times(self) -> list[float]:
        """All distinct entry start times [s] (as ``FaultSchedule.transition_times``)."""
        return sorted({float(e['start']) for e in self.fault_entries})

    @property
    def t_end(self) -> float:
        ends = [s.t[-1] for s in self.series.values() if len(s.t)]
        return float(max(ends)) if ends else 0.0


# -- reading -----------------------------------------------------------------------------------------
def _controller_from_path(path: Path) -> str | None:
    p = path if path.is_dir() else path.parent
    for cand in (p.name, p.parent.name):
        if cand in ('iifc', 'smc'):
            return cand
    return None


def _bag_dir_and_mcap(path: Path) -> tuple[Path, Path | None]:
    path = Path(path)
    if path.is_file():
        return path.parent, path
    mcaps = sorted(path.glob('*.mcap'))
    return path, (mcaps[0] if mcaps else None)


def _diag_to_dicts(m) -> list[dict]:
    out = []
    for st in m.status:
        out.append({'name': st.name, 'hardware_id': st.hardware_id, 'level': int(st.level),
                    'message': st.message,
                    'values': {kv.key: kv.value for kv in st.values}})
    return out


class _Accumulator:
    def __init__(self, namespace: str):
        self.namespace = namespace
        self.rows: dict[str, list] = {}
        self.times: dict[str, list] = {}
        self.log_times: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.schedule: str | None = None
        self.diag_last: dict[tuple, dict] = {}

    def wants_decode(self, topic: str) -> bool:
        name = relative(topic, self.namespace)
        return name in DECODERS or name in HEADERLESS or name in ('diagnostics', 'fault/state')

    def add(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        name = relative(topic, self.namespace)
        self.counts[name] = self.counts.get(name, 0) + 1
        self.types[name] = msgtype
        if msg is None:
            return
        if name == 'fault/schedule':
            self.schedule = msg.data
        if name in ('diagnostics', 'fault/state'):
            for d in _diag_to_dicts(msg):
                self.diag_last[(name, d['hardware_id'], d['name'])] = dict(d, topic=name)
            return
        dec = DECODERS.get(name)
        if dec is None and name not in HEADERLESS:
            return
        if name == '/clock':
            t = msg.clock.sec + msg.clock.nanosec * NS
        elif hasattr(msg, 'header'):
            t = _stamp(msg)
        else:
            t = log_ns * NS
        self.times.setdefault(name, []).append(t)
        self.log_times.setdefault(name, []).append(log_ns * NS)
        if dec is not None:
            self.rows.setdefault(name, []).append(dec(msg))

    def series(self) -> dict[str, Series]:
        out = {}
        for name, times in self.times.items():
            rows = self.rows.get(name, [])
            fields = {}
            if rows:
                for key in rows[0]:
                    fields[key] = np.asarray([r[key] for r in rows], dtype=float)
            t = np.asarray(times, dtype=float)
            log_t = np.asarray(self.log_times[name], dtype=float)
            order = np.argsort(t, kind='stable')
            if np.any(order != np.arange(len(t))):
                t, log_t = t[order], log_t[order]
                fields = {k: v[order] for k, v in fields.items()}
            out[name] = Series(name, t, log_t, fields)
        return out


def _read_metadata(bag_dir: Path) -> dict:
    meta = bag_dir / 'metadata.yaml'
    if not meta.exists():
        return {}
    from ruamel.yaml import YAML
    doc = YAML(typ='safe').load(meta.read_text())
    return (doc or {}).get('rosbag2_bagfile_information', {}) or {}


def _load_anyreader(bag_dir: Path, acc: _Accumulator) -> None:
    from rosbags.highlevel import AnyReader
    with AnyReader([bag_dir]) as reader:
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype) if acc.wants_decode(conn.topic) else None
            acc.add(conn.topic, conn.msgtype, log_ns, msg)


def iter_mcap_tolerant(mcap_path: Path, decode: bool = True):
    """Yield (topic, msgtype, log_time_ns, decoded msg or None, raw bytes) from an MCAP file,
    reading linearly and stopping quietly at a truncated tail (file of a killed recorder).

    Returns (via StopIteration value) nothing; check :func:`mcap_is_complete` for the footer.
    """
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, object] = {}
    with open(mcap_path, 'rb') as fh:
        reader = NonSeekingReader(fh)
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, OSError):
                return  # truncated record at the end: everything before it was yielded
            msgtype = schema.name if schema is not None else ''
            msg = None
            if decode and schema is not None:
                dec = decoders.get(schema.id)
                if dec is None:
                    dec = factory.decoder_for(channel.message_encoding, schema)
                    decoders[schema.id] = dec
                msg = dec(message.data)
            yield channel.topic, msgtype, message.log_time, msg, message.data


def mcap_is_complete(mcap_path: Path) -> bool:
    """True if the MCAP file ends with a footer and magic (closed properly)."""
    with open(mcap_path, 'rb') as fh:
        fh.seek(0, 2)
        size = fh.tell()
        if size < 8 + 29:
            return False
        fh.seek(size - 8)
        return fh.read(8) == b'\x89MCAP0\r\n'


def _load_mcap(mcap_path: Path, acc: _Accumulator, wants=None) -> None:
    for topic, msgtype, log_ns, msg, _raw in iter_mcap_tolerant(mcap_path):
        acc.add(topic, msgtype, log_ns, msg if acc.wants_decode(topic) else None)


def load_run(bag_path, namespace: str | None = None) -> Run:
    """Load a recorded run into numpy arrays by topic (see :class:`Run`).

    ``bag_path``: a rosbag2 directory, or an ``.mcap`` file. ``namespace``: the run's namespace
    (default: from metadata custom_data ``hils.namespace``, else inferred from the ``imu`` topic).
    """
    bag_dir, mcap_path = _bag_dir_and_mcap(Path(bag_path))
    meta = _read_metadata(bag_dir)
    custom = meta.get('custom_data') or {}
    if namespace is None:
        namespace = custom.get('hils.namespace')
    complete = bool(meta) and mcap_path is not None and mcap_is_complete(mcap_path)
    if namespace is None:
        namespace = _infer_namespace(meta, mcap_path)
    acc = _Accumulator(namespace or '')
    if complete:
        _load_anyreader(bag_dir, acc)
    elif mcap_path is not None:
        _load_mcap(mcap_path, acc)
    else:
        raise FileNotFoundError(f'{bag_path}: no .mcap file found')
    controller = custom.get('hils.controller') or _controller_from_path(bag_dir)
    return Run(path=bag_dir, controller=controller or None, series=acc.series(),
               counts=acc.counts, types=acc.types, fault_schedule=acc.schedule,
               diagnostics=list(acc.diag_last.values()), metadata=meta, complete=complete)


def _infer_namespace(meta: dict, mcap_path: Path | None) -> str:
    names = [t['topic_metadata']['name'] for t in meta.get('topics_with_message_count', [])]
    if not names and mcap_path is not None:
        for topic, *_ in iter_mcap_tolerant(mcap_path, decode=False):
            names.append(topic)
            if topic.endswith('/imu'):
                break
    for n in names:
        if n.endswith('/imu'):
            return n[:-len('/imu')] or ''
    return ''


# -- repair / writing ---------------------------------------------------------------------------
def repair_bag(src, dst) -> dict[str, int]:
    """Rewrite the readable part of a bag (e.g. after ``kill -9`` of the recorder) as a complete
    rosbag2 MCAP bag at ``dst`` (new directory): the messages, their log times, topics and types,
    with a summary and ``metadata.yaml``. Returns message counts per topic.
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    bag_dir, mcap_path = _bag_dir_and_mcap(Path(src))
    if mcap_path is None:
        raise FileNotFoundError(f'{src}: no .mcap file found')
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    conns = {}
    writer = Writer(Path(dst), version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.set_custom_data('hils.repaired_from', str(mcap_path))
    writer.open()
    try:
        for topic, msgtype, log_ns, _msg, raw in iter_mcap_tolerant(mcap_path, decode=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
            writer.write(conns[topic], log_ns, raw)
            counts[topic] = counts.get(topic, 0) + 1
    finally:
        writer.close()
    return counts


def write_bag(path, messages, namespace: str = '', compress: bool = True,
              custom_data: dict | None = None) -> dict[str, int]:
    """Write a bag from ``(topic, log_time_ns, rclpy_message)`` tuples (test helper).

    ``topic`` is a table name (relative names resolve under ``namespace``) or any full name, whose
    type is then taken from the table; serialisation uses rclpy (needs the ROS message packages).
    """
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from hils.topics import resolve

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.set_custom_data('hils.namespace', '/' + namespace.strip('/') if namespace else '/')
    for k, v in (custom_data or {}).items():
        writer.set_custom_data(k, str(v))
    writer.open()
    conns, counts = {}, {}
    try:
        for topic, log_ns, msg in messages:
            full = resolve(topic, namespace)
            name = relative(full, namespace)
            if full not in conns:
                msgtype = TOPIC_TYPES.get(name) or _type_of(msg)
                conns[full] = writer.add_connection(full, msgtype, typestore=typestore)
            writer.write(conns[full], int(log_ns),
                         _canonical_cdr(serialize_message(msg), conns[full].msgtype, typestore))
            counts[full] = counts.get(full, 0) + 1
    finally:
        writer.close()
    return counts


def _canonical_cdr(raw: bytes, msgtype: str, typestore) -> bytes:
    """Exact-length CDR of a message serialised by ``rclpy.serialization.serialize_message``.

    rclpy's buffer can be longer than the message (e.g. JointState with names: 92 bytes for an
    84-byte message, the tail uninitialised); DDS sends only the message, so recorded bags are
    exact, but rosbags rejects the padded form ("CDR message size mismatch"). Decode leniently
    and re-encode with rosbags.
    """
    msgdef = typestore.get_msgdef(msgtype)
    little = bool(raw[1])
    func = msgdef.deserialize_cdr_le if little else msgdef.deserialize_cdr_be
    msg, _pos = func(raw[4:], 0, msgdef.cls, typestore)
    return bytes(typestore.serialize_cdr(msg, msgtype, little_endian=little))


def _type_of(msg) -> str:
    mod = type(msg).__module__.split('.')  # e.g. sensor_msgs.msg._imu
    return f'{mod[0]}/msg/{type(msg).__name__}'


__all__ = ['Run', 'Series', 'load_run', 'repair_bag', 'write_bag', 'iter_mcap_tolerant',
           'mcap_is_complete', 'BY_NAME']
