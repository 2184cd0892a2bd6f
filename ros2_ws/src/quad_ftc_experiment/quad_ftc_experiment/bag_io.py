"""One loader for recorded runs: ``load_run(bag_path) -> Run`` with numpy arrays by topic.

Reads rosbag2 directories (``metadata.yaml`` + ``.mcap``): the MCAP chunks directly, or with rosbags'
``AnyReader`` (the reference, and the fallback for what the direct reader does not handle). A bag whose
recorder was killed (no ``metadata.yaml``, MCAP without summary/footer) is read with mcap's linear
reader instead, up to the last complete record; :func:`repair_bag` rewrites such a bag into a
complete one that every tool opens.

Conventions: times ``t`` in s from the header stamps (sim time in lockstep), else from the log
time (``log_t``, always present); quaternions converted from ROS ``xyzw`` to scalar-first ``wxyz``
(docs/design.md). No rclpy needed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quad_ftc_common.stamps import sec_from_ns
from quad_ftc_common.topics import BY_NAME, TOPIC_TYPES, relative



# -- decoding ------------------------------------------------------------------------------------
# Each topic's messages are decoded into "generic" arrays by message field (stamp, orientation,
# angular_velocity, vector, quaternion, position, velocity, effort), then named per topic below.
# Fast path: messages of one topic with the same byte layout (same length, frame_id, names and
# sequence lengths: the normal case) are decoded at once with numpy views on the stacked bytes;
# anything else goes through rosbags' deserialiser message by message. Both give equal arrays.

def _named(generic: dict, name: str) -> dict:
    g = generic

    def four(a):
        a = np.asarray(a, dtype=float)
        if a.ndim != 2:
            return np.full((len(g['stamp']), 4), np.nan)
        if a.shape[1] == 4:
            return a
        out = np.full((a.shape[0], 4), np.nan)
        out[:, :min(4, a.shape[1])] = a[:, :4]
        return out

    if name == 'imu':
        return {'q_wxyz': g['orientation'][:, [3, 0, 1, 2]], 'omega': g['angular_velocity']}
    if name == 'ground_truth/odometry':     # the true attitude (xyzw -> wxyz) and body rate
        return {'q_wxyz': g['pose_orientation'][:, [3, 0, 1, 2]], 'omega': g['twist_angular']}
    if name == 'rotors/thrust_cmd':
        return {'thrust': four(g['effort'])}
    if name == 'rotors/state':
        return {'thrust': four(g['effort']), 'speed': four(g['velocity'])}
    if name == 'fault/lambda':
        return {'lam': four(g['position'])}
    if name == 'observer/lambda_hat':
        return {'lambda_hat': four(g['position'])}
    if name == 'observer/scaling':
        pos = g['position']
        return {'r': pos[:, 0] if pos.ndim == 2 and pos.shape[1] else np.full(len(pos), np.nan)}
    if name == 'control/attitude_error':
        return {'e_q_wxyz': g['quaternion'][:, [3, 0, 1, 2]]}  # ROS xyzw -> wxyz
    vec = {'control/omega_error': 'omega_tilde', 'control/sliding_surface': 's',
           'control/torque_cmd': 'tau', 'observer/omega_error': 'e_omega',
           'observer/fault_torque': 'fault_torque'}
    if name in vec:
        return {vec[name]: g['vector']}
    return {}


DECODED_TOPICS = ('imu', 'ground_truth/odometry', 'rotors/thrust_cmd', 'rotors/state', 'fault/lambda',
                  'control/attitude_error', 'control/omega_error', 'control/sliding_surface',
                  'control/torque_cmd', 'observer/lambda_hat', 'observer/omega_error',
                  'observer/scaling', 'observer/fault_torque', '/clock')
FAST_TYPES = ('sensor_msgs/msg/Imu', 'sensor_msgs/msg/JointState', 'nav_msgs/msg/Odometry',
              'geometry_msgs/msg/Vector3Stamped', 'geometry_msgs/msg/QuaternionStamped',
              'rosgraph_msgs/msg/Clock')


def _align(p: int, n: int) -> int:
    """CDR alignment, relative to the payload after the 4-byte encapsulation header."""
    return 4 + ((p - 4 + n - 1) // n) * n


def cdr_layout(msgtype: str, raw) -> tuple[dict, list] | None:
    """Byte layout of one little-endian CDR message of a FAST_TYPES type.

    Returns ``(fields, structure)``: ``fields`` maps a generic field name to (offset, count) of
    float64 values (``stamp`` to the offset of int32 sec + uint32 nanosec); ``structure`` lists the
    (start, end) byte ranges that must be equal in every message sharing the layout (frame_id,
    names, sequence lengths; not padding, which DDS leaves uninitialised). None if not handled.
    """
    raw = memoryview(raw)
    if len(raw) < 12 or raw[1] != 1 or msgtype not in FAST_TYPES:
        return None
    u32 = lambda p: int.from_bytes(raw[p:p + 4], 'little')  # noqa: E731
    fields: dict = {'stamp': (4, 1)}
    if msgtype == 'rosgraph_msgs/msg/Clock':
        return (fields, []) if len(raw) >= 12 else None
    structure = []
    n = u32(12)  # frame_id length incl. NUL
    p = 16 + n
    structure.append((12, p))
    if msgtype == 'sensor_msgs/msg/JointState':
        p = _align(p, 4)
        count = u32(p)
        structure.append((p, p + 4))
        p += 4
        for _ in range(count):
            p = _align(p, 4)
            ln = u32(p)
            structure.append((p, p + 4 + ln))
            p += 4 + ln
        for key in ('position', 'velocity', 'effort'):
            p = _align(p, 4)
            k = u32(p)
            structure.append((p, p + 4))
            p += 4
            if k:
                p = _align(p, 8)
            fields[key] = (p, k)
            p += 8 * k
    elif msgtype == 'nav_msgs/msg/Odometry':
        p = _align(p, 4)                      # child_frame_id
        ln = u32(p)
        structure.append((p, p + 4 + ln))
        p = _align(p + 4 + ln, 8)
        for key, k in (('pose_position', 3), ('pose_orientation', 4), ('pose_covariance', 36),
                       ('twist_linear', 3), ('twist_angular', 3), ('twist_covariance', 36)):
            fields[key] = (p, k)
            p += 8 * k
    else:
        p = _align(p, 8)
        if msgtype == 'geometry_msgs/msg/Vector3Stamped':
            fields['vector'] = (p, 3)
            p += 24
        elif msgtype == 'geometry_msgs/msg/QuaternionStamped':
            fields['quaternion'] = (p, 4)
            p += 32
        else:  # Imu: orientation, cov, angular_velocity, cov, linear_acceleration, cov
            for key, k in (('orientation', 4), ('orientation_covariance', 9),
                           ('angular_velocity', 3), ('angular_velocity_covariance', 9),
                           ('linear_acceleration', 3), ('linear_acceleration_covariance', 9)):
                fields[key] = (p, k)
                p += 8 * k
    if p > len(raw) or len(raw) - p > 7:
        return None
    return fields, structure


def _decode_fast(msgtype: str, raws: list) -> dict | None:
    """Generic arrays for messages with one common layout, or None (use the slow path)."""
    lay = cdr_layout(msgtype, raws[0])
    if lay is None:
        return None
    fields, structure = lay
    length = len(raws[0])
    if len(set(map(len, raws))) != 1:
        return None
    arr = np.frombuffer(b''.join(raws), dtype=np.uint8).reshape(len(raws), length)
    if np.any(arr[:, 1] != 1):
        return None
    for a, b in structure:
        if b > a and not np.array_equal(arr[:, a:b], np.broadcast_to(arr[0, a:b], (len(raws), b - a))):
            return None
    out = {}
    sec = np.ascontiguousarray(arr[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
    nsec = np.ascontiguousarray(arr[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
    out['stamp'] = sec * 1_000_000_000 + nsec
    for key, (off, k) in fields.items():
        if key == 'stamp':
            continue
        out[key] = np.ascontiguousarray(arr[:, off:off + 8 * k]).view('<f8').reshape(len(raws), k)
    return out


def deserialize_lenient(typestore, raw, msgtype: str):
    """rosbags CDR deserialisation without its exact-size check (tolerates trailing padding)."""
    msgdef = typestore.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    msg, _pos = func(memoryview(raw)[4:], 0, msgdef.cls, typestore)
    return msg


def _decode_slow(msgtype: str, raws: list, typestore) -> dict:
    rows: dict[str, list] = {}
    for raw in raws:
        m = deserialize_lenient(typestore, raw, msgtype)
        if msgtype == 'rosgraph_msgs/msg/Clock':
            st = m.clock
        else:
            st = m.header.stamp
        rows.setdefault('stamp', []).append(st.sec * 1_000_000_000 + st.nanosec)
        if msgtype == 'nav_msgs/msg/Odometry':
            o, a = m.pose.pose.orientation, m.twist.twist.angular
            rows.setdefault('pose_orientation', []).append([o.x, o.y, o.z, o.w])
            rows.setdefault('twist_angular', []).append([a.x, a.y, a.z])
        for key in ('orientation', 'angular_velocity', 'vector', 'quaternion'):
            v = getattr(m, key, None)
            if v is not None:
                vals = [v.x, v.y, v.z] + ([v.w] if hasattr(v, 'w') else [])
                rows.setdefault(key, []).append(vals)
        for key in ('position', 'velocity', 'effort'):
            v = getattr(m, key, None)
            if v is not None:
                rows.setdefault(key, []).append([float(x) for x in v])
    out = {'stamp': np.asarray(rows.get('stamp', []), dtype=np.int64)}
    for key, vals in rows.items():
        if key == 'stamp':
            continue
        width = max((len(v) for v in vals), default=0)
        a = np.full((len(vals), width), np.nan)
        for i, v in enumerate(vals):
            a[i, :len(v)] = v
        out[key] = a
    return out


def decode_topic(msgtype: str, raws: list, typestore=None, fast: bool = True) -> dict:
    """Generic arrays (see module notes) of one topic's raw CDR messages."""
    if not raws:
        return {'stamp': np.zeros(0, dtype=np.int64)}
    if fast:
        got = _decode_fast(msgtype, raws)
        if got is not None:
            return got
    if typestore is None:
        typestore = _typestore()
    return _decode_slow(msgtype, raws, typestore)


_TYPESTORE = None


def _typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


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
        ``imu``: q_wxyz (N,4), omega (N,3) rad/s; ``ground_truth/odometry`` (``run.truth``): q_wxyz
        (N,4), omega (N,3) rad/s, the plant's true state; ``rotors/thrust_cmd``: thrust (N,4) N;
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
    truth = property(lambda self: self['ground_truth/odometry'])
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
    def run_info(self) -> dict | None:
        """The run's configuration the launcher stored in the bag (scenario, every node's effective
        parameters, seed, code version), or None for a bag without it."""
        custom = (self.metadata or {}).get('custom_data') or {}
        text = custom.get('quad_ftc.run_info')
        if not text:
            return None
        if custom.get('quad_ftc.run_info_encoding') == 'json+zlib+base64':
            import base64
            import zlib
            text = zlib.decompress(base64.b64decode(text)).decode()
        return json.loads(text)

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
    """Collects raw messages by topic while a bag is read; decodes at the end."""

    def __init__(self, namespace: str, fast: bool = True):
        self.namespace = namespace
        self.fast = fast
        self.raws: dict[str, list] = {}
        self.log_ns: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.schedule: str | None = None
        self.diag_last: dict[tuple, dict] = {}
        self._names: dict[str, str] = {}

    def add(self, topic: str, msgtype: str, log_ns: int, raw) -> None:
        name = self._names.get(topic)
        if name is None:
            name = self._names[topic] = relative(topic, self.namespace)
        self.counts[name] = self.counts.get(name, 0) + 1
        self.types[name] = msgtype
        if name in DECODED_TOPICS:
            self.raws.setdefault(name, []).append(raw)
            self.log_ns.setdefault(name, []).append(log_ns)
        elif name == 'fault/schedule':
            self.schedule = deserialize_lenient(_typestore(), raw, msgtype).data
        elif name in ('diagnostics', 'fault/state'):
            self.raws.setdefault(name, [None])[0] = raw  # keep the last one per topic
            m = deserialize_lenient(_typestore(), raw, msgtype) if msgtype.endswith(
                'DiagnosticArray') else None
            if m is not None:
                for d in _diag_to_dicts(m):
                    self.diag_last[(name, d['hardware_id'], d['name'])] = dict(d, topic=name)

    def _name(self, topic: str) -> str:
        name = self._names.get(topic)
        if name is None:
            name = self._names[topic] = relative(topic, self.namespace)
        return name

    def decoded(self, topic: str) -> bool:
        return self._name(topic) in DECODED_TOPICS

    def note(self, topic: str, msgtype: str) -> None:
        """A topic seen (its place in ``counts`` and ``types``), before its messages are added."""
        name = self._name(topic)
        self.counts.setdefault(name, 0)
        self.types[name] = msgtype

    def add_many(self, topic: str, msgtype: str, log_ns: list, raws: list) -> None:
        """Messages of one decoded topic, in order (what :meth:`add` does for each)."""
        name = self._name(topic)
        self.counts[name] = self.counts.get(name, 0) + len(raws)
        self.types[name] = msgtype
        self.raws.setdefault(name, []).extend(raws)
        self.log_ns.setdefault(name, []).extend(log_ns)

    def series(self) -> dict[str, Series]:
        out = {}
        for name in DECODED_TOPICS:
            raws = self.raws.get(name)
            if not raws:
                continue
            gen = decode_topic(self.types[name], raws, fast=self.fast)
            t = sec_from_ns(gen['stamp'])
            log_t = sec_from_ns(np.asarray(self.log_ns[name], dtype=np.int64))
            fields = _named(gen, name)
            fields['ns'] = gen['stamp']            # the stamps as integer nanoseconds
            order = np.argsort(t, kind='stable')
            if np.any(order != np.arange(len(t))):
                t, log_t = t[order], log_t[order]
                fields = {k: v[order] for k, v in fields.items()}
            out[name] = Series(name, t, log_t, fields)
        return out


def sequence_gaps(metadata: dict) -> dict:
    """``{topic: n}`` of the topics whose publisher sequence numbers had gaps (messages lost before the
    recorder), from a bag's ``metadata.yaml`` information (the recorder's ``quad_ftc.sequence_gaps``
    custom data; topics with several publishers are not countable and not in it); {} if none, or if
    the bag does not say."""
    import ast
    text = ((metadata or {}).get('custom_data') or {}).get('quad_ftc.sequence_gaps')
    try:
        gaps = ast.literal_eval(text) if text else {}
    except (ValueError, SyntaxError):
        return {}
    return {k: int(v) for k, v in gaps.items() if v} if isinstance(gaps, dict) else {}


def bag_sequence_gaps(bag_dir) -> dict:
    """:func:`sequence_gaps` of the bag in ``bag_dir`` (its metadata.yaml only; no message is read)."""
    return sequence_gaps(_read_metadata(Path(bag_dir)))


def _read_metadata(bag_dir: Path) -> dict:
    meta = bag_dir / 'metadata.yaml'
    if not meta.exists():
        return {}
    from ruamel.yaml import YAML
    doc = YAML(typ='safe').load(meta.read_text())
    return (doc or {}).get('rosbag2_bagfile_information', {}) or {}


_MCAP_MAGIC = b'\x89MCAP0\r\n'


class _NotPlainMcap(Exception):
    """The file uses something _load_mcap_chunks does not read (the caller uses rosbags instead)."""


def _load_mcap_chunks(mcap_path: Path, acc: _Accumulator) -> None:
    """Every message of a complete MCAP file into ``acc``, reading its chunk records directly (zstd or
    uncompressed): the messages of one topic in file order, which is the recorder's write order (the
    order AnyReader gives them, which merges topics by log time; the loader sorts by stamp anyway).
    About 5x faster than AnyReader's message iterator on the rig's bags (1.2 M messages for a 170 s
    run). Raises _NotPlainMcap for anything else (another compression, an unexpected record)."""
    import struct
    u16, u32, u64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
    head = struct.Struct('<BQ')
    msg_head = struct.Struct('<HIQQ')          # channel id, sequence, log time, publish time
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    per_channel: dict[int, tuple[list, list]] = {}

    def string(buf, p):
        n = u32.unpack_from(buf, p)[0]
        return bytes(buf[p + 4:p + 4 + n]).decode(), p + 4 + n

    def records(buf, top: bool):
        mv = memoryview(buf)
        p, end = (8, len(buf) - 8) if top else (0, len(buf))
        while p < end:
            op, ln = head.unpack_from(buf, p)
            c = p + 9
            if op == 0x05:                                      # Message
                ch, _seq, log_ns, _pub = msg_head.unpack_from(buf, c)
                lists = per_channel.get(ch)
                if lists is None:
                    lists = per_channel[ch] = ([], [])
                lists[0].append(log_ns)
                lists[1].append(mv[c + 22:c + ln])
            elif op == 0x06:                                    # Chunk
                q = c + 24 + 4                                  # start, end, uncompressed size, crc
                size = u64.unpack_from(buf, c + 16)[0]
                compression, q = string(buf, q)
                n = u64.unpack_from(buf, q)[0]
                data = buf[q + 8:q + 8 + n]
                if compression == 'zstd':
                    import zstandard
                    data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
                elif compression != '':
                    raise _NotPlainMcap(f'chunk compression {compression!r}')
                records(data, False)
            elif op == 0x03:                                    # Schema
                sid = u16.unpack_from(buf, c)[0]
                schemas[sid], _ = string(buf, c + 2)
            elif op == 0x04:                                    # Channel
                cid, sid = u16.unpack_from(buf, c)[0], u16.unpack_from(buf, c + 2)[0]
                topic, _ = string(buf, c + 4)
                channels[cid] = (topic, schemas.get(sid, ''))
            elif op == 0x0F:                                    # DataEnd: the summary follows
                return False
            elif op == 0x00 or op > 0x10:
                raise _NotPlainMcap(f'record opcode {op:#x}')
            p = c + ln
        return True

    data = mcap_path.read_bytes()
    if data[:8] != _MCAP_MAGIC:
        raise _NotPlainMcap('no MCAP magic')
    records(data, True)
    if set(per_channel) - set(channels):
        raise _NotPlainMcap('a message on an unknown channel')
    # the order AnyReader gives: topics by their first message's log time, and the few messages that
    # are not decoded as arrays (schedule, diagnostics: the last one per key is kept) merged by log time
    firsts = sorted(per_channel, key=lambda ch: per_channel[ch][0][0])
    rest = []
    for ch in firsts:
        topic, msgtype = channels[ch]
        logs, raws = per_channel[ch]
        if acc.decoded(topic):
            acc.add_many(topic, msgtype, logs, raws)
        else:
            acc.note(topic, msgtype)
            rest.extend((t, i, topic, msgtype, raw) for i, (t, raw) in enumerate(zip(logs, raws)))
    for t, _i, topic, msgtype, raw in sorted(rest, key=lambda m: (m[0], m[1])):
        acc.add(topic, msgtype, t, raw)


def _load_anyreader(bag_dir: Path, acc: _Accumulator) -> None:
    from rosbags.highlevel import AnyReader
    with AnyReader([bag_dir]) as reader:
        for conn, log_ns, raw in reader.messages():
            acc.add(conn.topic, conn.msgtype, log_ns, raw)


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


def _load_mcap(mcap_path: Path, acc: _Accumulator) -> None:
    for topic, msgtype, log_ns, _msg, raw in iter_mcap_tolerant(mcap_path, decode=False):
        acc.add(topic, msgtype, log_ns, raw)


def load_run(bag_path, namespace: str | None = None, fast: bool = True, reader: str = 'chunks') -> Run:
    """Load a recorded run into numpy arrays by topic (see :class:`Run`).

    ``reader``: ``'chunks'`` reads a complete bag's MCAP chunks directly (falls back to rosbags for
    what it does not read), ``'anyreader'`` through rosbags' AnyReader (the reference).

    ``bag_path``: a rosbag2 directory, or an ``.mcap`` file. ``namespace``: the run's namespace
    (default: from metadata custom_data ``quad_ftc.namespace``, else inferred from the ``imu`` topic).
    ``fast=False`` decodes every message with rosbags (the reference for the numpy fast path).
    """
    bag_dir, mcap_path = _bag_dir_and_mcap(Path(bag_path))
    meta = _read_metadata(bag_dir)
    custom = meta.get('custom_data') or {}
    if namespace is None:
        namespace = custom.get('quad_ftc.namespace')
    complete = bool(meta) and mcap_path is not None and mcap_is_complete(mcap_path)
    if namespace is None:
        namespace = _infer_namespace(meta, mcap_path)
    acc = _Accumulator(namespace or '', fast=fast)
    if complete and reader == 'chunks':
        try:
            _load_mcap_chunks(mcap_path, acc)
        except _NotPlainMcap:
            acc = _Accumulator(namespace or '', fast=fast)
            _load_anyreader(bag_dir, acc)
    elif complete:
        _load_anyreader(bag_dir, acc)
    elif mcap_path is not None:
        _load_mcap(mcap_path, acc)
    else:
        raise FileNotFoundError(f'{bag_path}: no .mcap file found')
    controller = custom.get('quad_ftc.controller') or _controller_from_path(bag_dir)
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
    writer.set_custom_data('quad_ftc.repaired_from', str(mcap_path))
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

    from quad_ftc_common.topics import resolve

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.set_custom_data('quad_ftc.namespace', '/' + namespace.strip('/') if namespace else '/')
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
